"""Simulator API behaviours: double buffering, zero-copy torch views, input validation, bench JSON."""

import json
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT, make_sim


def test_step_needs_distinct_buffers():
    sim = make_sim()
    s = sim.state()
    with pytest.raises(ValueError, match="distinct"):
        sim.step(s, s, sim.control())


def test_step_leaves_state_in_untouched():
    sim = make_sim(num_envs=4)
    s0, s1 = sim.state(), sim.state()
    sim.reset(s0, pos=(0, 0, 1.0), vel=(0.1, 0, -1))
    before = {k: v.copy() for k, v in s0.numpy().items()}
    sim.step(s0, s1, sim.control())
    after = s0.numpy()
    for k in before:
        np.testing.assert_array_equal(before[k], after[k])
    assert not np.allclose(s1.numpy()["body_p"], before["body_p"])


def test_torch_views_are_zero_copy():
    torch = pytest.importorskip("torch")
    sim = make_sim(num_envs=3)
    s = sim.state()
    sim.reset(s, pos=(0, 0, 1.0))
    views = s.torch()
    assert isinstance(views["body_p"], torch.Tensor) and tuple(views["body_p"].shape) == (3, 3)
    views["body_p"][1, 2] = 7.5  # write through torch, read through warp
    assert s.body_p.numpy()[1, 2] == 7.5


def test_reset_rejects_non_finite_and_zero_quaternion():
    sim = make_sim()
    s = sim.state()
    with pytest.raises(ValueError, match="pos"):
        sim.reset(s, pos=(0, 0, float("nan")))
    with pytest.raises(ValueError, match="quat"):
        sim.reset(s, quat_wxyz=(0, 0, 0, 0))


def test_effectiveness_scales_thrust():
    """F_z / eta_F (paper Sec. II-C): with eta_F = 1.05 the same command climbs less."""
    from conftest import rollout

    u = [0.75] * 4
    base = rollout(make_sim(), 40, u=u, pos=(0, 0, 1.0), u0=0.75)["body_p"][-1, 0, 2]
    sim = make_sim()
    sim.model.eff_force.fill_(1.05)
    weak = rollout(sim, 40, u=u, pos=(0, 0, 1.0), u0=0.75)["body_p"][-1, 0, 2]
    assert base > 1.0 and weak < base


def test_bench_json_has_the_issue_keys():
    r = subprocess.run(
        [sys.executable, "-m", "warphop.cli", "bench", "--json", "--num-envs", "8", "16", "--steps", "3", "--no-newton"],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert set(res["fused_steps_per_s"]) == {"8", "16"}
    assert all(v > 0 for v in res["fused_steps_per_s"].values())
    assert res["backward_over_forward"] > 0
    assert set(res["fused_ns_per_substep"]) == {"airborne", "contact"}


@pytest.mark.newton
def test_both_backends_implement_the_backend_protocol_on_one_state_table():
    from warphop.newton_backend import NewtonSimulator
    from warphop.sim import STATE_FIELDS, Backend, Simulator

    for sim in (Simulator(2), NewtonSimulator(num_envs=2)):
        assert isinstance(sim, Backend), type(sim).__name__
        s = sim.state()
        assert tuple(s.FIELDS) == tuple(STATE_FIELDS)
        for f, dtype in STATE_FIELDS.items():
            assert getattr(s, f).dtype == dtype and getattr(s, f).shape[0] == 2, (type(sim).__name__, f)
        sim.reset(s, pos=(0.0, 0.0, 1.0))
        assert s.numpy()["body_q"][0].tolist() == [1.0, 0.0, 0.0, 0.0]
