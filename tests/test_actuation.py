"""The asset is the one source of the actuation distribution (paper §II-C): editing its
``warphop:motorDelay*``, ``warphop:motorTimeConstant(Range)`` and effectiveness ranges changes the
env's draws and nominal values, play and evaluate, the reward tuner's / APG's closed-loop resets,
the Power Proxy's k inputs and the viewer alike; bad ranges are refused naming file, prim, attribute."""

from __future__ import annotations

import dataclasses
import pathlib

import numpy as np
import pytest
import torch

import warphop
from warphop import AssetError, load_asset

SHIPPED = pathlib.Path(warphop.default_asset_path())

# the modified asset: every actuation number moved away from the shipped one
EDITS = {
    "float warphop:motorTimeConstant = 0.125": "float warphop:motorTimeConstant = 0.05",
    "float2 warphop:motorTimeConstantRange = (0.10, 0.14)": "float2 warphop:motorTimeConstantRange = (0.04, 0.06)",
    "int warphop:motorDelaySteps = 3": "int warphop:motorDelaySteps = 1",
    "int2 warphop:motorDelayRange = (2, 4)": "int2 warphop:motorDelayRange = (1, 2)",
    "float2 warphop:thrustEffectivenessRange = (0.95, 1.05)": "float2 warphop:thrustEffectivenessRange = (0.8, 0.85)",
    "float2 warphop:torqueEffectivenessRange = (0.9, 1.1)": "float2 warphop:torqueEffectivenessRange = (1.2, 1.3)",
}


def _write_asset(tmp_path, edits, name="edited.usda") -> str:
    text = SHIPPED.read_text()
    for old, new in edits.items():
        assert old in text, f"the shipped asset no longer has {old!r}"
        text = text.replace(old, new)
    out = tmp_path / name
    out.write_text(text)
    return str(out)


@pytest.fixture(scope="module")
def modified(tmp_path_factory):
    return _write_asset(tmp_path_factory.mktemp("asset"), EDITS)


def test_shipped_asset_carries_the_actuation_distribution():
    d = load_asset().actuation
    assert d.delay_range == (2, 4) and d.nominal_delay == 3
    assert d.motor_tau_range == (0.10, 0.14) and d.nominal_motor_tau == 0.125  # the decimals of the file
    assert d.eff_force_range == (0.95, 1.05) and d.eff_torque_range == (0.9, 1.1)
    assert str(SHIPPED) in d.source and "/Hopper" in d.source


def test_modified_asset_is_read_into_the_distribution(modified):
    d = load_asset(modified).actuation
    assert (d.delay_range, d.nominal_delay, d.motor_tau_range, d.nominal_motor_tau) == ((1, 2), 1, (0.04, 0.06), 0.05)
    assert d.eff_force_range == (0.8, 0.85) and d.eff_torque_range == (1.2, 1.3)
    assert modified in d.source


def test_env_draws_and_nominal_values_follow_the_asset(modified):
    from warphop.env import EnvConfig, HopperEnv

    env = HopperEnv(EnvConfig(num_envs=256, seed=0, asset=modified))
    a = env.sim.actuation
    d, tau, ef, et = a.motor_delay.numpy(), a.motor_tau.numpy(), a.eff_force.numpy(), a.eff_torque.numpy()
    assert set(np.unique(d)) == {1, 2}
    assert 0.04 <= tau.min() and tau.max() <= 0.06 and tau.std() > 0.003
    assert 0.8 <= ef.min() and ef.max() <= 0.85 and 1.2 <= et.min() and et.max() <= 1.3
    # the checkpoint's env_cfg records the resolved numbers
    assert (env.cfg.delay_range, env.cfg.nominal_delay, env.cfg.motor_tau_range, env.cfg.nominal_motor_tau) == (
        (1, 2),
        1,
        (0.04, 0.06),
        0.05,
    )
    nominal = HopperEnv(EnvConfig(num_envs=4, seed=0, asset=modified, randomize=False))
    a = nominal.sim.actuation
    assert (a.motor_delay.numpy() == 1).all() and np.allclose(a.motor_tau.numpy(), 0.05)
    assert (a.eff_force.numpy() == 1).all() and (a.eff_torque.numpy() == 1).all()


def test_env_config_fields_override_the_asset_explicitly(modified):
    from warphop.env import EnvConfig, HopperEnv

    env = HopperEnv(EnvConfig(num_envs=64, seed=0, asset=modified, motor_tau_range=(0.2, 0.3), nominal_delay=2))
    tau = env.sim.actuation.motor_tau.numpy()
    assert 0.2 <= tau.min() and tau.max() <= 0.3
    assert env.cfg.nominal_delay == 2 and env.cfg.delay_range == (1, 2)  # the rest still from the asset
    assert "overridden: motor_tau_range, nominal_delay" in env.actuation_dist.source
    with pytest.raises(ValueError, match="motor_tau_range"):
        HopperEnv(EnvConfig(num_envs=1, motor_tau_range=(0.0, 0.1)))


class _Stop(Exception):
    pass


def _capture_rollout(monkeypatch):
    """Replace evaluate's rollout by a probe that records the simulator's actuation arrays."""
    import warphop.rl.evaluate as E

    seen = {}

    def probe(sim, *a, **k):
        act = sim.actuation
        seen.update(
            dt=sim.dt,
            delay=act.motor_delay.numpy().copy(),
            tau=act.motor_tau.numpy().copy(),
            eff_force=act.eff_force.numpy().copy(),
            eff_torque=act.eff_torque.numpy().copy(),
        )
        raise _Stop

    monkeypatch.setattr(E, "run_rollout", probe)
    return E, seen


def test_play_and_evaluate_actuation_follow_the_asset(modified, monkeypatch):
    E, seen = _capture_rollout(monkeypatch)
    with pytest.raises(_Stop):
        E.play("zero", asset=modified)
    assert (seen["delay"] == 1).all() and np.allclose(seen["tau"], 0.05) and (seen["eff_force"] == 1).all()
    with pytest.raises(_Stop):
        E.evaluate("zero", per_height=32, asset=modified, randomize=True)
    assert set(np.unique(seen["delay"])) == {1, 2}
    assert 0.04 <= seen["tau"].min() and seen["tau"].max() <= 0.06
    assert 0.8 <= seen["eff_force"].min() and seen["eff_force"].max() <= 0.85
    assert 1.2 <= seen["eff_torque"].min() and seen["eff_torque"].max() <= 1.3
    with pytest.raises(_Stop):
        E.evaluate("zero", per_height=2, asset=modified, randomize=False)
    assert (seen["delay"] == 1).all() and np.allclose(seen["tau"], 0.05)
    # a controller at its own rate (the PID's 5 ms) gets the asset's delay in its own steps
    with pytest.raises(_Stop):
        E.play("pid", asset=modified)
    assert seen["dt"] == pytest.approx(0.005) and (seen["delay"] == 2).all()


def test_closed_loop_resets_follow_the_asset(modified):
    from warphop.tuning.closed_loop import ClosedLoop
    from warphop.tuning.reward import RewardTuneConfig

    loop = ClosedLoop(RewardTuneConfig(num_envs=64, randomize=True), torch.nn.Linear(37, 4), asset=modified)
    carry = loop.reset(0)
    a = loop.sim.actuation
    assert set(np.unique(a.motor_delay.numpy())) == {1, 2}
    assert torch.equal(loop.delay, torch.as_tensor(a.motor_delay.numpy(), dtype=torch.long))
    assert 0.04 <= a.motor_tau.numpy().min() and a.motor_tau.numpy().max() <= 0.06
    assert 0.8 <= a.eff_force.numpy().min() and a.eff_torque.numpy().max() <= 1.3
    ids = torch.arange(0, 64, 2)
    loop.reset_envs(carry, ids, np.random.default_rng(5))
    assert set(np.unique(a.motor_delay.numpy()[::2])) == {1, 2}
    nominal = ClosedLoop(RewardTuneConfig(num_envs=4, randomize=False), torch.nn.Linear(37, 4), asset=modified)
    c = nominal.reset(0)
    a = nominal.sim.actuation
    assert (a.motor_delay.numpy() == 1).all() and np.allclose(a.motor_tau.numpy(), 0.05)
    assert (a.eff_force.numpy() == 1).all() and (nominal.delay == 1).all()
    a.motor_tau.fill_(0.9)
    nominal.reset_envs(c, torch.tensor([1, 3]), np.random.default_rng(0))
    assert np.allclose(a.motor_tau.numpy(), [0.9, 0.05, 0.9, 0.05])


def test_power_proxy_k_inputs_follow_the_asset(modified):
    from warphop.power.proxy import compute_k, proxy_sequences

    ship = proxy_sequences(n=8, steps=10)
    mod = proxy_sequences(n=8, steps=10, asset=modified)
    # the ESC sees the held target after the nominal delay: 3 steps shipped, 1 step modified
    assert (ship[:4] == 0).all() and (mod[:2] == 0).all() and (ship[4] > 0).all()
    assert (ship[4:] == ship[4]).all() and (mod[2:] == ship[4]).all()  # the same held targets
    r = compute_k(n=16, steps=20, asset=modified)
    assert r["delay_steps"] == 1 and r["asset"] == "edited.usda"


def test_viewer_defaults_and_hints_follow_the_asset(modified):
    from warphop.viewer.live import RunSettings, actuation_distribution, draw_randomisation, randomisation_hints

    asset = load_asset(modified)
    nominal = draw_randomisation(RunSettings(), asset, np.random.default_rng(0))
    assert nominal.motor_delay == 1 and nominal.motor_tau == pytest.approx(0.05) and nominal.eff_force == 1.0
    s = RunSettings(randomize_delay=True, randomize_tau=True, randomize_effectiveness=True)
    draws = [draw_randomisation(s, asset, np.random.default_rng(k)) for k in range(40)]
    assert {r.motor_delay for r in draws} == {1, 2}
    assert all(0.04 <= r.motor_tau <= 0.06 and 0.8 <= r.eff_force <= 0.85 for r in draws)
    assert all(1.2 <= x <= 1.3 for r in draws for x in r.eff_torque)
    h = randomisation_hints(actuation_distribution(RunSettings(), asset))
    assert "U{1..2}" in h["delay"] and "U(0.04, 0.06)" in h["tau"] and "U(0.8, 0.85)" in h["effectiveness"]


def test_checkpoint_sidecar_resolves_the_asset_and_keeps_explicit_values(tmp_path):
    from warphop.env import EnvConfig
    from warphop.rl.checkpoint import load_checkpoint
    from warphop.rl.export import sidecar

    ck = pathlib.Path(warphop.default_asset_path()).parents[1] / "policy" / "ppo_hopper.pt"
    if not ck.is_file():
        pytest.skip("shipped policy checkpoint not present")
    meta = load_checkpoint(ck)["warphop"]
    assert meta["env_cfg"]["nominal_delay"] == 3  # shipped checkpoints carry explicit numbers
    t = sidecar(meta, ck)["timing"]
    assert (t["assumed_delay_steps"], t["assumed_motor_tau_s"]) == (3, 0.125)
    edited = _write_asset(tmp_path, EDITS)
    meta_none = {**meta, "env_cfg": {**dataclasses.asdict(EnvConfig()), "asset": edited}}
    t = sidecar(meta_none, ck)["timing"]  # None = from the asset the config names
    assert (t["assumed_delay_steps"], t["assumed_motor_tau_s"]) == (1, 0.05)
    assert t["trained_delay_range_steps"] == [1, 2] and t["trained_motor_tau_range_s"] == [0.04, 0.06]


@pytest.mark.parametrize(
    "old,new,attr,problem",
    [
        (
            "float2 warphop:motorTimeConstantRange = (0.10, 0.14)",
            "float2 warphop:motorTimeConstantRange = (0.14, 0.10)",
            "warphop:motorTimeConstantRange",
            "inverted",
        ),
        (
            "float2 warphop:motorTimeConstantRange = (0.10, 0.14)",
            "float2 warphop:motorTimeConstantRange = (0, 0.14)",
            "warphop:motorTimeConstantRange",
            "positive",
        ),
        (
            "int2 warphop:motorDelayRange = (2, 4)",
            "int2 warphop:motorDelayRange = (4, 2)",
            "warphop:motorDelayRange",
            "increasing",
        ),
        (
            "int2 warphop:motorDelayRange = (2, 4)",
            "int2 warphop:motorDelayRange = (-1, 4)",
            "warphop:motorDelayRange",
            "non-negative",
        ),
        (
            "float2 warphop:thrustEffectivenessRange = (0.95, 1.05)",
            "float2 warphop:thrustEffectivenessRange = (1.05, 0.95)",
            "warphop:thrustEffectivenessRange",
            "inverted",
        ),
        (
            "float2 warphop:torqueEffectivenessRange = (0.9, 1.1)",
            "float2 warphop:torqueEffectivenessRange = (-0.9, 1.1)",
            "warphop:torqueEffectivenessRange",
            "positive",
        ),
        (
            "float warphop:motorTimeConstant = 0.125",
            "float warphop:motorTimeConstant = 0.2",
            "warphop:motorTimeConstant",
            "outside",
        ),
        ("int warphop:motorDelaySteps = 3", "int warphop:motorDelaySteps = 5", "warphop:motorDelaySteps", "outside"),
        ("    float2 warphop:torqueEffectivenessRange = (0.9, 1.1)\n", "", "warphop:torqueEffectivenessRange", "missing"),
    ],
)
def test_bad_actuation_attributes_are_refused_naming_file_prim_and_attribute(tmp_path, old, new, attr, problem):
    path = _write_asset(tmp_path, {old: new}, name="bad.usda")
    with pytest.raises(AssetError) as ei:
        load_asset(path)
    msg = str(ei.value)
    for fragment in (path, "prim /Hopper", f"attribute '{attr}'", problem):
        assert fragment in msg, f"{fragment!r} not in {msg!r}"


def test_evaluate_at_a_held_effectiveness_weakens_the_vehicle_and_one_changes_nothing():
    """``evaluate(..., effectiveness=eta)`` holds eta_F and every eta_tau at eta: eta 1 reproduces
    the play actuation bit for bit; at eta 1.5 (a third less thrust) no PID hopper reaches the
    1.2 m command, so none is sustained, and its apexes sink below the nominal run's."""
    import numpy as np

    from warphop.rl.evaluate import evaluate

    kw = dict(heights=(1.2,), per_height=2, seed=3, duration=6.0)
    a0, m0 = evaluate("pid", **kw)
    a1, _ = evaluate("pid", effectiveness=1.0, **kw)
    a2, m2 = evaluate("pid", effectiveness=1.5, **kw)
    assert np.array_equal(a0["p"], a1["p"]) and np.array_equal(a0["u_target"], a1["u_target"])
    assert m0["summary"]["sustained_fraction"] == 1.0 and m2["summary"]["sustained_fraction"] == 0.0
    assert a2["p"][200:, :, 2].max() < a0["p"][200:, :, 2].max() - 0.2
    assert a2["meta"]["effectiveness"] == 1.5
