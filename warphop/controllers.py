"""Controllers for ``warphop simulate`` and the experiments.

A controller writes ``control.u_target`` (normalized commands in [0, 1]) on the device each
control step. ``parse_controller`` turns the command line's ``--controller`` spec into one:

* ``off``: rotors switched off entirely (no thrust-map offset; the passive analytic checks)
* ``zero``: rotors on at u = 0 (the thrust map's 0.0113 N offset per motor remains)
* ``constant:U`` or ``constant:U1,U2,U3,U4``: fixed commands
* ``scripted`` or ``scripted:APEX``: a phase-scripted hopper (collective pulse after maximum
  compression, its length adapted hop to hop toward the commanded apex; default 1.3 m). A
  reference open-loop-ish baseline and the source of the estimator's hopping record, not the
  paper's PID (``pid``, below)

* ``pid`` / ``pid:GAINS.json``, ``ppo:CHECKPOINT.pt``, ``onnx:POLICY.onnx``: registered in
  ``CONTROLLER_FACTORIES`` below as lazily imported ``module:function`` factories, each taking the
  text after the colon (``""`` when absent) and returning a :class:`Controller`.
* ``adapt:SPEC`` (e.g. ``adapt:ppo``; ``adapt:ki=0.1,gmax=1.6:ppo`` sets the loop gain and the
  gain range): the controller of ``SPEC`` with a hop-to-hop thrust gain learned from the apex
  error (``warphop.adaptation``: memory across hops outside the policy, which the battery's sag
  calls for), also registered there.

Controllers that need the commanded target (PPO, PID) read ``self.target`` (N, 3) [m], which
rollouts set through :meth:`Controller.set_target` before ``reset``.

The seams are :class:`typing.Protocol` classes, checked structurally (no inheritance needed):

* :class:`ControllerProtocol`: what every rollout drives (``run_rollout``, play / evaluate, the
  viewer's live hoppers, ``EstimatedController``'s inner controller): ``name``, ``rotors_on``,
  ``set_target(target)``, ``reset(sim, state, control)``, ``compute(sim, state, t, control)``; an
  optional ``control_dt`` [s] (its own control period; absent or None: the asset's).
  :class:`Controller` is a convenience base that satisfies it.
* what the deployment stack (``warphop.estimation.loop.EstimatedController``, docs/deployment.md)
  can feed from estimated state instead of simulator truth: :class:`ObservationConsumer`
  (``compute_from_obs(obs) -> actions``), :class:`EstimateConsumer` (``compute_from_estimate(est)
  -> u_target``) or :class:`DeclaresStateInputs` (a ``state_inputs`` tuple of the ``State`` fields
  it reads).

:func:`check_controller` rejects an object that lacks a member of :class:`ControllerProtocol`,
naming it; :func:`parse_controller` applies it to what a registered factory returns.
"""

from __future__ import annotations

import inspect
import math
from typing import Any, Protocol, runtime_checkable

import numpy as np
import warp as wp

__all__ = [
    "ControllerProtocol",
    "ObservationConsumer",
    "EstimateConsumer",
    "DeclaresStateInputs",
    "Controller",
    "ConstantController",
    "ScriptedHopController",
    "parse_controller",
    "check_controller",
    "ControllerSpecError",
    "CONTROLLER_FACTORIES",
]


class ControllerSpecError(ValueError):
    """A ``--controller`` value that cannot be parsed; the message names the value."""


@runtime_checkable
class ControllerProtocol(Protocol):
    """What a rollout drives: ``set_target`` and ``reset`` once per rollout, ``compute`` once per control step."""

    name: str
    """Shown in trajectory metadata, tables and the viewer."""
    rotors_on: bool
    """False: the rollout switches the rotors off entirely (``Control.rotors_on``)."""

    def set_target(self, target) -> None:
        """The commanded (x*, y*, z*) per environment, (N, 3) [m]; called before :meth:`reset`."""

    def reset(self, sim, state, control) -> None:
        """Start a rollout from ``state`` on simulator ``sim``; may write the first ``control.u_target``."""

    def compute(self, sim, state, t: int, control) -> None:
        """Write ``control.u_target`` ((N,) vec4 in [0, 1]) for control step ``t`` from ``state``."""


@runtime_checkable
class ObservationConsumer(Protocol):
    """A policy on the 37-d observation (``warphop.observation``): the deployment stack calls it
    with the observation built from estimates instead of :meth:`ControllerProtocol.compute`."""

    def compute_from_obs(self, obs) -> Any:
        """Actions (N, 4) in [-1, 1] for observations (N, 37) float32 (a CPU torch tensor)."""


@runtime_checkable
class EstimateConsumer(Protocol):
    """A controller on the estimate dict (``warphop.estimation.loop.ESTIMATE_KEYS``)."""

    def compute_from_estimate(self, est: dict) -> Any:
        """Commands ``u_target`` (N, 4) in [0, 1] for the estimate ``est``."""


@runtime_checkable
class DeclaresStateInputs(Protocol):
    """A controller that reads only the listed ``State`` fields, so the deployment stack can hand
    it a shadow state filled from estimates."""

    state_inputs: tuple[str, ...]
    """The ``State`` fields :meth:`ControllerProtocol.compute` reads (e.g. ``("body_p", "body_v")``)."""


def _members(proto: type) -> list[str]:
    """The member names of a protocol class, in definition order."""
    names = list(getattr(proto, "__annotations__", {}))
    names += [k for k, v in vars(proto).items() if callable(v) and not k.startswith("_")]
    return names


def _describe(proto: type, member: str) -> str:
    """``compute(sim, state, t, control)`` for a method, the name for an attribute."""
    fn = vars(proto).get(member)
    if not callable(fn):
        return member
    params = [p for p in inspect.signature(fn).parameters if p != "self"]
    return f"{member}({', '.join(params)})"


def check_controller(obj, source: str = "controller"):
    """``obj`` if it satisfies :class:`ControllerProtocol`; otherwise :class:`ControllerSpecError`
    naming ``source`` (e.g. the spec that built it) and every missing member."""
    missing = [
        m
        for m in _members(ControllerProtocol)
        if not hasattr(obj, m) or (callable(vars(ControllerProtocol).get(m)) and not callable(getattr(obj, m)))
    ]
    if missing:
        raise ControllerSpecError(
            f"{source}: {type(obj).__name__} is not a controller: missing "
            f"{', '.join(_describe(ControllerProtocol, m) for m in missing)} "
            "(warphop.controllers.ControllerProtocol)"
        )
    return obj


class Controller:
    """Convenience base satisfying :class:`ControllerProtocol`: ``set_target`` stores ``target``,
    ``reset`` applies ``rotors_on``; subclasses implement ``compute`` (and extend ``reset``)."""

    name = "controller"
    rotors_on = True

    target = None
    """Commanded (x*, y*, z*) per environment, shape (N, 3) [m]; set by :meth:`set_target`."""

    control_dt: float | None = None
    """Control period [s] the controller is designed for; None means the asset's (0.01 s)."""

    def set_target(self, target) -> None:
        self.target = np.asarray(target, dtype=np.float32)

    def reset(self, sim, state, control) -> None:
        control.rotors_on = self.rotors_on

    def compute(self, sim, state, t: int, control) -> None:  # pragma: no cover - interface
        raise NotImplementedError


class ConstantController(Controller):
    """Fixed commands; ``rotors_on=False`` switches the rotors off entirely."""

    def __init__(self, u=(0.0, 0.0, 0.0, 0.0), rotors_on: bool = True, name: str | None = None):
        self.u = tuple(float(x) for x in u)
        self.rotors_on = rotors_on
        self.name = name or "constant:" + ",".join(f"{x:g}" for x in self.u)

    def reset(self, sim, state, control) -> None:
        super().reset(sim, state, control)
        control.u_target.fill_(wp.vec4(*self.u))

    def compute(self, sim, state, t, control) -> None:
        pass  # the command is already on the device


class ScriptedHopController(Controller):
    """Phase-scripted hopping, vectorised over environments with numpy.

    Per environment: in flight track the apex; at contact adapt the pulse length by
    ``gain * (target_apex - apex)`` (clipped to ``pulse_lim`` [s]); in stance wait for upward
    velocity, then fire ``u_pulse`` on all motors for the pulse length, then ``u_air`` in flight
    (0 until the first apex or 0.05 s). Reads the state once per step on the host: a scripted
    baseline, not a hot path.
    """

    AIR, STANCE, PULSE = 0, 1, 2

    def __init__(self, target_apex=1.3, u_pulse=0.9, pulse_s=0.17, u_air=0.15, gain=0.15, pulse_lim=(0.03, 0.5)):
        self.target_apex, self.u_pulse, self.pulse0, self.u_air = float(target_apex), u_pulse, pulse_s, u_air
        self.gain, self.lim = gain, pulse_lim
        self.name = f"scripted:{self.target_apex:g}"

    def reset(self, sim, state, control) -> None:
        super().reset(sim, state, control)
        n = sim.num_envs
        self.phase = np.full(n, self.AIR)
        self.t_fire = np.zeros(n)
        self.apex = np.zeros(n)
        self.pulse_s = np.full(n, float(self.pulse0))
        self.apexes: list[list[tuple[float, float]]] = [[] for _ in range(n)]
        control.u_target.zero_()

    def command(self, t: float, z: np.ndarray, vz: np.ndarray, contact: np.ndarray) -> np.ndarray:
        """Collective command per environment for time ``t`` [s] and the state before the step."""
        air = self.phase == self.AIR
        self.apex = np.where(air, np.maximum(self.apex, z), self.apex)
        land = air & contact
        for i in np.nonzero(land & (self.apex > 0))[0]:
            self.apexes[i].append((t, float(self.apex[i])))
            self.pulse_s[i] = float(np.clip(self.pulse_s[i] + self.gain * (self.target_apex - self.apex[i]), *self.lim))
        self.phase = np.where(land, self.STANCE, self.phase)
        self.apex = np.where(land, 0.0, self.apex)
        fire = (self.phase == self.STANCE) & (vz > 0)
        self.phase = np.where(fire, self.PULSE, self.phase)
        self.t_fire = np.where(fire, t, self.t_fire)
        pulsing = (self.phase == self.PULSE) & (t - self.t_fire < self.pulse_s)
        self.phase = np.where((self.phase == self.PULSE) & ~pulsing, self.AIR, self.phase)
        started = np.array([len(a) > 0 for a in self.apexes]) | (t > 0.05)
        u = np.where(pulsing, self.u_pulse, 0.0)
        return np.where(self.phase == self.AIR, np.where(started, self.u_air, 0.0), u)

    def compute(self, sim, state, t, control) -> None:
        z = state.body_p.numpy()[:, 2].astype(np.float64)
        vz = state.body_v.numpy()[:, 2].astype(np.float64)
        u = self.command(t * sim.dt, z, vz, state.contact.numpy() > 0.5)
        control.u_target.assign(np.repeat(u[:, None], 4, axis=1).astype(np.float32))


CONTROLLER_FACTORIES: dict[str, str] = {
    "pid": "warphop.pid.controller:controller_from_spec",
    "ppo": "warphop.rl.policy:ppo_controller_from_spec",
    "onnx": "warphop.rl.policy:onnx_controller_from_spec",
    "adapt": "warphop.adaptation:adaptive_from_spec",
}
"""``--controller`` prefix -> ``module:function`` building that controller from the text after the
colon; what it returns must satisfy :class:`ControllerProtocol` (:func:`check_controller`)."""


def parse_controller(spec: str) -> ControllerProtocol:
    """Build a controller from a ``--controller`` string (see module docstring)."""
    s = spec.strip()
    prefix, _, rest = s.partition(":")
    if prefix in CONTROLLER_FACTORIES:
        import importlib

        module, _, func = CONTROLLER_FACTORIES[prefix].partition(":")
        built = getattr(importlib.import_module(module), func)(rest)
        return check_controller(built, f"--controller {spec!r} ({CONTROLLER_FACTORIES[prefix]})")
    if s == "off":
        return ConstantController(rotors_on=False, name="off")
    if s == "zero":
        return ConstantController(name="zero")
    if s.startswith("constant:"):
        parts = s[len("constant:") :].split(",")
        if len(parts) not in (1, 4):
            raise ControllerSpecError(f"--controller {spec!r}: constant takes 1 or 4 comma-separated values, got {len(parts)}")
        try:
            vals = [float(x) for x in parts]
        except ValueError:
            raise ControllerSpecError(f"--controller {spec!r}: values must be numbers") from None
        for x in vals:
            if not math.isfinite(x) or not 0.0 <= x <= 1.0:
                raise ControllerSpecError(f"--controller {spec!r}: command {x} outside [0, 1] (u = PWM / 1000)")
        if len(vals) == 1:
            vals = vals * 4
        return ConstantController(vals)
    if s == "scripted" or s.startswith("scripted:"):
        apex = s.partition(":")[2] or "1.3"
        try:
            z = float(apex)
        except ValueError:
            raise ControllerSpecError(f"--controller {spec!r}: the apex must be a number of metres") from None
        if not math.isfinite(z) or not 0.3 < z < 3.0:
            raise ControllerSpecError(f"--controller {spec!r}: apex {z} m outside (0.3, 3.0)")
        return ScriptedHopController(z)
    raise ControllerSpecError(
        f"--controller {spec!r}: unknown controller; expected off, zero, constant:U, constant:U1,U2,U3,U4 "
        "scripted[:APEX], pid[:GAINS], ppo:PATH, onnx:PATH or adapt[:ki=K,gmin=G,gmax=G]:SPEC"
    )
