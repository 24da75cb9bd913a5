"""Training with rsl-rl-lib: seeded reproducibility, checkpoints (atomic, weights_only, clear errors),
resume, a tiny run whose reward rises, and the ONNX export's parity with torch."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from warphop.rl.checkpoint import CheckpointError, load_checkpoint
from warphop.rl.config import preset
from warphop.rl.runner import train

TINY = dict(
    num_envs=32,
    num_steps_per_env=8,
    max_iterations=2,
    save_interval=1,
    bc_teacher="",
    critic_warmup_iterations=0,
    select_best=False,
)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("run")
    rec = train(preset("cpu", seed=3, **TINY), d, quiet=True)
    return d, rec


def params(path):
    return load_checkpoint(path)["actor_state_dict"]


def test_same_seed_gives_identical_parameters(tiny_run, tmp_path):
    d, _ = tiny_run
    train(preset("cpu", seed=3, **TINY), tmp_path / "b", quiet=True)
    train(preset("cpu", seed=4, **TINY), tmp_path / "c", quiet=True)
    a, b, c = params(d / "policy.pt"), params(tmp_path / "b" / "policy.pt"), params(tmp_path / "c" / "policy.pt")
    assert a.keys() == b.keys()
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert any(not torch.equal(a[k], c[k]) for k in a)


def test_run_folder_has_config_record_and_checkpoints(tiny_run):
    d, rec = tiny_run
    cfg = json.loads((d / "config.json").read_text())
    assert cfg["train"]["seed"] == 3 and cfg["env"]["num_envs"] == 32
    assert cfg["env"]["curriculum_steps"] == 2 * 8  # the curriculum spans the run
    assert rec["preset"] == "cpu" and rec["wall_time_s"] > 0 and rec["transitions"] == 2 * 32 * 8
    assert (d / "model_0.pt").is_file() and (d / "policy.pt").is_file()
    assert not list(d.glob("*.tmp"))  # atomic writes leave no temporary files
    assert list(d.glob("events.out.tfevents.*"))  # tensorboard


def test_resume_restores_optimizer_iteration_normaliser_and_rng(tiny_run, tmp_path):
    from warphop.env import HopperEnv
    from warphop.rl.runner import HopperRunner, make_env_config

    d, _ = tiny_run
    ck = load_checkpoint(d / "policy.pt")
    cfg = preset("cpu", seed=3, **TINY)
    env = HopperEnv(make_env_config(cfg))
    runner = HopperRunner(env, cfg, None)
    torch.manual_seed(123)
    runner.load(str(d / "policy.pt"))
    assert runner.current_learning_iteration == ck["warphop"]["next_iteration"] == 2
    assert torch.equal(torch.get_rng_state(), ck["warphop"]["torch_rng"])
    assert torch.equal(env.gen.get_state(), ck["warphop"]["env_rng"])
    assert env.common_step_counter == ck["warphop"]["env_step_counter"]
    sd = runner.alg.get_policy().state_dict()
    norm = [k for k in sd if "normalizer" in k]
    assert norm and all(torch.equal(sd[k], ck["actor_state_dict"][k]) for k in norm)
    opt = runner.alg.optimizer.state_dict()
    saved = ck["optimizer_state_dict"]
    assert opt["param_groups"][0]["lr"] == saved["param_groups"][0]["lr"]
    s0 = next(iter(opt["state"].values()))
    assert torch.equal(s0["exp_avg"], next(iter(saved["state"].values()))["exp_avg"])
    # training on from the checkpoint runs the remaining iterations only
    cfg4 = preset("cpu", seed=3, **{**TINY, "max_iterations": 3})
    rec = train(cfg4, tmp_path / "resumed", resume=str(d / "policy.pt"), quiet=True)
    assert rec["transitions"] == 1 * 32 * 8
    assert load_checkpoint(tmp_path / "resumed" / "policy.pt")["warphop"]["next_iteration"] == 3


def test_critic_warm_up_freezes_the_actor_and_a_resume_does_not_repeat_it(tmp_path):
    """critic_warmup_iterations = 2: the actor (MLP and std) is unchanged by updates 0 and 1 while
    the critic learns; update 2 moves it. Resumed from iteration 1's checkpoint, the run's next
    update is again the first unfrozen one (the warm-up is counted across the resume)."""
    cfg = preset("cpu", seed=6, **{**TINY, "max_iterations": 3, "critic_warmup_iterations": 2})
    train(cfg, tmp_path / "a", quiet=True)
    ck = {i: load_checkpoint(tmp_path / "a" / f"model_{i}.pt") for i in (0, 1, 2)}
    a = {i: c["actor_state_dict"] for i, c in ck.items()}
    c = {i: ck[i]["critic_state_dict"] for i in ck}
    weights = [k for k in a[0] if "normalizer" not in k]
    assert all(torch.equal(a[0][k], a[1][k]) for k in weights)  # frozen through the warm-up
    assert any(not torch.equal(c[0][k], c[1][k]) for k in c[0] if "normalizer" not in k)  # the critic learns
    assert any(not torch.equal(a[1][k], a[2][k]) for k in weights)  # the first PPO update moves it
    train(cfg, tmp_path / "b", resume=str(tmp_path / "a" / "model_1.pt"), quiet=True)
    b = load_checkpoint(tmp_path / "b" / "policy.pt")["actor_state_dict"]
    assert any(not torch.equal(a[1][k], b[k]) for k in weights)


def test_corrupt_or_foreign_checkpoints_fail_clearly(tmp_path):
    bad = tmp_path / "corrupt.pt"
    bad.write_bytes(b"\x00not a torch file")
    with pytest.raises(CheckpointError, match="corrupt.pt: not a loadable torch checkpoint"):
        load_checkpoint(bad)
    foreign = tmp_path / "foreign.pt"
    torch.save({"model": torch.zeros(2)}, foreign)
    with pytest.raises(CheckpointError, match="no 'actor_state_dict'"):
        load_checkpoint(foreign)

    from fractions import Fraction

    pickled = tmp_path / "pickled.pt"
    torch.save({"actor_state_dict": Fraction(1, 3)}, pickled)  # needs full unpickling: weights_only refuses it
    with pytest.raises(CheckpointError, match="pickled.pt"):
        load_checkpoint(pickled)
    with pytest.raises(CheckpointError, match="no such checkpoint"):
        load_checkpoint(tmp_path / "missing.pt")


def test_cli_reports_a_bad_checkpoint_with_exit_code_2(tmp_path, capsys):
    from warphop.cli import main

    bad = tmp_path / "x.pt"
    bad.write_text("garbage")
    assert main(["play", "--controller", f"ppo:{bad}", "--duration", "0.1", "--no-progress"]) == 2
    assert "x.pt" in capsys.readouterr().err


def test_ship_writes_the_four_files_with_segments_lineage_and_totals(tmp_path, capsys):
    """``warphop ship``: a run trained in two segments (a ``--resume`` adds one) from a shipped
    policy becomes ``<name>.{pt,onnx,json,training.json}``: the .pt is the checkpoint byte for byte,
    the sidecar names its hash, the record lists both segments with their command lines, counts the
    transitions and the wall time to the checkpoint and embeds the parent's record; a folder
    without a run record is refused naming the file, and nothing is written."""
    from warphop.cli import main

    parent_dir = tmp_path / "shipped"
    parent_dir.mkdir()
    parent = parent_dir / "parent.pt"
    first = tmp_path / "first"
    train(preset("cpu", seed=5, **TINY), first, quiet=True)
    assert main(["ship", "--run-dir", str(first), "--name", "parent", "--out-dir", str(parent_dir)]) == 0
    run = tmp_path / "run"
    args = ["--preset", "finetune", "--init-actor", str(parent), "--num-envs", "32", "--steps", "8", "--save-interval", "1"]
    args += ["--critic-warmup", "0", "--no-select-best", "--quiet", "--run-dir", str(run)]
    assert main(["train", *args, "--iterations", "2"]) == 0
    assert main(["train", *args, "--iterations", "3", "--resume", str(run / "model_1.pt")]) == 0
    out = tmp_path / "out"
    assert main(["ship", "--run-dir", str(run), "--checkpoint", "model_2.pt", "--name", "p", "--out-dir", str(out)]) == 0
    assert (out / "p.pt").read_bytes() == (run / "model_2.pt").read_bytes()
    side = json.loads((out / "p.json").read_text())
    import hashlib

    assert side["source"]["sha256"] == hashlib.sha256((run / "model_2.pt").read_bytes()).hexdigest()
    assert (out / "p.onnx").stat().st_size > 0
    rec = json.loads((out / "p.training.json").read_text())
    assert rec["checkpoint_iteration"] == 2 and rec["transitions_to_checkpoint"] == 3 * 32 * 8
    assert [s["iterations"] for s in rec["segments"]] == [[0, 1], [2, 2]]
    assert "--iterations 2" in rec["segments"][0]["command"] and "--resume" in rec["segments"][1]["command"]
    walls = [r["wall_s"] for r in rec["history"]]
    assert [r["iteration"] for r in rec["history"]] == [0, 1, 2] and walls == sorted(walls)
    assert rec["wall_time_to_checkpoint_s"] == round(walls[-1], 1) > 0
    assert rec["warm_start"]["seed"] == 5 and rec["warm_start"]["transitions_to_checkpoint"] == 2 * 32 * 8
    assert rec["transitions_total"] == (3 + 2) * 32 * 8
    capsys.readouterr()
    assert main(["ship", "--run-dir", str(tmp_path / "shipped"), "--out-dir", str(tmp_path / "none")]) == 2
    assert "training_record.json" in capsys.readouterr().err
    assert not (tmp_path / "none").exists()


def test_ppo_storage_holds_the_observation_each_action_was_sampled_from():
    """rsl-rl's ``PPO.act`` keeps a reference to the observations and stores them after
    ``env.step``; the env must hand out fresh tensors or storage would hold o_{t+1} beside a_t
    (the bug that made every fine-tuning run collapse). The stored observations of a short
    rollout are the ones the actor saw, step by step, and the actions are reproduced from them."""
    from warphop.env import HopperEnv
    from warphop.rl.runner import HopperRunner, make_env_config

    cfg = preset(
        "cpu",
        seed=5,
        num_envs=8,
        num_steps_per_env=6,
        max_iterations=1,
        bc_teacher="",
        critic_warmup_iterations=0,
        select_best=False,
    )
    env = HopperEnv(make_env_config(cfg))
    runner = HopperRunner(env, cfg, None)
    alg = runner.alg
    seen = []
    obs = env.get_observations()
    with torch.inference_mode():
        for _ in range(cfg.num_steps_per_env):
            seen.append(obs["policy"].clone())
            actions = alg.act(obs)
            obs, rewards, dones, extras = env.step(actions)
            alg.process_env_step(obs, rewards, dones, extras)
    stored = alg.storage.observations["policy"]
    for t, o in enumerate(seen):
        assert torch.equal(stored[t], o), f"step {t}: storage holds a different observation"
    assert not torch.equal(stored[1], stored[0])  # the test would not notice a frozen buffer otherwise
    mean = alg.actor(TensorDict({"policy": stored[2]}, batch_size=[8]))
    assert torch.allclose(mean, alg.storage.distribution_params[0][2], atol=1e-6)


def test_train_rejects_an_out_of_range_curriculum_cap_naming_the_flag(tmp_path, capsys):
    from warphop.cli import main

    assert main(["train", "--curriculum-max", "1.5", "--run-dir", str(tmp_path / "r"), "--quiet"]) == 2
    assert "curriculum_max" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()  # nothing was started
    with pytest.raises(ValueError, match="curriculum_max"):
        preset("cpu", curriculum_max=-0.1)


def test_a_wider_effectiveness_range_reaches_the_env_draws_and_bad_ranges_are_refused(tmp_path, capsys):
    """``--eff-force-range`` / ``--eff-torque-range`` (training for the battery's sag) replace the
    asset's U[0.95, 1.05] / U[0.9, 1.1] in the env the run trains on: every episode's draw lies in
    the new range and some lie beyond the paper's. An empty or non-positive range is refused."""
    from warphop.cli import main
    from warphop.env import HopperEnv
    from warphop.rl.runner import make_env_config

    cfg = preset("collective", num_envs=256, eff_force_range=(0.95, 1.25), eff_torque_range=(0.9, 1.25))
    env = HopperEnv(make_env_config(cfg))
    env.reset()
    eta_f, eta_t = env._act["eta_f"].numpy(), env._act["eta_t"].numpy()
    assert env.cfg.eff_force_range == (0.95, 1.25) and env.cfg.eff_torque_range == (0.9, 1.25)
    assert 0.95 <= eta_f.min() and eta_f.max() <= 1.25 and (eta_f > 1.05).mean() > 0.5
    assert 0.9 <= eta_t.min() and eta_t.max() <= 1.25 and (eta_t > 1.1).mean() > 0.3
    assert main(["train", "--eff-force-range", "1.2", "1.0", "--run-dir", str(tmp_path / "r"), "--quiet"]) == 2
    assert "eff_force_range" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()
    with pytest.raises(ValueError, match="eff_torque_range"):
        preset("cpu", eff_torque_range=(0.0, 1.1))


def test_a_tiny_training_run_raises_the_reward():
    """The whole pipeline (env -> reward kernel -> estimator -> rsl-rl PPO) learns: with every
    reward weight zeroed except the estimated-power terms (lambda_P, lambda_air), PPO on 64 envs
    lowers the motor commands and the per-step reward rises within ten iterations (seeded, so the
    run is the same every time on one machine)."""
    from warphop.env import HopperEnv
    from warphop.rl.runner import HopperRunner, make_env_config

    cfg = preset(
        "cpu",
        seed=1,
        num_envs=64,
        num_steps_per_env=50,
        max_iterations=10,
        bc_teacher="",
        critic_warmup_iterations=0,
        select_best=False,
        init_noise_std=0.4,
        learning_rate=3e-4,
    )
    zero = {
        k: 0.0
        for k in (
            "w_surv",
            "w_dxy",
            "w_dz",
            "w_yaw",
            "w_att",
            "w_omega",
            "w_lazy",
            "w_xy_err",
            "w_goal",
            "w_lat",
            "w_rate",
            "w_progress",
            "w_term",
            "w_E",
            "w_A",
            "lambda_hov",
        )
    }
    torch.manual_seed(cfg.seed)
    env = HopperEnv(make_env_config(cfg, **zero))
    rewards, commands = [], []
    step = env.step

    def recording_step(a):
        out = step(a)
        rewards.append(out[1].mean().item())
        commands.append(env._u_target.mean().item())
        return out

    env.step = recording_step
    HopperRunner(env, cfg, None).learn(cfg.max_iterations)
    r = np.asarray(rewards).reshape(cfg.max_iterations, -1).mean(1)
    u = np.asarray(commands).reshape(cfg.max_iterations, -1).mean(1)
    assert r[-3:].mean() > r[:3].mean() + 0.003, r.round(4)  # rewards are negative: less power
    assert u[-3:].mean() < u[:3].mean(), u.round(4)


def test_onnx_export_matches_torch_and_drives_the_same_rollout(tiny_run, tmp_path):
    import onnxruntime as ort

    from warphop.rl.export import export_onnx
    from warphop.rl.policy import load_actor
    from warphop.rl.evaluate import play

    d, _ = tiny_run
    out = export_onnx(d / "policy.pt", tmp_path / "p.onnx")
    side = json.loads(out.with_suffix(".json").read_text())
    assert side["observation"]["dim"] == 37 and side["observation"]["quaternion_order"].startswith("wxyz")
    assert side["timing"]["assumed_delay_steps"] == 3 and "0.5 * a + 0.5" in side["action"]["scaling"]
    actor, _ = load_actor(d / "policy.pt")
    sess = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    x = torch.randn(256, 37, generator=torch.Generator().manual_seed(0)) * 2
    ref = actor(x).detach().numpy()
    got = sess.run(None, {"obs": x.numpy()})[0]
    assert np.abs(got - ref).max() < 1e-5
    a_t, _ = play(f"ppo:{d / 'policy.pt'}", seed=2, duration=1.0)
    a_o, _ = play(f"onnx:{out}", seed=2, duration=1.0)
    # the tiny policy tips over; once its body strikes the ground the impact amplifies the two runtimes'
    # 1e-6 output differences, so the rollouts are compared until the COM comes within 0.2 m of the
    # ground (the body box reaches 0.15 m from it), here the first ~70 of 100 steps
    k = int(np.argmax(a_t["p"][:, 0, 2] < 0.2)) or len(a_t["p"])
    assert k > 50
    np.testing.assert_allclose(a_o["p"][:k], a_t["p"][:k], atol=1e-4)
    np.testing.assert_allclose(a_o["u_target"][:k], a_t["u_target"][:k], atol=1e-4)


def test_behaviour_cloning_imitates_the_teacher_and_freezes_the_normaliser():
    """The warm start fits the PID's actions on its own states far better than the untrained actor."""
    from warphop.env import HopperEnv
    from warphop.rl.bc import BCConfig, collect_teacher_data, fit_actor
    from warphop.rl.runner import HopperRunner, freeze_normaliser, make_env_config

    cfg = preset("cpu", seed=0, **TINY)
    env = HopperEnv(make_env_config(cfg))
    actor = HopperRunner(env, cfg, None).alg.get_policy()
    bc = BCConfig(num_envs=32, episodes=2, episode_s=1.5, epochs=15, batch_size=512)
    obs, act, stats = collect_teacher_data(env.cfg, bc, seed=0)
    assert stats["samples"] == len(obs) == len(act) and len(obs) > 32 * 100
    assert act.min() >= -1 and act.max() <= 1 and act.std() > 0.1  # the PID pulses, it is not constant
    test_o, test_a, _ = collect_teacher_data(env.cfg, bc, seed=1)  # held-out episodes

    def mse():
        from tensordict import TensorDict

        with torch.no_grad():
            return torch.mean((actor(TensorDict({"policy": test_o}, batch_size=[len(test_o)])) - test_a) ** 2).item()

    before = mse()
    fit_actor(actor, obs, act, bc, seed=0)
    after = mse()
    assert after < 0.5 * before, (before, after)
    freeze_normaliser(actor)
    n0 = actor.obs_normalizer.count.item()
    actor.train()
    from tensordict import TensorDict

    actor.update_normalization(TensorDict({"policy": obs[:64] + 5.0}, batch_size=[64]))
    assert actor.obs_normalizer.count.item() == n0


def test_hopper_env_is_an_rsl_rl_vecenv_with_the_declared_sizes():
    from rsl_rl.env import VecEnv

    from warphop.env import EnvConfig, HopperEnv

    env = HopperEnv(EnvConfig(num_envs=3))
    assert isinstance(env, VecEnv)
    assert (env.num_envs, env.num_actions, env.max_episode_length) == (3, 4, 1500)
    assert env.get_observations()["policy"].shape == (3, 37) and env.episode_length_buf.shape == (3,)


def test_a_run_record_without_segments_reads_as_one_segment_from_iteration_zero():
    """Run records written before runs kept their segments: one that never resumed is one segment
    of all its iterations (its wall time, its command unknown); a resumed one has none to infer."""
    from warphop.rl.runner import record_segments

    old = {"iterations": 40, "wall_time_s": 956.0, "resumed_from": None}
    assert record_segments(old) == [{"iterations": [0, 39], "wall_s": 956.0, "command": None}]
    assert record_segments({**old, "resumed_from": "runs/x/model_39.pt"}) == []
    segs = [{"iterations": [0, 1], "wall_s": 1.0, "command": "warphop train"}]
    assert record_segments({**old, "segments": segs}) == segs
