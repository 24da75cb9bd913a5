"""Electrical plant: calibration targets (docs/power.md), loader errors, kernel consistency, gradients."""

import numpy as np
import pytest
import warp as wp

import warphop
from warphop.asset import AssetError, default_asset_path
from warphop.power.plant import PowerPlant, load_plant_spec, run_pwm_series, steady_state


def F(u):
    return -0.237 * u**2 + 0.813 * u + 0.0113


def Finv(T):
    return (0.813 - np.sqrt(0.813**2 - 4 * 0.237 * (T - 0.0113))) / (2 * 0.237)


@pytest.fixture(scope="module")
def spec():
    return load_plant_spec()


def test_steady_state_thrust_matches_map(spec):
    u = np.linspace(0.2, 1.0, 17)
    # algebraic steady state at the calibration soc
    ss = steady_state(spec, u)
    assert np.max(np.abs(ss["thrust"] / F(u) - 1)) < 0.03
    # the Warp kernel, started at the steady speed and run 0.5 s, stays there and matches the map
    series = np.repeat(u[:, None, None], 50, axis=1).repeat(4, axis=2)
    r = run_pwm_series(series, 0.01, spec, soc0=spec.calibration_soc, w0=ss["rotor_speed"][:, None].repeat(4, 1))
    T_end = r["thrust"][:, -1, 0]
    assert np.max(np.abs(T_end / F(u) - 1)) < 0.03
    assert np.max(np.abs(r["rotor_speed"][:, -1, 0] / ss["rotor_speed"] - 1)) < 0.01


def test_spin_up_time_constant(spec):
    r = run_pwm_series(np.full((200, 4), 0.669), 0.01, spec)
    ueq = np.concatenate([[Finv(spec.thrust(0.0))], Finv(r["thrust"][:, 0])])
    t = np.concatenate([[0.0], r["t"]])
    tgt = 0.632 * ueq[-1]
    k = np.argmax(ueq >= tgt)
    tau = t[k - 1] + (tgt - ueq[k - 1]) / (ueq[k] - ueq[k - 1]) * (t[k] - t[k - 1])
    assert 0.11 < tau < 0.14


def test_hover_power_and_inrush(spec):
    ss = steady_state(spec, np.array([0.669]))
    assert 45.0 < ss["power"][0] < 55.0
    # PWM step 0.2 -> 0.8: the battery current overshoots its settled value (back-EMF still low)
    u = np.concatenate([np.full((100, 4), 0.2), np.full((100, 4), 0.8)])
    r = run_pwm_series(u, 0.01, spec)
    settled = r["current"][-1]
    peak = r["current"][100:].max()
    assert peak > 1.3 * settled
    # step down: the motors stop conducting while the rotors coast (power drops below its new level)
    u = np.concatenate([np.full((100, 4), 0.8), np.full((100, 4), 0.4)])
    r = run_pwm_series(u, 0.01, spec)
    assert r["power"][100:110].min() < 0.6 * r["power"][-1]


def test_hover_drains_battery_in_minutes(spec):
    steps = 8 * 60 * 100
    r = run_pwm_series(np.full((steps, 4), 0.669), 0.01, spec)
    below = np.nonzero(r["voltage"] < spec.cutoff_voltage)[0]
    assert len(below), "hovering never reached the cut-off voltage in 8 min"
    minutes = r["t"][below[0]] / 60
    assert 2.0 < minutes < 6.0
    assert np.all(np.diff(r["soc"]) <= 0)


def test_plant_step_matches_series_and_is_batched(spec):
    rng = np.random.default_rng(0)
    N, T = 5, 40
    u = rng.uniform(0, 1, (N, T, 4)).astype(np.float32)
    ref = run_pwm_series(u, 0.01, spec)
    plant = PowerPlant(spec, N, "cpu")
    s0, s1 = plant.state(), plant.state()
    plant.reset(s0, soc=1.0)
    ua = wp.zeros(N, dtype=wp.vec4)
    for t in range(T):
        ua.assign(u[:, t])
        plant.step(s0, s1, ua, 0.01)
        s0, s1 = s1, s0
        np.testing.assert_allclose(s0.power.numpy(), ref["power"][:, t], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(s0.soc.numpy(), ref["soc"][:, -1], rtol=1e-6)
    with pytest.raises(ValueError):
        plant.step(s0, s0, ua, 0.01)


def test_plant_step_gradient_wrt_command(spec):
    plant = PowerPlant(spec, 2, "cpu")
    s0, s1 = plant.state(requires_grad=True), plant.state(requires_grad=True)
    plant.reset(s0, soc=0.9, rotor_speed=1500.0)
    u0 = np.array([[0.5, 0.6, 0.7, 0.4], [0.3, 0.3, 0.9, 0.8]], np.float32)
    u = wp.array(u0, dtype=wp.vec4, requires_grad=True)
    tape = wp.Tape()
    with tape:
        plant.step(s0, s1, u, 0.01)
    tape.backward(grads={s1.power: wp.ones(2, dtype=float)})
    g = u.grad.numpy()

    def power(uu):
        p0, p1 = plant.state(), plant.state()
        plant.reset(p0, soc=0.9, rotor_speed=1500.0)
        plant.step(p0, p1, wp.array(uu, dtype=wp.vec4), 0.01)
        return p1.power.numpy().astype(np.float64)

    eps = 1e-3
    for j in range(4):
        up, um = u0.copy(), u0.copy()
        up[:, j] += eps
        um[:, j] -= eps
        fd = (power(up) - power(um)) / (2 * eps)
        np.testing.assert_allclose(g[:, j], fd, rtol=0.03, atol=0.05)
    assert np.all(g > 0)


def _edit(tmp_path, old, new):
    src = open(default_asset_path()).read()
    assert old in src
    p = tmp_path / "hopper.usda"
    p.write_text(src.replace(old, new))
    return str(p)


def test_loader_errors_name_prim_and_attribute(tmp_path):
    p = _edit(tmp_path, "double warphop:backEmfConstant = 0.0005", "")
    with pytest.raises(AssetError, match=r"/Hopper/Power.*warphop:backEmfConstant.*missing"):
        load_plant_spec(p)
    p = _edit(tmp_path, "double warphop:rotorInertia = 1.92e-7", "double warphop:rotorInertia = -1")
    with pytest.raises(AssetError, match=r"warphop:rotorInertia.*positive"):
        load_plant_spec(p)
    p = _edit(tmp_path, "[0, 0.05, 0.1, 0.15,", "[0, 0.15, 0.1, 0.15,")
    with pytest.raises(AssetError, match=r"warphop:batteryOcvSoc.*increase"):
        load_plant_spec(p)
    p = _edit(tmp_path, 'def Scope "Power"', 'def Scope "NotPower"')
    with pytest.raises(AssetError, match=r"/Hopper/Power.*missing"):
        load_plant_spec(p)
    # the power prim does not disturb the main loader
    assert warphop.load_asset().body_mass == pytest.approx(0.173)


def test_usd_value_changes_the_plant(tmp_path):
    p = _edit(tmp_path, "double warphop:dragCoefficient = 3.7835e-10", "double warphop:dragCoefficient = 7.567e-10")
    a = steady_state(load_plant_spec(), np.array([0.669]))
    b = steady_state(load_plant_spec(p), np.array([0.669]))
    assert b["rotor_speed"][0] < 0.9 * a["rotor_speed"][0]


def test_pwm_from_sim_is_the_delayed_target(spec):
    sim = warphop.Simulator(num_envs=3)
    sim.model.set_motor_delay([0, 2, 3])
    plant = PowerPlant(spec, 3, "cpu")
    s0, s1 = sim.state(), sim.state()
    sim.reset(s0, pos=(0, 0, 1.0))
    c = sim.control()
    targets = [0.1 * (k + 1) for k in range(6)]
    pwm = None
    for k, u in enumerate(targets):
        c.u_target.fill_(wp.vec4(u, u, u, u))
        pwm = plant.pwm_from_sim(sim.actuation, s0, c, pwm)
        got = pwm.numpy()[:, 0]
        expect = [u, targets[k - 2] if k >= 2 else 0.0, targets[k - 3] if k >= 3 else 0.0]
        np.testing.assert_allclose(got, expect, atol=1e-6)
        sim.step(s0, s1, c)
        s0, s1 = s1, s0
