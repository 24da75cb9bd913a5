"""Deployment stack (paper §II-M, docs/deployment.md): sensor models, ESKF against ground truth, delayed-update replay,
spring reconstruction, the PID stack's estimator, the estimated closed loop and its protocols."""

import json
import pathlib

import numpy as np
import pytest
import warp as wp

import warphop
from warphop.controllers import ControllerSpecError, ScriptedHopController, Controller
from warphop.estimation import (
    EskfConfig,
    EstimatedController,
    ErrorStateKF,
    Imu,
    ImuConfig,
    LowPass,
    MocapConfig,
    MotionCapture,
    calibrate_biases,
    compression_from_pose,
    estimation_errors,
    interpolate_truth,
)
from warphop.estimation.so3 import quat_angle, quat_exp, quat_from_euler, quat_mul, quat_to_rot
from warphop.rollout import run_rollout
from warphop.trajectory import Recorder

G = np.array([0.0, 0.0, -9.81])


def _run(sim, ctrl, steps, target=(0.0, 0.0, 1.3), **reset):
    """Closed loop with any reset arguments (run_rollout has no omega); returns trajectory arrays."""
    s0, s1 = sim.state(), sim.state()
    sim.reset(s0, **reset)
    c = sim.control()
    ctrl.set_target(np.tile(np.asarray(target, np.float32), (sim.num_envs, 1)))
    ctrl.reset(sim, s0, c)
    tgt = wp.array(np.tile(np.asarray(target, np.float32), (sim.num_envs, 1)), dtype=wp.vec3)
    rec = Recorder(steps, sim.num_envs, sim.dt)
    rec.record(0, s0, c.u_target, tgt)
    for t in range(steps):
        ctrl.compute(sim, s0, t, c)
        sim.step(s0, s1, c)
        s0, s1 = s1, s0
        rec.record(t + 1, s0, c.u_target, tgt)
    return rec.arrays()


@pytest.fixture(scope="module")
def hopping():
    """Scripted hopping toward 1.3 m for 4 s, 2 environments, the stack in monitor mode (default
    sensor noise, 1 % capture dropouts, 10 ms latency, 16 g accelerometer saturation)."""
    sim = warphop.Simulator(num_envs=2)
    ctrl = EstimatedController(ScriptedHopController(1.3), mode="monitor", seed=0)
    arrays = run_rollout(sim, ctrl, 4.0, init_pos=(0.0, 0.0, 1.0), plant=False)
    return sim, ctrl, arrays, ctrl.history()


# ---------------------------------------------------------------------------- sensors
def test_truth_interpolation_integrates_back_to_the_next_state():
    """Integrating the synthetic gyro and accelerometer over a step lands exactly on the next state."""
    rng = np.random.default_rng(3)
    n, dt, m = 4, 0.01, 2
    q0 = quat_from_euler(rng.uniform(-1, 1, (n, 3)))
    w = rng.uniform(-5, 5, (n, 3))
    q1 = quat_mul(q0, quat_exp(w * dt))
    prev = {"p": rng.standard_normal((n, 3)), "v": rng.standard_normal((n, 3)), "q": q0}
    cur = {"p": prev["p"] + 0.01 * rng.standard_normal((n, 3)), "v": prev["v"] + rng.standard_normal((n, 3)), "q": q1}
    tt = interpolate_truth(prev, cur, dt, m, G)
    q, v = q0.copy(), prev["v"].copy()
    h = dt / m
    for j in range(m):
        qm = quat_mul(q, quat_exp(0.5 * h * tt.omega_b[j]))
        v = v + (np.einsum("nij,nj->ni", quat_to_rot(qm), tt.f_b[j]) + G) * h
        q = quat_mul(q, quat_exp(h * tt.omega_b[j]))
    np.testing.assert_allclose(quat_angle(q, q1), 0.0, atol=1e-7)
    np.testing.assert_allclose(v, cur["v"], atol=1e-12)
    np.testing.assert_allclose(tt.p[-1], cur["p"], atol=1e-12)
    np.testing.assert_allclose(quat_angle(tt.q[-1], q1), 0.0, atol=1e-7)


def test_imu_noise_bias_and_calibration():
    """Per-sample noise is density * sqrt(rate); the 400-sample calibration recovers the turn-on bias."""
    cfg = ImuConfig(gyro_bias_std=0.3, accel_bias_std=0.5)
    n = 64
    imu = Imu(cfg, n, np.random.default_rng(0))
    b_g, b_a = imu.gyro_bias.copy(), imu.accel_bias.copy()
    assert np.std(b_g) > 0.1  # biases were drawn
    gyro, accel = imu.stationary(G)
    assert gyro.shape == (400, n, 3)
    sg = cfg.gyro_noise_density * np.sqrt(cfg.rate_hz)
    assert np.std(gyro - gyro.mean(0)) == pytest.approx(sg, rel=0.1)
    bg_hat, ba_hat = calibrate_biases(gyro, accel, G)
    # residual: noise / sqrt(400) plus 2 s of bias random walk
    assert np.max(np.abs(bg_hat - b_g)) < 5 * sg / 20 + 5 * cfg.gyro_bias_walk * np.sqrt(2.0)
    sa = cfg.accel_noise_density * np.sqrt(cfg.rate_hz)
    assert np.max(np.abs(ba_hat - b_a)) < 5 * sa / 20 + 5 * cfg.accel_bias_walk * np.sqrt(2.0)
    assert np.max(np.abs(b_a)) > 0.5  # the calibration removed something that mattered


def test_imu_saturates_at_full_scale():
    imu = Imu(ImuConfig(), 2, np.random.default_rng(0))
    _, accel, _ = imu.sample(0.0, np.zeros((2, 3)), np.array([[0, 0, 300.0], [0, 0, 9.81]]))
    assert accel[0, 2] == pytest.approx(16 * 9.81) and imu.saturated(accel).tolist() == [True, False]


def test_mocap_latency_dropouts_and_seed():
    """Captures arrive latency ticks after their stamp; the dropout rate matches; one seed, one stream."""
    cfg = MocapConfig(latency_s=0.015, dropout_prob=0.1)
    n = 500

    def stream(seed):
        mc = MotionCapture(cfg, n, np.random.default_rng(seed))
        out = []
        for k in range(40):
            mc.capture(k, k * 0.005, np.zeros((n, 3)), np.tile([1.0, 0, 0, 0], (n, 1)))
            out.append(mc.arrivals(k))
        return out

    a, b, c = stream(1), stream(1), stream(2)
    assert all(len(x) == 0 for x in a[:3]) and all(s.stamp == k - 3 for k in range(3, 40) for s in a[k])
    frac = 1 - np.mean([s.mask.mean() for k in range(3, 40) for s in a[k]])
    assert frac == pytest.approx(0.1, abs=0.02)
    np.testing.assert_array_equal(a[10][0].p, b[10][0].p)
    assert not np.array_equal(a[10][0].p, c[10][0].p)
    assert np.std(a[10][0].p) == pytest.approx(cfg.pos_noise_std, rel=0.1)


def test_bad_config_names_the_field():
    with pytest.raises(ValueError, match=r"MocapConfig.dropout_prob"):
        MocapConfig(dropout_prob=1.5).validate()
    with pytest.raises(ValueError, match=r"ImuConfig.calibration_samples"):
        ImuConfig(calibration_samples=0).validate()
    with pytest.raises(ValueError, match=r"ImuConfig.rate_hz"):
        EstimatedController("scripted", imu=ImuConfig(rate_hz=150.0), mocap=MocapConfig(rate_hz=150.0)).reset(
            warphop.Simulator(), warphop.Simulator().state(), warphop.Simulator().control()
        )


# ---------------------------------------------------------------------------- ESKF vs truth
def test_eskf_tracks_truth_in_nominal_hopping(hopping):
    """The issue's check: position < 5 mm RMS, attitude < 1 deg RMS over scripted hopping."""
    _, ctrl, arrays, hist = hopping
    assert len([1 for k in range(1, len(arrays["t"])) if arrays["contact"][k, 0] and not arrays["contact"][k - 1, 0]]) >= 3
    e = estimation_errors(arrays, hist)
    assert e["pos_rms_m"] < 0.005, e
    assert e["att_rms_deg"] < 1.0, e
    assert e["vel_rms_mps"] < 0.2, e
    assert e["contact_agreement"] > 0.98, e
    assert not ctrl.stack.safety.tripped.any()  # nominal hopping never trips the supervisor
    # stance saturates the 16 g accelerometer: the filter must still hold position through it
    stance = arrays["qs"][:-1] > 0.04
    assert stance.any()
    err = np.linalg.norm(hist["est_p"] - arrays["p"][:-1], axis=-1)
    assert err[stance].max() < 0.02


def test_eskf_attitude_through_tumbling_flight():
    """Free flight with body rates up to 6 rad/s and tilts past 90 deg: attitude < 1 deg RMS."""
    sim = warphop.Simulator(num_envs=3)
    ctrl = EstimatedController("constant:0.5", mode="monitor", seed=1)
    arrays = _run(
        sim,
        ctrl,
        80,
        pos=(0.0, 0.0, 3.0),
        omega=np.array([[2, -1.5, 3], [0, 0, 6], [-3, 2, 1.0]]),
        quat_wxyz=quat_from_euler(np.array([[0.3, 0, 0], [0, 0.2, 0], [0, 0, 1.0]])),
    )
    tilt = np.degrees(np.arccos(np.clip(1 - 2 * (arrays["q"][..., 1] ** 2 + arrays["q"][..., 2] ** 2), -1, 1)))
    assert tilt.max() > 90
    e = estimation_errors(arrays, ctrl.history())
    assert e["att_rms_deg"] < 1.0 and e["pos_rms_m"] < 0.005 and e["omega_rms_radps"] < 0.05, e


# ---------------------------------------------------------------------------- replay
def _sensor_streams(arrays, n_ticks_per_step=2, seed=0):
    """IMU samples and noisy captures along a recorded trajectory (tick k = 1..K)."""
    rng = np.random.default_rng(seed)
    imu = Imu(ImuConfig(), arrays["p"].shape[1], rng)
    dt = float(arrays["t"][1] - arrays["t"][0])
    steps = len(arrays["t"]) - 1
    ticks = []
    for s in range(steps):
        prev = {"p": arrays["p"][s].astype(float), "v": arrays["v"][s].astype(float), "q": arrays["q"][s].astype(float)}
        cur = {
            "p": arrays["p"][s + 1].astype(float),
            "v": arrays["v"][s + 1].astype(float),
            "q": arrays["q"][s + 1].astype(float),
        }
        tt = interpolate_truth(prev, cur, dt, n_ticks_per_step, G)
        for j in range(n_ticks_per_step):
            g, a, _ = imu.sample(0.0, tt.omega_b[j], tt.f_b[j])
            pm = tt.p[j] + 5e-4 * rng.standard_normal(tt.p[j].shape)
            qm = quat_mul(tt.q[j], quat_exp(0.0035 * rng.standard_normal(tt.p[j].shape)))
            ticks.append((g, a, pm, qm, rng.random(pm.shape[0]) > 0.05))
    return ticks, imu, dt / n_ticks_per_step


def test_delayed_replay_equals_on_time_filter(hopping):
    """Poses delivered 1-4 ticks late and out of order, replayed from the buffer, give the same
    filter as poses fused at their capture tick, to float64 round-off; fusing them on arrival as
    if current (no replay) does not."""
    _, _, arrays, _ = hopping
    sub = {k: arrays[k][:121] for k in ("t", "p", "v", "q")}  # 1.2 s: flight, touchdown, stance
    ticks, imu, h = _sensor_streams(sub)
    n = sub["p"].shape[1]
    cfg = EskfConfig()
    from warphop.estimation.sensors import MocapSample

    filters = [ErrorStateKF(cfg, n, h, G, accel_range=16 * 9.81) for _ in range(3)]
    for f in filters:
        f.initialize(0, sub["p"][0], sub["q"][0])
    rng = np.random.default_rng(7)
    late: dict[int, list] = {}
    quiet = lambda k: (k // 25) % 2 == 1 and k % 25 >= 20  # noqa: E731  (5-tick capture gaps)
    checked = 0
    for k, (g, a, pm, qm, ok) in enumerate(ticks, start=1):
        for f in filters:
            f.propagate(k, g, a)
        capture = ok & (not quiet(k))
        if capture.any():
            filters[0].fuse([MocapSample(k, pm, qm, capture)])
            for d in np.unique(delay := rng.integers(1, 5, n)):
                late.setdefault(k + int(d), []).append(MocapSample(k, pm, qm, capture & (delay == d)))
        arrived = late.pop(k, [])
        filters[1].fuse(arrived)
        filters[2].fuse([MocapSample(k, s.p, s.q, s.mask) for s in arrived])  # stamped on arrival: no replay
        if quiet(k) and k % 25 == 24:  # every pose so far has arrived everywhere
            np.testing.assert_allclose(filters[1].x, filters[0].x, rtol=0, atol=1e-10)
            np.testing.assert_allclose(filters[1].P, filters[0].P, rtol=0, atol=1e-12)
            checked += 1
    assert checked >= 4
    naive_err = np.abs(filters[2].x[:, 0:6] - filters[0].x[:, 0:6]).max()
    assert naive_err > 1e-4, naive_err  # the check above would notice a filter that ignores the stamps


def test_replay_rejects_poses_older_than_the_buffer():
    f = ErrorStateKF(EskfConfig(buffer_s=0.02), 1, 0.005, G)
    f.initialize(0, np.zeros((1, 3)), np.array([[1.0, 0, 0, 0]]))
    for k in range(1, 10):
        f.propagate(k, np.zeros((1, 3)), -G[None])
    from warphop.estimation.sensors import MocapSample

    acc, rej, stale = f.fuse([MocapSample(2, np.zeros((1, 3)), np.array([[1.0, 0, 0, 0]]), np.array([True]))])
    assert stale.tolist() == [True] and not acc.any()
    with pytest.raises(ValueError, match="future"):
        f.fuse([MocapSample(12, np.zeros((1, 3)), np.array([[1.0, 0, 0, 0]]), np.array([True]))])


# ---------------------------------------------------------------------------- spring state
def test_spring_geometry_matches_the_simulator(hopping):
    """q_s = f - z / R_zz from the TRUE pose equals the simulator's leg compression in stance (to
    the contact penetration), and from the estimated pose within 2 mm RMS; contact z < 0.295 m."""
    sim, _, arrays, hist = hopping
    f, qmax = sim.asset.foot_offset, sim.asset.joint_upper
    T, N = arrays["qs"].shape
    geo = compression_from_pose(arrays["p"][..., 2].reshape(-1), arrays["q"].reshape(-1, 4), f, qmax).reshape(T, N)
    assert arrays["qs"].max() > 0.04
    np.testing.assert_allclose(geo, arrays["qs"], atol=2.5e-3)
    e = estimation_errors(arrays, hist)
    assert e["qs_rms_m"] < 0.002, e
    # the rate is a backward difference over the control period: lag of half a step in a 54 ms stance
    assert e["qsd_rms_mps"] < 0.5, e
    tilted = quat_from_euler(np.array([[0.3, 0.0, 0.0]]))
    assert compression_from_pose(np.array([0.22]), tilted, f, qmax)[0] == pytest.approx(f - 0.22 / np.cos(0.3))
    assert compression_from_pose(np.array([0.1]), tilted, f, qmax)[0] == pytest.approx(qmax)  # joint stop
    assert compression_from_pose(np.array([0.29]), tilted, f, qmax)[0] == 0.0  # tilted: foot off the ground


@pytest.mark.parametrize("tilt", [0.0, 0.2])
def test_spring_rate_difference_and_velocity(tilt):
    """A stance q_s(t) = A sin(w t): the backward difference lags by half a period; the geometric
    derivative from v_z and the body rate is exact."""
    from warphop.estimation import SpringEstimator

    f, A, w, dt = 0.295, 0.05, 59.0, 0.01
    q = quat_from_euler(np.array([[tilt, 0.0, 0.0]]))
    rzz = np.cos(tilt)
    est = {s: SpringEstimator(1, f, 0.08, f, rate_source=s) for s in ("difference", "velocity")}
    errs = {s: [] for s in est}
    for k in range(1, 6):
        t = k * dt
        qs, qd = A * np.sin(w * t), A * w * np.cos(w * t)
        z, vz = np.array([(f - qs) * rzz]), np.array([-qd * rzz])
        for s, e in est.items():
            q_s, qd_s, c = e.update(z, q, dt, vz, np.zeros((1, 3)))
            assert q_s[0] == pytest.approx(qs, abs=1e-12) and c[0] == 1.0
            if k > 1:
                errs[s].append(abs(qd_s[0] - qd))
    assert max(errs["velocity"]) < 1e-9
    assert max(errs["difference"]) > 0.3  # A w^2 dt / 2 ~ 0.9 m/s near the turning point


# ---------------------------------------------------------------------------- PID estimator
@pytest.mark.parametrize("freq, lo, hi", [(5.0, 0.98, 1.0), (40.0, 0.70, 0.715), (90.0, 0.0, 0.35)])
def test_pid_lowpass_gain(freq, lo, hi):
    """The 40 Hz low-pass at 200 Hz: unity well below, 1/sqrt(2) at the cut-off, attenuating above."""
    dt = 0.005
    lp = LowPass(40.0, dt, (1,))
    t = np.arange(4000) * dt
    y = np.array([lp(np.array([np.sin(2 * np.pi * freq * tk)]))[0] for tk in t])
    gain = np.sqrt(2) * np.std(y[2000:])
    assert lo <= gain <= hi


def test_pid_estimator_tracks_truth(hopping):
    """The PID stack's own filters (3 position-velocity KFs, 3 angle filters) on the same hopping."""
    _, _, arrays, hist = hopping
    T = len(hist["pid_p"])
    err = np.linalg.norm(hist["pid_p"] - arrays["p"][:T], axis=-1)
    att = np.degrees(quat_angle(hist["pid_q"], arrays["q"][:T]))
    assert np.sqrt(np.mean(err**2)) < 0.005
    assert np.sqrt(np.mean(att**2)) < 1.0
    vel = np.linalg.norm(hist["pid_v"] - arrays["v"][:T], axis=-1)
    assert np.sqrt(np.mean(vel**2)) < 0.4


# ---------------------------------------------------------------------------- closed loop
class _ObsConsumer(Controller):
    """A fake policy: records observations, returns a_t = 0.1 * (t mod 5) - 0.2 on every motor."""

    name = "fake-policy"

    def reset(self, sim, state, control):
        super().reset(sim, state, control)
        self.obs, self.actions = [], []

    def compute_from_obs(self, obs):
        o = obs.numpy() if hasattr(obs, "numpy") else np.asarray(obs)
        self.obs.append(np.array(o))
        a = np.full((o.shape[0], 4), 0.1 * (len(self.actions) % 5) - 0.2)
        self.actions.append(a)
        return a


def test_observation_protocol_builds_o_t_from_estimates():
    """compute_from_obs gets the 37-d o_t of the estimates with the five previous actions, and its
    action becomes u_target = clip(0.5 a + 0.5, 0, 1)."""
    sim = warphop.Simulator(num_envs=2)
    inner = _ObsConsumer()
    ctrl = EstimatedController(inner, seed=0)
    arrays = run_rollout(sim, ctrl, 0.12, init_pos=(0.0, 0.0, 1.0), target=(0.5, 0.0, 1.3), plant=False)
    hist = ctrl.history()
    assert ctrl.protocol == "obs" and len(inner.obs) == 12
    for k in range(12):
        o = inner.obs[k]
        assert o.shape == (2, 37)
        np.testing.assert_allclose(o[:, 13], hist["est_p"][k][:, 2], atol=1e-6)
        np.testing.assert_allclose(o[:, 6:10], hist["est_q"][k], atol=1e-6)
        np.testing.assert_allclose(o[:, 15], hist["est_qs"][k], atol=1e-6)
        R = quat_to_rot(hist["est_q"][k])
        np.testing.assert_allclose(o[:, 0:3], np.einsum("nji,nj->ni", R, hist["est_v"][k]), atol=1e-5)
        np.testing.assert_allclose(o[:, 10:13], np.einsum("nji,nj->ni", R, np.array([0.5, 0, 1.3]) - hist["est_p"][k]), atol=1e-5)
        past = [inner.actions[j] if j >= 0 else np.zeros((2, 4)) for j in range(k - 5, k)]
        np.testing.assert_allclose(o[:, 17:37], np.concatenate(past, axis=1), atol=1e-7)
        np.testing.assert_allclose(arrays["u_target"][k + 1], np.clip(0.5 * inner.actions[k] + 0.5, 0, 1), atol=1e-6)
    assert np.abs(hist["est_p"][-1] - arrays["p"][11]).max() < 0.005  # estimates, not truth copies
    assert np.abs(hist["est_p"][-1] - arrays["p"][11]).max() > 0


def test_controller_without_protocol_is_refused():
    class Blind(Controller):
        name = "blind"

        def compute(self, sim, state, t, control):
            pass

    with pytest.raises(ControllerSpecError, match="cannot run on estimated state"):
        EstimatedController(Blind())

    class NeedsThrust(Blind):
        state_inputs = ("body_p", "rotor_thrust")

    with pytest.raises(ControllerSpecError, match="rotor_thrust"):
        EstimatedController(NeedsThrust())


def test_scripted_hopping_sustained_on_estimated_state():
    """The scripted hopper on estimated state (shadow-State protocol) hops like it does on truth."""
    from warphop import metrics

    out = {}
    for mode in ("truth", "estimated"):
        sim = warphop.Simulator(num_envs=2)
        c = ScriptedHopController(1.3)
        ctrl = c if mode == "truth" else EstimatedController(c, seed=3)
        a = run_rollout(sim, ctrl, 6.0, init_pos=(0.0, 0.0, 1.0), plant=False)
        out[mode] = [[h for _, h in metrics.apexes(a["t"], a["p"][:, i, 2], a["contact"][:, i])] for i in range(2)]
        if mode == "estimated":
            assert ctrl.protocol == "state" and not ctrl.stack.safety.tripped.any()
            assert estimation_errors(a, ctrl.history())["pos_rms_m"] < 0.005
    for i in range(2):
        assert len(out["estimated"][i]) >= 4
        assert abs(np.mean(out["estimated"][i]) - np.mean(out["truth"][i])) < 0.1


def test_simulate_estimated_cli(tmp_path, capsys):
    """warphop simulate --estimated wraps the controller, saves estimates beside truth, reports errors."""
    from warphop.cli import main
    from warphop.trajectory import load_trajectory

    out = tmp_path / "est.npz"
    rc = main(
        [
            "simulate",
            "--estimated",
            "--controller",
            "scripted",
            "--duration",
            "1.0",
            "--num-envs",
            "2",
            "--seed",
            "4",
            "--out",
            str(out),
            "--json",
        ]
    )
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    est = summary["estimation"]
    assert est["pos_rms_m"] < 0.005 and est["att_rms_deg"] < 1.0 and est["protocol"] == "state"
    assert summary["meta"]["estimated"] is True and summary["meta"]["controller"] == "estimated(scripted:1.3)"
    arrays, _ = load_trajectory(out)
    assert arrays["est_p"].shape == arrays["p"].shape and np.isnan(arrays["est_p"][-1]).all()
    assert np.abs(arrays["est_p"][:-1] - arrays["p"][:-1]).max() < 0.02


def test_shipped_onnx_policy_hops_on_estimated_state():
    """The shipped policy, from ONNX at 100 Hz, keeps hopping on ESKF estimates (needs the lead's
    exported policy; skipped until assets/policy/ppo_hopper.onnx exists)."""
    onnx = pathlib.Path(__file__).resolve().parents[1] / "assets" / "policy" / "ppo_hopper.onnx"
    if not onnx.is_file():
        pytest.skip(f"no shipped ONNX policy at {onnx.name}")
    from warphop import metrics

    sim = warphop.Simulator(num_envs=1)
    ctrl = EstimatedController(f"onnx:{onnx}", seed=0)
    a = run_rollout(sim, ctrl, 6.0, init_pos=(0.0, 0.0, 1.0), target=(0.0, 0.0, 1.3), plant=False)
    assert ctrl.protocol == "obs" and ctrl.period == 1 and not ctrl.stack.safety.tripped.any()
    ap = [(t, h) for t, h in metrics.apexes(a["t"], a["p"][:, 0, 2], a["contact"][:, 0]) if t > 2.0]
    assert len(ap) >= 2 and all(abs(h - 1.3) < 0.25 for _, h in ap), ap
    assert a["p"][:, 0, 2].min() > 0.05


def test_policy_controller_runs_on_estimates_through_compute_from_obs():
    """The lead's PolicyController (warphop.rl.policy) plugs into the observation protocol: a tiny
    deterministic actor sees the estimated o_t (torch) at 100 Hz, and its clipped action is the PWM."""
    torch = pytest.importorskip("torch")
    pytest.importorskip("tensordict")
    from warphop.rl.policy import PolicyController

    seen = []

    def actor(o):
        o = torch.as_tensor(o)
        seen.append(o.clone())
        return torch.tanh(o[:, 13:14] - 1.0).repeat(1, 4)  # a function of the estimated height

    sim = warphop.Simulator(num_envs=2)
    ctrl = EstimatedController(PolicyController(actor, "tiny"), seed=0)
    arrays = run_rollout(sim, ctrl, 0.2, init_pos=(0.0, 0.0, 1.0), plant=False)
    hist = ctrl.history()
    assert ctrl.protocol == "obs" and ctrl.period == 1 and len(seen) == 20
    assert seen[0].shape == (2, 37) and seen[0].dtype == torch.float32
    np.testing.assert_allclose(seen[5][:, 13].numpy(), hist["est_p"][5][:, 2], atol=1e-6)
    u = np.clip(0.5 * np.tanh(hist["est_p"][5][:, 2] - 1.0) + 0.5, 0, 1)
    np.testing.assert_allclose(arrays["u_target"][6, :, 0], u, atol=1e-5)
    np.testing.assert_allclose(
        seen[6][:, 33:37].numpy(), np.tanh(seen[5][:, 13:14].numpy() - 1.0).repeat(4, 1), atol=1e-6
    )  # a_{t-1} in the history


def test_experiment_smoke(tmp_path):
    """experiments/estimated_vs_truth.py --test writes its table and figure; the scripted hopper
    sustains hopping on both truth and estimates."""
    import importlib.util

    path = pathlib.Path(__file__).resolve().parents[1] / "experiments" / "estimated_vs_truth.py"
    spec = importlib.util.spec_from_file_location("estimated_vs_truth", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.main(["--test", "--out-dir", str(tmp_path)]) == 0
    res = json.loads((tmp_path / "estimated_vs_truth.json").read_text())
    assert (tmp_path / "estimated_vs_truth.png").stat().st_size > 10_000
    rows = {r["state"]: r for r in res["rows"]}
    assert set(rows) == {"truth", "estimated"}
    assert rows["truth"]["sustained_fraction"] == 1.0 and rows["estimated"]["sustained_fraction"] == 1.0
    assert rows["estimated"]["pos_rms_m"] < 0.005 and rows["estimated"]["safety_trips"] == 0
    assert abs(rows["estimated"]["power_mean_W"] - rows["truth"]["power_mean_W"]) < 0.2 * rows["truth"]["power_mean_W"]


def test_pid_hops_on_its_own_estimator():
    """The paper's PID (200 Hz) runs unchanged on the shadow State filled by its own estimator
    (§III-A) and hops like it does on truth; its synthetic observation noise is switched off."""
    from warphop import metrics
    from warphop.controllers import parse_controller

    sim = warphop.Simulator(num_envs=2, config=warphop.SimConfig(control_dt=0.005))
    inner = parse_controller("pid")
    ctrl = EstimatedController(inner, seed=2)
    assert ctrl.protocol == "state" and ctrl.source == "pid" and inner.obs_noise_std == 0.0
    a = run_rollout(sim, ctrl, 5.0, init_pos=(0.0, 0.0, 1.0), target=(0.0, 0.0, 1.3), plant=False)
    assert ctrl.period == 1 and not ctrl.stack.safety.tripped.any()
    for i in range(2):
        ap = [h for t, h in metrics.apexes(a["t"], a["p"][:, i, 2], a["contact"][:, i]) if t > 1.0]
        assert len(ap) >= 3 and all(abs(h - 1.3) < 0.15 for h in ap), ap
    e = estimation_errors(a, ctrl.history())
    assert e["pos_rms_m"] < 0.005 and e["att_rms_deg"] < 1.0, e
