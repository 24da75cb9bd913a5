"""Coloured-noise exploration and the privileged critic: the noise has the configured spectrum
and marginal std, its state resets on done and does not advance during PPO updates; the
privileged group has its declared layout and never reaches the actor or the ONNX file."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from warphop.rl.config import preset
from warphop.rl.noise import ColoredGaussianDistribution, colored_noise, rollout_sampling

TINY = dict(
    num_envs=16,
    num_steps_per_env=8,
    max_iterations=2,
    save_interval=1,
    bc_teacher="",
    critic_warmup_iterations=0,
    select_best=False,
)


def spectrum_slope(x: torch.Tensor) -> float:
    """Least-squares slope of log power against log frequency (0.005 to 0.2 cycles per step) of
    sequences x (..., T)."""
    p = (torch.fft.rfft(x.double()).abs() ** 2).reshape(-1, x.shape[-1] // 2 + 1).mean(0)
    f = torch.fft.rfftfreq(x.shape[-1]).double()
    sel = (f > 0.005) & (f < 0.2)
    return float(np.polyfit(np.log(f[sel].numpy()), np.log(p[sel].numpy()), 1)[0])


@pytest.mark.parametrize("beta", [0.0, 0.5, 1.0, 2.0])
def test_colored_noise_has_the_configured_spectrum_slope_and_unit_variance(beta):
    torch.manual_seed(0)
    x = colored_noise((400, 4), beta, 1000)
    assert abs(spectrum_slope(x) + beta) < 0.08
    # every time step is N(0, 1) marginally (not only the whole-sequence average)
    per_step = x.reshape(-1, 1000).std(0)
    assert abs(float(x.std()) - 1.0) < 0.02
    assert float(per_step.min()) > 0.85 and float(per_step.max()) < 1.15


def test_rollout_samples_have_the_policy_std_and_the_spectrum_of_the_noise():
    torch.manual_seed(1)
    d = ColoredGaussianDistribution(4, init_std=0.3, beta=1.0, seq_len=512)
    mean = torch.full((200, 4), 0.2)
    samples = []
    with rollout_sampling(type("M", (), {"distribution": d})()):
        for _ in range(512):
            d.update(mean)
            samples.append(d.sample())
    x = torch.stack(samples, -1).detach() - 0.2  # (200, 4, 512)
    assert abs(float(x.std()) - 0.3) < 0.015
    assert abs(spectrum_slope(x) + 1.0) < 0.1
    # log_prob is the Gaussian marginal of the policy (what PPO's ratio uses)
    ref = torch.distributions.Normal(mean, 0.3).log_prob(x[..., 0] + 0.2).sum(-1)
    assert torch.allclose(d.log_prob(x[..., 0] + 0.2), ref)


def test_noise_state_resets_on_done_and_otherwise_continues():
    torch.manual_seed(2)
    d = ColoredGaussianDistribution(4, init_std=1.0, beta=1.0, seq_len=64)
    d.rollout = True
    d.update(torch.zeros(3, 4))
    d.sample()
    buf, idx = (t.clone() for t in d.noise_state())
    d.reset(torch.tensor([0, 1, 0]))
    buf2, idx2 = d.noise_state()
    assert idx.tolist() == [1, 1, 1] and idx2.tolist() == [1, 0, 1]
    assert torch.equal(buf2[0], buf[0]) and torch.equal(buf2[2], buf[2])
    assert not torch.equal(buf2[1], buf[1])
    # the next sample of env 0 continues its sequence: position 1
    d.update(torch.zeros(3, 4))
    assert torch.equal(d.sample()[0], buf[0, :, 1])


def test_noise_state_advances_in_rollouts_only_not_in_ppo_updates():
    from warphop.env import HopperEnv
    from warphop.rl.runner import HopperRunner, make_env_config

    cfg = preset("cpu", seed=5, action_noise="colored", noise_beta=1.0, **TINY)
    torch.manual_seed(cfg.seed)
    env = HopperEnv(make_env_config(cfg))
    runner = HopperRunner(env, cfg, None)
    alg = runner.alg
    obs = env.get_observations()
    with torch.inference_mode():
        for _ in range(cfg.num_steps_per_env):
            a = alg.act(obs)
            obs, r, done, extras = env.step(a)
            alg.process_env_step(obs, r, done, extras)
        alg.compute_returns(obs)
    dist = alg.actor.distribution
    buf, idx = (t.clone() for t in dist.noise_state())
    assert int(idx.max()) <= cfg.num_steps_per_env and int(idx.max()) > 0
    alg.update()
    buf2, idx2 = dist.noise_state()
    assert torch.equal(idx, idx2) and torch.equal(buf, buf2)
    # consecutive rollout actions are correlated (white noise would give ~0)
    with torch.inference_mode():
        seq = []
        for _ in range(40):
            seq.append(alg.act(obs) - alg.actor(obs))
            alg.transition.clear()
    e = torch.stack(seq)  # (T, N, 4)
    corr = (e[1:] * e[:-1]).mean() / (e * e).mean()
    assert float(corr) > 0.5


def test_privileged_group_has_the_declared_layout():
    from warphop.env import EnvConfig, HopperEnv

    env = HopperEnv(EnvConfig(num_envs=6, seed=3))
    for _ in range(30):
        obs, *_ = env.step(torch.rand(6, 4) * 2 - 1)
    priv, lay, v = obs["privileged"], env.privileged_layout, env._views[env._cur]
    assert obs["policy"].shape == (6, 37) and priv.shape == (6, env.privileged_dim)
    spans = sorted(lay.values())
    assert spans[0][0] == 0 and all(a[1] == b[0] for a, b in zip(spans, spans[1:]))  # the slices tile the vector

    def part(name):
        a, b, _ = lay[name]
        return priv[:, a:b]

    assert torch.allclose(part("target_rel_w"), v["body_p"] - env.target)
    assert torch.allclose(part("motor_u"), v["motor_u"])
    assert torch.allclose(part("pending").reshape(6, -1, 4), v["motor_hist"])
    assert torch.allclose(part("motor_tau")[:, 0], env._act["tau"])
    assert torch.equal(part("motor_delay")[:, 0], env._act["delay"].float())
    assert torch.allclose(part("eta_torque"), env._act["eta_t"])
    assert torch.allclose(part("power_hat")[:, 0], env.power_hat)
    assert torch.allclose(part("spring")[:, 0], v["leg_q"])
    # noise-free: the policy group's height carries N(0, 0.01^2), the privileged state does not
    z_obs = obs["policy"][:, 13]
    assert not torch.allclose(z_obs, v["body_p"][:, 2])
    assert torch.allclose(part("target_rel_w")[:, 2] + env.target[:, 2], v["body_p"][:, 2])


def test_privileged_critic_sees_the_group_and_the_actor_and_onnx_do_not(tmp_path):
    import onnx

    from warphop.rl.export import export_onnx
    from warphop.rl.runner import train

    run = tmp_path / "r"
    train(preset("cpu", seed=3, privileged_critic=True, **TINY), run, quiet=True)
    from warphop.rl.checkpoint import load_checkpoint

    ck = load_checkpoint(run / "policy.pt")
    actor_in = ck["actor_state_dict"]["mlp.0.weight"].shape[1]
    critic_in = ck["critic_state_dict"]["mlp.0.weight"].shape[1]
    from warphop.env import HopperEnv, EnvConfig

    pdim = HopperEnv(EnvConfig(num_envs=1)).privileged_dim
    assert actor_in == 37 and critic_in == 37 + pdim
    out = export_onnx(run / "policy.pt", tmp_path / "p.onnx")
    dims = [d.dim_value for d in onnx.load(str(out)).graph.input[0].type.tensor_type.shape.dim]
    assert dims[-1] == 37


def test_bad_noise_settings_are_refused_naming_the_field(tmp_path, capsys):
    from warphop.cli import main

    with pytest.raises(ValueError, match="action_noise"):
        preset("cpu", action_noise="pink")
    with pytest.raises(ValueError, match="noise_beta"):
        preset("cpu", action_noise="colored", noise_beta=2.5)
    with pytest.raises(ValueError, match="beta"):
        ColoredGaussianDistribution(4, beta=-0.1)
    assert main(["train", "--action-noise", "colored", "--noise-beta", "3", "--run-dir", str(tmp_path / "r"), "--quiet"]) == 2
    assert "noise_beta" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()
    with pytest.raises(SystemExit):
        main(["train", "--action-noise", "brown"])
    assert "--action-noise" in capsys.readouterr().err


def test_mode_noise_is_colored_on_the_collective_white_on_attitude_with_the_right_log_prob():
    from warphop.asset import load_asset
    from warphop.rl.noise import motor_modes

    torch.manual_seed(4)
    basis = torch.tensor(motor_modes(load_asset()))
    d = ColoredGaussianDistribution(
        4,
        init_std=0.05,
        beta=1.0,
        seq_len=256,
        basis=basis.tolist(),
        mode_betas=[1.0, 0.0, 0.0, 0.0],
        mode_stds=[0.2, 0.05, 0.05, 0.05],
    )
    mu = torch.randn(300, 4) * 0.1
    d.rollout = True
    seq = []
    for _ in range(256):
        d.update(mu)
        seq.append(d.sample() - mu)
    e = torch.stack(seq, -1).detach()  # (N, 4 motors, T)
    z = torch.einsum("mk,nkt->nmt", basis, e)  # mode coordinates
    assert abs(float(z[:, 0].std()) - 0.2) < 0.01 and abs(float(z[:, 1:].std()) - 0.05) < 0.003
    assert abs(spectrum_slope(z[:, 0]) + 1.0) < 0.12 and abs(spectrum_slope(z[:, 1:])) < 0.12
    # log_prob equals the density of N(mu, B^T diag(sigma^2) B) in motor space
    cov = basis.T @ torch.diag(torch.tensor([0.2, 0.05, 0.05, 0.05]) ** 2) @ basis
    a = mu + e[..., 0]
    d.update(mu)
    ref = torch.distributions.MultivariateNormal(mu, covariance_matrix=cov).log_prob(a)
    assert torch.allclose(d.log_prob(a), ref, atol=1e-3)
    # KL of a shifted mean matches the closed form with the full covariance
    d2 = ColoredGaussianDistribution(4, init_std=0.05, basis=basis.tolist(), mode_stds=[0.2, 0.05, 0.05, 0.05])
    d2.update(mu + torch.tensor([0.01, 0.0, 0.0, 0.0]))
    kl = d.kl_divergence(d.params, d2.params)
    dm = torch.tensor([0.01, 0.0, 0.0, 0.0])
    assert torch.allclose(kl, 0.5 * dm @ torch.linalg.inv(cov) @ dm * torch.ones_like(kl), rtol=1e-3)


def test_a_mode_noise_run_resumes_and_its_checkpoint_loads_as_a_plain_deterministic_actor(tmp_path):
    from warphop.rl.policy import load_actor
    from warphop.rl.runner import train

    cfg = preset(
        "cpu",
        seed=3,
        action_noise="modes",
        noise_collective_std=0.2,
        privileged_critic=True,
        init_actor="assets/policy/pid_clone.pt",
        **{**TINY, "critic_warmup_iterations": 1},
    )
    rec = train(cfg, tmp_path / "r", quiet=True)
    assert [h["iteration"] for h in rec["history"]] == [0, 1]
    assert {"reward_per_s", "loss/value", "loss/kl", "noise_std", "power_hat_W"} <= set(rec["history"][0])
    actor, meta = load_actor(tmp_path / "r" / "policy.pt")
    assert meta["train_cfg"]["action_noise"] == "modes"
    obs = torch.zeros(3, 37)
    assert actor(obs).shape == (3, 4)
    # the clone's weights arrived (the warm start is the clone's mean), the std is this run's
    clone, _ = load_actor("assets/policy/pid_clone.pt")
    first, _ = load_actor(tmp_path / "r" / "model_0.pt")
    assert torch.allclose(first(obs), clone(obs), atol=1e-6)  # model_0: after a critic-only update
    from warphop.rl.checkpoint import load_checkpoint

    std = load_checkpoint(tmp_path / "r" / "model_0.pt")["actor_state_dict"]["distribution.std_param"]
    assert torch.allclose(std, torch.tensor([0.2, 0.05, 0.05, 0.05]))
    # --resume continues the history where it stopped
    cfg2 = preset(
        "cpu",
        seed=3,
        action_noise="modes",
        noise_collective_std=0.2,
        privileged_critic=True,
        init_actor="assets/policy/pid_clone.pt",
        **{**TINY, "critic_warmup_iterations": 1, "max_iterations": 3},
    )
    rec2 = train(cfg2, tmp_path / "r", resume=str(tmp_path / "r" / "policy.pt"), quiet=True)
    assert [h["iteration"] for h in rec2["history"]] == [0, 1, 2]
    # the clone's normaliser stays frozen across the resume, as in the run before it
    before = load_checkpoint(tmp_path / "r" / "model_0.pt")["actor_state_dict"]
    after = load_checkpoint(tmp_path / "r" / "policy.pt")["actor_state_dict"]
    for k in ("obs_normalizer._mean", "obs_normalizer._var", "obs_normalizer.count"):
        assert torch.equal(before[k], after[k]), k


def test_checkpoint_selection_by_power_keeps_tracking_and_sustain_first():
    from warphop.rl.runner import pick_checkpoint

    rows = [
        {"checkpoint": "a", "sustained_fraction": 1.0, "apex_error_mean": 0.03, "cycle_power_mean": 13.0},
        {"checkpoint": "b", "sustained_fraction": 1.0, "apex_error_mean": 0.05, "cycle_power_mean": 12.5},
        {"checkpoint": "c", "sustained_fraction": 1.0, "apex_error_mean": 0.09, "cycle_power_mean": 11.0},
        {"checkpoint": "d", "sustained_fraction": 0.5, "apex_error_mean": 0.02, "cycle_power_mean": 10.0},
        {"checkpoint": "e", "sustained_fraction": 1.0, "apex_error_mean": float("nan"), "cycle_power_mean": 9.0},
    ]
    assert pick_checkpoint(rows, "apex")["checkpoint"] == "a"
    assert pick_checkpoint(rows, "power", 0.06)["checkpoint"] == "b"  # c tracks too badly, d falls, e is NaN
    assert pick_checkpoint(rows, "power", 0.1)["checkpoint"] == "c"
    assert pick_checkpoint(rows, "power", 0.01)["checkpoint"] == "a"  # nothing qualifies: the apex rule
    with pytest.raises(ValueError, match="select_by"):
        preset("cpu", select_by="energy")


def test_collective_noise_moves_only_the_collective_and_its_likelihood_ignores_the_attitude_modes():
    from warphop.asset import load_asset
    from warphop.rl.noise import motor_modes

    torch.manual_seed(5)
    basis = torch.tensor(motor_modes(load_asset()))
    d = ColoredGaussianDistribution(
        4,
        init_std=0.05,
        beta=0.0,
        seq_len=256,
        basis=basis.tolist(),
        mode_stds=[0.2, 0.05, 0.05, 0.05],
        active_modes=[True, False, False, False],
    )
    mu = (torch.randn(300, 4) * 0.1).requires_grad_(True)
    for rollout in (True, False):  # the rollout's noise sequences and the update's plain draws
        d.rollout = rollout
        d.update(mu)
        z = (d.sample() - mu).detach() @ basis.T
        assert torch.allclose(z[:, 1:], torch.zeros_like(z[:, 1:]), atol=1e-6)
        assert abs(float(z[:, 0].std()) - 0.2) < 0.03
    d.rollout = False
    # log_prob is the 1-d Gaussian of the collective coordinate; its gradient has no attitude part
    a = (mu + torch.randn(300, 4) * 0.1).detach()
    d.update(mu)
    lp = d.log_prob(a)
    c = (a - mu) @ basis[0]
    assert torch.allclose(lp, torch.distributions.Normal(0.0, 0.2).log_prob(c), atol=1e-5)
    (g,) = torch.autograd.grad(lp.sum(), mu)
    assert float((g @ basis[1:].T).abs().max()) < 1e-5 and float((g @ basis[0]).abs().max()) > 1.0
    # KL and the logged std see the collective only: an attitude shift of the mean costs nothing
    d2 = ColoredGaussianDistribution(
        4, init_std=0.05, basis=basis.tolist(), mode_stds=[0.2, 0.05, 0.05, 0.05], active_modes=[True, False, False, False]
    )
    d2.update(mu.detach() + 0.3 * basis[1])
    assert float(d.kl_divergence(tuple(p.detach() for p in d.params), d2.params).abs().max()) < 1e-9
    assert d.std.shape[-1] == 1 and abs(float(d.std.mean()) - 0.2) < 1e-6
    with pytest.raises(ValueError, match="active_modes"):
        ColoredGaussianDistribution(4, active_modes=[False] * 4)


def test_anchor_phase_returns_the_attitude_outputs_to_the_warm_start_and_leaves_the_collective():
    from warphop.env import HopperEnv
    from warphop.rl.runner import HopperRunner, init_actor_from, make_env_config

    torch.manual_seed(6)
    cfg = preset("cpu", seed=6, init_actor="assets/policy/pid_clone.pt", anchor_epochs=20, anchor_learning_rate=1e-3, **TINY)
    env = HopperEnv(make_env_config(cfg))
    runner = HopperRunner(env, cfg, None)
    alg = runner.alg
    init_actor_from(alg.get_policy(), cfg.init_actor)
    obs = torch.cat([env.get_observations()["policy"] + 0.1 * torch.randn(16, 37) for _ in range(8)])
    from tensordict import TensorDict

    td = TensorDict({"policy": obs}, batch_size=[obs.shape[0]])
    alg._take_reference()
    assert alg.mode_drift(td) == {"drift_collective": 0.0, "drift_attitude": 0.0}
    with torch.no_grad():  # an output shift of 0.1 on the collective and on each attitude mode
        alg.actor.mlp[-1].bias += 0.1 * alg.basis.sum(0)
    before = alg.mode_drift(td)
    assert abs(before["drift_collective"] - 0.1) < 1e-5 and abs(before["drift_attitude"] - 0.1 * 3**0.5) < 1e-5
    alg.anchor_phase(td)
    after = alg.mode_drift(td)
    assert after["drift_attitude"] < 0.2 * before["drift_attitude"]
    assert abs(after["drift_collective"] - 0.1) < 0.02  # a fit of the attitude part alone moved it by 0.035


def test_clipped_likelihood_counts_a_sample_beyond_a_bound_as_the_whole_tail():
    from warphop.rl.noise import ClippedGaussianDistribution

    d = ClippedGaussianDistribution(2, init_std=0.1)
    mu = torch.tensor([[0.95, -0.2], [-0.97, 0.0]])
    d.update(mu)
    a = torch.tensor([[1.3, -0.25], [-1.05, 0.02]])  # beyond +1 / inside; beyond -1 / inside
    n = torch.distributions.Normal(mu, 0.1)
    ref0 = torch.log(1 - n.cdf(torch.tensor(1.0)))[0, 0] + n.log_prob(a)[0, 1]
    ref1 = torch.log(n.cdf(torch.tensor(-1.0)))[1, 0] + n.log_prob(a)[1, 1]
    assert torch.allclose(d.log_prob(a), torch.stack([ref0, ref1]), atol=1e-5)
    # every sample beyond the bound acts the same in the env, so it has the same likelihood
    assert torch.allclose(d.log_prob(a), d.log_prob(torch.tensor([[2.0, -0.25], [-3.0, 0.02]])))
    with pytest.raises(ValueError, match="clipped_likelihood"):
        preset("cpu", action_noise="colored", clipped_likelihood=True)


def test_the_collective_preset_is_the_lever_arm_it_was_measured_as():
    """docs/ppo.md measures the recipe as a lever of experiments/ppo_levers.py; the preset must train
    exactly that configuration (only the name, the length and the selection rule may differ)."""
    import dataclasses
    import pathlib
    import sys

    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "experiments"))
    from ppo_levers import ARMS, BASE

    over = {**BASE, **ARMS["coll0.2_priv_kl0.003_anchor_lam1_batch4x"]}
    arm = dataclasses.asdict(preset(over.pop("preset"), **over))
    rec = dataclasses.asdict(preset("collective"))
    differ = {k for k in rec if rec[k] != arm[k]}
    # bc_* fields do nothing with init_actor (no cloning)
    assert differ <= {"preset", "max_iterations", "select_by", "bc_dagger_rounds", "bc_episodes", "bc_epochs"}, differ
    assert rec["init_actor"] == arm["init_actor"] != "" and rec["bc_teacher"] == arm["bc_teacher"] == ""


def test_the_burst_preset_is_the_collective_recipe_from_the_burst_clone_whose_teacher_ships():
    """``burst`` differs from ``collective`` only in its start (docs/ppo.md, "The burst-shaped
    teacher"): the shipped clone of a burst-shaped PID, whose gains file ships beside it, names
    no machine path and gives the burst shape (full-duty stance entered above the touchdown height)."""
    import dataclasses

    from conftest import ROOT

    from warphop.pid.config import load_gains
    from warphop.rl.checkpoint import load_checkpoint

    a, b = dataclasses.asdict(preset("collective")), dataclasses.asdict(preset("burst"))
    assert {k for k in a if a[k] != b[k]} == {"preset", "init_actor"}
    assert b["init_actor"] == "assets/policy/burst_clone.pt" and b["bc_teacher"] == ""
    clone = load_checkpoint(f"{ROOT}/{b['init_actor']}")["warphop"]
    teacher = clone["train_cfg"]["bc_teacher"]
    assert teacher == "pid:assets/policy/burst_clone_teacher.json" and "/work" not in clone["note"]
    g = load_gains(f"{ROOT}/{teacher.partition(':')[2]}")
    assert g.stance_u == 1.0 and g.contact_on_z > g.touchdown_z and g.rebound_vz < 0 and g.aerial_u < 0.15


def test_the_collective_preset_learns_to_spend_less_thrust_and_the_fixed_set_reward_rises(tmp_path):
    """The ``collective`` recipe learns in the direction of the paper's reward: started from the
    shipped PID clone whose four motor outputs are all biased up by 0.3 (a hopper that wastes thrust
    in flight, fixed-set reward about 9/s against the clone's 18/s), twelve seeded iterations on
    128 envs (two of them critic-only) raise the deterministic actor's reward per second on the
    fixed evaluation set, through the power terms: the estimated power it pays in flight falls.
    The preset's other settings (collective noise 0.2, anchor, lambda 1, KL 0.003, privileged
    critic) are the ones the shipped policy was trained with."""
    from conftest import ROOT

    from warphop.rl.evaluate import fixed_set_reward
    from warphop.rl.policy import load_actor_model
    from warphop.rl.runner import train

    d = torch.load(f"{ROOT}/assets/policy/pid_clone.pt", weights_only=True)
    d["actor_state_dict"]["mlp.4.bias"] = d["actor_state_dict"]["mlp.4.bias"] + 0.3
    start = tmp_path / "overthrust.pt"
    torch.save(d, start)
    cfg = preset(
        "collective",
        init_actor=str(start),
        num_envs=128,
        num_steps_per_env=96,
        max_iterations=12,
        critic_warmup_iterations=2,
        save_interval=12,
        select_best=False,
        seed=0,
    )
    train(cfg, tmp_path / "run", quiet=True)
    before = fixed_set_reward(load_actor_model(tmp_path / "run" / "model_0.pt")[0], num_envs=64, seconds=3.0)
    after = fixed_set_reward(load_actor_model(tmp_path / "run" / "model_11.pt")[0], num_envs=64, seconds=3.0)
    assert after["alive_fraction"] == before["alive_fraction"] == 1.0
    assert after["reward_per_s"] > before["reward_per_s"] + 0.5, (before["reward_per_s"], after["reward_per_s"])
    assert after["terms"]["air_power"] > before["terms"]["air_power"] + 0.2, (before["terms"], after["terms"])
