"""warphop reward-tune: the torch mirrors of the env's kernels agree with them, the torch/Warp bridge
and the per-parameter policy gradients match central finite differences, the meta-gradient matches
a finite difference of the outer objective over a look-ahead step, and the CLI writes its files
and rejects bad weights files clearly."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
import torch
import warp as wp

import warphop
from warphop.tuning import differentiable as D
from warphop.tuning.reward import (
    PAPER_WEIGHTS,
    RewardTuneConfig,
    RewardTuner,
    RewardWeightsError,
    load_reward_weights,
    save_reward_weights,
    select_best,
)


def _tiny_checkpoint(path, hidden=(8,), seed=0, scale=0.3):
    """A valid warphop PPO checkpoint with a tiny actor (small weights: actions stay inside the clip)."""
    from rsl_rl.models import MLPModel
    from tensordict import TensorDict

    from warphop.rl.checkpoint import FORMAT, save_checkpoint

    torch.manual_seed(seed)
    obs = TensorDict({"policy": torch.zeros(1, 37)}, batch_size=[1])
    actor = MLPModel(
        obs,
        {"actor": ["policy"]},
        "actor",
        4,
        hidden_dims=list(hidden),
        activation="elu",
        obs_normalization=True,
        distribution_cfg={"class_name": "GaussianDistribution", "init_std": 0.1},
    )
    with torch.no_grad():
        for p in actor.mlp.parameters():
            p.mul_(scale)
        actor.mlp[-1].bias.fill_(0.2)  # u ~ 0.6: close to hover thrust, away from the clip
    save_checkpoint(
        path,
        {
            "actor_state_dict": actor.state_dict(),
            "warphop": {
                "format": FORMAT,
                "train_cfg": {"actor_hidden": list(hidden), "obs_normalization": True, "init_noise_std": 0.1},
                "env_cfg": {},
            },
        },
    )
    return path


@pytest.fixture(scope="module")
def tiny_policy(tmp_path_factory):
    return _tiny_checkpoint(tmp_path_factory.mktemp("pol") / "tiny.pt")


def _tuner(policy, **kw):
    from warphop.rl.policy import load_actor

    actor, _ = load_actor(policy)
    for q in actor.parameters():
        q.requires_grad_(False)
    cfg = RewardTuneConfig(
        policy=str(policy),
        **{"num_envs": 4, "horizon_s": 0.1, "burn_in_s": 0.0, "burn_in_spread_s": 0.0, "obs_noise_std": 0.0, **kw},
    )
    return RewardTuner(cfg, actor)


def _flight_start(tuner, z=(1.6, 1.8, 2.0, 2.2), vz=(0.3, -0.2, 0.1, -0.4)):
    """Starts high in the air (no contact within the window, no apex event): smooth rollouts."""
    c = tuner.loop.reset(0)
    c.state["body_p"][:, 2] = torch.tensor(z)
    c.state["body_v"][:, 2] = torch.tensor(vz)
    c.state["body_w"][:] = torch.tensor([0.3, -0.2, 0.1])
    # targets near each start's energy level: the Energy-Manifold terms are far from saturation
    tuner.loop.target[:, 2] = torch.tensor(z) + torch.tensor(vz) ** 2 / 19.62 + torch.tensor([0.05, -0.1, 0.15, -0.05])
    return c


# -- torch mirrors ------------------------------------------------------------------------------


def test_torch_reward_and_observation_match_the_env_kernels():
    from warphop.env import EnvConfig, HopperEnv

    env = HopperEnv(EnvConfig(num_envs=16, obs_noise_std=0.0, seed=5, curriculum_steps=0))
    env.auto_reset = False
    P = D.reward_params(env._params)  # the kernel's own parameter struct: one source
    g = torch.Generator().manual_seed(0)
    checked_hover = checked_air = 0
    for t in range(120):
        prev, dxy_prev = env.action_hist[:, -4:].clone(), env.d_xy_prev.clone()
        a = torch.rand(16, 4, generator=g) * 1.6 - 0.8
        env.step(a)
        st = {k: v for k, v in env._views[env._cur].items()}
        terms, term, dxy = D.reward_terms(P, st, st["contact"], env.target, env.action, prev, env.power_hat, dxy_prev)
        np.testing.assert_allclose(terms.numpy(), env.terms.numpy(), rtol=1e-4, atol=2e-5)
        assert torch.equal(term, env.terminated)
        obs = D.observation(st, st["contact"], env.target, env.action_hist)
        np.testing.assert_allclose(obs.numpy(), env.obs.numpy(), rtol=1e-5, atol=1e-5)
        checked_hover += int((env.terms[:, 15] != 0).sum())
        checked_air += int((env.terms[:, 14] != 0).sum())
    assert checked_air > 0 and checked_hover > 0  # the comparison saw the efficiency terms active


def test_torch_reward_matches_the_env_kernel_at_every_gate():
    """Crafted states that cross every gate of eq. 20-21 (contact with z above z_hov, z below 0,
    the lazy and goal thresholds, termination by height and by tilt, the hover window of |v_z|):
    the env's reward kernel and the differentiable mirror agree term by term."""
    import itertools

    from warphop.env import EnvConfig, HopperEnv

    zs, cs, vzs = (-0.1, 0.03, 0.2, 0.45, 0.6, 1.2), (0.0, 1.0), (0.0, 0.2, -0.3, 1.5)
    tilts, xys = (0.0, 0.8), (0.1, 0.6)
    combos = list(itertools.product(zs, cs, vzs, tilts, xys))
    n = len(combos)
    env = HopperEnv(EnvConfig(num_envs=n, obs_noise_std=0.0, seed=5, curriculum_steps=0, variant="power_proxy"))
    v = env._views[env._cur]
    g = torch.Generator().manual_seed(3)
    for i, (z, c, vz, tilt, xy) in enumerate(combos):
        v["body_p"][i] = torch.tensor([xy, 0.0, z])
        v["body_v"][i] = torch.tensor([0.3, -0.1, vz])
        # unit quaternion (x, y, z, w) with q_x^2 + q_y^2 = tilt
        v["body_q"][i] = torch.tensor([np.sqrt(tilt / 2), np.sqrt(tilt / 2), 0.05, np.sqrt(1.0 - tilt - 0.0025)])
        v["body_w"][i] = torch.tensor([0.2, -0.4, 0.1])
        v["contact"][i] = c
    env.target[:] = torch.tensor([0.0, 0.0, 1.2])
    env.action[:] = torch.rand(n, 4, generator=g) * 2 - 1
    env.action_hist[:] = torch.rand(n, 20, generator=g) * 2 - 1
    env.power_hat[:] = torch.rand(n, generator=g) * 60
    env.d_xy_prev[:] = torch.rand(n, generator=g)
    prev, dxy_prev = env.action_hist[:, -4:].clone(), env.d_xy_prev.clone()
    env.compute_reward(env.state)
    st = {k: t for k, t in v.items()}
    terms, term, dxy = D.reward_terms(
        D.reward_params(env._params), st, st["contact"], env.target, env.action, prev, env.power_hat, dxy_prev
    )
    np.testing.assert_allclose(terms.numpy(), env.terms.numpy(), rtol=1e-5, atol=1e-6)
    assert torch.equal(term, env.terminated)
    np.testing.assert_allclose(dxy.numpy(), env.d_xy_prev.numpy(), atol=1e-6)
    # every gate was exercised both ways
    for col in (6, 8, 15, 17):  # lazy, goal, hover, termination
        assert (env.terms[:, col] != 0).any() and (env.terms[:, col] == 0).any()
    assert ((env.terms[:, 14] != 0) & (st["body_p"][:, 2] > env.cfg.z_hov)).any()  # airborne power high up
    assert (env.terms[:, 14] == 0).any()  # ... and gated off in contact
    assert (st["body_p"][:, 2] < 0).any() and env.terminated.any() and (~env.terminated).any()


def test_power_features_match_the_batched_estimator():
    from warphop.power.estimator import BatchedPowerEstimator

    n = 3
    est = BatchedPowerEstimator(None, n, dt=0.01)
    est.reset(None, 0.0)
    pf = D.PowerFeatures(torch.zeros(n, D.PowerFeatures.length(est.stride), 4), torch.zeros(n), est.stride)
    g = torch.Generator().manual_seed(1)
    for _ in range(70):
        u = torch.rand(n, 4, generator=g)
        p_ref = est.update(u)
        pf = pf.push(u)
        np.testing.assert_allclose(pf.features().numpy(), est.features().numpy(), atol=1e-6)
        np.testing.assert_allclose(est.model(pf.features()).detach().numpy(), p_ref.numpy(), rtol=1e-5, atol=1e-5)


# -- the bridge and the gradients --------------------------------------------------------------


def test_bridge_step_matches_simulator_and_its_gradient_matches_finite_differences():
    sim = warphop.Simulator(3)
    s0, s1 = sim.state(), sim.state()
    sim.reset(s0, pos=np.array([[0, 0, 1.0], [0.1, 0, 1.2], [0, 0, 0.32]]), vel=(0, 0, -1.0))
    c = sim.control()
    c.u_target.fill_(wp.vec4(0.5, 0.6, 0.4, 0.5))
    sim.step(s0, s1, c)
    st = {f: wp.to_torch(getattr(s0, f)).clone() for f in D.SIM_FIELDS}
    out = D.sim_step(sim, st, wp.to_torch(c.u_target).clone())
    for f in D.SIM_FIELDS:
        assert torch.equal(out[f], wp.to_torch(getattr(s1, f))), f

    def loss(u):
        s = dict(st)
        for _ in range(25):  # env 3 touches down inside the window
            o = D.sim_step(sim, s, u)
            s = {f: o[f] for f in D.SIM_FIELDS}
        return (s["body_p"][:, 2] ** 2).sum() + 3.0 * s["body_q"][:, 0].sum() + s["leg_q"].sum()

    u0 = wp.to_torch(c.u_target).clone()
    u = u0.clone().requires_grad_(True)
    loss(u).backward()
    d = torch.randn(u0.shape, generator=torch.Generator().manual_seed(2))
    eps = 1e-3
    fd = (loss(u0 + eps * d) - loss(u0 - eps * d)) / (2 * eps)
    ad = (u.grad * d).sum()
    assert abs(float(ad - fd)) < 0.01 * abs(float(fd)) + 1e-4, (float(ad), float(fd))


def test_per_parameter_policy_gradients_match_finite_differences(tiny_policy):
    tu = _tuner(tiny_policy, params=("w_E", "w_A", "lambda_P", "lambda_air", "sigma_z"), horizon_s=0.3)
    carry = _flight_start(tu)
    noise = tu.loop.noise(0, tu.steps)
    theta = {k: v.clone().requires_grad_(True) for k, v in tu.theta.items()}
    res = tu.inner(theta, carry, noise, tu._logphi())
    psi, G = res["psi"], res["G"]

    def psi_at(th, lp=None):
        th = {k: v.detach().clone().requires_grad_(True) for k, v in th.items()}
        r = tu.inner(th, carry, noise, tu._logphi(lp), per_param=False)
        return r["psi"].double(), r["J"]

    # Psi_j = dJ/dlog phi_j against a finite difference in log phi
    for j in range(len(tu.names)):
        e = np.zeros(len(tu.names))
        e[j] = 1e-2
        jp, jm = psi_at(tu.theta, tu.logphi + e)[1], psi_at(tu.theta, tu.logphi - e)[1]
        fd = (jp - jm) / 2e-2
        assert abs(float(psi[j]) - fd) < 0.02 * abs(fd) + 1e-5, (tu.names[j], float(psi[j]), fd)
    # g_j = grad_theta Psi_j along a random direction against central differences of Psi_j
    gen = torch.Generator().manual_seed(3)
    u = {k: torch.randn(v.shape, generator=gen) for k, v in tu.theta.items()}
    uf = torch.cat([u[k].reshape(-1) for k in tu.keys])
    u, uf = {k: v / uf.norm() for k, v in u.items()}, uf / uf.norm()
    eps = 0.03  # in parameter space along a unit direction: above float32 noise, below curvature
    plus = psi_at({k: v + eps * u[k] for k, v in tu.theta.items()})[0]
    minus = psi_at({k: v - eps * u[k] for k, v in tu.theta.items()})[0]
    fd = (plus - minus) / (2 * eps)
    ad = G.double() @ uf.double()
    assert torch.all(fd.abs() > 1e-4)  # every parameter's return does depend on the policy
    np.testing.assert_allclose(ad.numpy(), fd.numpy(), rtol=0.03)


def test_meta_gradient_matches_a_finite_difference_of_the_lookahead_objective(tiny_policy):
    # a large look-ahead step (0.3 RMS action change) lifts dO above float32 resolution of O; in
    # flight O(theta'(log phi)) stays smooth. Without the derivative of the step normalisation
    # the meta-gradient here would be off by 100-1000x.
    tu = _tuner(tiny_policy, params=("w_E", "lambda_P", "lambda_air"), inner_step=0.3, w_apex=0.0)
    carry = _flight_start(tu)
    noise = tu.loop.noise(0, tu.steps)
    res = tu.meta_gradient(carry, noise)
    assert res["ok"]
    m = res["meta_grad"]
    # O(theta') at the look-ahead agrees with the objective the meta-gradient reports
    assert abs(tu.lookahead_objective(carry, noise, tu.logphi) - res["O_outer"]) < 1e-4 * abs(res["O_outer"])
    h = 0.05
    for j, name in enumerate(tu.names):
        e = np.zeros(len(tu.names))
        e[j] = h
        fd = (tu.lookahead_objective(carry, noise, tu.logphi + e) - tu.lookahead_objective(carry, noise, tu.logphi - e)) / (2 * h)
        assert np.sign(fd) == np.sign(m[j]) and abs(m[j] - fd) < 0.05 * abs(fd) + 1e-5, (name, m[j], fd)
    assert min(abs(x) for x in m) > 3e-4  # every weight moves the objective through the look-ahead


# -- weights files and the CLI -----------------------------------------------------------------


def test_weights_file_round_trip_and_clear_errors(tmp_path):
    p = save_reward_weights(tmp_path / "w.json", {"w_E": 10.0, "lambda_P": 0.1}, command="x")
    assert load_reward_weights(p) == {"w_E": 10.0, "lambda_P": 0.1}
    (tmp_path / "flat.json").write_text(json.dumps({"lambda_air": 0.5}))
    assert load_reward_weights(tmp_path / "flat.json") == {"lambda_air": 0.5}
    cases = {
        "missing.json": None,
        "bad.json": "{not json",
        "key.json": json.dumps({"w_E": 1.0, "w_foo": 2.0}),
        "neg.json": json.dumps({"w_E": -1.0}),
        "fmt.json": json.dumps({"format": "other/1", "weights": {}}),
        "str.json": json.dumps({"w_A": "8"}),
        "list.json": json.dumps([1, 2]),
    }
    expect = {
        "missing.json": "no such",
        "bad.json": "not valid JSON",
        "key.json": "unknown reward parameter 'w_foo'",
        "neg.json": "w_E must be a finite number > 0",
        "fmt.json": "format must be",
        "str.json": "w_A must be",
        "list.json": "expected an object",
    }
    for name, text in cases.items():
        if text is not None:
            (tmp_path / name).write_text(text)
        with pytest.raises(RewardWeightsError, match=expect[name]) as ei:
            load_reward_weights(tmp_path / name)
        assert name in str(ei.value)


def test_select_best_takes_the_smoothed_validation_minimum():
    objs = [5.0, 4.0, 1.0, 5.0, 5.0, 2.9, 2.8, 2.9, 5.0]  # a lone dip at 2 vs a sustained low at 5-7
    rows = [{"iteration": i, "ok": True, "values": {"w_E": float(i)}, "validation": {"objective": o}} for i, o in enumerate(objs)]
    best = select_best(rows)
    assert best["iteration"] == 6 and best["values"] == {"w_E": 6.0}
    assert best["objective"] == pytest.approx((2.9 + 2.8 + 2.9) / 3) and best["objective_raw"] == 2.8
    assert select_best([{"iteration": 0, "ok": True, "values": {}}]) is None


def test_cli_tiny_run_writes_history_plot_and_loadable_weights(tiny_policy, tmp_path, capsys):
    from warphop.cli import main

    out = tmp_path / "rt"
    rc = main(
        [
            "reward-tune",
            "--policy",
            str(tiny_policy),
            "--iters",
            "2",
            "--num-envs",
            "4",
            "--horizon",
            "0.05",
            "--burn-in",
            "0.05",
            "--spread",
            "0.05",
            "--out-dir",
            str(out),
            "--json",
            "--threads",
            "1",
            "--select",
            "last",
        ]
    )
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    for f in ("history.json", "history.csv", "reward_tune.png", "reward_weights_tuned.json"):
        assert (out / f).stat().st_size > 0, f
    hist = json.loads((out / "history.json").read_text())
    assert len(hist["iterations"]) == 2 and all(r["ok"] for r in hist["iterations"])
    w = load_reward_weights(out / "reward_weights_tuned.json")
    assert set(w) == {"w_E", "w_A", "lambda_P", "lambda_air", "lambda_hov"}
    assert w == pytest.approx(summary["tuned"])
    # two Adam steps of 0.05 in log space: every weight moved, by at most ~10 %
    for k, v in w.items():
        assert 0.0 < abs(math.log(v / PAPER_WEIGHTS[k])) <= 0.101, (k, v)
    with open(out / "history.csv") as fh:
        assert len(fh.read().strip().splitlines()) == 3


def test_cli_rejects_a_bad_weights_file_with_exit_2(tmp_path, capsys):
    from warphop.cli import main

    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"weights_E": 3.0}))
    assert main(["reward-tune", "--eval-weights", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "unknown reward parameter 'weights_E'" in err and "bad.json" in err
    assert main(["reward-tune", "--init", str(tmp_path / "nope.json")]) == 2
    assert "no such reward-weights file" in capsys.readouterr().err


def test_compare_ppo_trains_both_arms_from_one_warm_start_with_the_given_weights(tmp_path):
    from warphop.tuning.reward import compare_ppo

    # the first update trains only the critic (as the cpu preset does): model_0 is the shared warm start
    tiny = dict(
        num_envs=16,
        num_steps_per_env=8,
        save_interval=1,
        bc_teacher="",
        critic_warmup_iterations=1,
        num_learning_epochs=1,
        num_mini_batches=1,
        torch_threads=1,
    )
    setting = dict(
        seeds=(3,), iterations=2, eval_per_height=1, eval_duration=0.5, heights=(1.3,), train_overrides=tiny, progress=False
    )
    res = compare_ppo({"w_E": 9.0, "lambda_P": 0.2}, tmp_path, **setting)
    arms = {r["arm"]: r for r in res["runs"]}
    assert set(arms) == {"paper", "tuned", "warm_start"} and arms["warm_start"]["same_for_both_arms"]
    assert arms["tuned"]["weights"] == {"w_E": 9.0, "lambda_P": 0.2}
    assert arms["paper"]["weights"] == {"w_E": 12.0, "lambda_P": 0.08}
    env_t = json.loads((tmp_path / "ppo_tuned_seed3" / "config.json").read_text())["env"]
    env_p = json.loads((tmp_path / "ppo_paper_seed3" / "config.json").read_text())["env"]
    assert (env_t["w_E"], env_t["lambda_P"], env_t["w_A"]) == (9.0, 0.2, 8.0)
    assert (env_p["w_E"], env_p["lambda_P"]) == (12.0, 0.08)
    assert json.loads((tmp_path / "comparison.json").read_text())["mean"].keys() == {"warm_start", "paper", "tuned"}
    assert (tmp_path / "comparison.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # a second comparison into the same folder reuses the finished runs of the same config and
    # retrains only the arm whose weights changed
    stamp = {a: (tmp_path / f"ppo_{a}_seed3" / "policy.pt").stat().st_mtime_ns for a in ("paper", "tuned")}
    again = compare_ppo({"w_E": 10.0, "lambda_P": 0.2}, tmp_path, **setting)
    rows = {r["arm"]: r for r in again["runs"]}
    assert rows["paper"]["reused"] and not rows["tuned"]["reused"]
    assert (tmp_path / "ppo_paper_seed3" / "policy.pt").stat().st_mtime_ns == stamp["paper"]
    assert (tmp_path / "ppo_tuned_seed3" / "policy.pt").stat().st_mtime_ns != stamp["tuned"]
    for k in ("sustained_fraction", "apex_error_mean", "cycle_power_mean"):  # the same policy, evaluated again
        np.testing.assert_equal(rows["paper"][k], arms["paper"][k])


def test_finished_run_matches_only_the_same_finished_config(tmp_path):
    import os

    from warphop.rl.config import preset
    from warphop.rl.runner import finished_run, make_env_config

    cfg = preset("cpu", seed=5, max_iterations=3, torch_threads=1)
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(
        json.dumps({"train": dataclasses.asdict(cfg), "env": dataclasses.asdict(make_env_config(cfg))})
    )
    (run / "policy.pt").write_bytes(b"")
    (run / "training_record.json").write_text(json.dumps({"iterations": 3, "wall_time_s": 1.5}))
    assert finished_run(run, cfg)["wall_time_s"] == 1.5
    assert finished_run(run, preset("cpu", seed=5, max_iterations=3, torch_threads=2)) is not None  # threads aside
    assert finished_run(run, preset("cpu", seed=6, max_iterations=3)) is None
    assert finished_run(run, cfg, {"w_E": 9.0}) is None
    (run / "training_record.json").write_text(json.dumps({"iterations": 2}))  # a shorter run of the same config
    assert finished_run(run, cfg) is None
    (run / "training_record.json").write_text(json.dumps({"iterations": 3}))
    t = (run / "training_record.json").stat().st_mtime
    os.utime(run / "config.json", (t + 10, t + 10))  # an interrupted retrain: config newer than the record
    assert finished_run(run, cfg) is None


def test_an_unknown_comparison_preset_is_refused_naming_the_flag(capsys):
    from warphop.cli import main

    assert main(["reward-tune", "--eval-weights", "assets/reward_weights_tuned.json", "--eval-preset", "fast"]) == 2
    err = capsys.readouterr().err
    assert "--eval-preset" in err and "'fast'" in err and "burst" in err
