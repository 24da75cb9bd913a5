"""Analytic policy gradients through the simulator (warphop/rl/apg.py, docs/apg.md)."""

from __future__ import annotations

import json

import pytest
import torch

from warphop.rl.apg import APGConfig, APGError, APGTrainer, train_apg


def _small(**kw) -> APGConfig:
    base = dict(
        num_envs=16,
        horizon=8,
        max_iterations=4,
        critic_warmup_iterations=0,
        eval_interval=2,
        save_interval=2,
        select_best=False,
        seed=3,
        eval_s=0.5,
    )
    base.update(kw)
    return APGConfig(**base)


def _hopping(trainer: APGTrainer, steps: int = 60):
    """A carry some way into the drop (the starts are at rest; this puts some hoppers in contact)."""
    with torch.no_grad():
        carry = trainer.carry
        for _ in range(steps):
            carry, _ = trainer.loop.step(trainer._theta(), carry, None, trainer.P)
    return carry.detached()


def test_apg_loss_gradient_matches_central_finite_differences():
    """The window loss's gradient along a random parameter direction equals the central finite
    difference of the loss within 5 % (same carry, same noise; contact included)."""
    torch.manual_seed(0)
    tr = APGTrainer(_small(bootstrap=True, gradient_modes="all"))  # the true gradient, no projection
    carry = _hopping(tr)
    noise = 0.01 * torch.randn(tr.cfg.horizon + 1, tr.cfg.num_envs, 37, generator=torch.Generator().manual_seed(1))
    params = list(tr.actor.mlp.parameters())
    loss, _, _ = tr.window(carry.detached(), noise, None)
    grads = torch.autograd.grad(loss, params)
    gen = torch.Generator().manual_seed(2)
    direction = [torch.randn(p.shape, generator=gen) for p in params]
    norm = torch.sqrt(sum((d**2).sum() for d in direction))
    direction = [d / norm for d in direction]
    analytic = float(sum((g * d).sum() for g, d in zip(grads, direction)))
    eps = 1e-3

    def loss_at(sign):
        with torch.no_grad():
            for p, d in zip(params, direction):
                p.add_(d, alpha=sign * eps)
            value = float(tr.window(carry.detached(), noise, None)[0])
            for p, d in zip(params, direction):
                p.add_(d, alpha=-sign * eps)
        return value

    fd = (loss_at(+1) - loss_at(-1)) / (2 * eps)
    assert abs(analytic) > 1e-4
    assert fd == pytest.approx(analytic, rel=0.05)


def test_apg_steps_lower_the_loss_on_a_fixed_batch():
    """Seeded APG actor steps on one fixed window (carry and noise held) lower its loss, for both
    the Adam and the trust-region step."""
    for step in ("adam", "trust"):
        tr = APGTrainer(_small(bootstrap=False, actor_step=step, actor_lr=1e-4, action_step=0.01, gradient_modes="all"))
        carry = _hopping(tr)
        noise = torch.zeros(tr.cfg.horizon + 1, tr.cfg.num_envs, 37)
        first = None
        for _ in range(5):
            loss, _, data = tr.window(carry.detached(), noise, None)
            tr.actor_opt.zero_grad(set_to_none=True)
            loss.backward()
            if step == "trust":
                tr._trust_step(torch.cat(data["seen"]))
            else:
                tr.actor_opt.step()
            first = float(loss) if first is None else first
        final = float(tr.window(carry.detached(), noise, None)[0])
        assert final < first, step


def test_apg_same_seed_gives_identical_parameters():
    a, b = APGTrainer(_small()), APGTrainer(_small())
    for _ in range(3):
        a.iteration()
        b.iteration()
    for (k, p), q in zip(a.actor.named_parameters(), b.actor.parameters()):
        assert torch.equal(p, q), k
    for p, q in zip(a.critic.parameters(), b.critic.parameters()):
        assert torch.equal(p, q)


def test_apg_collective_gradient_moves_only_the_collective_on_the_window():
    """With gradient_modes = "collective" the cotangent of the actions lies on the collective mode:
    the parameter gradient equals that of the loss with the projected action cotangent."""
    tr = APGTrainer(_small(gradient_modes="collective"))
    obs = torch.randn(32, 37)
    out = tr.actor(obs)
    g = torch.randn(32, 4)
    (out * g).sum().backward()
    grads = [p.grad.clone() for p in tr.actor.mlp.parameters()]
    tr.actor.zero_grad()
    tr.actor.project = None
    P = tr.collective.T @ tr.collective
    (tr.actor(obs) * (g @ P)).sum().backward()
    for a, b in zip(grads, (p.grad for p in tr.actor.mlp.parameters())):
        assert torch.allclose(a, b, atol=1e-6)
    assert torch.allclose(P @ torch.ones(4), torch.ones(4), atol=1e-6)  # collective passes
    assert torch.allclose(P @ torch.tensor([1.0, -1.0, 1.0, -1.0]), torch.zeros(4), atol=1e-6)


def test_apg_run_writes_ppo_compatible_checkpoints_and_resumes(tmp_path):
    """A short run writes model_<it>.pt / policy.pt that load as ``ppo:PATH`` controllers and export
    to ONNX; --resume continues at the next iteration and keeps the earlier history; its ship record
    counts the windows' transitions."""
    from warphop.rl.export import export_onnx
    from warphop.rl.policy import load_actor

    cfg = _small(max_iterations=2)
    rec = train_apg(cfg, tmp_path / "run", progress=None)
    assert rec["algo"] == "apg" and len(rec["history"]) == 2 and rec["error"] is None
    assert "val_power_W" in rec["history"][0] and "reward_per_s/power" in rec["history"][0]
    actor, meta = load_actor(tmp_path / "run" / "policy.pt")
    assert meta["algo"] == "apg" and actor(torch.zeros(3, 37)).shape == (3, 4)
    out = export_onnx(tmp_path / "run" / "policy.pt", tmp_path / "p.onnx")
    assert out.is_file() and json.loads(out.with_suffix(".json").read_text())["source"]["preset"] == "apg"
    cfg2 = _small(max_iterations=4)
    rec2 = train_apg(cfg2, tmp_path / "run", resume=str(tmp_path / "run" / "model_2.pt"), progress=None)
    assert [r["iteration"] for r in rec2["history"]] == [0, 1, 2, 3]
    assert rec2["resumed_from"].endswith("model_2.pt")
    # one segment per invocation, the resumed one from the checkpoint's window
    assert [g["iterations"] for g in rec2["segments"]] == [[0, 1], [2, 3]]
    assert rec2["segments"][1]["resumed_from"].endswith("model_2.pt") and rec2["segments"][1]["wall_s"] > 0
    # `warphop ship` counts an APG window as num_envs x horizon transitions (model_2 follows windows 0, 1)
    from warphop.rl.ship import training_summary

    summary = training_summary(tmp_path / "run", checkpoint="model_2.pt")
    assert summary["checkpoint_iteration"] == 1 and summary["transitions_to_checkpoint"] == 2 * 16 * 8


def test_apg_non_finite_gradient_stops_the_run_naming_iteration_and_window(tmp_path, monkeypatch):
    cfg = _small(max_iterations=6)
    real = APGTrainer.window

    def poisoned(self, carry, obs_noise, act_noise):
        loss, c, d = real(self, carry, obs_noise, act_noise)
        return (loss * float("nan") if self.iteration_k >= 3 else loss), c, d

    monkeypatch.setattr(APGTrainer, "window", poisoned)
    with pytest.raises(APGError, match=r"iteration 3 \(window of control steps 24\.\.31"):
        train_apg(cfg, tmp_path / "run", progress=None)
    kept = sorted(p.name for p in (tmp_path / "run").glob("model_*.pt"))
    assert kept == ["model_0.pt", "model_2.pt"]  # the last good checkpoints survive
    rec = json.loads((tmp_path / "run" / "training_record.json").read_text())
    assert "iteration 3" in rec["error"] and len(rec["history"]) == 3


@pytest.mark.parametrize(
    "field,value",
    [
        ("horizon", 0),
        ("gamma", 1.5),
        ("actor_step", "sgd"),
        ("gradient_modes", "roll"),
        ("action_step", 0.0),
        ("critic_iterations", -1),
        ("variant", "no_energy"),
    ],
)
def test_apg_config_refuses_bad_values_naming_the_field(field, value):
    with pytest.raises(ValueError, match=f"APGConfig.{field}"):
        APGConfig(**{field: value}).validate()


def test_apg_without_critic_moves_the_actor_as_with_it_and_refuses_bootstrap():
    """Without ``bootstrap`` the critic never enters the actor's objective: a window's actor step is
    the same with the critic fitted or skipped (``critic_iterations = 0``), and the record has no
    value loss; a bootstrapped objective without a critic is refused."""
    fitted, skipped = APGTrainer(_small()), APGTrainer(_small(critic_iterations=0))
    critic0 = [p.clone() for p in skipped.critic.parameters()]
    rec_f, rec_s = fitted.iteration(), skipped.iteration()
    moved, start = False, APGTrainer(_small()).actor.parameters()
    for (k, p), q, p0 in zip(fitted.actor.named_parameters(), skipped.actor.parameters(), start):
        assert torch.equal(p, q), k
        moved |= not torch.equal(p, p0)
    assert moved  # the step did move the actor
    assert all(torch.equal(p, p0) for p, p0 in zip(skipped.critic.parameters(), critic0))
    assert "value_loss" in rec_f and "value_loss" not in rec_s
    assert rec_s["loss"] == rec_f["loss"]
    with pytest.raises(ValueError, match="APGConfig.critic_iterations = 0.*bootstrap"):
        APGConfig(critic_iterations=0, bootstrap=True).validate()


def test_apg_reward_weights_enter_the_objective_but_not_the_validation(tmp_path):
    w = tmp_path / "apex.json"
    w.write_text(json.dumps({"w_A": 16.0}))
    tr = APGTrainer(_small(reward_weights=str(w)))
    paper = APGTrainer(_small())
    assert tr.P["w_A"] == 16.0 and paper.P["w_A"] == 8.0
    # the same actor on the same batch: a doubled apex anchor changes the window's loss
    assert not torch.equal(tr.window(tr.carry.detached(), None, None)[0], paper.window(paper.carry.detached(), None, None)[0])
    tr.validate()
    assert tr._val[0].base["w_A"] == 8.0  # validation and selection keep the paper's reward
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"w_apex": 1.0}))
    with pytest.raises(ValueError, match="APGConfig.reward_weights: .*bad.json.*w_apex"):
        APGConfig(reward_weights=str(bad)).validate()


def test_apg_cli_refuses_ppo_only_flags(capsys):
    from warphop.cli import main

    with pytest.raises(SystemExit, match="--privileged-critic is a PPO option"):
        main(["train", "--algo", "apg", "--privileged-critic"])
