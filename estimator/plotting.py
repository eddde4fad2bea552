"""The one plotting helper every figure writer uses: headless matplotlib and atomic PNGs.

Figure writers live with their stage (:mod:`estimator.model.figures` for the model curves,
:mod:`estimator.app.plots` for a recording's spectrum and a tension track, the contact and
calibration packages for theirs) and all go through :func:`pyplot` and :func:`save_png`.
"""

from __future__ import annotations

import os
from pathlib import Path

from estimator.atomic import atomic_path

__all__ = ["pyplot", "save_png", "DEFAULT_DPI"]

#: Resolution of saved figures (dots per inch): a 7 x 4 in figure is about 840 x 480 px.
DEFAULT_DPI = 120


def pyplot():
    """``matplotlib.pyplot`` on the non-interactive Agg backend.

    The backend is selected here, on first use, not at import time, so importing the
    package never touches matplotlib and no display is ever needed.

    Returns
    -------
    module
        ``matplotlib.pyplot``.
    """
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def save_png(fig, path: str | os.PathLike, dpi: int = DEFAULT_DPI) -> Path:
    """Write ``fig`` to ``path`` as a PNG, atomically, and close the figure.

    The canvas is cropped to the drawn artists (``bbox_inches="tight"``), so a long title
    or label is never cut off; the image is then about ``figsize * dpi`` pixels, a little
    smaller where the margins were empty.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure; it is closed even if writing fails.
    path : str or os.PathLike
        Output file (its folder is created if needed).
    dpi : int
        Resolution, dots per inch.

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    OSError
        If the file cannot be written.
    """
    path = Path(path)
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format="png", dpi=dpi, bbox_inches="tight")
    finally:
        pyplot().close(fig)
    return path
