"""Plots of hopping rollouts (PNG)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

__all__ = ["plot_heights"]


def plot_heights(arrays: dict, path, title: str = "", max_envs: int = 8) -> None:
    """COM height of up to ``max_envs`` environments with their commanded heights."""
    t = arrays["t"]
    fig, ax = plt.subplots(figsize=(9, 3.6))
    n = min(arrays["p"].shape[1], max_envs)
    for i in range(n):
        (line,) = ax.plot(t, arrays["p"][:, i, 2], lw=1)
        ax.axhline(float(arrays["target"][0, i, 2]), color=line.get_color(), ls=":", lw=0.8)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("COM height z [m]")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
