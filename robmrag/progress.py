"""Progress lines for long work: done / total, rate and ETA, in the terminal and in notebooks.

Plain printed lines (no carriage returns, no widgets) so that they read the same in a terminal,
in papermill's streamed log and in the executed notebook.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO


def _fmt_duration(seconds: float) -> str:
    seconds = max(0.0, seconds)
    if seconds < 90:
        return f"{seconds:.0f}s"
    if seconds < 5400:
        return f"{seconds / 60:.1f}min"
    return f"{seconds / 3600:.1f}h"


class Progress:
    """Prints ``label: done/total (pct) rate/s ETA`` at most every ``interval`` seconds.

    Args:
        total: Number of items expected.
        label: What is being counted, e.g. ``"testset episodes"``.
        interval: Minimum seconds between two lines (the last line is always printed).
        unit: Unit name for the rate.
        stream: Where to print (default stdout, which papermill captures).
    """

    def __init__(
        self,
        total: int,
        label: str,
        interval: float = 10.0,
        unit: str = "it",
        stream: TextIO | None = None,
    ) -> None:
        self.total, self.label, self.interval, self.unit = total, label, interval, unit
        self.stream = stream or sys.stdout
        self.done = 0
        self.start = time.perf_counter()
        self._last = -1e9
        self.extra = ""

    def update(self, n: int = 1, extra: str = "") -> None:
        """Count ``n`` more items done; ``extra`` is appended to the line (e.g. success rate)."""
        self.done += n
        self.extra = extra or self.extra
        now = time.perf_counter()
        if now - self._last >= self.interval or self.done >= self.total:
            self._last = now
            self.stream.write(self.line() + "\n")
            self.stream.flush()

    def line(self) -> str:
        """The current progress line."""
        elapsed = time.perf_counter() - self.start
        rate = self.done / elapsed if elapsed > 0 else 0.0
        left = (self.total - self.done) / rate if rate > 0 else float("nan")
        pct = 100.0 * self.done / self.total if self.total else 100.0
        eta = _fmt_duration(left) if left == left else "?"
        tail = f" | {self.extra}" if self.extra else ""
        return (
            f"{self.label}: {self.done}/{self.total} ({pct:.0f}%) "
            f"{rate:.2f} {self.unit}/s, elapsed {_fmt_duration(elapsed)}, ETA {eta}{tail}"
        )
