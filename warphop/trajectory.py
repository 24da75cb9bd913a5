"""The trajectory file format (read by experiments, the viewer and tests) and a device-side recorder.

One ``.npz`` per rollout, arrays over time (T) and environments (N):

=================  ===========  ==========================================================
key                shape        meaning
=================  ===========  ==========================================================
t                  [T]          time [s]; sample 0 is the initial state
p, v               [T, N, 3]    main-body COM position [m] and velocity [m/s], world
q                  [T, N, 4]    orientation quaternion (w, x, y, z)
w                  [T, N, 3]    angular velocity, body frame [rad/s]
qs, qsd            [T, N]       leg compression [m] and its rate [m/s]
contact            [T, N]       c_t = 1[q_s > 0.002 m] (paper eq. 9)
foot               [T, N, 3]    foot contact point, world [m]
u_target, u        [T, N, 4]    target and realized motor commands in [0, 1]
thrust             [T, N, 4]    rotor thrusts F_i [N]
target             [T, N, 3]    commanded (x*, y*, z*) [m]
vz_contact         [T, N]       COM vertical velocity [m/s] at the end of the first physics substep
                                of the step into sample k in which the foot touches the ground; NaN
                                where no substep of that step had foot contact (and from a backend
                                that does not report it). A touchdown is a finite value after a NaN.
power_plant        [T, N]       electrical power of the plant model, P = V_bat I [W] ("measured")
power_est          [T, N]       history-aware estimator's P_hat on the same PWM [W]
battery_voltage    [T, N]       battery terminal voltage [V]
soc                [T, N]       battery state of charge in [0, 1]
meta               scalar str   JSON: asset, dt, substeps, seed, controller, backend, ...
=================  ===========  ==========================================================

Sample k holds the state after k control steps together with the command that produced it
(``u_target`` of sample 0 is what the controller set before the first step).
"""

from __future__ import annotations

import json
import os

import numpy as np
import warp as wp

from warphop.kernels.record import record_step

__all__ = ["Recorder", "TrajectoryError", "save_trajectory", "load_trajectory", "REQUIRED_KEYS"]

REQUIRED_KEYS = {
    "t": 1,
    "p": 3,
    "v": 3,
    "q": 3,
    "w": 3,
    "qs": 2,
    "qsd": 2,
    "contact": 2,
    "foot": 3,
    "u_target": 3,
    "u": 3,
    "thrust": 3,
    "target": 3,
}
_LAST_DIM = {"p": 3, "v": 3, "q": 4, "w": 3, "foot": 3, "u_target": 4, "u": 4, "thrust": 4, "target": 3}


class TrajectoryError(ValueError):
    """A trajectory file that does not follow the format; the message names file and key."""


class Recorder:
    """Preallocated device buffers for ``num_steps + 1`` samples of N environments."""

    _KEYS = (
        ("p", wp.vec3),
        ("v", wp.vec3),
        ("q", wp.vec4),
        ("w", wp.vec3),
        ("qs", float),
        ("qsd", float),
        ("contact", float),
        ("foot", wp.vec3),
        ("u", wp.vec4),
        ("thrust", wp.vec4),
        ("u_target", wp.vec4),
        ("target", wp.vec3),
        ("vz_contact", float),
    )

    def __init__(self, num_steps: int, num_envs: int, dt: float, device=None):
        self.T = int(num_steps) + 1
        self.dt = dt
        self.device = wp.get_device(device)
        self.buffers = {k: wp.zeros((self.T, num_envs), dtype=d, device=self.device) for k, d in self._KEYS}
        # recorded where a state carries no contact_vz (a backend without substep contact data)
        self._no_contact_vz = wp.full(num_envs, wp.nan, dtype=float, device=self.device)
        self.count = 0

    def record(self, t: int, state, u_target: wp.array, target: wp.array) -> None:
        if not 0 <= t < self.T:
            raise IndexError(f"sample {t} outside [0, {self.T})")
        b = self.buffers
        vz_contact = getattr(state, "contact_vz", None)
        wp.launch(
            record_step,
            dim=state.body_p.shape[0],
            inputs=[
                t,
                state.body_p,
                state.body_v,
                state.body_q,
                state.body_w,
                state.leg_q,
                state.leg_qd,
                state.contact,
                state.foot_p,
                state.motor_u,
                state.rotor_thrust,
                u_target,
                target,
                self._no_contact_vz if vz_contact is None else vz_contact,
            ],
            outputs=[b[k] for k, _ in self._KEYS],
            device=self.device,
        )
        self.count = max(self.count, t + 1)

    def arrays(self) -> dict[str, np.ndarray]:
        out = {k: self.buffers[k].numpy()[: self.count] for k, _ in self._KEYS}
        out["t"] = np.arange(self.count, dtype=np.float64) * self.dt
        return out


def save_trajectory(path: str | os.PathLike, arrays: dict[str, np.ndarray], meta: dict) -> None:
    """Write a trajectory ``.npz`` (atomically: temporary file, then rename)."""
    path = os.fspath(path)
    missing = [k for k in REQUIRED_KEYS if k not in arrays]
    if missing:
        raise TrajectoryError(f"{path}: cannot save, missing arrays {missing}")
    tmp = path + ".tmp.npz"
    np.savez_compressed(tmp, meta=np.array(json.dumps(meta, sort_keys=True)), **arrays)
    os.replace(tmp, path)


def load_trajectory(path: str | os.PathLike) -> tuple[dict[str, np.ndarray], dict]:
    """Read and validate a trajectory file. Returns (arrays, meta)."""
    path = os.fspath(path)
    try:
        with np.load(path, allow_pickle=False) as f:
            data = {k: f[k] for k in f.files}
    except FileNotFoundError:
        raise TrajectoryError(f"{path}: file not found") from None
    except Exception as exc:
        raise TrajectoryError(f"{path}: not a trajectory .npz ({exc})") from None
    if "meta" not in data:
        raise TrajectoryError(f"{path}: missing key 'meta'")
    try:
        meta = json.loads(str(data.pop("meta")))
    except json.JSONDecodeError as exc:
        raise TrajectoryError(f"{path}: key 'meta' is not JSON ({exc})") from None
    T = None
    for k, ndim in REQUIRED_KEYS.items():
        if k not in data:
            raise TrajectoryError(f"{path}: missing key '{k}'")
        a = data[k]
        if a.ndim != ndim:
            raise TrajectoryError(f"{path}: key '{k}' must have {ndim} dimensions, has shape {a.shape}")
        if k in _LAST_DIM and a.shape[-1] != _LAST_DIM[k]:
            raise TrajectoryError(f"{path}: key '{k}' must end in {_LAST_DIM[k]}, has shape {a.shape}")
        T = a.shape[0] if T is None else T
        if a.shape[0] != T:
            raise TrajectoryError(f"{path}: key '{k}' has {a.shape[0]} samples, 't' has {T}")
    if T and np.any(np.diff(data["t"]) <= 0):
        raise TrajectoryError(f"{path}: key 't' must increase strictly")
    return data, meta
