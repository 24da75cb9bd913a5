"""Reward and termination kernels of the hopping env (paper §II-F, §II-H, §II-I, Table III, eq. 20-21).

One launch per control step computes every reward term of every environment from the new state.
Which terms, in which order, with which numbers and formulas is the task's (``warphop.task``):
each term's formula is a plain Python function there (``warphop.task.TERMS``), as are the
quantities the terms share (``warphop.task.reward_inputs``) and what they read
(``warphop.task.RewardInputs``). :func:`warp_formula` makes a ``@wp.func`` of such a function:
the same code with its module-level names rebound to Warp's (``m`` to :class:`warp_math`, the
declarations to the structs below), so Warp compiles the very source that the torch mirror
(``warphop.tuning.differentiable``) runs. :func:`make_hop_reward` builds the kernel of a task's
term list from them, so a task without a term compiles without it. Weights and thresholds enter
through :class:`RewardParams` (``warphop.task.Task.reward_params``); each contribution is written
to its own column so the env can log ``Episode_Reward/<term>`` and the reward-weight tuner can
take the per-term returns.
"""

from __future__ import annotations

import hashlib
import inspect
import re

import warp as wp

from warphop import task
from warphop.task import PARAMS, TERM_NAMES, TERMS, term_formulas

# column of each term in the (num_envs, NUM_TERMS) contribution array of the paper's task
NUM_TERMS = wp.constant(len(TERM_NAMES))

_WARP_TYPES = {task.Vec3: wp.vec3, task.Vec4: wp.vec4, task.Quat: wp.quat, float: float}


def _struct(decl_name: str, fields: dict, doc: str):
    """A ``@wp.struct`` named ``decl_name`` with ``fields`` (name -> Warp type)."""
    cls = type(decl_name, (), {"__annotations__": fields, "__module__": __name__, "__qualname__": decl_name, "__doc__": doc})
    return wp.struct(cls)


def _declared(decl) -> dict:
    return {k: _WARP_TYPES[t] for k, t in inspect.get_annotations(decl, eval_str=True).items()}


RewardParams = _struct("RewardParams", dict.fromkeys(("dt", "g", *PARAMS), float), task.RewardParams.__doc__)
"""``warphop.task.RewardParams``: dt [s], g [m/s^2] and every ``warphop.task.PARAMS`` entry."""

GateTemperatures = _struct("GateTemperatures", _declared(task.GateTemperatures), task.GateTemperatures.__doc__)
"""``warphop.task.GateTemperatures`` (the kernel passes zeros: hard gates)."""

RewardInputs = _struct("RewardInputs", _declared(task.RewardInputs), task.RewardInputs.__doc__)
"""``warphop.task.RewardInputs``: what the terms read, per environment."""


@wp.func
def _lt(a: float, b: float):
    if a < b:
        return 1.0
    return 0.0


@wp.func
def _gt(a: float, b: float):
    if a > b:
        return 1.0
    return 0.0


@wp.func
def _soft_lt(a: float, b: float, t: float):
    return _lt(a, b)  # the env takes the hard gate


@wp.func
def _soft_gt(a: float, b: float, t: float):
    return _gt(a, b)  # the env takes the hard gate


class warp_math:
    """``m`` of the reward formulas in the kernel (the vocabulary of ``warphop.task._Vocabulary``)."""

    exp = wp.exp
    abs = wp.abs
    sqrt = wp.sqrt
    sin = wp.sin
    cos = wp.cos
    atan2 = wp.atan2
    min = wp.min
    max = wp.max
    clamp = wp.clamp
    dot = wp.dot
    lt = _lt
    gt = _gt
    soft_lt = _soft_lt
    soft_gt = _soft_gt


_NAMES = {
    "m": warp_math,
    "RewardParams": RewardParams,
    "GateTemperatures": GateTemperatures,
    "RewardInputs": RewardInputs,
    "Vec3": wp.vec3,
    "Vec4": wp.vec4,
    "Quat": wp.quat,
}
_funcs: dict = {}


def warp_formula(f, term: bool = True):
    """The ``@wp.func`` of a reward formula of ``warphop.task`` (a term's, (P, x) -> its
    contribution, or with ``term=False`` one typed by its own annotations, e.g.
    ``reward_inputs``): ``f``'s code with ``m`` and the declarations bound to Warp's; cached per
    function. Its key carries the function's name and a digest of its source, so that two
    formulas of one name (a task's replacement) compile side by side."""
    g = _funcs.get(f)
    if g is not None:
        return g
    b = task.bind(f, _NAMES)
    if term:
        names = f.__code__.co_varnames[: f.__code__.co_argcount]
        if len(names) != 2:
            raise TypeError(f"a term's formula takes (P, x); {f.__qualname__} takes {names}")
        b.__annotations__ = {names[0]: RewardParams, names[1]: RewardInputs}
    digest = hashlib.sha1(inspect.getsource(f).encode()).hexdigest()[:8]
    key = re.sub(r"\W", "_", f"{f.__module__}.{f.__qualname__}") + "_" + digest
    g = _funcs[f] = wp.func(b, name=key, module="unique")
    return g


TERM_FUNCS = {t.name: warp_formula(t.formula) for t in TERMS}
"""The Warp form of each term of ``warphop.task.TERMS`` (its contribution to R_t), built from its formula."""

reward_inputs = warp_formula(task.reward_inputs, term=False)
"""``warphop.task.reward_inputs`` in Warp: the shared quantities of the terms for the new state."""


_kernels: dict = {}


def make_hop_reward(terms: tuple[str, ...] = TERM_NAMES, formulas=None):
    """The reward kernel of a task's term list (``warphop.task.Task.terms``, in ``TERMS`` order)
    and formulas (``Task.formulas``: name -> function; a term not in it takes its ``TERMS``
    formula); cached per list of (term, formula). Its signature::

        hop_reward(P, body_p, body_v, body_q, body_w, contact, target, action, action_hist,
                   power_hat, d_xy_prev, terms, reward, terminated)

    Reward R_t (eq. 21) of the transition into the state given, per environment. ``action`` is
    a_t (num_envs, 4) in [-1, 1]; ``action_hist`` (num_envs, 20) still holds a_{t-5..t-1} (its
    last four columns are a_{t-1}); ``power_hat`` the estimated electrical power P_hat [W] during
    the step; ``d_xy_prev`` the horizontal target distance before the step [m], overwritten with
    the new one. Writes each term's contribution to ``terms`` (one column per term of the list),
    their sum to ``reward`` and z < term_z or q_x^2 + q_y^2 > term_tilt to ``terminated``.
    """
    formulas = term_formulas(tuple(terms), formulas)
    key = tuple(zip(terms, formulas))
    k = _kernels.get(key)
    if k is not None:
        return k
    funcs = [warp_formula(f) for f in formulas]
    n_terms = len(funcs)

    @wp.kernel(module="unique", module_options={"max_unroll": 64})
    def hop_reward(
        P: RewardParams,
        body_p: wp.array(dtype=wp.vec3),
        body_v: wp.array(dtype=wp.vec3),
        body_q: wp.array(dtype=wp.quat),
        body_w: wp.array(dtype=wp.vec3),
        contact: wp.array(dtype=float),
        target: wp.array(dtype=wp.vec3),
        action: wp.array2d(dtype=float),
        action_hist: wp.array2d(dtype=float),
        power_hat: wp.array(dtype=float),
        d_xy_prev: wp.array(dtype=float),
        # outputs
        terms: wp.array2d(dtype=float),
        reward: wp.array(dtype=float),
        terminated: wp.array(dtype=wp.bool),
    ):
        i = wp.tid()
        a = wp.vec4(action[i, 0], action[i, 1], action[i, 2], action[i, 3])
        a_prev = wp.vec4(action_hist[i, 16], action_hist[i, 17], action_hist[i, 18], action_hist[i, 19])
        T = GateTemperatures()  # zeros: the hard gates
        x = reward_inputs(
            P, T, body_p[i], body_v[i], body_q[i], body_w[i], contact[i], target[i], a, a_prev, power_hat[i], d_xy_prev[i]
        )
        terminated[i] = x.term > 0.5
        d_xy_prev[i] = x.d_xy
        for j in range(wp.static(n_terms)):
            terms[i, j] = wp.static(funcs[j])(P, x)
        total = float(0.0)
        for j in range(wp.static(n_terms)):
            total += terms[i, j]
        reward[i] = total

    _kernels[key] = hop_reward
    return hop_reward


hop_reward = make_hop_reward()
"""The paper's task's reward kernel (every term of ``warphop.task.TERMS``)."""


@wp.kernel
def horizontal_distance(body_p: wp.array(dtype=wp.vec3), target: wp.array(dtype=wp.vec3), out: wp.array(dtype=float)):
    """d_xy = ||p_xy - p*_xy|| [m] per environment (re-primes the progress term after a reset)."""
    i = wp.tid()
    d = body_p[i] - target[i]
    out[i] = wp.sqrt(d[0] * d[0] + d[1] * d[1])
