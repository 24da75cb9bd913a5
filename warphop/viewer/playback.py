"""Playback of a saved trajectory file (the format of :mod:`warphop.trajectory`) in the viewer.

:class:`Playback` reads a ``.npz`` through :func:`warphop.trajectory.load_trajectory` (the same
validation as every other reader) and hands the viewer one time sample at a time. No viser here.
"""

from __future__ import annotations

import json
import os

import numpy as np

from warphop.trajectory import load_trajectory

__all__ = ["Playback"]


class Playback:
    """A loaded trajectory: ``T`` samples of ``N`` environments.

    Args:
        path: the ``.npz`` file.
        max_envs: show at most this many environments (the first ones); a 4096-env training
            record would otherwise flood the scene.
        weight: m g [N] of the asset, for F_z/(m g) from the recorded rotor thrusts.

    Raises:
        TrajectoryError: the file is missing or does not follow the format (the message names the key).
    """

    def __init__(self, path: str | os.PathLike, max_envs: int = 8, weight: float | None = None):
        self.path = os.fspath(path)
        self.arrays, self.meta = load_trajectory(self.path)
        a = self.arrays
        self.t = np.asarray(a["t"], np.float64)
        self.num_envs_total = int(a["p"].shape[1])
        self.num_envs = min(self.num_envs_total, int(max_envs))
        self.dt = float(self.t[1] - self.t[0]) if len(self.t) > 1 else 0.01
        self.duration = float(self.t[-1] - self.t[0]) if len(self.t) > 1 else 0.0
        self.weight = weight
        self.has_power = "power_plant" in a

    @property
    def num_samples(self) -> int:
        return len(self.t)

    def index_at(self, time: float) -> int:
        """Sample index nearest to ``time`` [s] (clipped to the record)."""
        k = int(np.searchsorted(self.t, time))
        k = min(max(k, 0), len(self.t) - 1)
        if k > 0 and abs(self.t[k - 1] - time) <= abs(self.t[k] - time):
            k -= 1
        return k

    def frame(self, k: int) -> list[dict]:
        """Poses of the shown environments at sample ``k``: p, q (w, x, y, z), qs, contact, foot, target."""
        a = self.arrays
        out = []
        for i in range(self.num_envs):
            out.append(
                {
                    "p": a["p"][k, i].astype(np.float64),
                    "q": a["q"][k, i].astype(np.float64),
                    "qs": float(a["qs"][k, i]),
                    "contact": bool(a["contact"][k, i] > 0.5),
                    "foot": a["foot"][k, i].astype(np.float64),
                    "target": a["target"][k, i].astype(np.float64),
                    "trail": a["p"][max(0, k - int(round(3.0 / self.dt))) : k + 1, i].astype(np.float64),
                }
            )
        return out

    def signals(self, k: int, window_s: float) -> dict[str, np.ndarray]:
        """Signals over the ``window_s`` seconds up to sample ``k``, one column per shown env.

        Keys ``t`` (n,) and ``z power fz_mg qs`` (n, num_envs); power is zero where the file
        carries no ``power_plant``, F_z/(m g) zero without ``weight``.
        """
        a = self.arrays
        k0 = max(0, k - int(round(window_s / self.dt)))
        sl = slice(k0, k + 1)
        n = self.num_envs
        power = a["power_plant"][sl, :n] if self.has_power else np.zeros((k + 1 - k0, n))
        fz = a["thrust"][sl, :n].sum(axis=-1) / self.weight if self.weight else np.zeros((k + 1 - k0, n))
        return {"t": self.t[sl], "z": a["p"][sl, :n, 2], "power": power, "fz_mg": fz, "qs": a["qs"][sl, :n]}

    def label(self, i: int) -> str:
        """Legend text of environment ``i``: the controller from ``meta`` and the index."""
        ctrl = self.meta.get("controller", "?") if isinstance(self.meta, dict) else "?"
        return f"{ctrl} #{i}"

    def describe(self) -> str:
        m = {k: self.meta[k] for k in ("controller", "backend", "dt", "seed") if k in self.meta}
        shown = f"{self.num_envs} of {self.num_envs_total}" if self.num_envs < self.num_envs_total else f"{self.num_envs}"
        return (
            f"`{os.path.basename(self.path)}`: {self.num_samples} samples, {self.duration:.2f} s, "
            f"{shown} env(s); {json.dumps(m)}"
        )
