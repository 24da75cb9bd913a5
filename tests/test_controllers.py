"""The controller seams (warphop/controllers.py): every shipped controller satisfies
ControllerProtocol, the deployment stack's protocols pick the right feed, and an object that is no
controller is refused where controllers are built, naming what it lacks."""

from __future__ import annotations

import sys
import types

import numpy as np
import pytest

from warphop.controllers import (
    CONTROLLER_FACTORIES,
    ControllerProtocol,
    ControllerSpecError,
    DeclaresStateInputs,
    EstimateConsumer,
    ObservationConsumer,
    check_controller,
    parse_controller,
)

SPECS = [
    "off",
    "zero",
    "constant:0.3",
    "constant:0.1,0.2,0.3,0.4",
    "scripted",
    "scripted:1.1",
    "pid",
    "pid:assets/pid_tuned.json",
    "ppo",
    "onnx",
    "adapt:ppo",
    "adapt:pid",
]


@pytest.mark.parametrize("spec", SPECS)
def test_every_shipped_controller_satisfies_the_protocol(spec):
    c = parse_controller(spec)
    assert isinstance(c, ControllerProtocol), spec
    assert check_controller(c) is c


def test_wrappers_and_open_loop_controllers_satisfy_the_protocol():
    from warphop.estimation import EstimatedController
    from warphop.tuning.min_energy import PulseController, SequenceController

    assert isinstance(EstimatedController("pid"), ControllerProtocol)
    assert isinstance(EstimatedController("scripted", mode="monitor"), ControllerProtocol)
    assert isinstance(PulseController(0.35, 0.8, 0.1), ControllerProtocol)
    assert isinstance(SequenceController(np.zeros((4, 4), np.float32)), ControllerProtocol)


def test_the_deployment_protocols_tell_the_controllers_apart():
    ppo, onnx, pid = parse_controller("ppo"), parse_controller("onnx"), parse_controller("pid")
    assert isinstance(ppo, ObservationConsumer) and isinstance(onnx, ObservationConsumer)
    assert not isinstance(pid, ObservationConsumer) and not isinstance(pid, EstimateConsumer)
    assert not isinstance(parse_controller("scripted"), DeclaresStateInputs)  # listed in STATE_INPUTS instead

    class Reads(parse_controller("zero").__class__):
        state_inputs = ("body_p", "body_v")

    assert isinstance(Reads(), DeclaresStateInputs)


class _NoCompute:
    """Has everything of a controller but compute."""

    name = "half"
    rotors_on = True

    def set_target(self, target):
        pass

    def reset(self, sim, state, control):
        pass


def test_check_controller_names_the_missing_members():
    with pytest.raises(ControllerSpecError, match=r"is not a controller: missing compute\(sim, state, t, control\)"):
        check_controller(_NoCompute(), "mine")
    with pytest.raises(
        ControllerSpecError,
        match=r"mine: object is not a controller: missing name, rotors_on, "
        r"set_target\(target\), reset\(sim, state, control\), compute",
    ):
        check_controller(object(), "mine")
    not_callable = _NoCompute()
    not_callable.compute = 3
    with pytest.raises(ControllerSpecError, match=r"missing compute"):
        check_controller(not_callable)
    assert not isinstance(_NoCompute(), ControllerProtocol)


def test_a_registered_factory_returning_no_controller_is_refused_naming_the_spec(monkeypatch):
    mod = types.ModuleType("_warphop_test_factories")
    mod.half = lambda rest: _NoCompute()
    monkeypatch.setitem(sys.modules, mod.__name__, mod)
    monkeypatch.setitem(CONTROLLER_FACTORIES, "half", f"{mod.__name__}:half")
    with pytest.raises(
        ControllerSpecError,
        match=r"--controller 'half:x' \(_warphop_test_factories:half\): " r"_NoCompute is not a controller: missing compute",
    ):
        parse_controller("half:x")


def test_estimated_controller_refuses_an_inner_object_that_is_no_controller():
    from warphop.estimation import EstimatedController

    with pytest.raises(
        ControllerSpecError, match=r"EstimatedController\(inner\): _NoCompute is not a controller: " r"missing compute"
    ):
        EstimatedController(_NoCompute())
