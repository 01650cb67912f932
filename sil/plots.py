"""Figures (matplotlib, Agg backend, PNG files)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

__all__ = ["plot_poles"]


def plot_poles(report: dict[str, Any], path: Path) -> Path:
    """Figure 10: closed-loop poles of TS and RS, RMPC and IMPC, with the unit and beta circles."""
    fig, axes = plt.subplots(1, 2, figsize=(10, 5))
    circle = np.linspace(0.0, 2.0 * np.pi, 400)
    for ax, sub, title in zip(axes, ("ts", "rs"), ("TS", "RS"), strict=True):
        ax.plot(np.cos(circle), np.sin(circle), "k-", lw=1, label="unit circle")
        beta = report[sub]["impc"]["beta"]
        ax.plot(beta * np.cos(circle), beta * np.sin(circle), "g--", lw=1,
                label=f"beta = {beta:g}")
        for kind, marker, colour in (("rmpc", "x", "tab:red"), ("impc", "o", "tab:blue")):
            poles = np.array(report[sub][kind]["poles"])
            ax.scatter(poles.real, poles.imag, marker=marker, color=colour,
                       facecolors="none" if marker == "o" else colour,
                       label=f"{kind.upper()} (rho = {report[sub][kind]['spectral_radius']:.3f})")
        ax.set_aspect("equal")
        ax.set_xlim(-1.1, 1.1)
        ax.set_ylim(-1.1, 1.1)
        ax.set_xlabel("Re z")
        ax.set_ylabel("Im z")
        ax.set_title(f"{title} closed-loop poles (tuning {report['tuning']})")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
