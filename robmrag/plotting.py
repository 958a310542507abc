"""Saving matplotlib figures the one way every figure of the project is saved."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def save_figure(fig: Any, path: str | Path, *, dpi: float | None = None,
                rect: tuple[float, float, float, float] | None = None) -> Path:
    """Lay ``fig`` out tightly (inside ``rect`` when a suptitle needs room), write it to ``path``
    (parent folders made), close it, and return the path.

    Args:
        fig: A ``matplotlib.figure.Figure``.
        path: The image file; its suffix picks the format.
        dpi: Resolution (matplotlib's default when ``None``).
        rect: ``tight_layout``'s rectangle in figure coordinates.
    """
    import matplotlib.pyplot as plt

    if rect is None:
        fig.tight_layout()
    else:
        fig.tight_layout(rect=rect)
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, **({} if dpi is None else {"dpi": dpi}))
    plt.close(fig)
    return out
