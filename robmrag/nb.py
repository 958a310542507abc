"""The papermill runner: one DVC stage = one line that executes one notebook.

Usage (what ``dvc.yaml`` calls)::

    python -m robmrag.nb STAGE [--params params.yaml] [--item KEY=VALUE ...]

``STAGE`` names the step (``assets``, ``testset``, ...). The runner

1. finds the notebook ``notebooks/NN_STAGE.py`` (jupytext percent format; only text sources are
   committed) and the sections of ``params.yaml`` the stage reads (``STAGE_SECTIONS``),
2. validates the whole of ``params.yaml`` through :mod:`robmrag.config` (a typo fails here, before
   any work, with the file and key named),
3. converts the notebook in memory, sets the ``robmrag`` kernel (installed into the virtual
   environment by ``scripts/setup.sh``), creates the output folder, and runs
   ``papermill.execute_notebook`` with one parameter per section (a dict) plus ``item`` for
   ``foreach``/``matrix`` stages, streaming cell output to the terminal,
4. writes the executed notebook to ``reports/executed/NN_STAGE[@ITEM].ipynb`` and, with
   ``--html PATH``, renders it to HTML (nbconvert, code cells hidden): the report's
   ``reports/report.html``.

Downstream stages never read executed notebooks: notebooks write their data through the library.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from robmrag.config import STAGE_SECTIONS, load_params

KERNEL_NAME = "robmrag"


def scrub_paths(notebook: Path, root: Path | None = None, venv: Path | None = None) -> None:
    """Write paths under the project root relative, and those under a venv elsewhere (a linked
    ``.venv``, a shared one) as ``<venv>/``, in an executed notebook, so that it reads the same on
    every machine (warnings quote absolute file names)."""
    root = (root or Path.cwd()).resolve()
    venv = Path(venv or sys.prefix)
    text = notebook.read_text()
    cleaned = text.replace(f"{root}/", "")
    for prefix in {str(venv), str(venv.resolve())}:
        cleaned = cleaned.replace(f"{prefix}/", "<venv>/")
    if cleaned != text:
        notebook.write_text(cleaned)


def find_notebook(stage: str, notebooks_dir: Path = Path("notebooks")) -> Path:
    """The notebook of ``stage``: ``notebooks/NN_<stage>.py``."""
    hits = sorted(notebooks_dir.glob(f"[0-9][0-9]_{stage}.py"))
    if len(hits) != 1:
        raise SystemExit(
            f"robmrag.nb: expected exactly one notebook {notebooks_dir}/NN_{stage}.py, "
            f"found {[str(h) for h in hits]}"
        )
    return hits[0]


def _parse_item(pairs: list[str]) -> dict[str, str]:
    item: dict[str, str] = {}
    for pair in pairs:
        if "=" not in pair:
            raise SystemExit(f"robmrag.nb: --item expects KEY=VALUE, got {pair!r}")
        k, v = pair.split("=", 1)
        item[k] = v
    return item


def run_stage(
    stage: str,
    params_file: Path = Path("params.yaml"),
    item: dict[str, str] | None = None,
    out_dir: Path | None = None,
    log_output: bool = True,
    html: Path | None = None,
) -> Path:
    """Execute the notebook of ``stage`` with its ``params.yaml`` sections; return the output path.

    With ``log_output``, the cells' own stdout and stderr stream to this process's (the stages'
    progress lines and warnings); papermill's cell markers and the cells' displayed values (tables,
    figures) stay in the executed notebook only. With ``html``, the executed notebook is also
    rendered there (:func:`export_html`).
    """
    import jupytext
    import papermill

    if stage not in STAGE_SECTIONS:
        raise SystemExit(
            f"robmrag.nb: unknown stage {stage!r}; expected one of {sorted(STAGE_SECTIONS)}"
        )
    raw, P = load_params(params_file)  # validates everything, raises ConfigError on bad input
    out_dir = P.base.reports / "executed" if out_dir is None else out_dir
    source = find_notebook(stage)
    nb = jupytext.read(source)
    nb.metadata["kernelspec"] = {"name": KERNEL_NAME, "display_name": KERNEL_NAME,
                                 "language": "python"}
    nb.metadata.setdefault("jupytext", {})["source"] = str(source)
    parameters: dict[str, object] = {s: raw.get(s, {}) for s in STAGE_SECTIONS[stage]}
    parameters["params_file"] = str(params_file)
    suffix = ""
    if item:
        parameters["item"] = item
        suffix = "@" + "-".join(f"{v}" for v in item.values())
    out_dir.mkdir(parents=True, exist_ok=True)
    quiet_libraries()
    out = out_dir / f"{source.stem}{suffix}.ipynb"
    tmp_in = out_dir / f".{source.stem}{suffix}.input.ipynb"
    jupytext.write(nb, tmp_in)
    try:
        papermill.execute_notebook(
            str(tmp_in),
            str(out),
            parameters=parameters,
            kernel_name=KERNEL_NAME,
            log_output=False,
            progress_bar=False,
            cwd=str(Path.cwd()),
            stdout_file=sys.stdout if log_output else None,
            stderr_file=sys.stderr if log_output else None,
            kernel_manager_class=ipc_kernel_manager(),
        )
    finally:
        tmp_in.unlink(missing_ok=True)
        if out.exists():
            scrub_paths(out)
    if html is not None:
        export_html(out, html)
    return out


#: Environment of a stage's kernel and workers: third-party progress bars and tqdm's
#: "IProgress not found" warning off (model loading printed them at every stage); the stages'
#: own progress lines (:mod:`robmrag.progress`) and every other warning stay.
QUIET_ENV = {"TQDM_DISABLE": "1", "HF_HUB_DISABLE_PROGRESS_BARS": "1",
             "PYTHONWARNINGS": "ignore:IProgress not found"}


def quiet_libraries() -> None:
    """Set :data:`QUIET_ENV` for the kernel about to start (values already set are kept)."""
    import os

    for k, v in QUIET_ENV.items():
        os.environ.setdefault(k, v)


def ipc_kernel_manager() -> type:
    """The kernel manager of a stage: the notebook's kernel talks over Unix sockets in Jupyter's
    runtime folder, not TCP on loopback (ipykernel warns of unencrypted TCP at every start,
    noise that hid real warnings in the terminal; nothing outside the user's account can reach
    a socket there)."""
    from jupyter_client.manager import AsyncKernelManager
    from traitlets import CaselessStrEnum

    class IPCKernelManager(AsyncKernelManager):
        transport = CaselessStrEnum(["tcp", "ipc"], default_value="ipc", config=True)

    return IPCKernelManager


def export_html(notebook: Path, html: Path, exclude_input: bool = True) -> Path:
    """Render an executed notebook to a standalone HTML page (images embedded).

    Args:
        notebook: The executed ``.ipynb``.
        html: The page to write.
        exclude_input: Hide code cells (a report shows its outputs and Markdown only).
    """
    import nbformat
    from nbconvert import HTMLExporter

    nb = nbformat.read(str(notebook), as_version=4)
    body, _ = HTMLExporter(exclude_input=exclude_input).from_notebook_node(nb)
    html.parent.mkdir(parents=True, exist_ok=True)
    html.write_text(body, encoding="utf-8")
    return html


def main(argv: list[str] | None = None) -> None:
    """Command-line entry point of ``python -m robmrag.nb``."""
    ap = argparse.ArgumentParser(prog="python -m robmrag.nb", description=__doc__.split("\n")[0])
    ap.add_argument("stage")
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--item", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--out-dir", type=Path, default=None,
                    help="where the executed notebook goes (default <base.reports>/executed)")
    ap.add_argument("--quiet", action="store_true", help="do not stream cell output")
    ap.add_argument("--html", type=Path, default=None, metavar="PATH",
                    help="also render the executed notebook to this HTML file")
    args = ap.parse_args(argv)
    import logging

    # papermill's own warnings and errors; its INFO lines (cell markers) are noise in a stage
    logging.basicConfig(level=logging.WARNING, format="%(name)s: %(message)s")
    out = run_stage(args.stage, args.params, _parse_item(args.item) or None, args.out_dir,
                    log_output=not args.quiet, html=args.html)
    print(f"robmrag.nb: wrote {out}" + (f" and {args.html}" if args.html else ""))


if __name__ == "__main__":
    main()
