"""Thrust adaptation (warphop/adaptation.py, kernels/adaptation.py): the rewritten command gives the
gain times the commanded thrust through the asset's thrust map, a touchdown moves the gain by ki
times the apex shortfall, and under a constant derating the adapted policy keeps hopping where the
policy alone does not."""

from __future__ import annotations

import pathlib
import sys

import numpy as np
import pytest
import warp as wp

from warphop.adaptation import ADAPT_GAIN_RANGE, ADAPT_KI, ThrustAdaptation
from warphop.asset import load_asset
from warphop.controllers import ControllerSpecError, parse_controller
from warphop.kernels.adaptation import adapt_thrust


def _params(ki=ADAPT_KI, lo=0.9, hi=1.5):
    """The kernel's parameters as ThrustAdaptation builds them for the shipped asset."""
    from warphop.sim import Simulator

    ctrl = ThrustAdaptation(parse_controller("zero"), ki=ki, gain_range=(lo, hi))
    sim = Simulator(1)
    ctrl.reset(sim, sim.state(), sim.control())
    return ctrl._params, sim.asset


def _launch(P, z, leg_q, target_z, gain, apex, flying, u):
    n = len(z)
    arrs = dict(
        body_p=wp.array([[0.0, 0.0, float(x)] for x in z], dtype=wp.vec3),
        leg_q=wp.array(np.asarray(leg_q, np.float32), dtype=float),
        target=wp.array([[0.0, 0.0, float(target_z)]] * n, dtype=wp.vec3),
    )
    u_arr = wp.array(np.asarray(u, np.float32), dtype=wp.vec4)
    wp.launch(adapt_thrust, dim=n, inputs=[P, arrs["body_p"], arrs["leg_q"], arrs["target"], gain, apex, flying], outputs=[u_arr])
    return u_arr.numpy()


def _thrust(asset, u):
    c = np.array([r.thrust_coeffs for r in asset.rotors], np.float64)  # (4, 3)
    return c[:, 0] * u * u + c[:, 1] * u + c[:, 2]


def test_the_rewritten_command_gives_the_gain_times_the_thrust_capped_at_a_full_command():
    P, asset = _params()
    u = np.array([[0.0, 0.3, 0.7, 0.95]] * 4, np.float64)
    g = np.array([1.0, 1.2, 0.9, 1.5])
    gain = wp.array(g.astype(np.float32), dtype=float)
    out = _launch(P, [0.2] * 4, [0.01] * 4, 1.2, gain, wp.zeros(4, dtype=float), wp.zeros(4, dtype=int), u)
    for i in range(4):
        want = np.minimum(g[i] * _thrust(asset, u[i]), _thrust(asset, np.ones(4)))
        below = g[i] * _thrust(asset, u[i]) < _thrust(asset, np.zeros(4))  # under the map's offset: u = 0
        got = _thrust(asset, out[i].astype(np.float64))
        np.testing.assert_allclose(got[~below], want[~below], rtol=2e-5)
        assert np.all(out[i][below] == 0.0)
    np.testing.assert_allclose(out[0], u[0], atol=2e-6)  # gain 1 leaves the command as it is
    assert out[3][3] == pytest.approx(1.0)  # 1.5 x F(0.95) is above F(1): a full command


def test_a_touchdown_moves_the_gain_by_ki_times_the_apex_shortfall_once():
    ki = 0.1
    P, _ = _params(ki=ki)
    gain, apex, flying = wp.ones(1, dtype=float), wp.zeros(1, dtype=float), wp.zeros(1, dtype=int)
    u = [[0.2, 0.2, 0.2, 0.2]]
    # a flight through 0.5, 1.05, 0.98 m (the spring unloaded), then two steps in contact
    for z, q in ((0.5, 0.0), (1.05, 0.0), (0.98, 0.0), (0.3, 0.01), (0.29, 0.02)):
        _launch(P, [z], [q], 1.2, gain, apex, flying, u)
    assert apex.numpy()[0] == pytest.approx(1.05)
    assert gain.numpy()[0] == pytest.approx(1.0 + ki * (1.2 - 1.05), rel=1e-6)
    # an apex above the command lowers it, no lower than the range allows
    P2, _ = _params(ki=10.0, lo=0.9)
    for z, q in ((2.0, 0.0), (0.3, 0.01)):
        _launch(P2, [z], [q], 1.2, gain, apex, flying, u)
    assert gain.numpy()[0] == pytest.approx(0.9)


def test_under_constant_derating_the_adapted_policy_keeps_hopping_where_the_policy_alone_falls(tmp_path):
    """Thrust and torques divided by 1.08 (the battery's sag at about half its charge), start
    1.0 m, command 1.2 m, 4 hoppers for 40 s: the memoryless policy whose endurance docs/ppo.md
    analyses (``ppo_collective.pt``: the collective recipe from the paper's PID clone) loses its
    hop on every one, the same policy inside the thrust adaptation keeps every one hopping
    (experiments/derating_robustness.py). The shipped policy holds this derating on its own."""
    import json

    import torch

    from conftest import ROOT

    sys.path.insert(0, str(pathlib.Path(ROOT) / "experiments"))
    threads = torch.get_num_threads()
    try:
        import derating_robustness as D

        policy = f"ppo:{pathlib.Path(ROOT) / 'assets' / 'policy' / 'ppo_collective.pt'}"
        argv = ["--out-dir", str(tmp_path), "--no-progress", "--only-extra", "--extra", policy, f"adapt:{policy}"]
        assert D.main(argv + ["--etas", "1.08", "--envs", "4", "--duration", "40"]) == 0
    finally:
        sys.path.remove(str(pathlib.Path(ROOT) / "experiments"))
        torch.set_num_threads(threads)
    rows = json.loads((tmp_path / "derating_robustness.json").read_text())["rows"]
    assert rows[policy][0]["hopping_fraction"] == 0.0
    assert rows[f"adapt:{policy}"][0]["hopping_fraction"] == 1.0


@pytest.mark.parametrize(
    "spec, words",
    [
        ("adapt:", "name the controller"),
        ("adapt:adapt:ppo", "one thrust adaptation"),
        ("adapt:bogus", "unknown controller"),
        ("adapt:ki=0.1:", "name the controller"),
        ("adapt:kp=0.1:zero", "'kp=0.1' is not one of ki=VALUE"),
        ("adapt:ki=fast:zero", "ki='fast' is not a number"),
        ("adapt:ki=nan:zero", "not finite"),
        ("adapt:ki=0.1,ki=0.2:zero", "'ki' given twice"),
        ("adapt:ki=-0.1:zero", "ki must be finite and >= 0"),
        ("adapt:gmin=1.1:zero", "gain_range must hold 1"),
    ],
)
def test_a_bad_adapt_spec_is_refused_naming_it(spec, words):
    with pytest.raises(ControllerSpecError, match=words):
        parse_controller(spec)


def test_the_spec_options_set_the_loop_gain_and_range_and_the_rest_keep_their_defaults():
    a = parse_controller("adapt:ki=0.1,gmax=1.6:zero")
    assert (a.ki, a.gain_range, a.inner.name) == (0.1, (ADAPT_GAIN_RANGE[0], 1.6), "zero")
    b = parse_controller("adapt:zero")
    assert (b.ki, b.gain_range) == (ADAPT_KI, ADAPT_GAIN_RANGE)


def test_bad_adaptation_options_are_refused_naming_the_field():
    inner = parse_controller("zero")
    with pytest.raises(ValueError, match="ki"):
        ThrustAdaptation(inner, ki=float("nan"))
    with pytest.raises(ValueError, match="gain_range"):
        ThrustAdaptation(inner, gain_range=(1.1, 1.5))


def test_the_asset_thrust_map_is_what_the_adaptation_inverts():
    P, asset = _params()
    c = np.array([r.thrust_coeffs for r in load_asset().rotors], np.float32)
    assert tuple(P.c2) == pytest.approx(tuple(c[:, 0])) and tuple(P.c0) == pytest.approx(tuple(c[:, 2]))


def test_the_adapted_policy_hops_on_estimated_state_and_its_gain_reads_the_estimated_apex():
    """In the deployment stack (ESKF estimates, radio, safety) the adaptation runs with the policy
    on the shadow State filled from the estimates: both hop for 8 s toward 1.3 m with no safety
    trip. On estimates ``ppo_collective.pt`` alone hops low (docs/ppo.md: about 0.08 m under the
    command), so the gain rises above 1, and the adapted hop ends nearer the command than the
    policy alone."""
    import warphop
    from warphop import metrics
    from warphop.estimation import EstimatedController
    from warphop.rollout import run_rollout

    policy = f"ppo:{pathlib.Path(__file__).resolve().parents[1] / 'assets' / 'policy' / 'ppo_collective.pt'}"
    late = {}
    for spec in (f"adapt:{policy}", policy):
        sim = warphop.Simulator(num_envs=1)
        ctrl = EstimatedController(spec, seed=0)
        a = run_rollout(sim, ctrl, 8.0, init_pos=(0.0, 0.0, 1.0), target=(0.0, 0.0, 1.3), plant=False)
        assert not ctrl.stack.safety.tripped.any() and a["p"][:, 0, 2].min() > 0.05
        ap = [h for t, h in metrics.apexes(a["t"], a["p"][:, 0, 2], a["contact"][:, 0]) if t > 2.0]
        assert len(ap) >= 4 and all(abs(h - 1.3) < 0.25 for h in ap), (spec, ap)
        late[spec] = float(np.mean(ap[-3:]))
        if spec.startswith("adapt:"):
            assert ctrl.protocol == "state" and isinstance(ctrl.inner, ThrustAdaptation)
            assert ctrl.inner.gain.numpy()[0] > 1.0
    assert abs(late[f"adapt:{policy}"] - 1.3) < abs(late[policy] - 1.3), late
