"""The paper's PID baseline (§III-A): 200 Hz simulator, phase logic on hand-built
states, landing-feedback limits, PWM clipping, gains files, sustained hopping, gradients."""

import json
import math

import numpy as np
import pytest
import warp as wp

import warphop
from warphop.cli import main as cli_main
from warphop.kernels.pid import PIDDebug, PIDMemory, PIDNoise, pid_step
from warphop.pid.config import GAIN_KEYS, PIDConfig, load_gains, save_gains
from warphop.pid.controller import PIDController, gains_array, make_consts, mixer_signs
from warphop.rollout import run_rollout
from warphop import metrics

DT = 0.005
PAPER = PIDConfig()


# ------------------------------------------------------------------------------------------------
# the simulator at 200 Hz


def test_control_dt_default_unchanged_and_200hz_scaling(asset):
    a = warphop.Simulator(1, asset)
    b = warphop.Simulator(1, asset, warphop.SimConfig(control_dt=None))
    assert a.dt == b.dt == asset.control_dt and a.substeps == 8
    assert a.model.motor_delay.numpy()[0] == asset.motor_delay_steps and a.model.history_len == 4
    f = warphop.Simulator(1, asset, warphop.SimConfig(control_dt=0.005))
    assert f.dt == 0.005 and f.substeps == 4  # the 1.25 ms substep stays
    assert f.model.motor_delay.numpy()[0] == 6 and f.model.max_delay == 8 and f.model.history_len == 8
    assert f.model.delay_steps(3) == 6 and a.model.delay_steps(3) == 3
    with pytest.raises(ValueError, match="whole number"):
        warphop.Simulator(1, asset, warphop.SimConfig(control_dt=0.003))
    with pytest.raises(ValueError, match="positive"):
        warphop.Simulator(1, asset, warphop.SimConfig(control_dt=-0.01))


def test_200hz_simulator_matches_100hz_physics(asset):
    """Same substep: a passive drop is the same; the motor chain keeps its 30 ms delay and lag."""
    from warphop.controllers import ConstantController

    out = {}
    for cdt in (None, 0.005):
        sim = warphop.Simulator(1, asset, warphop.SimConfig(control_dt=cdt))
        drop = run_rollout(sim, ConstantController(rotors_on=False), 1.5, init_pos=(0, 0, 1.2), plant=False)
        ap = metrics.apexes(drop["t"], drop["p"][:, 0, 2], drop["contact"][:, 0])
        spin = run_rollout(sim, ConstantController((0.6,) * 4), 0.3, init_pos=(0, 0, 5.0), plant=False)
        k = int(round(0.2 / sim.dt))
        out[cdt] = (ap[0][1], spin["u"][k, 0, 0], spin["u"][int(round(0.03 / sim.dt)), 0, 0])
    (a0, u0, d0), (a1, u1, d1) = out[None], out[0.005]
    assert abs(a1 - a0) < 1e-4 * a0
    assert abs(u1 - u0) < 0.02 * u0  # same lag tau_m within the discretisation of alpha
    assert d0 < 0.05 and d1 < 0.05  # nothing before the 30 ms delay (plus one lag step)


# ------------------------------------------------------------------------------------------------
# hand-built states through one launch of the exact controller


def _mem(phase="air", **kw):
    """Controller memory in one phase ("air", "stance" or "pulse"), hopping already."""
    m = dict(
        contact=0.0,
        air=0.0,
        stance=0.0,
        pulse=0.0,
        t_pulse=0.0,
        hopped=1.0,
        pulse_s=PAPER.pulse_s,
        i_apex=0.0,
        z_max=1.2,
        i_term=(0.0, 0.0, 0.0),
        w_prev=(0.0, 0.0, 0.0),
    )
    m[phase] = 1.0
    m.update(kw)
    return m


def _step(cases, config=PAPER, asset=None):
    """Run one exact PID step (noise 0) for each case dict(mem=..., p, v, q (w,x,y,z), w, target)."""
    n = len(cases)
    asset = asset or warphop.load_asset()
    C = make_consts(asset, DT, noise_std=0.0)
    G = gains_array(config, n, "cpu")
    mem_in = wp.zeros(n, dtype=PIDMemory)
    host = mem_in.numpy()
    for i, c in enumerate(cases):
        for k, v in c.get("mem", _mem()).items():
            host[k][i] = v
    mem_in.assign(host)

    def arr(key, default, dtype, conv=lambda x: x):
        return wp.array(np.array([conv(c.get(key, default)) for c in cases], np.float32), dtype=dtype)

    q = arr("q", (1, 0, 0, 0), wp.quat, lambda x: [x[1], x[2], x[3], x[0]])
    mem_out = wp.zeros(n, dtype=PIDMemory)
    u = wp.zeros(n, dtype=wp.vec4)
    pwm = wp.zeros(n, dtype=wp.vec4)
    dbg = wp.zeros(n, dtype=PIDDebug)
    hist = wp.zeros((n, 1), dtype=wp.vec4)
    delay = wp.zeros(n, dtype=wp.int32)  # d = 0: the driver's PWM is this step's command
    wp.launch(
        pid_step,
        dim=n,
        inputs=[
            C,
            G,
            mem_in,
            arr("p", (0, 0, 1.0), wp.vec3),
            arr("v", (0, 0, 0), wp.vec3),
            q,
            arr("w", (0, 0, 0), wp.vec3),
            arr("target", (0, 0, 1.2), wp.vec3),
            wp.zeros(n, dtype=PIDNoise),
            hist,
            delay,
        ],
        outputs=[mem_out, u, pwm, dbg],
    )
    np.testing.assert_array_equal(pwm.numpy(), u.numpy())
    return mem_out.numpy(), u.numpy(), dbg.numpy()


def test_contact_hysteresis_and_stance_arming():
    m, u, d = _step(
        [
            dict(p=(0, 0, 0.293), v=(0, 0, -3.0)),  # above 0.291: still airborne
            dict(p=(0, 0, 0.290), v=(0, 0, -3.0)),  # below 0.291: touchdown
            dict(mem=_mem("stance", contact=1.0), p=(0, 0, 0.293), v=(0, 0, -1.0)),  # in the band: stays in contact
            dict(mem=_mem(contact=1.0), p=(0, 0, 0.296), v=(0, 0, 2.0)),  # above 0.295: contact ends
        ]
    )
    assert m["contact"].tolist() == [0.0, 1.0, 1.0, 0.0]
    assert m["stance"].tolist() == [0.0, 1.0, 1.0, 0.0]
    np.testing.assert_allclose(u[0], [PAPER.aerial_u] * 4, rtol=1e-6)  # level, at rest: baseline only
    np.testing.assert_array_equal(u[1], [0.0] * 4)  # zero stance commands
    np.testing.assert_array_equal(u[2], [0.0] * 4)
    assert d["phase"][1].tolist() == [1.0, 0.0, 0.0] and d["phase"][0].tolist() == [0.0, 0.0, 1.0]


def test_rebound_pulse_timing_and_aerial_baseline():
    T = PAPER.pulse_s
    m, u, d = _step(
        [
            dict(mem=_mem("stance", contact=1.0), p=(0, 0, 0.25), v=(0, 0, -0.01)),  # still compressing
            dict(mem=_mem("stance", contact=1.0), p=(0, 0, 0.25), v=(0, 0, 0.01)),  # rebound: pulse starts
            dict(mem=_mem("pulse", t_pulse=T - 2 * DT), p=(0, 0, 0.6), v=(0, 0, 2.0)),  # last pulse step
            dict(mem=_mem("pulse", t_pulse=T - DT), p=(0, 0, 0.6), v=(0, 0, 2.0)),  # pulse over: aerial
            dict(mem=_mem("pulse", t_pulse=0.02), p=(0, 0, 0.289), v=(0, 0, 1.0)),  # height noise in the pulse
        ]
    )
    np.testing.assert_array_equal(u[0], [0.0] * 4)
    assert m["stance"][1] == 0.0 and m["t_pulse"][1] == 0.0 and m["hopped"][1] == 1.0
    np.testing.assert_allclose(u[1], [PAPER.pulse_u] * 4, rtol=1e-6)
    np.testing.assert_allclose(u[2], [PAPER.pulse_u] * 4, rtol=1e-6)
    np.testing.assert_allclose(u[3], [PAPER.aerial_u] * 4, rtol=1e-6)
    assert m["stance"][4] == 0.0  # a touchdown reading during the pulse does not re-arm the stance
    np.testing.assert_allclose(u[4], [PAPER.pulse_u] * 4, rtol=1e-6)
    # the pulse lasts exactly pulse_s at 200 Hz: 30 steps of 5 ms
    assert round(T / DT) == 30


def test_pulse_adapts_to_the_last_apex_at_touchdown():
    cases = [
        dict(mem=_mem(z_max=z, hopped=h), p=(0, 0, 0.290), v=(0, 0, -3.0), target=(0, 0, 1.2))
        for z, h in ((1.0, 1.0), (1.3, 1.0), (1.0, 0.0), (3.0, 1.0))
    ]
    m, _, _ = _step(cases)
    k, ki = PAPER.apex_kp, PAPER.apex_ki
    np.testing.assert_allclose(
        m["pulse_s"][:3], [0.15 + k * 0.2 + ki * 0.2, 0.15 - k * 0.1 - ki * 0.1, 0.15 + k * 0.2], rtol=1e-5
    )
    np.testing.assert_allclose(m["i_apex"][:3], [ki * 0.2, -ki * 0.1, 0.0], atol=1e-7)
    assert m["pulse_s"][3] == pytest.approx(PAPER.pulse_min_s)  # clipped
    np.testing.assert_allclose(m["z_max"], 0.290, rtol=1e-6)  # the apex tracker restarts


def _ttc_case(ttc, vz_sign=-1.0, target=(0, 0, 1.2), vxy=(0.0, 0.0)):
    """Descending at 1 m/s with ballistic time to contact ``ttc`` (ascending at 1 m/s, z = 0.9 m,
    for vz_sign = +1)."""
    g = 9.81
    if vz_sign < 0:
        vz = -1.0
        z = 0.295 - vz * ttc + 0.5 * g * ttc * ttc  # z + vz t - g t^2 / 2 = 0.295 at t = ttc
    else:
        vz, z = 1.0, 0.9
    return dict(p=(0, 0, z), v=(vxy[0], vxy[1], vz), target=target)


def test_landing_window_and_final_phase():
    tgt = (0.5, 0.0, 1.2)
    m, u, d = _step(
        [
            _ttc_case(0.60, target=tgt),
            _ttc_case(0.50, target=tgt),
            _ttc_case(0.10, target=tgt),
            _ttc_case(0.05, target=tgt),
            _ttc_case(0.5, vz_sign=+1, target=tgt),
        ]
    )
    np.testing.assert_allclose(d["ttc"][:4], [0.60, 0.50, 0.10, 0.05], atol=2e-3)
    assert d["landing"].tolist() == [0.0, 1.0, 1.0, 0.0, 0.0]
    assert np.all(d["tilt_cmd"][[0, 3, 4]] == 0.0)
    # target ahead in +x: pitch forward, no roll
    assert d["tilt_cmd"][1][1] > 0 and abs(d["tilt_cmd"][1][0]) < 1e-6


def test_landing_feedback_limits():
    L = PAPER
    cases = [
        _ttc_case(0.3, target=(5.0, 0.0, 1.2)),  # far: speed limit
        _ttc_case(0.3, target=(0.0, 5.0, 1.2), vxy=(0.0, -3.0)),  # far and moving away: tilt limit, roll
        _ttc_case(0.3, target=(0.04, 0.0, 1.2)),  # inside the deadband
        _ttc_case(0.3, target=(0.15, 0.0, 1.2)),  # deadband shrinks the error
    ]
    m, u, d = _step(cases)
    vc, tc = d["v_cmd"], d["tilt_cmd"]
    assert np.linalg.norm(vc[0]) == pytest.approx(L.speed_limit, rel=1e-5)
    assert np.linalg.norm(tc[0]) == pytest.approx(L.tilt_per_speed * L.landing_kv * L.speed_limit, rel=1e-4)
    assert np.linalg.norm(tc[1]) == pytest.approx(L.tilt_limit_deg, rel=1e-5)
    assert tc[1][0] < 0 and abs(tc[1][1]) < 1e-4  # +y is reached by rolling negative
    assert np.all(vc[2] == 0.0) and np.all(tc[2] == 0.0)
    assert vc[3][0] == pytest.approx(L.landing_kp * (0.15 - L.deadband_m), rel=1e-4)


def test_pwm_correction_and_clipping():
    cases = [
        dict(mem=_mem("pulse", t_pulse=0.0), p=(0, 0, 0.6), v=(0, 0, 2.0), w=(5.0, 0, 0)),  # pulse, large roll rate
        dict(p=(0, 0, 1.0), v=(0, 0, 0.5), w=(0, -5.0, 0)),  # aerial, large pitch rate
        dict(mem=_mem("stance", contact=1.0), p=(0, 0, 0.25), v=(0, 0, -1), w=(5.0, 5.0, 5.0)),  # stance
        dict(p=(0, 0, 1.0), v=(0, 0, 0.5), w=(0, 0, 0.01)),  # small yaw rate
    ]
    m, u, d = _step(cases)
    L = PAPER.corr_limit
    roll, pitch, yaw = (np.array(s) for s in mixer_signs(warphop.load_asset()))
    # positive roll rate -> negative roll correction, limited to 200 counts per motor, PWM in [0, 1000]
    np.testing.assert_allclose(d["corr"][0], -roll * L)
    np.testing.assert_allclose(u[0], np.clip(PAPER.pulse_u - roll * L / 1000, 0, 1), rtol=1e-6)
    assert u[0].max() == 1.0 and u[0].min() == pytest.approx(0.7)
    np.testing.assert_allclose(d["corr"][1], pitch * L)
    assert u[1].min() == 0.0 and u[1].max() == pytest.approx(0.35)  # 150 - 200 clipped to 0
    np.testing.assert_array_equal(u[2], 0.0)
    # a yaw-rate error gives the yaw mixer pattern with the yaw gain (P + D on the first step)
    c = d["corr"][3]
    assert np.all(np.sign(c) == -yaw)
    expected = (PAPER.yaw_kp + PAPER.yaw_kd / DT) * math.degrees(0.01) + PAPER.yaw_ki * math.degrees(0.01) * DT
    assert abs(c[0]) == pytest.approx(expected, rel=1e-3)


def test_mixer_matches_the_asset_wrench(asset):
    """Raising the motors of a positive roll / pitch / yaw correction spins the simulated body about
    that axis, positively, and (almost) only about it: the mixer's signs against the simulator's
    own wrench (paper eq. 8), flown in free flight from hover-level commands."""
    import warphop

    roll, pitch, yaw = mixer_signs(asset)
    sim = warphop.Simulator(3, asset=asset)
    s0, s1 = sim.state(), sim.state()
    sim.reset(s0, pos=np.tile([0.0, 0.0, 2.0], (3, 1)), u0=0.5)
    c = sim.control()
    c.u_target.assign((0.5 + 0.05 * np.array([roll, pitch, yaw], np.float32)).astype(np.float32))
    for _ in range(8):  # past the 3-step delay, into the lag
        sim.step(s0, s1, c)
        s0, s1 = s1, s0
    w = s0.numpy()["body_w"]  # body-frame rates [rad/s], row k: the correction about axis k
    for k in range(3):
        assert w[k, k] > 0, w
        assert np.all(np.abs(np.delete(w[k], k)) < 0.02 * w[k, k]), w


# ------------------------------------------------------------------------------------------------
# closed loop


def _pid_sim(n, asset):
    return warphop.Simulator(n, asset, warphop.SimConfig(control_dt=PIDController.control_dt))


def test_attitude_loop_recovers_from_a_tilt(asset):
    sim = _pid_sim(1, asset)
    a = math.radians(10.0) / 2
    arrays = run_rollout(
        sim,
        PIDController(obs_noise_std=0.0),
        1.5,
        init_pos=(0, 0, 30.0),
        init_vel=(0, 0, 10.0),
        init_quat_wxyz=(math.cos(a), math.sin(a), 0, 0),
        plant=False,
    )
    q = arrays["q"][:, 0]
    roll = np.degrees(np.arctan2(2 * (q[:, 0] * q[:, 1] + q[:, 2] * q[:, 3]), 1 - 2 * (q[:, 1] ** 2 + q[:, 2] ** 2)))
    assert roll[0] == pytest.approx(10.0, rel=1e-3)
    assert roll[int(0.3 / DT)] < 5.0 and abs(roll[-30:]).max() < 4.0


def test_paper_gains_sustain_hopping_at_1p2m(asset):
    """The sustained-hopping criterion (warphop.metrics.SustainedCriterion): no termination, an apex at least
    every 1.5 s after 2 s, each within 0.25 m."""
    n, dur = 2, 10.0
    sim = _pid_sim(n, asset)
    ctrl = PIDController()  # the paper's gains, the policy's observation noise (0.01)
    arrays = run_rollout(sim, ctrl, dur, init_pos=(0, 0, 1.0), target=(0, 0, 1.2), plant=False)
    assert arrays["t"][1] == pytest.approx(DT)
    for i in range(n):
        q = arrays["q"][:, i]
        assert arrays["p"][:, i, 2].min() > 0.05 and (q[:, 1] ** 2 + q[:, 2] ** 2).max() < 0.5
        ap = [(t, h) for t, h in metrics.apexes(arrays["t"], arrays["p"][:, i, 2], arrays["contact"][:, i]) if t > 2.0]
        times = np.array([2.0] + [t for t, _ in ap] + [dur])
        assert np.diff(times).max() < 1.5
        h = np.array([h for _, h in ap])
        assert np.all(np.abs(h - 1.2) < 0.25), h
        assert abs(h.mean() - 1.2) < 0.08, h
        land = metrics.touchdowns(arrays["foot"][:, i, 2])
        assert np.hypot(*arrays["p"][land[-1], i, :2]) < 0.4  # stays near the xy target


def test_noise_is_seeded(asset):
    runs = []
    for seed in (3, 3, 4):
        sim = _pid_sim(1, asset)
        runs.append(run_rollout(sim, PIDController(seed=seed), 0.6, init_pos=(0, 0, 1.0), plant=False)["u_target"])
    np.testing.assert_array_equal(runs[0], runs[1])
    assert np.abs(runs[0] - runs[2]).max() > 1e-4
    sim = _pid_sim(1, asset)
    clean = run_rollout(sim, PIDController(obs_noise_std=0.0), 0.6, init_pos=(0, 0, 1.0), plant=False)["u_target"]
    assert np.all(clean[1:80] == np.float32(PAPER.aerial_u))  # truth: level descent at the baseline


# ------------------------------------------------------------------------------------------------
# config, files, command line


def test_gain_struct_matches_config():
    from warphop.kernels.pid import PIDGains

    assert set(GAIN_KEYS) == set(PIDGains.vars.keys())
    assert (PAPER.contact_on_z, PAPER.contact_off_z, PAPER.pulse_u, PAPER.pulse_s, PAPER.aerial_u) == (
        0.291,
        0.295,
        0.90,
        0.15,
        0.15,
    )
    assert (PAPER.rate_kp, PAPER.rate_ki, PAPER.rate_kd, PAPER.yaw_kp, PAPER.yaw_ki, PAPER.yaw_kd) == (
        1.8,
        0.5,
        0.05,
        3.0,
        0.5,
        0.05,
    )
    assert (
        PAPER.landing_kp,
        PAPER.landing_kv,
        PAPER.deadband_m,
        PAPER.speed_limit,
        PAPER.tilt_per_speed,
        PAPER.att_gain,
        PAPER.corr_limit,
        PAPER.landing_ttc,
        PAPER.final_ttc,
        PAPER.tilt_limit_deg,
    ) == (1.2, 0.65, 0.05, 0.6, 5.0, 5.0, 200.0, 0.55, 0.06, 7.0)


def test_gains_file_round_trip_and_errors(tmp_path):
    path = tmp_path / "g.json"
    cfg = PAPER.replace(pulse_u=0.8, rate_kp=2.0)
    save_gains(path, cfg, meta={"by": "test"})
    assert load_gains(path) == cfg
    doc = json.loads(path.read_text())
    for bad, match in (
        (dict(doc, gains={**doc["gains"], "bogus": 1.0}), "gains.bogus"),
        (dict(doc, gains={**doc["gains"], "pulse_u": float("nan")}), "gains.pulse_u"),
        (dict(doc, gains={**doc["gains"], "pulse_u": "high"}), "gains.pulse_u"),
        (dict(doc, gains={**doc["gains"], "aerial_u": 1.5}), "aerial_u"),
        (dict(doc, gains={**doc["gains"], "contact_on_z": 0.3}), "contact_on_z"),
        ({"gains": {}}, "format"),
    ):
        path.write_text(json.dumps(bad))
        with pytest.raises(ValueError, match=match) as e:
            load_gains(path)
        assert str(path) in str(e.value)
    path.write_text("{not json")
    with pytest.raises(ValueError, match="JSON"):
        load_gains(path)
    with pytest.raises(ValueError, match="no such file"):
        load_gains(tmp_path / "missing.json")


def test_cli_simulate_pid_at_200hz(tmp_path, capsys):
    gains = tmp_path / "g.json"
    save_gains(gains, PAPER)
    out = tmp_path / "t.npz"
    assert (
        cli_main(
            [
                "simulate",
                "--controller",
                f"pid:{gains}",
                "--duration",
                "0.5",
                "--target",
                "0",
                "0",
                "1.2",
                "--out",
                str(out),
                "--json",
                "--seed",
                "2",
            ]
        )
        == 0
    )
    summary = json.loads(capsys.readouterr().out)
    assert summary["meta"]["dt"] == 0.005 and summary["meta"]["substeps"] == 4
    assert summary["meta"]["controller"] == f"pid:{gains}"
    arr = np.load(out)
    assert arr["t"].shape == (101,) and arr["t"][1] == pytest.approx(0.005)
    assert cli_main(["simulate", "--controller", f"pid:{tmp_path / 'nope.json'}", "--duration", "0.1"]) == 2
    assert "nope.json" in capsys.readouterr().err
    assert cli_main(["simulate", "--controller", "pid", "--backend", "newton", "--duration", "0.1"]) == 2


# ------------------------------------------------------------------------------------------------
# differentiable rollouts of the relaxed controller (warphop pid-tune, docs/pid.md)

from warphop.kernels.pid_loss import terminal_loss  # noqa: E402
from warphop.pid.config import RelaxConfig  # noqa: E402
from warphop.pid.diff import PIDClosedLoop, LossConfig, make_pid_simulator  # noqa: E402

# Segments with a fixed contact mode of the simulator (across a touchdown or lift-off the discrete
# map's gradient omits the event-time sensitivity, docs/dynamics.md), together exercising every
# part of the phase logic; the relaxed controller at temperature 0.5.
SEGMENTS = {
    # descent with a horizontal offset through the 0.55 s landing window: attitude and landing gains
    "descent": (
        0.56,
        dict(
            init_pos=(0.3, -0.2, 2.0),
            target=(0.0, 0.0, 1.25),
            init_quat_wxyz=(0.999, 0.03, -0.02, 0.01),
            init_omega=(0.2, -0.1, 0.1),
        ),
        None,
        {},
        (5.0, -3.0, 10.0),
        ("aerial_u", "landing_ttc", "landing_kp", "landing_kv", "att_gain", "rate_kp", "rate_kd"),
    ),
    # touchdown detection, stance and the rebound trigger within one stance, the leg already
    # compressed so the simulator's contact set does not change (motor delay 0 so the commands act
    # within the 45 ms). The stance collective is not checked: at 0 it sits on the PWM clip's kink.
    "stance": (
        0.045,
        dict(
            init_pos=(0.02, 0.0, 0.2935),
            init_vel=(0.0, 0.0, -2.5),
            target=(0.0, 0.0, 1.2),
            init_leg=(0.0015, 2.5),
            init_memory=dict(z_max=1.17),
        ),
        0,
        dict(pulse_s=0.01),
        (5.0, -3.0, 200.0),
        ("contact_on_z", "rebound_vz", "pulse_u"),
    ),
    # the end of a rebound pulse in flight
    "pulse": (
        0.2,
        dict(
            init_pos=(0.05, 0.0, 0.5),
            init_vel=(0.1, 0.0, 2.0),
            target=(0.0, 0.0, 1.2),
            init_quat_wxyz=(1, 0.01, -0.01, 0.0),
            init_omega=(0.1, 0.2, 0.0),
            init_memory=dict(air=0.0, pulse=1.0, t_pulse=0.1),
        ),
        None,
        {},
        (5.0, -3.0, 10.0),
        ("pulse_u", "pulse_s", "aerial_u", "rate_kp", "rate_kd"),
    ),
}
EPS_SCALE = {"stance_u": 1.0, "rebound_vz": 1.0}
"""Finite-difference step scale of gains whose paper value is 0 (else the value itself)."""


def _fd_check(name, rel=0.01, tol=0.08):
    horizon, batch, delay, base_kw, c_v, keys = SEGMENTS[name]
    base = PAPER.replace(**base_kw)
    cfgs, eps = [base], {}
    for k in GAIN_KEYS:
        v = getattr(base, k)
        eps[k] = rel * max(abs(v), EPS_SCALE.get(k, 0.01))
        cfgs += [base.replace(**{k: v + eps[k]}), base.replace(**{k: v - eps[k]})]
    n = len(cfgs)
    sim = make_pid_simulator(n)
    if delay is not None:
        sim.model.set_motor_delay(delay)
    # no failure constant in the loss (a segment completes no hop): the energy term (zero without
    # a hop cycle) and the pose functional remain, so the finite differences stay clean
    cl = PIDClosedLoop(
        sim,
        int(round(horizon / sim.dt)),
        loss=LossConfig(w_failure=0.0),
        relax=RelaxConfig(temperature=0.5),
        obs_noise_std=0.0,
        requires_grad=True,
    )
    cl.set_batch(**batch)

    def pose(ro, st):  # a functional of the final pose and velocity
        wp.launch(
            terminal_loss,
            dim=ro.n,
            inputs=[st.body_p, st.body_v, wp.vec3(30.0, -20.0, 5.0), wp.vec3(*c_v)],
            outputs=[ro.loss_env, ro.loss],
        )

    cl.set_gains(cfgs)
    cl.forward(tape=False, extra_loss=pose)
    L = cl.loss_env.numpy().astype(np.float64)
    cl.set_gains(base)
    cl.forward(tape=True, extra_loss=pose)
    cl.backward()
    g = cl.gains_grad()
    for k in GAIN_KEYS:
        assert np.all(np.isfinite(g[k])), k
        np.testing.assert_allclose(g[k], g[k][0], rtol=1e-4, atol=1e-9)  # identical envs, identical grads
    for k in keys:
        j = GAIN_KEYS.index(k)
        fd = (L[1 + 2 * j] - L[2 + 2 * j]) / (2 * eps[k])
        an = float(g[k][0]) * n  # d(batch mean)/d(gain of env 0) = dL_0/dg / n
        assert abs(fd) > 1e-3, (name, k, fd)
        assert abs(an - fd) < tol * abs(fd), (name, k, an, fd)
    return cl


def test_gradients_match_finite_differences_in_descent():
    cl = _fd_check("descent")
    d = cl.debug.numpy()[0]
    assert d["landing"] > 0.99 and np.linalg.norm(d["tilt_cmd"]) > 0.5  # ends inside the landing window


def test_gradients_match_finite_differences_in_stance():
    cl = _fd_check("stance")
    foot = np.array([s.foot_p.numpy()[0, 2] for s in cl.states[1:]])
    assert foot.max() < 1e-5  # the foot stays on the ground: one contact mode


def test_gradients_match_finite_differences_at_the_pulse_end():
    _fd_check("pulse")


def test_relaxed_controller_tends_to_the_exact_one():
    """The relaxed rollout's loss approaches the exact controller's as the temperature falls, and a
    second backward gives the same gradient (gradients are zeroed, not accumulated)."""
    n = 4
    rng = np.random.default_rng(3)
    sim = make_pid_simulator(n)
    cl = PIDClosedLoop(sim, 400, relax=RelaxConfig(), obs_noise_std=0.0, requires_grad=True)
    cl.set_batch(
        np.c_[rng.uniform(-0.1, 0.1, (n, 2)), rng.uniform(0.9, 1.3, n)], np.c_[np.zeros((n, 2)), rng.uniform(1.1, 1.4, n)]
    )
    cl.set_temperature(0.0)
    exact = cl.forward(tape=False)
    gaps = []
    for T in (1.0, 0.1, 0.01):
        cl.set_temperature(T)
        gaps.append(abs(cl.forward(tape=False) - exact))
    assert gaps[2] < gaps[0] and gaps[2] < 0.02 * exact
    cl.set_temperature(0.3)
    grads = []
    for _ in range(2):
        cl.forward(tape=True)
        cl.backward()
        grads.append(cl.gains_grad()["pulse_u"].copy())
    np.testing.assert_array_equal(grads[0], grads[1])
    assert np.all(grads[0] != 0)
