"""PNG maps of the aiming error, in the rover frame like the paper's Figs. 7-8."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from pipeline.atomic import atomic_path  # noqa: E402

from .montecarlo import ErrorMaps  # noqa: E402


def write_map_png(maps: ErrorMaps, which: str, path: Path, title: str) -> Path:
    """Filled contour map of one 3-sigma field (deg) over rover Y (lateral) x Z (forward)."""
    data = getattr(maps, f"{which}_3sigma_deg")
    fig, ax = plt.subplots(figsize=(6.4, 5.0), dpi=110)
    Zg, Yg = np.meshgrid(maps.forward_m, maps.lateral_m)
    if np.any(np.isfinite(data)) and np.nanmax(data) > np.nanmin(data):
        cs = ax.contourf(Yg, Zg, data, levels=14, cmap="viridis")
        ax.contour(Yg, Zg, data, levels=cs.levels[::2], colors="k", linewidths=0.4)
        fig.colorbar(cs, ax=ax, label="aiming error, 3σ (deg)")
    else:
        im = ax.pcolormesh(Yg, Zg, data, cmap="viridis", shading="auto")
        fig.colorbar(im, ax=ax, label="aiming error, 3σ (deg)")
    ax.set_xlabel("rover Y, right (m)")
    ax.set_ylabel("rover Z, forward (m)")
    ax.set_title(title, fontsize=10)
    ax.set_aspect("equal")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return path
