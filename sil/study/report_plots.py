"""The figures of a study's report (``sil study report DIR --plot OUT``; matplotlib, PNG).

ECDF
    Per controller, the fraction of its flights whose figure is at most ``x``: a step of
    ``1 / n`` at each of its ``n`` finite values (flights without a figure are left out and
    counted in the legend).  The axis is logarithmic when the values span more than
    :data:`LOG_SPAN` (a crash next to centimetre errors).
Box plot
    Per controller, the quartiles (NumPy's linear quantiles), whiskers to the farthest value
    within 1.5 interquartile ranges, and each value beyond as a point (matplotlib's default).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sil.logs.plots import save_figure, series_colour

__all__ = ["LOG_SPAN", "STUDY_FIGURES", "plot_study"]

#: The file names of :func:`plot_study`, in its order.
STUDY_FIGURES = ("study_ecdf.png", "study_box.png")
#: A figure's axis is logarithmic when its largest positive value exceeds the smallest by more.
LOG_SPAN = 100.0
_FIGURES = (("rms_tracking_m", "RMS tracking error [m]"),
            ("rms_formation_m", "RMS formation error [m]"))


def _values(rows: Sequence[Mapping[str, Any]], controller: str, column: str) -> np.ndarray:
    """The figures of ``controller``'s flights, NaN where a flight has none."""
    return np.array([np.nan if r[column] is None else float(r[column]) for r in rows
                     if r["controller"] == controller], dtype=float)


def _scale(ax: Any, values: list[np.ndarray], axis: str) -> None:
    """A logarithmic ``axis`` when the positive values span more than :data:`LOG_SPAN`."""
    finite = np.concatenate([v[np.isfinite(v)] for v in values]) if values else np.array([])
    positive = finite[finite > 0.0]
    spread = positive.size and positive.max() > LOG_SPAN * positive.min()
    if spread and positive.size == finite.size:
        (ax.set_xscale if axis == "x" else ax.set_yscale)("log")


def _ecdf(rows: Sequence[Mapping[str, Any]], controllers: list[str], title: str,
          path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(_FIGURES), figsize=(12, 4.5), squeeze=False)
    for ax, (column, label) in zip(axes[0], _FIGURES, strict=True):
        values = [_values(rows, c, column) for c in controllers]
        for k, (controller, v) in enumerate(zip(controllers, values, strict=True)):
            finite = np.sort(v[np.isfinite(v)])
            missing = v.size - finite.size
            legend = f"{controller.upper()} (n = {finite.size}"
            legend += f", {missing} without)" if missing else ")"
            if finite.size:
                fraction = np.arange(1, finite.size + 1) / finite.size
                ax.step(np.r_[finite[0], finite], np.r_[0.0, fraction], where="post",
                        color=series_colour(k), lw=1.4, label=legend)
        _scale(ax, values, "x")
        ax.set_xlabel(label)
        ax.set_ylabel("fraction of flights <= x")
        ax.set_ylim(0.0, 1.02)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="lower right")
        ax.set_title(f"ECDF of the {label.split(' [')[0]}")
    fig.suptitle(title)
    return save_figure(fig, path)


def _box(rows: Sequence[Mapping[str, Any]], controllers: list[str], title: str,
         path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(_FIGURES), figsize=(12, 4.5), squeeze=False)
    for ax, (column, label) in zip(axes[0], _FIGURES, strict=True):
        values = [_values(rows, c, column) for c in controllers]
        shown = [v[np.isfinite(v)] if np.isfinite(v).any() else np.array([np.nan])
                 for v in values]
        parts = ax.boxplot(shown, tick_labels=[c.upper() for c in controllers],
                           patch_artist=True, widths=0.5, medianprops={"color": "k"})
        for k, box in enumerate(parts["boxes"]):
            box.set_facecolor(series_colour(k))
            box.set_alpha(0.5)
        _scale(ax, values, "y")
        ax.set_ylabel(label)
        ax.grid(True, axis="y", alpha=0.3)
        ax.set_title(f"{label.split(' [')[0]}: quartiles, whiskers 1.5 IQR")
    fig.suptitle(title)
    return save_figure(fig, path)


def plot_study(rows: Sequence[Mapping[str, Any]], controllers: list[str], out_dir: Path,
               title: str) -> list[Path]:
    """Write the ECDF and box plots of both RMS errors, one colour per controller.

    Parameters
    ----------
    rows : sequence of mapping
        The study's rows.
    controllers : list of str
        In the order (and colour) shown.
    out_dir : Path
        Where the :data:`STUDY_FIGURES` go (created).
    title : str

    Returns
    -------
    list of Path
        The files written.

    Raises
    ------
    OSError
        A figure cannot be written (one-line ``strerror``, :mod:`sil.logs.plots`).
    """
    return [_ecdf(rows, controllers, title, out_dir / STUDY_FIGURES[0]),
            _box(rows, controllers, title, out_dir / STUDY_FIGURES[1])]
