"""Closed-loop hopper rollouts differentiable end to end in torch: policy (torch) -> u_target ->
``Simulator.step`` (Warp) -> reward terms, power estimate and plant power (torch / Warp).

The bridge is :class:`WarpStep`, a ``torch.autograd.Function`` around one Warp kernel launch: its
forward wraps the torch tensors zero-copy as Warp arrays and records the launch on a one-launch
``wp.Tape``; its backward copies torch's output cotangents into the arrays' ``.grad`` buffers and
replays the tape. Each control step is its own node of torch's graph, so torch's engine does the
bookkeeping over time (many backward passes through one graph with ``retain_graph``, pruning of
paths that do not reach the requested inputs) and everything around the physics stays plain,
readable torch.

What is computed in torch here mirrors a Warp kernel of the env, and the tests check they agree:

* :func:`observation` = ``kernels/observation.py::compose_observation`` (the 37-d o_t);
* :func:`reward_terms` = ``kernels/env.py::make_hop_reward`` (the terms of a ``warphop.task.Task``):
  it runs the task's formulas themselves (``warphop.task.reward_inputs`` and each term's, plain
  Python functions) with their math vocabulary ``m`` bound to torch (:data:`TORCH_MATH`,
  :func:`torch_formula`), the code that the kernel compiles with ``m`` bound to Warp; with optional
  smooth surrogates for the indicator gates that would otherwise carry no gradient;
* :class:`PowerFeatures` = ``warphop.power.estimator.BatchedPowerEstimator`` (eq. 16 features).

Units: SI throughout; shapes (N, ...) with N environments.
"""

from __future__ import annotations

import dataclasses
import math
from types import SimpleNamespace

import torch
import warp as wp

from warphop import task
from warphop.power.features import HIST, MEAN_LONG, MEAN_SHORT, S_GAIN
from warphop.sim import STATE_FIELDS, STEP_FIELDS

__all__ = [
    "WarpStep",
    "sim_step",
    "plant_step",
    "observation",
    "reward_terms",
    "reward_params",
    "PowerFeatures",
    "Smoothing",
    "quat_rotate_inv",
    "SIM_FIELDS",
    "TORCH_TERMS",
    "TORCH_MATH",
    "torch_formula",
]

SIM_FIELDS = STEP_FIELDS
"""State fields a control step reads and writes (the differentiable ones; ``warphop.sim.STEP_FIELDS``)."""
_SIM_DTYPES = STATE_FIELDS
_SIM_OUT_EXTRA = ("rotor_thrust", "foot_p", "contact", "ground")


def _wrap(t: torch.Tensor, dtype, grad: bool):
    """Zero-copy Warp view of a contiguous float32 tensor (and of a fresh zero gradient buffer)."""
    if not grad:
        return wp.from_torch(t, dtype=dtype), None
    g = torch.zeros_like(t)
    return wp.from_torch(t, dtype=dtype, requires_grad=True, grad=g), g


class WarpStep(torch.autograd.Function):
    """One Warp launch as a torch op: ``WarpStep.apply(launch, *inputs) -> outputs``.

    ``launch`` is an object with ``in_dtypes`` (Warp dtype per input tensor), ``out_specs``
    ((shape, dtype, differentiable) per output) and ``run(in_arrays, out_arrays)`` (performs the
    ``wp.launch``). Inputs must be float32 torch tensors on the Warp device's torch device.
    Non-differentiable outputs (e.g. the contact flag) get no cotangent.
    """

    @staticmethod
    def forward(ctx, launch, *inputs):
        ins, in_grads = [], []
        for t, dt in zip(inputs, launch.in_dtypes):
            a, g = _wrap(t.detach().contiguous(), dt, True)
            ins.append(a)
            in_grads.append(g)
        outs_t, outs, out_grads = [], [], []
        for shape, dt, diff in launch.out_specs:
            t = torch.zeros(shape, dtype=torch.float32, device=inputs[0].device)
            a, g = _wrap(t, dt, True)  # every output gets an adjoint buffer (Warp reads them all)
            outs_t.append(t)
            outs.append(a)
            out_grads.append(g)
        tape = wp.Tape()
        with tape:
            launch.run(ins, outs)
        ctx.tape, ctx.keep = tape, (ins, outs)
        ctx.in_grads, ctx.out_grads = in_grads, out_grads
        nondiff = [t for t, (_, _, diff) in zip(outs_t, launch.out_specs) if not diff]
        if nondiff:
            ctx.mark_non_differentiable(*nondiff)
        return tuple(outs_t)

    @staticmethod
    def backward(ctx, *grad_outputs):
        # the adjoint kernel accumulates into the input adjoints: clear them on every pass, because
        # the same graph is differentiated several times (one pass per reward parameter)
        for g in ctx.in_grads:
            g.zero_()
        for buf, g in zip(ctx.out_grads, grad_outputs):
            if g is None:
                buf.zero_()
            else:
                buf.copy_(g)
        ctx.tape.backward()
        return (None, *[g.clone() for g in ctx.in_grads])


class _SimLaunch:
    """``Simulator.step`` on duck-typed states built from the bridge's arrays."""

    def __init__(self, sim, n: int, hist_len: int):
        self.sim = sim
        self.in_dtypes = [_SIM_DTYPES[f] for f in SIM_FIELDS] + [wp.vec4]  # + u_target
        shapes = {
            "body_p": (n, 3),
            "body_v": (n, 3),
            "body_q": (n, 4),
            "body_w": (n, 3),
            "leg_q": (n,),
            "leg_qd": (n,),
            "motor_u": (n, 4),
            "motor_hist": (n, hist_len, 4),
            "rotor_thrust": (n, 4),
            "foot_p": (n, 3),
            "contact": (n,),
            "ground": (n,),
        }
        out_fields = SIM_FIELDS + _SIM_OUT_EXTRA
        self.out_fields = out_fields
        self.out_specs = [(shapes[f], _SIM_DTYPES[f], f not in ("contact", "ground")) for f in out_fields]
        self.control = SimpleNamespace(u_target=None, rotors_on=True)

    def run(self, ins, outs):
        s_in = SimpleNamespace(**dict(zip(SIM_FIELDS, ins[:-1])))
        s_out = SimpleNamespace(**dict(zip(self.out_fields, outs)))
        self.control.u_target = ins[-1]
        self.sim.step(s_in, s_out, self.control)


_sim_launch_cache: dict = {}


def sim_step(sim, state: dict, u_target: torch.Tensor) -> dict:
    """One control step of ``sim`` (a :class:`~warphop.sim.Simulator`) as a differentiable torch op.

    ``state``: dict with the tensors of :data:`SIM_FIELDS` (body_q as x, y, z, w; motor_hist
    (N, H, 4)); ``u_target`` (N, 4) in [0, 1]. Returns the next state's dict, plus ``contact``
    (N,) c_t in {0, 1} (no gradient), ``foot_p`` (N, 3) [m] and ``rotor_thrust`` (N, 4) [N].
    The model's per-environment arrays (delay, tau_m, effectiveness, spring) are read from ``sim``.
    """
    key = (id(sim), u_target.shape[0], state["motor_hist"].shape[1])
    launch = _sim_launch_cache.get(key)
    if launch is None or launch.sim is not sim:
        launch = _sim_launch_cache[key] = _SimLaunch(sim, u_target.shape[0], state["motor_hist"].shape[1])
    outs = WarpStep.apply(launch, *[state[f] for f in SIM_FIELDS], u_target)
    return dict(zip(launch.out_fields, outs))


class _PlantLaunch:
    def __init__(self, plant, n: int, dt: float):
        self.plant, self.dt = plant, float(dt)
        self.in_dtypes = [wp.vec4, wp.vec4, wp.float32]  # duty, rotor speed, soc
        # rotor speed, soc, voltage, current, power, thrust, motor currents
        self.out_specs = [((n, 4), wp.vec4, True)] + [((n,), wp.float32, True)] * 4 + [((n, 4), wp.vec4, True)] * 2

    def run(self, ins, outs):
        u, w, soc = ins
        s_in = SimpleNamespace(rotor_speed=w, soc=soc)
        s_out = SimpleNamespace(
            **dict(zip(("rotor_speed", "soc", "voltage", "current", "power", "thrust", "motor_current"), outs))
        )
        self.plant.step(s_in, s_out, u, self.dt)


def plant_step(plant, rotor_speed: torch.Tensor, soc: torch.Tensor, duty: torch.Tensor, dt: float):
    """One step of the electrical plant (``PowerPlant.step``) as a differentiable torch op.

    ``rotor_speed`` (N, 4) [rad/s], ``soc`` (N,), ``duty`` (N, 4) PWM in [0, 1] (the delayed
    target command). Returns (rotor_speed, soc, power P_elec = V I [W]) after the step.
    """
    launch = _PlantLaunch(plant, duty.shape[0], dt)
    w, s, _v, _i, p, _thr, _im = WarpStep.apply(launch, duty, rotor_speed, soc)
    return w, s, p


# -- torch mirrors of the env's kernels ---------------------------------------------------------


def quat_rotate_inv(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """R(q)^T v for quaternions (N, 4) in Warp's (x, y, z, w) order and vectors (N, 3)."""
    u, w = -q[:, :3], q[:, 3:4]
    t = 2.0 * torch.cross(u, v, dim=1)
    return v + w * t + torch.cross(u, t, dim=1)


def observation(
    state: dict, contact: torch.Tensor, target: torch.Tensor, action_hist: torch.Tensor, noise: torch.Tensor | None = None
) -> torch.Tensor:
    """o_t (N, 37) of paper §II-D, as ``compose_observation``: [R^T v, w_B, q (w, x, y, z),
    R^T (p* - p), z, c, q_s, qd_s, a_{t-5..t-1}] (+ ``noise`` (N, 37), drawn by the caller)."""
    q = state["body_q"]
    o = torch.cat(
        [
            quat_rotate_inv(q, state["body_v"]),
            state["body_w"],
            q[:, 3:4],
            q[:, :3],
            quat_rotate_inv(q, target - state["body_p"]),
            state["body_p"][:, 2:3],
            contact[:, None],
            state["leg_q"][:, None],
            state["leg_qd"][:, None],
            action_hist,
        ],
        dim=1,
    )
    return o if noise is None else o + noise


@dataclasses.dataclass
class Smoothing:
    """Temperatures of the smooth surrogates of indicator terms (0 = the env's hard indicator).

    An indicator 1[x > x0] has zero derivative almost everywhere, so an analytic policy gradient
    never sees it; ``sigmoid((x - x0) / T)`` does. Only the differentiable rollouts use these:
    ``hover_z`` and ``hover_v`` are the ``T`` (``warphop.task.GateTemperatures``) of the formulas'
    soft gates, ``contact`` replaces the input c_t.
    """

    hover_z: float = 0.05
    """[m] of 1[z > z_hov] in the hover penalty."""
    hover_v: float = 0.05
    """[m/s] of 1[|v_z| < v_hov] in the hover penalty."""
    contact: float = 0.0
    """[m] of c_t = 1[q_s > 0.002 m] in the airborne-power and hover terms (0: the simulator's flag)."""

    def validate(self) -> None:
        for f in dataclasses.fields(self):
            x = getattr(self, f.name)
            if not math.isfinite(x) or x < 0:
                raise ValueError(f"Smoothing.{f.name} must be a finite number >= 0, got {x}")


def reward_params(struct) -> dict:
    """The reward kernel's parameters (a ``kernels/env.py::RewardParams``, e.g. from
    ``warphop.task.Task.reward_params``) as the dict :func:`reward_terms` reads; the same dict as
    ``Task.param_dict(dt, g)``."""
    from warphop.kernels.env import RewardParams

    return {k: float(getattr(struct, k)) for k in RewardParams.vars}


def _tensor(u):
    return u if torch.is_tensor(u) else torch.as_tensor(u, dtype=torch.get_default_dtype())


def _indicator(c, a, b):
    """A comparison as 1.0 / 0.0 in the operands' floating dtype."""
    return c.to(torch.result_type(a, b)) if torch.is_tensor(c) else float(c)


def _min(a, b):
    if not torch.is_tensor(b):
        return torch.clamp(a, max=b) if torch.is_tensor(a) else min(a, b)
    return torch.clamp(b, max=a) if not torch.is_tensor(a) else torch.minimum(a, b)


def _max(a, b):
    if not torch.is_tensor(b):
        return torch.clamp(a, min=b) if torch.is_tensor(a) else max(a, b)
    return torch.clamp(b, min=a) if not torch.is_tensor(a) else torch.maximum(a, b)


def _clamp(a, lo, hi):
    if torch.is_tensor(lo) or torch.is_tensor(hi):
        return _min(_max(a, lo), hi)
    return torch.clamp(_tensor(a), lo, hi)


def _soft_gt(a, b, t):
    return _indicator(a > b, a, b) if t <= 0 else torch.sigmoid((a - b) / t)


def _soft_lt(a, b, t):
    return _indicator(a < b, a, b) if t <= 0 else torch.sigmoid((b - a) / t)


TORCH_MATH = SimpleNamespace(
    exp=lambda u: torch.exp(_tensor(u)),
    abs=lambda u: torch.abs(_tensor(u)),
    sqrt=lambda u: torch.sqrt(_tensor(u) + 1e-12),
    sin=lambda u: torch.sin(_tensor(u)),
    cos=lambda u: torch.cos(_tensor(u)),
    atan2=lambda y, x: torch.atan2(_tensor(y), _tensor(x)),
    min=_min,
    max=_max,
    clamp=_clamp,
    dot=lambda a, b: (a * b).sum(0),
    lt=lambda a, b: _indicator(a < b, a, b),
    gt=lambda a, b: _indicator(a > b, a, b),
    soft_gt=_soft_gt,
    soft_lt=_soft_lt,
)
"""``m`` of the reward formulas in torch (the vocabulary of ``warphop.task._Vocabulary``): vectors
are (3, N) or (4, N) tensors, component first, so ``v[i]`` reads a component as in Warp."""

_funcs: dict = {}


def torch_formula(f):
    """The torch form of a reward formula of ``warphop.task`` (a term's or ``reward_inputs``):
    ``f``'s code with ``m`` bound to :data:`TORCH_MATH`; cached per function."""
    g = _funcs.get(f)
    if g is None:
        g = _funcs[f] = task.bind(f, {"m": TORCH_MATH})
    return g


TORCH_TERMS = {t.name: torch_formula(t.formula) for t in task.TERMS}
"""The torch form of each term of ``warphop.task.TERMS`` (its contribution to R_t), built from its formula."""

_reward_inputs = torch_formula(task.reward_inputs)


class _Params:
    """Attribute access to the parameter dict (``P.<name>``), as the formulas read ``RewardParams``."""

    __slots__ = ("_d",)

    def __init__(self, d: dict):
        self._d = d

    def __getattr__(self, k):
        try:
            return self._d[k]
        except KeyError:
            raise AttributeError(f"reward parameter {k!r} is not in P") from None


_HARD = SimpleNamespace(hover_z=0.0, hover_v=0.0)


def reward_terms(
    P: dict,
    state: dict,
    contact: torch.Tensor,
    target: torch.Tensor,
    action: torch.Tensor,
    prev_action: torch.Tensor,
    power_hat: torch.Tensor,
    d_xy_prev: torch.Tensor,
    smooth: Smoothing | None = None,
    contact_threshold: float = 0.002,
    terms=None,
    formulas=None,
):
    """Every reward term's contribution (eq. 20-21) for the transition into ``state``: the
    formulas of ``warphop.task`` (``reward_inputs`` and each term's) run in torch.

    ``P``: the reward kernel's parameters by ``RewardParams`` field name (``Task.param_dict``;
    floats or 0-d tensors, e.g. the tuned ones as functions of their logs); ``contact`` (N,) c_t;
    ``target`` (N, 3) [m]; ``action``/``prev_action`` (N, 4) a_t, a_{t-1}; ``power_hat`` (N,) [W];
    ``d_xy_prev`` (N,) [m]; ``terms`` the task's term list (``Task.terms``; default every term of
    ``warphop.task.TERMS``) and ``formulas`` its formulas (``Task.formulas``; default the
    ``TERMS`` ones). ``smooth`` None reproduces the env's kernel exactly (up to the 1e-12 m^2
    inside the distance's square root, which keeps its gradient finite at the target); otherwise
    its temperatures smooth the hover gates and, with ``smooth.contact`` > 0, c_t becomes
    sigmoid((q_s - contact_threshold) / smooth.contact).

    Returns (terms (N, len(terms)) in that order, terminated (N,) bool, d_xy (N,) [m]).
    """
    names = task.TERM_NAMES if terms is None else tuple(terms)
    fs = [torch_formula(f) for f in task.term_formulas(names, formulas)]
    if smooth is not None and smooth.contact > 0:
        contact = torch.sigmoid((state["leg_q"] - contact_threshold) / smooth.contact)
    Pa = _Params(P)
    x = _reward_inputs(
        Pa,
        _HARD if smooth is None else smooth,
        state["body_p"].T,
        state["body_v"].T,
        state["body_q"].T,
        state["body_w"].T,
        contact,
        target.T,
        action.T,
        prev_action.T,
        power_hat,
        d_xy_prev,
    )
    n = contact.shape
    return torch.stack([torch.broadcast_to(_tensor(f(Pa, x)), n) for f in fs], 1), x.term > 0.5, x.d_xy


class PowerFeatures:
    """The history-aware estimator's 49-d input (eq. 16), differentiable in the commands.

    Same index arithmetic as ``BatchedPowerEstimator`` (``stride = 0.02 s / dt`` samples per
    estimator step, history of ``L = stride * 24 + 1`` samples, s_t += 1e-4 sum u / stride), but the
    history is an immutable tensor rebuilt each step, so autograd sees every command.
    """

    def __init__(self, hist: torch.Tensor, s: torch.Tensor, stride: int):
        self.hist, self.s, self.stride = hist, s, int(stride)  # (N, L, 4) oldest first, (N,)
        L = hist.shape[1]
        self.cols = L - 1 - torch.arange(MEAN_LONG, device=hist.device) * self.stride  # newest first

    @staticmethod
    def length(stride: int) -> int:
        return int(stride) * (MEAN_LONG - 1) + 1

    def push(self, u: torch.Tensor) -> "PowerFeatures":
        """A new history with this step's PWM ``u`` (N, 4) appended."""
        hist = torch.cat([self.hist[:, 1:], u[:, None]], 1)
        return PowerFeatures(hist, self.s + S_GAIN * u.sum(1) / self.stride, self.stride)

    def features(self) -> torch.Tensor:
        h = self.hist[:, self.cols]  # (N, 25, 4) newest first
        n = h.shape[0]
        return torch.cat([h[:, :HIST].flip(1).reshape(n, 4 * HIST), h[:, :MEAN_SHORT].mean(1), h.mean(1), self.s[:, None]], 1)
