"""The hopping task in one place: reward terms, terminations, observation, resets and hop events.

Every consumer reads the task from here: the PPO env (``warphop.env.HopperEnv``, its reward kernel
``kernels/env.py::make_hop_reward``), the differentiable closed loop of the reward tuner and the
APG trainer (``warphop.tuning.closed_loop.ClosedLoop``, its torch reward
``warphop.tuning.differentiable.reward_terms``), the PID tuner's loss (``kernels/pid_loss.py``)
and the metrics (``warphop.metrics``).

* **Reward** (paper eq. 20-21, Table III, eq. 10-14 and 18): :data:`TERMS` lists the terms in
  their column order, each with the weight that scales it and whether eq. 21 multiplies it by dt;
  :data:`PARAMS` holds every number (the weights as they enter the sum, signs included, and the
  scales and thresholds). A :class:`Task` is a choice of terms, numbers and formulas;
  :data:`TASK` is the paper's. Changing a weight is an edit of :data:`PARAMS` (or
  ``TASK.replace(w_E=...)``); removing a term is ``TASK.without("hover")`` (or deleting its line
  of :data:`TERMS`): the env's kernel and the differentiable mirror are both built from the
  task's term list.
* **Reward formulas**, written once for both backends: each term's contribution is a plain
  Python function of (P, x) here (:func:`r_survival`, ...; :data:`TERMS` names it), and so are
  the quantities the terms share (:func:`reward_inputs`, filling :class:`RewardInputs`). They
  compute through the module-level name :data:`m` (``m.exp``, ``m.min``, ``m.lt``, ...; the
  vocabulary is :class:`_Vocabulary`), which each backend rebinds (:func:`bind`): the env's
  kernel compiles the function's own source as a ``wp.func`` with ``m`` bound to Warp
  (``kernels/env.py::warp_formula``), the torch mirror calls it with ``m`` bound to torch
  (``warphop.tuning.differentiable.torch_formula``, differentiable in P and the state). Changing a
  formula is one edit here; a new term is its function, a line of :data:`TERMS` and its numbers
  in :data:`PARAMS`; ``TASK.with_formula("hover", f)`` replaces one for a single task.
  Indicators are expressions (``m.lt``, ``m.gt``), not ``if``; the gates a differentiable rollout
  may smooth take a temperature of :class:`GateTemperatures` (``m.soft_gt``, ``m.soft_lt``).
  ``tests/test_task.py`` checks that both backends run the same code and agree at every gate.
* **Terminations** (Table III r_term): :data:`TERMINATION`.
* **Observation** (§II-D): :data:`OBS_LAYOUT`, the 37-d o_t that ``kernels/observation.py``
  composes.
* **Resets** (§II-L): :data:`RESET`, the commanded apex and drop-height ranges every trainer and
  tuner draws from, and the curriculum's full-difficulty offsets.
* **Hop events** (§III-B, §III-C): :func:`is_apex`, :func:`cycle_energy` (energy per hop) and
  :func:`hop_period`.

Imports neither Warp, torch nor numpy at import time (the settings dataclasses read it, and
``--help`` stays light).
"""

from __future__ import annotations

import dataclasses
import math
import types
from collections.abc import Callable
from types import MappingProxyType
from typing import Protocol

__all__ = [
    "RewardTerm",
    "TERMS",
    "TERM_NAMES",
    "term_formulas",
    "reward_inputs",
    "RewardInputs",
    "RewardParams",
    "GateTemperatures",
    "Vec3",
    "Vec4",
    "Quat",
    "m",
    "bind",
    "PARAMS",
    "CONFIG_PARAMS",
    "Task",
    "TASK",
    "Termination",
    "TERMINATION",
    "OBS_LAYOUT",
    "Reset",
    "RESET",
    "is_apex",
    "cycle_energy",
    "hop_period",
    "STEP_STAGES",
    "StepStages",
    "StepResult",
    "command_from_action",
    "control_step",
]


@dataclasses.dataclass(frozen=True)
class RewardTerm:
    """One term of R_t (eq. 21)."""

    name: str
    """Column name (``Episode_Reward/<name>``, ``reward_per_s/<name>``)."""
    weight: str
    """The :data:`PARAMS` entry that scales it."""
    in_dt: bool
    """Inside eq. 21's dt bracket (a rate) or outside it (progress, termination)."""
    paper: str
    """Where the paper defines it."""
    formula: Callable
    """Its contribution to R_t as a function of (P, x) (:class:`RewardParams`, :class:`RewardInputs`),
    already weighted and multiplied by dt where eq. 21 does; both backends are built from it."""


# -- the reward's formulas, written once for both backends ---------------------------------------


class Vec3:
    """A 3-vector: ``wp.vec3`` in the kernel, a (3, N) tensor (component first) in torch."""


class Vec4:
    """A 4-vector: ``wp.vec4`` in the kernel, a (4, N) tensor in torch."""


class Quat:
    """A unit quaternion (x, y, z, w): ``wp.quat`` in the kernel, a (4, N) tensor in torch."""


class RewardParams:
    """``P``: the reward's numbers by name, :data:`PARAMS` plus ``dt`` [s] (the control step) and
    ``g`` [m/s^2] (:meth:`Task.param_dict`). The kernel's ``kernels/env.py::RewardParams`` struct
    has these fields; torch reads the dict (floats or 0-d tensors) through attributes."""


class GateTemperatures:
    """``T``: the temperatures of the gates a differentiable rollout may smooth (``m.soft_gt``,
    ``m.soft_lt``; ``warphop.tuning.differentiable.Smoothing``). 0 is the hard indicator, the
    only one the env's kernel takes."""

    hover_z: float
    """[m] of 1[z > z_hov] in the hover penalty."""
    hover_v: float
    """[m/s] of 1[|v_z| < v_hov] in the hover penalty."""


class RewardInputs:
    """``x``: what the terms read, per environment (:func:`reward_inputs`): the new state and the
    quantities several terms share."""

    p: Vec3
    """COM position [m]."""
    v: Vec3
    """COM velocity [m/s]."""
    w: Vec3
    """Body angular velocity [rad/s]."""
    tgt: Vec3
    """Target position p* [m]."""
    z: float
    vz: float
    tilt: float
    """q_x^2 + q_y^2."""
    term: float
    """1 if terminated (Table III r_term), else 0."""
    d_xy: float
    """Horizontal distance to the target [m]."""
    psi: float
    """Yaw, wrapped to (-pi, pi] (the commanded yaw is 0: the paper's target has no heading)."""
    r_att: float
    """eq. 19 r_att."""
    r_lazy: float
    r_goal: float
    rate: float
    """|a_t - a_t-1|^2."""
    progress: float
    """clip(d_xy,t-1 - d_xy,t, -1, 1)."""
    r_E: float
    """w_E exp(-|eps - eps*| / sigma_E), eq. 10-13."""
    r_A: float
    """w_A exp(-|z - z*| / sigma_z) exp(-|v_z| / sigma_v), eq. 14."""
    ph: float
    """P_hat [W]."""
    air: float
    """1 - c_t."""
    hov: float
    """1[z > z_hov] 1[|v_z| < v_hov] (eq. 18)."""


class _Vocabulary:
    """``m``, the operations a formula may use, bound per backend (``kernels/env.py::warp_math``,
    ``warphop.tuning.differentiable.TORCH_MATH``); the formulas are not called unbound.

    * ``exp``, ``abs``, ``sin``, ``cos``, ``atan2(y, x)``, ``sqrt`` (torch takes sqrt(u + 1e-12),
      so its derivative stays finite at 0, a distance at its target);
    * ``min(a, b)``, ``max(a, b)``, ``clamp(a, lo, hi)``; ``dot(a, b)`` of two vectors;
    * ``lt(a, b)``, ``gt(a, b)``: 1.0 where a < b (a > b), else 0.0 (an indicator carries no
      gradient);
    * ``soft_gt(a, b, t)``, ``soft_lt(a, b, t)``: the same gates with a temperature t (a field
      of ``T``): torch takes sigmoid((a - b) / t) (sigmoid((b - a) / t)) where t > 0, the kernel
      always the hard gate.

    Besides: arithmetic, comparisons inside these calls, ``float(0.0)`` accumulators over ``for j
    in range(n)``, a vector's components ``v[i]``, and attributes of ``P``, ``T`` and ``x``.
    """

    def __getattr__(self, name):
        raise RuntimeError(
            f"m.{name}: warphop.task's reward formulas run through a backend, the env's kernel "
            "(kernels/env.py::warp_formula) or torch (warphop.tuning.differentiable.torch_formula)"
        )


m = _Vocabulary()
"""The math vocabulary of the reward formulas (:class:`_Vocabulary`); each backend rebinds it."""


def bind(f, names: dict):
    """A copy of the formula ``f`` whose module-level names ``names`` (``m``, the declarations
    above) resolve to a backend's: the same code object, other globals. Warp reads the copy's
    source and resolves its names through these globals; torch calls it."""
    g = types.FunctionType(f.__code__, {**f.__globals__, **names}, f.__name__, f.__defaults__, f.__closure__)
    g.__annotations__ = dict(getattr(f, "__annotations__", {}))
    g.__qualname__, g.__doc__ = f.__qualname__, f.__doc__
    return g


def reward_inputs(
    P: RewardParams,
    T: GateTemperatures,
    p: Vec3,
    v: Vec3,
    q: Quat,
    w: Vec3,
    c: float,
    tgt: Vec3,
    a: Vec4,
    a_prev: Vec4,
    ph: float,
    d_prev: float,
):
    """:class:`RewardInputs` of the transition into the state (p, v, q, w) with contact flag c
    (c_t), target tgt, actions a = a_t and a_prev = a_t-1, P_hat ph [W] and the horizontal target
    distance d_prev before the step [m]."""
    x = RewardInputs()
    z = p[2]
    x.p = p
    x.v = v
    x.w = w
    x.tgt = tgt
    x.z = z
    # --- termination (Table III r_term) ---
    tilt = q[0] * q[0] + q[1] * q[1]
    x.tilt = tilt
    x.term = m.max(m.lt(z, P.term_z), m.gt(tilt, P.term_tilt))
    # --- baseline terms (Table III) ---
    dx = p[0] - tgt[0]
    dy = p[1] - tgt[1]
    d_xy = m.sqrt(dx * dx + dy * dy)
    x.d_xy = d_xy
    # yaw of a z-y-x rotation, wrapped
    yaw = m.atan2(2.0 * (q[3] * q[2] + q[0] * q[1]), 1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2]))
    x.psi = m.atan2(m.sin(yaw), m.cos(yaw))
    x.r_att = tilt * (1.0 + 5.0 * m.clamp(1.0 - z, 0.0, 1.0))
    x.r_lazy = m.lt(z, P.lazy_z)
    x.r_goal = m.lt(d_xy, P.goal_radius)
    rate = float(0.0)
    for j in range(4):
        da = a[j] - a_prev[j]
        rate += da * da
    x.rate = rate
    x.progress = m.clamp(d_prev - d_xy, -1.0, 1.0)
    # --- Energy-Manifold Shaping (eq. 10-14) ---
    vz = v[2]
    x.vz = vz
    eps = P.g * m.max(z, 0.0) + 0.5 * vz * vz
    eps_star = P.g * tgt[2]
    x.r_E = P.w_E * m.exp(-m.abs(eps - eps_star) / P.sigma_E)
    x.r_A = P.w_A * m.exp(-m.abs(z - tgt[2]) / P.sigma_z) * m.exp(-m.abs(vz) / P.sigma_v)
    # --- Efficiency Shaping (eq. 18) ---
    x.ph = ph
    x.air = 1.0 - c
    x.hov = m.soft_gt(z, P.z_hov, T.hover_z) * m.soft_lt(m.abs(vz), P.v_hov, T.hover_v)
    return x


# each term's contribution to R_t: already weighted, and multiplied by dt where eq. 21 does


def r_survival(P: RewardParams, x: RewardInputs):
    return P.dt * P.w_surv * (1.0 - x.term)


def r_xy_distance(P: RewardParams, x: RewardInputs):
    return P.dt * P.w_dxy * m.exp(-x.d_xy / P.dxy_scale)


def r_z_distance(P: RewardParams, x: RewardInputs):
    return P.dt * P.w_dz * m.exp(-m.abs(x.tgt[2] - x.z) / P.dz_scale)


def r_yaw(P: RewardParams, x: RewardInputs):
    return P.dt * P.w_yaw * x.psi * x.psi


def r_attitude(P: RewardParams, x: RewardInputs):
    return P.dt * P.w_att * x.r_att


def r_ang_vel(P: RewardParams, x: RewardInputs):
    return P.dt * P.w_omega * m.dot(x.w, x.w)


def r_lazy(P: RewardParams, x: RewardInputs):
    return P.dt * P.w_lazy * x.r_lazy


def r_xy_error(P: RewardParams, x: RewardInputs):
    return P.dt * P.w_xy_err * m.min(x.d_xy, P.xy_err_cap)


def r_goal(P: RewardParams, x: RewardInputs):
    return P.dt * P.w_goal * x.r_goal


def r_lateral_vel(P: RewardParams, x: RewardInputs):
    return P.dt * P.w_lat * (x.v[0] * x.v[0] + x.v[1] * x.v[1])


def r_action_rate(P: RewardParams, x: RewardInputs):
    return P.dt * P.w_rate * x.rate


def r_energy_manifold(P: RewardParams, x: RewardInputs):
    return P.dt * x.r_E


def r_apex_anchor(P: RewardParams, x: RewardInputs):
    return P.dt * x.r_A


def r_power(P: RewardParams, x: RewardInputs):
    return -P.dt * P.lambda_P * x.ph


def r_air_power(P: RewardParams, x: RewardInputs):
    return -P.dt * P.lambda_air * x.air * x.ph


def r_hover(P: RewardParams, x: RewardInputs):
    return -P.dt * P.lambda_hov * x.air * x.hov


def r_progress(P: RewardParams, x: RewardInputs):
    return P.w_progress * x.progress  # eq. 21: outside the dt bracket


def r_termination(P: RewardParams, x: RewardInputs):
    return P.w_term * x.term  # eq. 21: outside the dt bracket


TERMS: tuple[RewardTerm, ...] = (
    RewardTerm("survival", "w_surv", True, "Table III r_surv", r_survival),
    RewardTerm("xy_distance", "w_dxy", True, "Table III exp(-d_xy / 0.5)", r_xy_distance),
    RewardTerm("z_distance", "w_dz", True, "Table III exp(-|z* - z| / 0.4)", r_z_distance),
    RewardTerm("yaw", "w_yaw", True, "Table III yaw error^2", r_yaw),
    RewardTerm("attitude", "w_att", True, "eq. 19 r_att", r_attitude),
    RewardTerm("ang_vel", "w_omega", True, "Table III |omega|^2", r_ang_vel),
    RewardTerm("lazy", "w_lazy", True, "Table III 1[z < 0.30 m]", r_lazy),
    RewardTerm("xy_error", "w_xy_err", True, "Table III min(d_xy, 1)", r_xy_error),
    RewardTerm("goal", "w_goal", True, "Table III 1[d_xy < 0.35 m]", r_goal),
    RewardTerm("lateral_vel", "w_lat", True, "Table III |v_xy|^2", r_lateral_vel),
    RewardTerm("action_rate", "w_rate", True, "Table III |a_t - a_t-1|^2", r_action_rate),
    RewardTerm("energy_manifold", "w_E", True, "eq. 10-13 r_E", r_energy_manifold),
    RewardTerm("apex_anchor", "w_A", True, "eq. 14 r_A", r_apex_anchor),
    RewardTerm("power", "lambda_P", True, "eq. 18 -lambda_P P_hat", r_power),
    RewardTerm("air_power", "lambda_air", True, "eq. 18 -lambda_air (1 - c_t) P_hat", r_air_power),
    RewardTerm("hover", "lambda_hov", True, "eq. 18 -lambda_hov (1 - c_t) 1[z > z_hov] 1[|v_z| < v_hov]", r_hover),
    RewardTerm("progress", "w_progress", False, "eq. 21 clip(d_xy,t-1 - d_xy,t, -1, 1)", r_progress),
    RewardTerm("termination", "w_term", False, "eq. 21 r_term", r_termination),
)
"""Every reward term, in column order (the order of the logs and of the sum)."""

TERM_NAMES: tuple[str, ...] = tuple(t.name for t in TERMS)


def term_formulas(terms=TERM_NAMES, formulas=None) -> tuple:
    """The formula of each of ``terms``: ``formulas[name]`` where given (``Task.formulas``), else
    the term's :data:`TERMS` entry's. What both backends build their reward from."""
    formulas = {} if formulas is None else formulas
    missing = [t for t in terms if t not in formulas and t not in TERM_NAMES]
    if missing:
        raise KeyError(f"reward terms without a formula (neither in warphop.task.TERMS nor given): {missing}")
    out = tuple(formulas[t] if t in formulas else TERMS[TERM_NAMES.index(t)].formula for t in terms)
    bad = [t for t, f in zip(terms, out) if not isinstance(f, types.FunctionType) or f.__name__ == "<lambda>"]
    if bad:
        raise TypeError(f"the formulas of {bad} are not Python functions (def, not lambda or a builtin)")
    return out


PARAMS = MappingProxyType(
    {
        # baseline weights, eq. 20-21 (signs included)
        "w_surv": 5.0,
        "w_dxy": 15.0,
        "w_dz": 2.0,
        "w_yaw": -7.0,
        "w_att": -20.0,
        "w_omega": -0.5,
        "w_lazy": -10.0,
        "w_xy_err": -1.5,
        "w_goal": 8.0,
        "w_lat": -10.0,
        "w_rate": -0.5,
        "w_progress": 20.0,
        "w_term": -10.0,
        # Table III scales and thresholds
        "dxy_scale": 0.5,
        "dz_scale": 0.4,
        "lazy_z": 0.30,
        "goal_radius": 0.35,
        "xy_err_cap": 1.0,
        "term_z": 0.05,
        "term_tilt": 0.5,
        # Energy-Manifold Shaping, eq. 10-14
        "w_E": 12.0,
        "sigma_E": 2.0,
        "w_A": 8.0,
        "sigma_z": 0.18,
        "sigma_v": 0.35,
        # Efficiency Shaping, eq. 18 (lambda_* enter with a minus sign)
        "lambda_P": 0.08,
        "lambda_air": 0.6,
        "lambda_hov": 12.0,
        "z_hov": 0.55,
        "v_hov": 0.25,
    }
)
"""Every number of the reward and the terminations (``kernels/env.py::RewardParams`` fields but
dt and g), the paper's values."""

CONFIG_PARAMS: tuple[str, ...] = tuple(
    k for k in PARAMS if k not in ("dxy_scale", "dz_scale", "lazy_z", "goal_radius", "xy_err_cap")
)
"""The :data:`PARAMS` that ``EnvConfig`` exposes as fields (its defaults are these values)."""

VARIANT_ZEROS = MappingProxyType(
    {"full": (), "power_proxy": (), "no_energy": ("w_E", "w_A"), "no_efficiency": ("lambda_P", "lambda_air", "lambda_hov")}
)
"""The weights each ablation of §II-J sets to 0 (Power Proxy changes P_hat, not a weight)."""


@dataclasses.dataclass(frozen=True)
class Task:
    """A choice of reward terms (names from :data:`TERMS`, in that order), numbers (:data:`PARAMS`)
    and formulas (each term's from :data:`TERMS` unless :meth:`with_formula` replaced it)."""

    terms: tuple[str, ...] = TERM_NAMES
    params: MappingProxyType = dataclasses.field(default_factory=lambda: PARAMS)
    formulas: MappingProxyType = dataclasses.field(default_factory=lambda: MappingProxyType({}))
    """Each term's formula by name; given entries replace the :data:`TERMS` ones."""

    def __post_init__(self):
        unknown = [t for t in self.terms if t not in TERM_NAMES]
        if unknown:
            raise ValueError(f"unknown reward terms {unknown}; known: {TERM_NAMES}")
        if len(set(self.terms)) != len(self.terms):
            raise ValueError(f"reward terms repeat: {self.terms}")
        missing = [k for k in PARAMS if k not in self.params]
        if missing:
            raise ValueError(f"task parameters missing: {missing}")
        stray = [k for k in self.formulas if k not in self.terms]
        if stray:
            raise ValueError(f"formulas {stray} are not of terms of this task ({self.terms})")
        object.__setattr__(self, "terms", tuple(t for t in TERM_NAMES if t in self.terms))
        object.__setattr__(self, "params", MappingProxyType({k: float(self.params[k]) for k in PARAMS}))
        object.__setattr__(self, "formulas", MappingProxyType(dict(zip(self.terms, term_formulas(self.terms, self.formulas)))))

    def replace(self, **params: float) -> "Task":
        """The same terms with some numbers changed (``PARAMS`` keys)."""
        bad = [k for k in params if k not in PARAMS]
        if bad:
            raise ValueError(f"unknown task parameters {bad}")
        return Task(self.terms, {**self.params, **params}, self.formulas)

    def without(self, *names: str) -> "Task":
        """The task without the named terms (their columns disappear from the env and the mirror)."""
        bad = [k for k in names if k not in self.terms]
        if bad:
            raise ValueError(f"{bad} are not terms of this task ({self.terms})")
        keep = tuple(t for t in self.terms if t not in names)
        return Task(keep, self.params, {k: self.formulas[k] for k in keep})

    def with_formula(self, name: str, formula: Callable) -> "Task":
        """The task with term ``name`` computed by ``formula`` instead, a function of (P, x) written
        as the :data:`TERMS` formulas are (through ``m``); the env's kernel and the torch mirror
        are both built from it."""
        if name not in self.terms:
            raise ValueError(f"{name!r} is not a term of this task ({self.terms})")
        return Task(self.terms, self.params, {**self.formulas, name: formula})

    def configured(self, cfg) -> "Task":
        """This task with an ``EnvConfig``'s explicit reward numbers (fields that differ from
        :data:`PARAMS`) and its ablation variant (§II-J) applied."""
        over = {k: float(getattr(cfg, k)) for k in CONFIG_PARAMS if float(getattr(cfg, k)) != PARAMS[k]}
        over.update({k: 0.0 for k in VARIANT_ZEROS[getattr(cfg, "variant", "full")]})
        return self.replace(**over) if over else self

    def param_dict(self, dt: float, g: float) -> dict[str, float]:
        """The reward kernel's parameters by name (``RewardParams`` fields): these numbers plus dt, g."""
        return {"dt": float(dt), "g": float(g), **self.params}

    def reward_params(self, dt: float, g: float):
        """The reward kernel's ``RewardParams`` struct (imports Warp)."""
        from warphop.kernels.env import RewardParams

        P = RewardParams()
        for k, v in self.param_dict(dt, g).items():
            setattr(P, k, v)
        return P

    def term(self, name: str) -> RewardTerm:
        """The :data:`TERMS` entry of ``name`` with this task's formula."""
        return dataclasses.replace(TERMS[TERM_NAMES.index(name)], formula=self.formulas[name])


TASK = Task()
"""The paper's task: every term of eq. 20-21 with the paper's numbers."""


@dataclasses.dataclass(frozen=True)
class Termination:
    """r_term of Table III: an episode ends when z < z_min or q_x^2 + q_y^2 > tilt_max."""

    z_min: float = PARAMS["term_z"]
    """[m]"""
    tilt_max: float = PARAMS["term_tilt"]
    """q_x^2 + q_y^2 (0.5: a tilt of 90 degrees)."""

    def fired(self, z, qx, qy):
        """1[z < z_min or q_x^2 + q_y^2 > tilt_max] elementwise (numpy or torch)."""
        return (z < self.z_min) | (qx * qx + qy * qy > self.tilt_max)


TERMINATION = Termination()

OBS_LAYOUT: dict[str, tuple[int, int, str]] = {
    "lin_vel_b": (0, 3, "body-frame COM velocity R^T v [m/s]"),
    "ang_vel_b": (3, 6, "body-frame angular velocity [rad/s]"),
    "quat_wxyz": (6, 10, "orientation, scalar first (w, x, y, z)"),
    "target_rel_b": (10, 13, "body-frame target-relative position R^T (p* - p) [m]"),
    "z": (13, 14, "COM height [m]"),
    "contact": (14, 15, "c_t = 1[q_s > 0.002 m] (truth) or 1[z < 0.295 m] (deployment)"),
    "q_s": (15, 16, "spring compression [m]"),
    "qd_s": (16, 17, "spring compression rate [m/s]"),
    "action_hist": (17, 37, "actor actions a_{t-5}, ..., a_{t-1} (4 each, oldest first) in [-1, 1]"),
}
"""o_t of §II-D: name -> (start, stop, meaning); the slices tile 0..37. ``kernels/observation.py``
composes it in Warp, ``warphop.tuning.differentiable.observation`` in torch."""


@dataclasses.dataclass(frozen=True)
class Reset:
    """The reset distribution of §II-L (Table II)."""

    target_z: tuple[float, float] = (1.0, 1.5)
    """Commanded apex height z* [m], uniform."""
    init_z: tuple[float, float] = (0.8, 1.5)
    """Drop height of the COM [m], uniform; level, at rest, motors off."""
    xy_radius: float = 5.0
    """Largest horizontal start offset at full curriculum difficulty [m] (area-uniform disk)."""
    tilt: float = 0.25
    """Largest initial roll / pitch at full difficulty [rad]."""
    yaw: float = math.pi
    """Largest initial yaw at full difficulty [rad]."""


RESET = Reset()

STEP_STAGES = ("action", "delay", "power_estimate", "simulate", "reward", "observe")
"""One control step, in order: a_t clipped to [-1, 1] and mapped to u_target = 0.5 a_t + 0.5
(eq. 5); the ESC command u_target[t-d] from the delay queue; P_hat from that command (the
history-aware estimator, eq. 16-17, or the Power Proxy); ``Simulator.step``; the reward terms and
terminations of the new state; the observation. :func:`control_step` runs the first five for
``HopperEnv.step`` (batched, in place, no tape) and ``ClosedLoop.step`` (on torch's graph through
``wp.Tape``); each observes on its own (the env after its resets, the closed loop as the actor's
input at the start of the next step)."""


class StepStages(Protocol):
    """What an implementation of the control step provides (:func:`control_step` calls them in order)."""

    def delayed_command(self, u_target):
        """u_target[t-d] (N, 4): the command the ESCs see during this step."""

    def estimate_power(self, pwm):
        """P_hat (N,) [W] during this step, from the ESC command."""

    def simulate(self, u_target):
        """The next simulator state (``Simulator.step``)."""

    def reward(self, state, action, power_hat):
        """(terms (N, len(task.terms)), terminated (N,) bool) of the transition into ``state``."""


@dataclasses.dataclass
class StepResult:
    action: object
    """a_t, clipped to [-1, 1] (N, 4)."""
    u_target: object
    """0.5 a_t + 0.5 (N, 4), eq. 5."""
    pwm: object
    """u_target[t-d] (N, 4)."""
    power_hat: object
    """P_hat (N,) [W]."""
    state: object
    """The state after the step."""
    terms: object
    terminated: object


def command_from_action(a):
    """u_target = 0.5 a + 0.5 in [0, 1] for a in [-1, 1] (eq. 5; numpy or torch)."""
    return 0.5 * a + 0.5


def control_step(stages: StepStages, action) -> StepResult:
    """One control step of the task (:data:`STEP_STAGES` up to the reward) for ``action`` a_t
    (N, 4, torch): clip, eq. 5, delay queue, power estimate, ``Simulator.step``, reward terms."""
    a = action.clamp(-1.0, 1.0)
    u = command_from_action(a)
    pwm = stages.delayed_command(u)
    p_hat = stages.estimate_power(pwm)
    state = stages.simulate(u)
    terms, terminated = stages.reward(state, a, p_hat)
    return StepResult(a, u, pwm, p_hat, state, terms, terminated)


# -- hop events (§III-B, §III-C) ----------------------------------------------------------------


def is_apex(vz_prev, vz, contact):
    """An apex during a step: airborne, v_z turns from positive to non-positive (numpy or torch)."""
    return (vz_prev > 0) & (vz <= 0) & (contact < 0.5)


def cycle_energy(power, boundaries, dt: float) -> tuple[float, int]:
    """Energy per hop [J] and the number of hops it averages: the plant electrical energy drawn
    between the first and the last cycle boundary over the complete cycles between them.

    The task's one definition of energy per hop. Cycles run between successive lowest COM points
    of stance (paper §III-B, ``warphop.metrics.cycle_boundaries``): there the body's kinetic energy
    is nil and the spring holds the stance's energy, so every cycle is the same physical state to
    the same state, independent of the contact threshold that flags a touchdown. ``power[k]`` is
    the power during the step into sample k, so the energy between samples a and b is
    sum_{k=a+1..b} P_k dt. Returns (nan, 0) with fewer than two boundaries. The PID tuner's loss
    (``kernels/pid_loss.py``) accumulates the same quantity step by step.
    """
    import numpy as np

    b = np.asarray(boundaries, np.int64)
    if len(b) < 2:
        return float("nan"), 0
    P = np.asarray(power, np.float64)
    return float(P[b[0] + 1 : b[-1] + 1].sum() * dt / (len(b) - 1)), int(len(b) - 1)


def hop_period(z_target, foot_offset: float, g: float, floor: float = 0.01):
    """The ballistic flight time 2 sqrt(2 (z* - z_td) / g) of a hop to apex z* [s] (z_td the COM
    height at touchdown, ``foot_offset``): the period a window shorter than a cycle multiplies its
    mean power by to estimate :func:`cycle_energy` (the reward tuner's objective). It leaves out
    the stance and any thrust in flight, so it is below the measured cycle of a thrusting policy
    (docs/reward_tuning.md, section 1.4). Works on floats, numpy and torch (``.clamp``/``.sqrt``)."""
    if hasattr(z_target, "clamp"):
        return 2.0 * ((2.0 * (z_target - foot_offset).clamp(min=floor)) / g).sqrt()
    import numpy as np

    return 2.0 * np.sqrt(2.0 * np.maximum(np.asarray(z_target) - foot_offset, floor) / g)
