"""Figures in the layout of the paper's Figures 4-9 (matplotlib, imported lazily)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # pragma: no cover
    from .result import SimulationResult

__all__ = ["plot_result"]


def _plt():
    try:
        import matplotlib

        matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt
    except ImportError as exc:  # pragma: no cover
        raise ImportError("plotting needs matplotlib: pip install matplotlib") from exc
    return plt


def plot_result(result: SimulationResult, path: str | Path | None = None,
                title: str | None = None):
    """Air gap (reference dashed), gap velocity and coil current, stacked."""
    plt = _plt()
    fig, axes = plt.subplots(3, 1, figsize=(7.5, 7.5), sharex=True)
    t = result.time
    ax = axes[0]
    ax.plot(t, result.gap * 1e3, lw=1.2, label="air gap")
    ax.axhline(result.reference * 1e3, ls="--", color="k", lw=1.0, label="reference")
    ax.set_ylabel("air gap [mm]")
    ax.legend(loc="best", fontsize=8)
    axes[1].plot(t, result.velocity * 1e3, lw=1.0, color="tab:green")
    axes[1].set_ylabel("gap velocity [mm/s]")
    axes[2].plot(t, result.current, lw=1.0, color="tab:red")
    axes[2].set_ylabel("coil current [A]")
    axes[2].set_xlabel("time [s]")
    for a in axes:
        a.grid(True, alpha=0.3)
    ctrl = result.meta.get("controller", {}).get("controller", "")
    head = title or f"{ctrl}: {result.message}"
    fig.suptitle(head, fontsize=10)
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=120)
        plt.close(fig)
    return fig
