"""Controllers for ``warphop simulate`` and the experiments.

A controller writes ``control.u_target`` (normalized commands in [0, 1]) on the device each
control step. ``parse_controller`` turns the command line's ``--controller`` spec into one:

* ``off``: rotors switched off entirely (no thrust-map offset; the passive analytic checks)
* ``zero``: rotors on at u = 0 (the thrust map's 0.0113 N offset per motor remains)
* ``constant:U`` or ``constant:U1,U2,U3,U4``: fixed commands

PID, PPO and ONNX controllers register here as they arrive (issues 4 and 5).
"""

from __future__ import annotations

import math

import warp as wp

__all__ = ["Controller", "ConstantController", "parse_controller", "ControllerSpecError"]


class ControllerSpecError(ValueError):
    """A ``--controller`` value that cannot be parsed; the message names the value."""


class Controller:
    """Base class: ``reset`` once per rollout, ``compute`` once per control step."""

    name = "controller"
    rotors_on = True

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


def parse_controller(spec: str) -> Controller:
    """Build a controller from a ``--controller`` string (see module docstring)."""
    s = spec.strip()
    if s == "off":
        return ConstantController(rotors_on=False, name="off")
    if s == "zero":
        return ConstantController(name="zero")
    if s.startswith("constant:"):
        parts = s[len("constant:"):].split(",")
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
    raise ControllerSpecError(
        f"--controller {spec!r}: unknown controller; expected off, zero, constant:U or constant:U1,U2,U3,U4")
