"""Analytic checks of the hybrid dynamics (paper §II-A) and the motor chain (§II-C)."""

import os
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT, make_sim, rollout
from warphop import metrics

G = 9.81


def mech_energy(a, asset, i=0):
    """Total mechanical energy [J] of env i over time: both bodies' kinetic + potential + spring."""
    mb, ml = asset.body_mass, asset.leg_mass
    Jb, Jl = np.array(asset.body_inertia), np.array(asset.leg_inertia)
    p, v, w, qs, qsd = a["body_p"][:, i], a["body_v"][:, i], a["body_w"][:, i], a["leg_q"][:, i], a["leg_qd"][:, i]
    q = a["body_q"][:, i]  # w, x, y, z
    E = []
    for k in range(len(p)):
        qw, qx, qy, qz = q[k]
        R = np.array(
            [
                [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw)],
                [2 * (qx * qy + qz * qw), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw)],
                [2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx * qx + qy * qy)],
            ]
        )
        r = np.array([0, 0, asset.leg_com[2] + qs[k]])
        vl = v[k] + R @ (np.cross(w[k], r) + np.array([0, 0, qsd[k]]))
        pl = p[k] + R @ r
        T = 0.5 * mb * v[k] @ v[k] + 0.5 * ml * vl @ vl + 0.5 * w[k] @ ((Jb + Jl) * w[k])
        U = mb * G * p[k, 2] + ml * G * pl[2] + 0.5 * asset.spring_stiffness * qs[k] ** 2
        E.append(T + U)
    return np.array(E)


@pytest.mark.parametrize("z0", [0.6, 1.2, 1.5])
def test_free_fall_touchdown_speed(z0, asset):
    """Rotors off, dropped from rest: the COM speed the simulator records at the first physics
    substep with foot contact (``vz_contact``, warphop.trajectory) is the free-fall speed
    sqrt(2 g (z0 - foot offset)) plus at most one substep of gravity (the foot meets the ground
    within that substep and the body falls on to its end). This reads the contact, not only the
    flight: a contact that fired at another height or slowed the body would move it (a 2 mm
    height error moves it by g 2 mm / v, 5-8 mm/s). The touchdown extrapolated from the last
    airborne sample, which checks the flight integration only, agrees to 0.5 %."""
    from warphop.controllers import ConstantController
    from warphop.rollout import run_rollout

    sim = make_sim()
    a = run_rollout(sim, ConstantController(rotors_on=False), np.sqrt(2 * z0 / G) + 0.1, init_pos=(0, 0, z0), plant=False)
    vc = a["vz_contact"][:, 0]
    k = metrics.contact_touchdowns(vc)
    assert len(k) == 1 and k[0] == metrics.touchdowns(a["foot"][:, 0, 2])[0]  # the step the foot reaches the ground
    assert np.all(np.isnan(vc[: k[0]])) and np.all(np.isfinite(vc[k[0] : k[0] + 5]))  # none in flight, each stance step
    v_ff = np.sqrt(2 * G * (z0 - asset.foot_offset))
    h = sim.dt / sim.substeps
    assert v_ff - 1e-4 <= -vc[k[0]] <= v_ff + G * h + 1e-4, (-vc[k[0]], v_ff, G * h)
    td = metrics.touchdown_speeds(a["v"][:, 0, 2], a["foot"][:, 0, 2], accel=-G)  # extrapolated
    assert td[0] == pytest.approx(v_ff, rel=0.005)
    # the foot never sinks more than 2 mm into the ground, even at 4 m/s
    assert a["foot"][:, 0, 2].min() > -0.002


def test_flight_conserves_energy(asset):
    """Rotors off, thrown up and tumbling: mechanical energy constant within 0.1 % over 1 s."""
    a = rollout(make_sim(), 100, rotors_on=False, pos=(0, 0, 3.0), vel=(0.5, -0.3, 4.0), omega=(2.0, -1.5, 3.0))
    assert a["foot_p"][:, 0, 2].min() > 0.0  # stays airborne
    E = mech_energy(a, asset)
    assert np.max(np.abs(E - E[0])) < 1e-3 * abs(E[0])


def _pinned_stance_time(k, d, m, v_td, g=G):
    """Closed form of the stance of a body of mass m on the damped spring, foot pinned, with gravity:
    q'' = g - (k q + d q') / m, q(0) = 0, q'(0) = v_td gives
    q(t) = q_eq [1 - e^(-zeta w t) (cos w_d t + zeta w / w_d sin w_d t)] + v_td / w_d e^(-zeta w t) sin w_d t
    with q_eq = m g / k; returns its first return to q = 0 after t = 0 (bisection)."""
    w = np.sqrt(k / m)
    zeta = d / (2 * np.sqrt(k * m))
    wd, s = w * np.sqrt(1 - zeta**2), zeta * w
    q_eq = m * g / k

    def q(t):
        e = np.exp(-s * t)
        return q_eq * (1 - e * (np.cos(wd * t) + s / wd * np.sin(wd * t))) + v_td / wd * e * np.sin(wd * t)

    lo, hi = 0.5 * np.pi / wd, 1.5 * np.pi / wd  # q > 0 at lo, q < 0 at hi
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if q(mid) > 0 else (lo, mid)
    return lo


@pytest.mark.parametrize("z0", [0.6, 1.2, 1.5])
def test_stance_duration(z0, asset):
    """Passive drop: the first stance (q_s > 0, touchdown to the leg's return to its stop) lasts as
    long as the closed form of the body on the damped spring with the foot pinned and gravity
    acting (:func:`_pinned_stance_time`, touchdown speed sqrt(2 g (z0 - foot offset))), within 1 %.
    Without gravity the half damped period pi / w_d is 2.5-5 % shorter and would fail."""
    a = rollout(make_sim(), 60 + int(np.sqrt(2 * z0 / G) * 100), rotors_on=False, pos=(0, 0, z0))
    t = np.arange(len(a["leg_q"])) * 0.01
    (t0, t1), *_ = metrics.stance_intervals(t, a["leg_q"][:, 0], a["foot_p"][:, 0, 2])
    k, d, m = asset.spring_stiffness, asset.spring_damping, asset.body_mass
    T = _pinned_stance_time(k, d, m, np.sqrt(2 * G * (z0 - asset.foot_offset)))
    assert t1 - t0 == pytest.approx(T, rel=0.01), (t1 - t0, T)
    wd = np.sqrt(k / m - (d / (2 * m)) ** 2)
    assert abs(np.pi / wd - T) > 0.02 * T  # the gravity term is resolved by the 1 % band


def test_passive_rebound_matches_the_two_mass_impact_model(asset):
    """Rebound apex above touchdown height over the drop height, against a closed form: at touchdown
    the leg (mass m_l) stops, the body (m_b) rebounds on the damped spring with the velocity ratio
    e = exp(-zeta pi / sqrt(1 - zeta^2)) of half a damped period, and at lift-off the joint stop
    takes the leg along inelastically, so the height ratio is (m_b e / (m_b + m_l))^2 (gravity
    during the ~50 ms stance neglected). A massless leg would give e^2 (0.54 with the shipped
    asset), a leg that kept its momentum more."""
    a = rollout(make_sim(), 150, rotors_on=False, pos=(0, 0, 1.2))
    t = np.arange(len(a["leg_q"])) * 0.01
    ap = metrics.apexes(t, a["body_p"][:, 0, 2], a["contact"][:, 0])
    frac = (ap[0][1] - asset.foot_offset) / (1.2 - asset.foot_offset)
    mb, ml, k, d = asset.body_mass, asset.leg_mass, asset.spring_stiffness, asset.spring_damping
    zeta = d / (2 * np.sqrt(k * mb))
    e = np.exp(-zeta * np.pi / np.sqrt(1 - zeta**2))
    predicted = (mb * e / (mb + ml)) ** 2
    assert abs(frac - predicted) < 0.02, (frac, predicted)
    assert abs(frac - e**2) > 0.04  # the leg's mass matters: a massless leg would not pass


def _apex_for(substeps):
    a = rollout(make_sim(substeps=substeps), 150, rotors_on=False, pos=(0, 0, 1.2))
    t = np.arange(len(a["leg_q"])) * 0.01
    return metrics.apexes(t, a["body_p"][:, 0, 2], a["contact"][:, 0])[0][1]


def test_substep_convergence(asset):
    """Halving the substep (8 -> 16 per control step) moves the rebound apex by < 1 %."""
    a8, a16 = _apex_for(8), _apex_for(16)
    assert abs(a8 - a16) / (a16 - asset.foot_offset) < 0.01


def hover_command(asset):
    c2, c1, c0 = asset.rotors[0].thrust_coeffs
    f = asset.total_mass * G / 4
    return (c1 - np.sqrt(c1 * c1 - 4 * (-c2) * (f - c0))) / (2 * -c2)


def test_hover_command_holds_altitude(asset):
    u = hover_command(asset)
    assert u == pytest.approx(0.669, abs=1e-3)
    a = rollout(make_sim(), 200, u=[u] * 4, pos=(0, 0, 1.0), u0=u)
    z = a["body_p"][:, 0, 2]
    assert np.max(np.abs(z - 1.0)) < 0.005
    assert np.max(np.abs(a["body_w"][:, 0])) < 1e-3
    # 2 % more thrust climbs, 2 % less sinks
    up = rollout(make_sim(), 50, u=[u * 1.02] * 4, pos=(0, 0, 1.0), u0=u)["body_p"][-1, 0, 2]
    dn = rollout(make_sim(), 50, u=[u * 0.98] * 4, pos=(0, 0, 1.0), u0=u)["body_p"][-1, 0, 2]
    assert up > 1.005 and dn < 0.995


# torque signs of the wrench map (paper §II-C; docs/dynamics.md): tau_x = L(F1+F4-F2-F3), tau_y = L(F1+F2-F3-F4),
# tau_z = -K(u1^2+u3^2-u2^2-u4^2)
SIGNS = {0: (+1, +1, -1), 1: (-1, +1, +1), 2: (-1, -1, -1), 3: (+1, -1, +1)}


@pytest.mark.parametrize("motor", [0, 1, 2, 3])
def test_wrench_signs_and_magnitude_per_motor(motor, asset):
    u_h = hover_command(asset)
    du = 0.1
    u = np.full(4, u_h)
    u[motor] += du
    sim = make_sim()
    sim.model.set_motor_delay(0)
    a = rollout(sim, 3, u=u, pos=(0, 0, 1.0), u0=u_h)
    w = a["body_w"][:, 0]
    assert np.all(np.sign(w[-1]) == np.array(SIGNS[motor]))
    # magnitude: angular acceleration = tau / J_eff about the system COM (leg on the Z axis adds
    # m_b m_l s^2 / M to the roll and pitch inertia)
    L, K = 0.0813, 5.4e-2
    c2, c1, c0 = asset.rotors[0].thrust_coeffs
    ur = a["motor_u"][1, 0]  # realized command during the first step
    F = c2 * ur**2 + c1 * ur + c0
    tau = np.array(
        [
            L * (F[0] + F[3] - F[1] - F[2]),
            L * (F[0] + F[1] - F[2] - F[3]),
            -K * (ur[0] ** 2 + ur[2] ** 2 - ur[1] ** 2 - ur[3] ** 2),
        ]
    )
    s = asset.leg_com[2]
    mb, ml = asset.body_mass, asset.leg_mass
    J = np.array(asset.body_inertia) + np.array(asset.leg_inertia) + np.array([1, 1, 0]) * mb * ml * s * s / (mb + ml)
    np.testing.assert_allclose(w[1], tau / J * 0.01, rtol=0.02, atol=1e-6)


def test_roll_from_m1_m4():
    """Raising M1 and M4 rolls positive (the wrench map of paper §II-C)."""
    import warphop

    u_h = hover_command(warphop.load_asset())
    a = rollout(make_sim(), 20, u=[u_h + 0.05, u_h, u_h, u_h + 0.05], pos=(0, 0, 1.0), u0=u_h)
    qw, qx = a["body_q"][-1, 0, 0], a["body_q"][-1, 0, 1]
    assert a["body_w"][-1, 0, 0] > 0.1 and qx * qw > 0


@pytest.mark.parametrize("delay", [0, 1, 2, 3, 4])
def test_motor_delay_and_lag_step_response(delay, asset):
    """u stays exactly 0 for d steps, then follows 1 - (1 - alpha)^n ~ 1 - exp(-t / tau)."""
    sim = make_sim()
    sim.model.set_motor_delay(delay)
    a = rollout(sim, 60, u=[1, 1, 1, 1], pos=(0, 0, 5.0))
    u = a["motor_u"][1:, 0, 0]  # u_t for t = 0, 1, ...
    assert np.all(u[:delay] == 0.0)
    assert u[delay] > 0
    tau, dt = asset.motor_time_constant, asset.control_dt
    alpha = dt / (tau + dt)
    n = np.arange(len(u)) - delay + 1
    discrete = np.where(n > 0, 1 - (1 - alpha) ** np.maximum(n, 0), 0.0)
    np.testing.assert_allclose(u, discrete, atol=2e-6)
    continuous = np.where(n > 0, 1 - np.exp(-np.maximum(n, 0) * dt / tau), 0.0)
    assert np.max(np.abs(u - continuous)) < 0.02
    # the time constant: 63.2 % reached one tau after the delay, to within a control step
    k63 = np.argmax(u >= 1 - np.exp(-1))
    assert abs((k63 - delay + 1) * dt - tau) <= dt


def test_delay_out_of_range_is_rejected():
    sim = make_sim()
    with pytest.raises(ValueError, match="motor delay"):
        sim.model.set_motor_delay(7)


def test_quaternion_stays_unit_and_no_nan():
    """Random commands, tilted starts, hard landings over 4 s in 64 envs: finite state, unit q."""
    rng = np.random.default_rng(0)
    n = 64
    sim = make_sim(num_envs=n)
    q0 = np.concatenate([np.ones((n, 1)), rng.uniform(-0.2, 0.2, (n, 3))], axis=1)
    s0, s1 = sim.state(), sim.state()
    sim.reset(
        s0,
        pos=np.c_[rng.uniform(-1, 1, (n, 2)), rng.uniform(0.4, 2.0, n)],
        vel=rng.normal(0, 1, (n, 3)),
        quat_wxyz=q0,
        omega=rng.normal(0, 2, (n, 3)),
    )
    c = sim.control()
    worst = 0.0
    for t in range(400):
        c.u_target.assign(rng.uniform(0, 1, (n, 4)).astype(np.float32))
        sim.step(s0, s1, c)
        s0, s1 = s1, s0
        d = s0.numpy()
        for k, v in d.items():
            assert np.all(np.isfinite(v)), f"non-finite {k} at step {t}"
        worst = max(worst, np.max(np.abs(np.linalg.norm(d["body_q"], axis=1) - 1)))
        assert d["leg_q"].min() >= -1e-4 and d["leg_q"].max() <= 0.08 + 1e-4
    assert worst < 1e-5


def test_contact_indicator_threshold(asset):
    a = rollout(make_sim(), 60, rotors_on=False, pos=(0, 0, 1.2))
    qs, c = a["leg_q"][:, 0], a["contact"][:, 0]
    np.testing.assert_array_equal(c, (qs > asset.contact_threshold).astype(np.float32))
    assert c.sum() > 0


def test_friction_stops_sliding_foot():
    """Landing with 1 m/s horizontal speed: Coulomb friction (mu = 1.5) holds the foot in stance."""
    a = rollout(make_sim(), 60, rotors_on=False, pos=(0, 0, 0.8), vel=(1.0, 0, 0))
    g = a["ground"][:, 0] > 0
    foot_x = a["foot_p"][:, 0, 0]
    idx = np.nonzero(g)[0]
    stance = idx[: np.argmax(np.diff(idx) > 1) + 1] if np.any(np.diff(idx) > 1) else idx
    assert len(stance) >= 3
    assert np.ptp(foot_x[stance[1:]]) < 2e-3  # foot sticks after the first contact substep


_DET_SCRIPT = r"""
import sys, numpy as np, warphop
sim = warphop.Simulator(num_envs=16)
rng = np.random.default_rng(int(sys.argv[2]))
s0, s1 = sim.state(), sim.state()
sim.reset(s0, pos=np.c_[np.zeros((16, 2)), rng.uniform(0.6, 1.5, 16)], omega=rng.normal(0, 1, (16, 3)))
c = sim.control()
out = []
for t in range(150):
    c.u_target.assign(rng.uniform(0, 1, (16, 4)).astype(np.float32))
    sim.step(s0, s1, c); s0, s1 = s1, s0
    out.append(np.concatenate([s0.body_p.numpy().ravel(), s0.body_q.numpy().ravel(), s0.leg_q.numpy()]))
np.save(sys.argv[1], np.array(out))
print(sim._kernel.module.name)
"""


def test_same_seed_bit_identical_across_processes(tmp_path):
    """Two fresh processes with different Python hash seeds: identical trajectories, same kernel names."""
    outs, names = [], []
    for hs in ("1", "12345"):
        f = tmp_path / f"traj_{hs}.npy"
        env = dict(os.environ, PYTHONHASHSEED=hs)
        r = subprocess.run(
            [sys.executable, "-c", _DET_SCRIPT, str(f), "7"], capture_output=True, text=True, env=env, cwd=ROOT, check=True
        )
        names.append(r.stdout.strip().splitlines()[-1])
        outs.append(np.load(f))
    assert names[0] == names[1]
    assert outs[0].tobytes() == outs[1].tobytes()
