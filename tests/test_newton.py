"""Cross-check of the fused kernel (warphop.Simulator) against Newton (warphop.newton_backend).

The same USD asset, the same scripted open-loop command sequences, two engines. What the two
engines share and what they do not:

* shared code: the motor chain and the rotor wrench. The Newton backend calls the fused kernels'
  own ``motor_chain`` and ``rotor_wrench`` and applies the result through ``body_f``, so the two
  engines' agreement on motor commands and thrusts checks nothing; each engine's recorded
  commands and thrusts are checked against the paper's eq. 6-7 computed here in numpy instead;
* independent: the rigid-body and contact response (Newton's Featherstone articulation with
  penalty contact and joint-limit springs against the fused kernel's mass blocks with impulse
  contact and stops). Those are compared between the engines and with closed forms.

Runs:

* passive drop: body COM from 1.2 m at rest, rotors off (``rotors_on = False``), through the first
  touchdown, stance and rebound to the next apex;
* thrust pulse: the same drop with the rotors on at u_target = 0 through descent and stance, a
  0.15 s pulse of u_target = 0.9 on all motors from the first control step after the body starts
  moving up in stance (each engine triggers on its own state; the trigger steps must agree), then
  u_target = 0.15 in flight, to the next apex;
* free flight with an asymmetric command: each engine's body rates and climb rate against the
  Euler and Newton equations integrated in numpy from the recorded thrusts (paper eq. 8).

Compared, per run: stance duration (within 2 % between the engines, and within 2 % of the closed
form of the damped spring with the foot pinned, tests/test_dynamics.py, for the passive drop),
next apex (within 1.5 %), the passive rebound against the two-mass impact model (0.482 of the
drop height). The touchdown speed read here extrapolates the last airborne sample along the
flight parabola, so it checks the flight integration only (within 0.5 % of sqrt(2 g h));
tests/test_dynamics.py reads the fused kernel's at its first contact substep. How the events are
measured from the 100 Hz samples (the same code for both engines):

* touchdown: the last sample before the foot touches, extrapolated along the flight parabola to
  foot height 0: ``sqrt(v_z^2 + 2 a f_z)`` with ``a = g - F_rotor / m_total``;
* stance duration: from touchdown (the same parabola's zero crossing of the foot height) to the
  zero crossing of q_s (q_s > 0 in stance) linearly extrapolated from the last in-stance sample
  with its rate q_s / -qd_s (interpolating q_s between samples would be biased: q_s sits at 0
  on the stop after liftoff);
* apex: the sampled maximum of the body height after liftoff, refined by a parabola through the
  three samples around it.

Run time: one Newton simulator (Featherstone, 100 substeps) built once, ~210 control steps,
about a minute on two CPU cores.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("newton")

import warphop  # noqa: E402
from warphop import Simulator  # noqa: E402
from warphop.newton_backend import NewtonSimulator  # noqa: E402

pytestmark = pytest.mark.newton

PULSE_STEPS = 15  # 0.15 s at 100 Hz


@pytest.fixture(scope="module")
def asset():
    return warphop.load_asset()


@pytest.fixture(scope="module")
def fused(asset):
    return Simulator(1, asset=asset)


@pytest.fixture(scope="module")
def newton_sim(asset):
    return NewtonSimulator(1, asset=asset)


def rollout(sim, steps, policy, **reset):
    """Run ``steps`` control steps; ``policy(k, last_sample) -> (rotors_on, u_target)``."""
    s0, s1 = sim.state(), sim.state()
    sim.reset(s0, **reset)
    c = sim.control()
    samples = [s0.numpy()]
    for k in range(steps):
        on, u = policy(k, samples[-1])
        c.rotors_on = bool(on)
        c.u_target.assign(np.broadcast_to(np.asarray(u, np.float32), (1, 4)).copy())
        sim.step(s0, s1, c)
        s0, s1 = s1, s0
        samples.append(s0.numpy())
    return {key: np.stack([s[key][0] for s in samples]) for key in samples[0]}


def hop_metrics(L, asset, dt):
    g = asset.g
    m = asset.total_mass
    z, vz = L["body_p"][:, 2].astype(np.float64), L["body_v"][:, 2].astype(np.float64)
    fz = L["foot_p"][:, 2].astype(np.float64)
    qs, qsd = L["leg_q"].astype(np.float64), L["leg_qd"].astype(np.float64)
    touching = (L["ground"] > 0) | (qs > 1e-4)
    i_td = int(np.argmax(touching))
    assert touching[i_td] and i_td > 0, "no touchdown in the run"
    j = i_td - 1  # last flight sample
    a = g - L["rotor_thrust"][i_td].sum() / m  # flight deceleration over the touchdown step
    v_td = math.sqrt(vz[j] ** 2 + 2.0 * a * fz[j])
    t_td = dt * j + (vz[j] + v_td) / a  # foot height zero crossing on the parabola
    # stance end: first sample at or below q_s = 0 after max compression
    i_max = i_td + int(np.argmax(qs[i_td:]))
    i_end = i_max + int(np.argmax(qs[i_max:] <= 1e-9))  # float rounding at the stop
    assert i_end > i_max, "the stance did not end in the run"
    b = i_end - 1
    t_lo = dt * b + qs[b] / max(-qsd[b], 1e-9)
    # apex: first local maximum of z after liftoff, parabola through 3 samples
    k = i_end + int(np.argmax(vz[i_end:] < 0.0))
    assert k > i_end and k + 1 < len(z), "no apex in the run"
    i = k - 1 if z[k - 1] >= z[k] else k
    y0, y1, y2 = z[i - 1], z[i], z[i + 1]
    den = y0 - 2.0 * y1 + y2
    apex = y1 - 0.125 * (y0 - y2) ** 2 / den if den < 0 else y1
    return {"v_td": v_td, "t_td": t_td, "stance": t_lo - t_td, "apex": apex, "t_apex": dt * i, "qs_max_sampled": float(qs.max())}


def _report(name, mf, mn):
    print(f"\n{name}:")
    for key in ("v_td", "t_td", "stance", "apex", "t_apex", "qs_max_sampled"):
        rel = (mn[key] - mf[key]) / mf[key]
        print(f"  {key:15s} fused {mf[key]:.5f}  newton {mn[key]:.5f}  rel diff {rel:+.3%}")


def _assert_close(mf, mn):
    """The engines' contact response: stance within 2 % (they differ by ~0.7 %: Newton's penalty
    contact lets the foot sink ~0.4 mm), next apex within 1.5 % (~0.4 %)."""
    assert mn["stance"] == pytest.approx(mf["stance"], rel=0.02)
    assert mn["apex"] == pytest.approx(mf["apex"], rel=0.015)


def _pinned_stance_time(asset, v_td):
    """Closed-form stance time of the body on the damped spring, foot pinned, gravity acting
    (tests/test_dynamics.py derives it)."""
    import test_dynamics

    return test_dynamics._pinned_stance_time(asset.spring_stiffness, asset.spring_damping, asset.body_mass, v_td)


def test_passive_drop_matches(asset, fused, newton_sim):
    def off(k, s):
        return False, 0.0

    Lf = rollout(fused, 85, off, pos=(0.0, 0.0, 1.2))
    Ln = rollout(newton_sim, 85, off, pos=(0.0, 0.0, 1.2))
    mf = hop_metrics(Lf, asset, fused.dt)
    mn = hop_metrics(Ln, asset, newton_sim.dt)
    _report("passive drop from 1.2 m, rotors off", mf, mn)
    # flight integration only (the touchdown is extrapolated from the last airborne sample): both
    # against the ballistic touchdown speed
    v_ref = math.sqrt(2 * asset.g * (1.2 - asset.foot_offset))
    assert mf["v_td"] == pytest.approx(v_ref, rel=0.005)
    assert mn["v_td"] == pytest.approx(v_ref, rel=0.005)
    _assert_close(mf, mn)
    # the contact response of each engine against closed forms: the stance of the damped spring
    # with the foot pinned (without gravity, pi / w_d, it would be 2.9 % shorter), and the rebound
    # of the two-mass impact model, 0.482 of the drop height (a massless leg would give 0.539)
    T = _pinned_stance_time(asset, v_ref)
    for m in (mf, mn):
        assert m["stance"] == pytest.approx(T, rel=0.02), (m["stance"], T)
        assert abs((m["apex"] - asset.foot_offset) / (1.2 - asset.foot_offset) - 0.482) < 0.02
    assert np.all(np.isfinite(Ln["body_p"]))
    assert np.abs(Ln["body_p"][:, :2]).max() < 1e-4  # a vertical drop stays vertical


def _pulse_policy():
    trig = {}

    def policy(k, s):
        if "k" not in trig and s["leg_q"][0] > 0.002 and s["body_v"][0, 2] > 0.0:
            trig["k"] = k
        if "k" not in trig:
            return True, 0.0
        return True, (0.9 if k < trig["k"] + PULSE_STEPS else 0.15)

    return policy, trig


def test_thrust_pulse_matches(asset, fused, newton_sim):
    pf, tf = _pulse_policy()
    pn, tn = _pulse_policy()
    Lf = rollout(fused, 115, pf, pos=(0.0, 0.0, 1.2))
    Ln = rollout(newton_sim, 115, pn, pos=(0.0, 0.0, 1.2))
    print(f"\npulse trigger step: fused {tf.get('k')}  newton {tn.get('k')}")
    assert tf.get("k") is not None and tf.get("k") == tn.get("k")
    mf = hop_metrics(Lf, asset, fused.dt)
    mn = hop_metrics(Ln, asset, newton_sim.dt)
    _report("drop from 1.2 m, u=0, pulse 0.9 for 0.15 s, then 0.15", mf, mn)
    _assert_close(mf, mn)
    # the pulse adds energy: the apex is above the drop height
    assert mf["apex"] > 1.2 and mn["apex"] > 1.2
    # Shared actuation code, not a cross-engine check: the Newton backend calls the fused kernels'
    # motor_chain and rotor_wrench. Each engine's recorded commands and thrusts are checked against
    # paper eq. 6-7 computed here from the asset: the target delayed by d steps, then
    # u_t = a u_target,t-d + (1 - a) u_t-1 with a = dt / (tau_m + dt), and F = c2 u^2 + c1 u + c0.
    k0 = tf["k"]
    target = np.array([0.0 if k < k0 else (0.9 if k < k0 + PULSE_STEPS else 0.15) for k in range(115)])
    d, tau, dt = asset.motor_delay_steps, asset.motor_time_constant, fused.dt
    a = dt / (tau + dt)
    u = np.zeros(116)
    for k in range(115):
        u[k + 1] = a * (target[k - d] if k >= d else 0.0) + (1 - a) * u[k]
    c2, c1, c0 = asset.rotors[0].thrust_coeffs
    for L in (Lf, Ln):
        np.testing.assert_allclose(L["motor_u"], np.repeat(u[:, None], 4, 1), atol=1e-5)
        np.testing.assert_allclose(L["rotor_thrust"][1:], np.repeat((c2 * u * u + c1 * u + c0)[1:, None], 4, 1), atol=1e-5)


def test_rigid_body_response_to_the_rotor_wrench_in_flight(asset, fused, newton_sim):
    """An asymmetric command in free flight. The wrench is shared code (``rotor_wrench``); what each
    engine does with it is not: its body rates and climb rate after 0.1 s against the Euler and
    Newton equations integrated in numpy from the recorded thrusts and commands with the paper's
    wrench map (eq. 8: L = 0.0813 m, K_tau = 5.4e-2 N m) and the asset's masses and inertias (the
    leg on the Z axis adds m_b m_l s^2 / M to the roll and pitch inertia), within 1 %; and the
    engines against each other."""
    u = (0.75, 0.70, 0.62, 0.72)

    def policy(k, s):
        return True, u

    kw = dict(pos=(0.0, 0.0, 2.0), u0=0.669)
    steps = 10
    Lf = rollout(fused, steps, policy, **kw)
    Ln = rollout(newton_sim, steps, policy, **kw)
    dt, L, K = fused.dt, 0.0813, 5.4e-2
    mb, ml, s = asset.body_mass, asset.leg_mass, asset.leg_com[2]
    J = np.array(asset.body_inertia) + np.array(asset.leg_inertia) + np.array([1, 1, 0]) * mb * ml * s * s / (mb + ml)
    for lab, Lr in (("fused", Lf), ("newton", Ln)):
        F, ur = Lr["rotor_thrust"][1:].astype(np.float64), Lr["motor_u"][1:].astype(np.float64)  # held over step k
        tau = np.stack(
            [
                L * (F[:, 0] + F[:, 3] - F[:, 1] - F[:, 2]),
                L * (F[:, 0] + F[:, 1] - F[:, 2] - F[:, 3]),
                -K * (ur[:, 0] ** 2 + ur[:, 2] ** 2 - ur[:, 1] ** 2 - ur[:, 3] ** 2),
            ],
            1,
        )
        w_ref = (tau / J).sum(0) * dt  # rates stay below 0.1 rad/s: the gyroscopic term is ~0.1 % of tau
        vz_ref = (F.sum(1) / (mb + ml) - asset.g).sum() * dt  # level within 0.01 rad: thrust along +Z
        print(f"\n{lab}: body_w {Lr['body_w'][-1]}  Euler {w_ref}  v_z {Lr['body_v'][-1, 2]:.5f}  Newton {vz_ref:.5f}")
        assert np.all(w_ref > 0)  # tau_x, tau_y, tau_z > 0 for this command
        np.testing.assert_allclose(Lr["body_w"][-1], w_ref, rtol=0.01)
        assert Lr["body_v"][-1, 2] == pytest.approx(vz_ref, rel=0.01)
    np.testing.assert_allclose(Ln["body_w"][-1], Lf["body_w"][-1], rtol=0.01)
    np.testing.assert_allclose(Ln["body_v"][-1], Lf["body_v"][-1], rtol=0.02, atol=2e-3)
    np.testing.assert_allclose(Ln["body_q"][-1], Lf["body_q"][-1], atol=2e-4)


def test_reset_round_trip(newton_sim):
    """reset() maps warphop's conventions (w, x, y, z quaternion, body-frame omega) onto Newton's."""
    s = newton_sim.state()
    q = np.array([0.9, 0.2, -0.3, 0.1])
    q /= np.linalg.norm(q)
    newton_sim.reset(s, pos=(0.1, -0.2, 1.0), vel=(0.3, 0.2, -1.0), quat_wxyz=q, omega=(1.0, -2.0, 0.5), u0=0.3)
    d = s.numpy()
    np.testing.assert_allclose(d["body_p"][0], (0.1, -0.2, 1.0), atol=1e-6)
    np.testing.assert_allclose(d["body_v"][0], (0.3, 0.2, -1.0), atol=1e-6)
    np.testing.assert_allclose(d["body_q"][0], q, atol=1e-6)
    np.testing.assert_allclose(d["body_w"][0], (1.0, -2.0, 0.5), atol=1e-5)
    assert d["leg_q"][0] == pytest.approx(0.0, abs=1e-6) and d["leg_qd"][0] == pytest.approx(0.0, abs=1e-5)
    np.testing.assert_allclose(d["motor_u"][0], 0.3)
    # foot contact point 0.295 m below the COM along body -Z
    w, x, y, z = q
    ez = np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
    np.testing.assert_allclose(d["foot_p"][0], np.array((0.1, -0.2, 1.0)) - 0.295 * ez, atol=1e-5)
