"""The hopping env: observation layout and frames, reward terms against hand-computed values,
terminations and time-outs, curriculum, randomisation, determinism, bad actions."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from warphop.env import EnvConfig, HopperEnv, curriculum_difficulty
from warphop.kernels.env import TERM_NAMES
from warphop.observation import OBS_LAYOUT

G = 9.81


def quat_xyzw(axis, angle):
    axis = np.asarray(axis, np.float64) / np.linalg.norm(axis)
    return np.r_[axis * math.sin(angle / 2), math.cos(angle / 2)].astype(np.float32)


def rotmat(q):  # x, y, z, w
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


@pytest.fixture(scope="module")
def env():
    return HopperEnv(EnvConfig(num_envs=4, seed=3, obs_noise_std=0.0))


def place(env, i, p, q, v, w, qs=0.0, qsd=0.0, contact=0.0):
    views = env._views[env._cur]
    ids = torch.tensor([i])
    env.set_state(
        ids,
        torch.tensor(np.array([p]), dtype=torch.float32),
        torch.tensor(np.array([q])),
        torch.tensor(np.array([v]), dtype=torch.float32),
        torch.tensor(np.array([w]), dtype=torch.float32),
    )
    views["leg_q"][i], views["leg_qd"][i], views["contact"][i] = qs, qsd, contact


def test_layout_tiles_37_dims():
    spans = sorted((a, b) for a, b, _ in OBS_LAYOUT.values())
    assert spans[0][0] == 0 and spans[-1][1] == 37
    assert all(b0 == a1 for (_, b0), (a1, _) in zip(spans, spans[1:]))


def test_observation_order_and_frames_on_a_hand_built_state(env):
    q = quat_xyzw([0.3, -0.5, 0.8], 0.7)
    p, v, w = [0.4, -0.2, 1.1], [0.5, -1.0, 2.0], [0.1, 0.2, -0.3]
    place(env, 1, p, q, v, w, qs=0.03, qsd=-0.4, contact=1.0)
    env.target[1] = torch.tensor([1.0, 2.0, 1.3])
    hist = torch.arange(20, dtype=torch.float32) / 20 - 0.5
    env.action_hist[1] = hist
    env._observe()
    o = env.obs[1].numpy()
    R = rotmat(q)
    np.testing.assert_allclose(o[0:3], R.T @ np.array(v), atol=1e-5)  # body-frame velocity
    np.testing.assert_allclose(o[3:6], w, atol=1e-6)  # body rates are stored in the body frame
    np.testing.assert_allclose(o[6:10], [q[3], q[0], q[1], q[2]], atol=1e-6)  # scalar first
    np.testing.assert_allclose(o[10:13], R.T @ (np.array([1.0, 2.0, 1.3]) - p), atol=1e-5)
    np.testing.assert_allclose(o[13:17], [p[2], 1.0, 0.03, -0.4], atol=1e-6)
    np.testing.assert_allclose(o[17:37], hist.numpy(), atol=1e-7)  # oldest first


def test_observation_noise_has_the_configured_std_and_a_seed_fixes_it():
    cfg = EnvConfig(num_envs=256, seed=5, obs_noise_std=0.01)
    a, b = HopperEnv(cfg), HopperEnv(EnvConfig(num_envs=256, seed=5, obs_noise_std=0.0))
    # same seed -> same resets; the difference is the noise alone
    d = (a.obs - b.obs).numpy()
    assert abs(d.std() - 0.01) < 0.0005 and abs(d.mean()) < 0.0005
    c = HopperEnv(cfg)
    assert torch.equal(a.obs, c.obs)


def test_each_reward_term_matches_hand_computed_values(env):
    cfg = env.cfg
    dt = env.dt
    q = quat_xyzw([1.0, 0.5, 0.2], 0.4)
    p, v, w = np.array([0.3, -0.4, 0.9]), np.array([0.2, -0.3, -1.5]), np.array([0.5, -0.2, 0.1])
    tgt = np.array([0.1, 0.2, 1.25])
    place(env, 2, p, q, v, w, contact=0.0)
    env.target[2] = torch.tensor(tgt, dtype=torch.float32)
    a = np.array([0.2, -0.4, 0.6, 0.1], np.float32)
    a_prev = np.array([0.1, -0.1, 0.2, 0.3], np.float32)
    env.action[2] = torch.tensor(a)
    env.action_hist[2, -4:] = torch.tensor(a_prev)
    env.power_hat[2] = 23.5
    env.d_xy_prev[2] = 0.9
    env.compute_reward(env.state)
    got = dict(zip(TERM_NAMES, env.terms[2].tolist()))

    d_xy = np.hypot(*(p[:2] - tgt[:2]))
    x, y, z, qw = q
    yaw = math.atan2(2 * (qw * z + x * y), 1 - 2 * (y * y + z * z))
    tilt = x * x + y * y
    eps = G * p[2] + 0.5 * v[2] ** 2
    want = {
        "survival": dt * 5.0,
        "xy_distance": dt * 15 * math.exp(-d_xy / 0.5),
        "z_distance": dt * 2 * math.exp(-abs(tgt[2] - p[2]) / 0.4),
        "yaw": dt * -7 * yaw**2,
        "attitude": dt * -20 * tilt * (1 + 5 * min(max(1 - p[2], 0), 1)),
        "ang_vel": dt * -0.5 * (w @ w),
        "lazy": 0.0,
        "xy_error": dt * -1.5 * min(d_xy, 1.0),
        "goal": 0.0,
        "lateral_vel": dt * -10 * (v[0] ** 2 + v[1] ** 2),
        "action_rate": dt * -0.5 * float(((a - a_prev) ** 2).sum()),
        "energy_manifold": dt * 12 * math.exp(-abs(eps - G * tgt[2]) / 2.0),
        "apex_anchor": dt * 8 * math.exp(-abs(p[2] - tgt[2]) / 0.18) * math.exp(-abs(v[2]) / 0.35),
        "power": -dt * 0.08 * 23.5,
        "air_power": -dt * 0.6 * 23.5,
        "hover": 0.0,  # |v_z| = 1.5 m/s is not near-stationary
        "progress": 20 * float(np.clip(0.9 - d_xy, -1, 1)),
        "termination": 0.0,
    }
    assert cfg.w_E == 12 and env.asset.g == pytest.approx(G, abs=1e-3)
    for k in TERM_NAMES:
        assert got[k] == pytest.approx(want[k], rel=2e-4, abs=1e-6), k
    assert env.reward[2].item() == pytest.approx(sum(want.values()), rel=1e-4)
    assert env.d_xy_prev[2].item() == pytest.approx(d_xy, rel=1e-5)  # progress re-primed


def test_hover_lazy_goal_and_termination_fire_on_their_thresholds(env):
    # hovering above z_hov, slow, in the air, inside the goal radius, above 0.30 m
    place(env, 0, [0.1, 0.0, 0.8], quat_xyzw([0, 0, 1], 0.0), [0, 0, 0.1], [0, 0, 0])
    env.target[0] = torch.tensor([0.0, 0.0, 1.2])
    env.power_hat[0] = 0.0
    env.compute_reward(env.state)
    t = dict(zip(TERM_NAMES, env.terms[0].tolist()))
    assert t["hover"] == pytest.approx(-12 * env.dt) and t["goal"] == pytest.approx(8 * env.dt)
    assert t["lazy"] == 0.0 and not env.terminated[0]
    # low: lazy; lower than 0.05 m: terminated
    place(env, 0, [0.0, 0.0, 0.2], quat_xyzw([0, 0, 1], 0.0), [0, 0, 0.1], [0, 0, 0], contact=1.0)
    env.compute_reward(env.state)
    t = dict(zip(TERM_NAMES, env.terms[0].tolist()))
    assert t["lazy"] == pytest.approx(-10 * env.dt) and t["hover"] == 0.0 and not env.terminated[0]
    place(env, 0, [0.0, 0.0, 0.04], quat_xyzw([0, 0, 1], 0.0), [0, 0, 0], [0, 0, 0])
    env.compute_reward(env.state)
    assert env.terminated[0] and env.terms[0, TERM_NAMES.index("termination")] == pytest.approx(-10.0)
    assert env.terms[0, TERM_NAMES.index("survival")] == 0.0
    # tilt: q_x^2 + q_y^2 = sin^2(theta / 2) > 0.5 means more than 90 degrees
    for angle, dead in ((math.radians(89), False), (math.radians(91), True)):
        place(env, 0, [0.0, 0.0, 1.0], quat_xyzw([1, 1, 0], angle), [0, 0, 0], [0, 0, 0])
        env.compute_reward(env.state)
        assert bool(env.terminated[0]) == dead


# (contact c_t, z [m], v_z [m/s]): every combination of the gates of eq. 18 ((1 - c_t), z > z_hov,
# |v_z| < v_hov) and of the max(z, 0) of eq. 10, the COM below the ground included
GATE_CASES = [
    (1.0, 0.80, 0.10),  # in contact above z_hov and slow: the (1 - c) gate silences hover and air power
    (0.0, 0.80, 0.10),  # airborne, above z_hov, slow: every efficiency term fires
    (0.0, 0.80, -0.30),  # airborne above z_hov but |v_z| >= v_hov: no hover penalty
    (0.0, 0.50, 0.10),  # airborne, slow, below z_hov: no hover penalty
    (1.0, 0.56, -0.24),  # in contact just above z_hov and just under v_hov: still silenced
    (0.0, -0.02, -1.20),  # airborne with the COM below the ground: eq. 10 takes max(z, 0) = 0
    (1.0, -0.02, -1.20),  # the same in contact
    (1.0, 0.03, 0.00),  # in contact at 3 cm: no clamp (z > 0), terminated (z < 0.05 m)
]


@pytest.mark.parametrize("c,z,vz", GATE_CASES)
def test_energy_and_efficiency_terms_at_every_gate_against_the_paper(env, c, z, vz):
    """Eq. 10-14 (energy manifold, apex anchor) and eq. 18 (power, airborne power, airborne
    near-stationarity) by hand, with the paper's constants (§II-F, §II-H), for states that combine
    contact with z above z_hov and with z below 0."""
    dt, P_hat, z_star = env.dt, 17.25, 1.3
    place(env, 3, [0.0, 0.0, z], quat_xyzw([0, 0, 1], 0.0), [0.0, 0.0, vz], [0, 0, 0], contact=c)
    env.target[3] = torch.tensor([0.0, 0.0, z_star])
    env.power_hat[3] = P_hat
    env.compute_reward(env.state)
    got = dict(zip(TERM_NAMES, env.terms[3].tolist()))
    eps = G * max(z, 0.0) + 0.5 * vz * vz  # eq. 10
    airborne = 1.0 - c
    hovering = 1.0 if (z > 0.55 and abs(vz) < 0.25) else 0.0  # z_hov = 0.55 m, v_hov = 0.25 m/s
    dead = z < 0.05
    want = {
        "energy_manifold": dt * 12.0 * math.exp(-abs(eps - G * z_star) / 2.0),  # eq. 13: w_E = 12, sigma_E = 2
        "apex_anchor": dt * 8.0 * math.exp(-abs(z - z_star) / 0.18) * math.exp(-abs(vz) / 0.35),  # eq. 14
        "power": -dt * 0.08 * P_hat,  # eq. 18, lambda_P
        "air_power": -dt * 0.6 * airborne * P_hat,  # lambda_air (1 - c)
        "hover": -dt * 12.0 * airborne * hovering,  # lambda_hov (1 - c) 1[z > z_hov] 1[|v_z| < v_hov]
        "termination": -10.0 if dead else 0.0,
        "survival": 0.0 if dead else dt * 5.0,
    }
    for k, v in want.items():
        assert got[k] == pytest.approx(v, rel=2e-4, abs=1e-7), (k, got[k], v)
    assert bool(env.terminated[3]) == dead


def test_ablation_variants_zero_their_modules():
    from warphop.env import make_reward_params

    ne = make_reward_params(EnvConfig(variant="no_energy"), 0.01, G)
    assert ne.w_E == 0 and ne.w_A == 0 and ne.lambda_P == 0.08
    nf = make_reward_params(EnvConfig(variant="no_efficiency"), 0.01, G)
    assert nf.lambda_P == nf.lambda_air == nf.lambda_hov == 0 and nf.w_E == 12
    env = HopperEnv(EnvConfig(num_envs=2, variant="power_proxy", proxy_k=20.0))
    env._act["delay"][:] = 0
    env.step(torch.full((2, 4), 0.6))  # u_target = 0.8, seen by the ESC at once (d = 0)
    u = env.power_input  # the delayed target command, as the estimator arm reads
    assert env.estimator is None
    torch.testing.assert_close(u, torch.full((2, 4), 0.8))
    torch.testing.assert_close(env.power_hat, 20.0 * (u * u).sum(1))


def test_curriculum_schedule():
    total = 1000
    assert curriculum_difficulty(0, total) == 0.0
    assert curriculum_difficulty(400, total) == 0.0
    assert curriculum_difficulty(600, total) == pytest.approx(0.5)
    assert curriculum_difficulty(800, total) == 1.0
    assert curriculum_difficulty(5000, total) == 1.0
    assert curriculum_difficulty(3, 0) == 1.0  # no schedule: full difficulty


def test_resets_follow_the_curriculum_and_randomisation_ranges():
    easy = HopperEnv(EnvConfig(num_envs=512, seed=1, curriculum_steps=10**6))
    p = easy.state.numpy()["body_p"]
    q = easy.state.numpy()["body_q"]
    assert np.abs(p[:, :2]).max() < 1e-6 and np.abs(q[:, 1:]).max() < 1e-6  # difficulty 0: at target, level
    assert 0.8 <= p[:, 2].min() and p[:, 2].max() <= 1.5
    tz = easy.target[:, 2].numpy()
    assert 1.0 <= tz.min() and tz.max() <= 1.5 and tz.std() > 0.1
    hard = HopperEnv(EnvConfig(num_envs=4096, seed=1))
    p = hard.state.numpy()["body_p"]
    r = np.hypot(p[:, 0], p[:, 1])
    assert r.max() <= 5.0 + 1e-5 and r.max() > 4.9
    assert abs(np.mean(r < 5 / math.sqrt(2)) - 0.5) < 0.03  # area-uniform: half the points inside r/sqrt(2)
    act = hard.sim.actuation
    d, tau = act.motor_delay.numpy(), act.motor_tau.numpy()
    assert set(np.unique(d)) == {2, 3, 4}
    assert 0.10 <= tau.min() and tau.max() <= 0.14
    ef, et = act.eff_force.numpy(), act.eff_torque.numpy()
    assert 0.95 <= ef.min() and ef.max() <= 1.05 and 0.9 <= et.min() and et.max() <= 1.1


def test_time_outs_are_reported_as_time_outs_not_terminations():
    env = HopperEnv(EnvConfig(num_envs=3, seed=0, episode_s=0.05, curriculum_steps=10**6))
    for k in range(5):
        _, _, dones, extras = env.step(torch.zeros(3, 4))
    assert dones.all() and extras["time_outs"].all()
    assert "Episode_Reward/energy_manifold" in extras["log"]
    assert extras["log"]["Episode_Termination/time_out"] == 3
    assert (env.episode_length_buf == 0).all()  # reset for the next episode


def test_same_seed_same_rollout_bit_for_bit():
    def run(seed):
        env = HopperEnv(EnvConfig(num_envs=64, seed=seed))
        g = torch.Generator().manual_seed(0)
        out = []
        for _ in range(60):
            o, r, d, _ = env.step(torch.randn(64, 4, generator=g) * 0.4)
            out.append(torch.cat([o["policy"], r[:, None]], 1))
        return torch.stack(out)

    a, b, c = run(7), run(7), run(8)
    assert torch.equal(a, b)
    assert not torch.equal(a, c)


def test_non_finite_actions_are_rejected_naming_the_environments():
    env = HopperEnv(EnvConfig(num_envs=5, seed=0))
    before = env.state.numpy()["body_p"].copy()
    a = torch.zeros(5, 4)
    a[1, 2] = float("nan")
    a[3, 0] = float("inf")
    with pytest.raises(ValueError, match=r"environment\(s\): \[1, 3\]"):
        env.step(a)
    np.testing.assert_array_equal(env.state.numpy()["body_p"], before)  # nothing stepped
    with pytest.raises(ValueError, match="shape"):
        env.step(torch.zeros(4, 4))


def test_bad_config_values_name_the_field():
    with pytest.raises(ValueError, match="variant"):
        HopperEnv(EnvConfig(num_envs=1, variant="nope"))
    with pytest.raises(ValueError, match="sigma_E"):
        HopperEnv(EnvConfig(num_envs=1, sigma_E=float("nan")))
    with pytest.raises(ValueError, match="delay_range"):
        HopperEnv(EnvConfig(num_envs=1, delay_range=(2, 9)))
