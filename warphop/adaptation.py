"""Thrust adaptation around any controller: ``--controller adapt:SPEC`` (e.g. ``adapt:ppo``).

The paper's policy sees o_t (§II-D), which carries no memory across hops, so it cannot notice that
the battery's sag has made every command weaker (docs/ppo.md, "Endurance"). The hand-tuned PID has
that memory in its hop-to-hop apex integral (docs/pid.md). :class:`ThrustAdaptation` gives any
controller the same kind of memory outside it: one thrust gain g per hopper, raised by ``ki`` per
metre of apex shortfall at each touchdown, applied by rewriting the controller's commands so the
rotors give g times the thrust it asked for (kernels/adaptation.py). The policy, its 37 inputs and
its ONNX file are unchanged; the loop is host-side deployment logic, like the ESKF.

It reads the COM height and spring compression of the State it is given for the apex: simulator
truth in truth rollouts (simulate, play, evaluate, the viewer, the experiments), the estimates in
the deployment stack (``--estimated``), which runs it and the controller inside it on its shadow
State (the ``state_inputs`` protocol, docs/deployment.md).
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from warphop.controllers import Controller, ControllerSpecError
from warphop.kernels.adaptation import ThrustAdaptationParams, adapt_thrust

__all__ = ["ThrustAdaptation", "adaptive_from_spec", "ADAPT_KI", "ADAPT_GAIN_RANGE", "ADAPT_OPTIONS"]

ADAPT_KI = 0.03
"""Default gain change per metre of apex shortfall [1/m]. The policy's apex moves about 6 m per
unit of thrust gain (at eta 1.08 it sinks by about 0.25 m), so this is a loop gain of about 0.2 per
hop: the battery's sag (minutes) is followed, while 2-3 cm of apex noise moves the gain by 0.1 %.
Larger gains oscillate on the evaluation drops (the apex map is nearly integrating, docs/pid.md);
the cost is a slow answer to a step: a vehicle derated by 1.12 from the start falls before the
gain has risen (docs/ppo.md, "Thrust adaptation")."""

ADAPT_GAIN_RANGE = (0.9, 1.5)
"""Default (lowest, highest) gain: the battery's sag needs up to about 1.25 (fig7_endurance)."""


OBSERVED_FIELDS = ("body_p", "body_v", "body_q", "body_w", "leg_q", "leg_qd", "contact")
"""The ``State`` fields a policy's observation o_t is built from (paper §II-D)."""


class ThrustAdaptation(Controller):
    """``inner`` (any controller) with a hop-to-hop thrust gain learned from the apex error.

    ``ki`` gain change per metre of (command - apex) at each touchdown [1/m]; ``gain_range``
    (lowest, highest) gain. After :meth:`compute`, ``gain`` (num_envs,) holds each hopper's gain."""

    def __init__(self, inner, ki: float = ADAPT_KI, gain_range: tuple[float, float] = ADAPT_GAIN_RANGE):
        lo, hi = (float(x) for x in gain_range)
        if not (math.isfinite(ki) and ki >= 0.0):
            raise ValueError(f"ThrustAdaptation: ki must be finite and >= 0, got {ki}")
        if not (0.0 < lo <= 1.0 <= hi and math.isfinite(hi)):
            raise ValueError(f"ThrustAdaptation: gain_range must hold 1 with 0 < lowest, got {gain_range}")
        self.inner, self.ki, self.gain_range = inner, float(ki), (lo, hi)
        self.name = f"adapt({inner.name})"
        self.rotors_on = inner.rotors_on
        self.control_dt = getattr(inner, "control_dt", None)
        self.gain = None

    # the evaluation seed and observation noise belong to the controller inside
    # (warphop.rl.evaluate.make_controller sets them on what parse_controller returns)
    @property
    def seed(self):
        return getattr(self.inner, "seed", None)

    @seed.setter
    def seed(self, value):
        if hasattr(self.inner, "seed"):
            self.inner.seed = value

    @property
    def obs_noise_std(self):
        return getattr(self.inner, "obs_noise_std", 0.0)

    @obs_noise_std.setter
    def obs_noise_std(self, value):
        if hasattr(self.inner, "obs_noise_std"):
            self.inner.obs_noise_std = value

    @property
    def state_inputs(self) -> tuple[str, ...] | None:
        """The ``State`` fields this loop and its controller read, so that the deployment stack
        (``--estimated``) can run both on its shadow State filled from the estimates
        (docs/deployment.md); None where the inner controller does not say what it reads."""
        from warphop.estimation.loop import STATE_INPUTS

        if hasattr(self.inner, "compute_from_obs"):  # a policy: it observes through warphop.observation.observe
            fields = OBSERVED_FIELDS
        else:
            fields = getattr(self.inner, "state_inputs", None)
            qual = f"{type(self.inner).__module__}.{type(self.inner).__qualname__}"
            if fields is None and qual in STATE_INPUTS:
                fields = STATE_INPUTS[qual][0]
        return None if fields is None else tuple(dict.fromkeys((*fields, "body_p", "leg_q")))

    def set_target(self, target) -> None:
        super().set_target(target)
        self.inner.set_target(target)

    def reset(self, sim, state, control) -> None:
        self.inner.reset(sim, state, control)
        n, d = sim.num_envs, sim.device
        coeffs = np.array([r.thrust_coeffs for r in sim.asset.rotors], np.float32)  # (4, 3): c2, c1, c0
        P = ThrustAdaptationParams()
        P.c2, P.c1, P.c0 = (wp.vec4(*coeffs[:, k].tolist()) for k in range(3))
        P.ki, (P.gain_min, P.gain_max) = self.ki, self.gain_range
        P.contact_threshold = float(sim.asset.contact_threshold)
        self._params = P
        tgt = self.target if self.target is not None else np.tile([0.0, 0.0, 1.3], (n, 1))
        self._target = wp.array(np.asarray(tgt, np.float32).reshape(n, 3), dtype=wp.vec3, device=d)
        self.gain = wp.ones(n, dtype=float, device=d)
        self._apex = wp.zeros(n, dtype=float, device=d)
        self._flying = wp.zeros(n, dtype=int, device=d)

    def compute(self, sim, state, t, control) -> None:
        self.inner.compute(sim, state, t, control)
        wp.launch(
            adapt_thrust,
            dim=sim.num_envs,
            inputs=[self._params, state.body_p, state.leg_q, self._target, self.gain, self._apex, self._flying],
            outputs=[control.u_target],
            device=sim.device,
        )


ADAPT_OPTIONS = ("ki", "gmin", "gmax")
"""Options of ``adapt:OPTIONS:SPEC`` (comma-separated ``name=value``): ``ki`` [1/m] and the gain
range ``gmin``, ``gmax``; the others keep their defaults (:data:`ADAPT_KI`, :data:`ADAPT_GAIN_RANGE`)."""


def _parse_options(spec: str, text: str) -> dict:
    opts = {}
    for item in text.split(","):
        name, eq, value = (x.strip() for x in item.partition("="))
        if not eq or name not in ADAPT_OPTIONS:
            raise ControllerSpecError(
                f"--controller 'adapt:{spec}': option {item.strip()!r} is not one of "
                f"{', '.join(o + '=VALUE' for o in ADAPT_OPTIONS)}"
            )
        if name in opts:
            raise ControllerSpecError(f"--controller 'adapt:{spec}': option {name!r} given twice")
        try:
            opts[name] = float(value)
        except ValueError:
            raise ControllerSpecError(f"--controller 'adapt:{spec}': option {name}={value!r} is not a number") from None
        if not math.isfinite(opts[name]):
            raise ControllerSpecError(f"--controller 'adapt:{spec}': option {name}={value!r} is not finite")
    return opts


def adaptive_from_spec(spec: str) -> ThrustAdaptation:
    """``adapt:SPEC``: the controller of ``SPEC`` (pid, ppo, ppo:PATH, onnx, ...) with thrust
    adaptation at the default gains; ``adapt:ki=0.1,gmax=1.6:SPEC`` sets some of them
    (:data:`ADAPT_OPTIONS`)."""
    from warphop.controllers import parse_controller

    inner = spec.strip()
    head, _, rest = inner.partition(":")
    opts = {}
    if "=" in head:  # an option list comes first; controller specs never have '=' before their first ':'
        opts = _parse_options(spec, head)
        inner = rest.strip()
    if not inner:
        raise ControllerSpecError(
            f"--controller 'adapt:{spec}': name the controller to adapt, e.g. adapt:ppo or adapt:ki=0.05:pid"
        )
    if inner.partition(":")[0] == "adapt":
        raise ControllerSpecError(f"--controller 'adapt:{spec}': one thrust adaptation per controller")
    lo, hi = opts.get("gmin", ADAPT_GAIN_RANGE[0]), opts.get("gmax", ADAPT_GAIN_RANGE[1])
    built = parse_controller(inner)
    try:
        return ThrustAdaptation(built, ki=opts.get("ki", ADAPT_KI), gain_range=(lo, hi))
    except ValueError as e:  # the options' ranges: ki >= 0, gmin <= 1 <= gmax
        raise ControllerSpecError(f"--controller 'adapt:{spec}': {e}") from None
