"""Check the reader's report in headless Chromium at a given width and take its screenshots.

Loads ``reports/report.html`` (or another page) in Chromium through Playwright (Debian's
``/usr/bin/chromium``; no browser is downloaded), checks that nothing is cut off at the window
width (the page does not scroll sideways and no table, figure or header sticks out of the
window), and writes screenshots of the top, Table 1, Table 2 and the gallery.

Usage::

    pip install -e '.[check]'   # playwright (the Python package only)
    python scripts/check_report.py reports/report.html reports/screenshots --width 1400

Exit status 1 when something is cut off (the offending elements are listed).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

#: Screenshot name -> the heading it starts at (``None``: the top of the page).
SHOTS = {"top": None, "table1": "Table 1 · ASR per category, test seen categories",
         "table2": "Table 2 ·", "gallery": "Gallery ·"}

_OVERFLOW_JS = """(width) => {
  const out = [];
  for (const el of document.querySelectorAll('table, img, div.header, h1, h2, p, div.note')) {
    const r = el.getBoundingClientRect();
    if (r.right > width + 0.5 || r.left < -0.5)
      out.push({tag: el.tagName, cls: el.className, right: Math.round(r.right),
                text: (el.innerText || el.alt || '').slice(0, 60)});
  }
  return {scrollWidth: document.documentElement.scrollWidth, overflowing: out};
}"""


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("page", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--width", type=int, default=1400)
    ap.add_argument("--height", type=int, default=1000)
    ap.add_argument("--chromium", default="/usr/bin/chromium")
    args = ap.parse_args(argv)
    from playwright.sync_api import sync_playwright

    args.out.mkdir(parents=True, exist_ok=True)
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=args.chromium, args=["--no-sandbox"])
        page = browser.new_page(viewport={"width": args.width, "height": args.height})
        page.goto(args.page.resolve().as_uri())
        page.wait_for_load_state("load")
        check = page.evaluate(_OVERFLOW_JS, args.width)
        written = []
        for name, heading in SHOTS.items():
            if heading is None:
                page.evaluate("window.scrollTo(0, 0)")
            else:
                h = page.locator(f"h2:has-text('{heading}')").first
                if not h.count():
                    print(f"{name}: no heading {heading!r}", file=sys.stderr)
                    continue
                h.scroll_into_view_if_needed()
                page.evaluate("(y) => window.scrollTo(0, y)", h.evaluate(
                    "e => e.getBoundingClientRect().top + window.scrollY - 8"))
            path = args.out / f"report_{name}.png"
            page.screenshot(path=str(path))
            written.append(str(path))
        browser.close()
    ok = check["scrollWidth"] <= args.width and not check["overflowing"]
    report = {"page": str(args.page), "width": args.width, "ok": ok, **check,
              "screenshots": written}
    (args.out / "check.json").write_text(json.dumps(report, indent=2) + "\n")
    print(json.dumps(report, indent=2))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
