"""warphop.task: one task definition. A modified task (a weight doubled, a term removed) changes the
env's reward kernel and the differentiable mirror alike, and the two still agree at every gate;
every term has both formulas; the env's step and the closed loop's step agree term by term on the
same inputs; the PID loss and the metrics measure the same energy per hop."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch
import warp as wp

from warphop import metrics
from warphop.task import PARAMS, TASK, TERM_NAMES, TERMS, Task, cycle_energy


def test_every_term_has_a_warp_and_a_torch_formula_and_a_weight():
    from warphop.kernels.env import TERM_FUNCS
    from warphop.tuning.differentiable import TORCH_TERMS

    assert set(TERM_FUNCS) == set(TERM_NAMES) == set(TORCH_TERMS)
    assert all(t.weight in PARAMS for t in TERMS)
    assert TASK.terms == TERM_NAMES and dict(TASK.params) == dict(PARAMS)
    with pytest.raises(ValueError, match="unknown reward terms"):
        Task(("survival", "no_such_term"))
    with pytest.raises(ValueError, match="unknown task parameters"):
        TASK.replace(w_nope=1.0)


def _gate_env(task):
    """An env whose environments sit on both sides of every gate of eq. 20-21: contact with z above
    z_hov, z below 0, the lazy and goal thresholds, termination by height and by tilt, the hover
    window of |v_z|."""
    from warphop.env import EnvConfig, HopperEnv

    zs, cs, vzs = (-0.1, 0.03, 0.2, 0.45, 0.6, 1.2), (0.0, 1.0), (0.0, 0.2, -0.3, 1.5)
    combos = list(itertools.product(zs, cs, vzs, (0.0, 0.8), (0.1, 0.6)))
    n = len(combos)
    env = HopperEnv(EnvConfig(num_envs=n, obs_noise_std=0.0, seed=5, curriculum_steps=0, variant="power_proxy"), task=task)
    v = env._views[env._cur]
    g = torch.Generator().manual_seed(3)
    for i, (z, c, vz, tilt, xy) in enumerate(combos):
        v["body_p"][i] = torch.tensor([xy, 0.0, z])
        v["body_v"][i] = torch.tensor([0.3, -0.1, vz])
        v["body_q"][i] = torch.tensor([np.sqrt(tilt / 2), np.sqrt(tilt / 2), 0.05, np.sqrt(1.0 - tilt - 0.0025)])
        v["body_w"][i] = torch.tensor([0.2, -0.4, 0.1])
        v["contact"][i] = c
    env.target[:] = torch.tensor([0.0, 0.0, 1.2])
    env.action[:] = torch.rand(n, 4, generator=g) * 2 - 1
    env.action_hist[:] = torch.rand(n, 20, generator=g) * 2 - 1
    env.power_hat[:] = torch.rand(n, generator=g) * 60
    env.d_xy_prev[:] = torch.rand(n, generator=g)
    return env, v


def _env_and_mirror(task):
    from warphop.tuning import differentiable as D

    env, v = _gate_env(task)
    prev, dxy_prev = env.action_hist[:, -4:].clone(), env.d_xy_prev.clone()
    env.compute_reward(env.state)
    st = {k: t for k, t in v.items()}
    P = env.task.param_dict(env.dt, env.asset.g)
    mirror, term, _ = D.reward_terms(
        P, st, st["contact"], env.target, env.action, prev, env.power_hat, dxy_prev, terms=env.task.terms
    )
    assert torch.equal(term, env.terminated)
    return env, env.terms.clone(), mirror, st


@pytest.mark.parametrize("edit", ["double_w_E", "remove_hover", "both"])
def test_a_modified_task_changes_env_and_mirror_alike_and_they_still_agree_at_every_gate(edit):
    base_env, base, base_mirror, st = _env_and_mirror(TASK)
    task = TASK
    if edit in ("double_w_E", "both"):
        task = task.replace(w_E=2 * PARAMS["w_E"])
    if edit in ("remove_hover", "both"):
        task = task.without("hover")
    env, got, mirror, _ = _env_and_mirror(task)
    assert env.term_names == task.terms and got.shape[1] == len(task.terms) == mirror.shape[1]
    # kernel and mirror agree on the modified task (float32 rounding)
    np.testing.assert_allclose(mirror.numpy(), got.numpy(), rtol=1e-5, atol=1e-6)
    # ... and each column changed as the edit says
    for j, name in enumerate(task.terms):
        want = base[:, TERM_NAMES.index(name)]
        if name == "energy_manifold" and edit != "remove_hover":
            want = 2 * want
        np.testing.assert_allclose(got[:, j].numpy(), want.numpy(), rtol=1e-6, atol=0)
    assert ("hover" in env.term_names) == (edit == "double_w_E")
    np.testing.assert_allclose(env.reward.numpy(), got.sum(1).numpy(), rtol=1e-5, atol=1e-5)
    hov = base[:, TERM_NAMES.index("hover")]
    assert (hov != 0).any()  # the removed term was active in the base task
    if edit == "remove_hover":
        np.testing.assert_allclose(env.reward.numpy(), (base_env.reward - hov).numpy(), rtol=1e-5, atol=1e-5)
    # the gates were crossed: z below 0 and above z_hov, contact and flight, terminated and not
    z, c = st["body_p"][:, 2], st["contact"]
    assert (z < 0).any() and ((z > PARAMS["z_hov"]) & (c > 0.5)).any() and ((z > PARAMS["z_hov"]) & (c < 0.5)).any()
    assert env.terminated.any() and (~env.terminated).any()
    assert env.cfg.w_E == task.params["w_E"]  # the config records the numbers in use


def test_env_config_overrides_apply_on_top_of_the_task():
    from warphop.env import EnvConfig

    t = TASK.without("lazy").configured(EnvConfig(w_A=3.0, variant="no_efficiency"))
    assert t.terms == tuple(k for k in TERM_NAMES if k != "lazy")
    assert t.params["w_A"] == 3.0 and t.params["lambda_P"] == t.params["lambda_air"] == t.params["lambda_hov"] == 0.0
    assert t.params["w_E"] == PARAMS["w_E"]


def _zero_actor():
    actor = torch.nn.Linear(37, 4)
    with torch.no_grad():
        actor.weight.zero_()
        actor.bias.zero_()
    return actor


def test_env_step_and_closed_loop_step_agree_term_by_term_on_the_same_inputs():
    """The batched no-tape step (HopperEnv.step) and the taped one (ClosedLoop.step) run the same
    stages (warphop.task.control_step): from the same start with the same actions they give the
    same ESC commands, P_hat, states, reward terms and observations."""
    from warphop.env import EnvConfig, HopperEnv
    from warphop.tuning.closed_loop import ClosedLoop
    from warphop.tuning.reward_config import RewardTuneConfig
    from warphop.tuning.differentiable import observation

    n, steps = 6, 60
    env = HopperEnv(EnvConfig(num_envs=n, obs_noise_std=0.0, seed=1, randomize=False, curriculum_steps=0))
    env.auto_reset = False
    loop = ClosedLoop(RewardTuneConfig(num_envs=n, randomize=False, obs_noise_std=0.0, hover_z=0.0, hover_v=0.0), _zero_actor())
    carry = loop.reset(0)
    # the closed loop's start (drop heights, targets) into the env
    ids = torch.arange(n)
    env.set_state(ids, carry.state["body_p"].clone(), carry.state["body_q"].clone())
    env.set_targets(loop.target.clone())
    env._act["delay"][:] = loop.delay.to(torch.int32)
    carry.d_xy = env.d_xy_prev.clone()
    theta = dict(loop.actor.named_parameters())
    g = torch.Generator().manual_seed(4)
    zeros = torch.zeros(n, 37)
    saw_contact = False
    with torch.no_grad():
        for t in range(steps):
            a = torch.rand(n, 4, generator=g) * 1.4 - 0.5
            carry, o = loop.step(theta, carry, zeros, loop.base, smooth=False, action_noise=a)
            obs, _, _, _ = env.step(a)
            np.testing.assert_allclose(o.pwm.numpy(), env.power_input.numpy(), rtol=0, atol=1e-7)
            np.testing.assert_allclose(o.terms.numpy(), env.terms.numpy(), rtol=1e-4, atol=2e-5)
            assert torch.equal(o.terminated, env.terminated)
            v = env._views[env._cur]
            for f in ("body_p", "body_v", "body_q", "motor_u"):
                np.testing.assert_allclose(carry.state[f].numpy(), v[f].numpy(), rtol=1e-5, atol=1e-5)
            o_next = observation(carry.state, carry.contact, loop.target, carry.action_hist)
            np.testing.assert_allclose(o_next.numpy(), obs["policy"].numpy(), rtol=1e-4, atol=1e-4)
            saw_contact |= bool((env.state.contact.numpy() > 0.5).any())
    assert saw_contact  # the comparison crossed a touchdown


def test_pid_loss_and_metrics_measure_the_same_energy_per_hop():
    """A synthetic record of three stances: the PID loss's step-by-step tracking (kernels/pid_loss.py)
    and metrics.energy_per_hop (lowest points of stance, warphop.task.cycle_energy) agree."""
    from warphop.kernels.pid_loss import LossMemory, LossWeights, loss_final, loss_reset, loss_track

    T, dt = 400, 0.01
    t = np.arange(T) * dt
    z = 0.3 + 0.9 * np.abs(np.sin(np.pi * t / 1.17 + 0.4))  # three bounces
    contact = (z < 0.33).astype(np.float32)
    rng = np.random.default_rng(0)
    power = rng.uniform(5, 25, T).astype(np.float32)
    e_ref, hops = metrics.energy_per_hop(power, z, contact, dt)
    assert hops >= 2 and np.isfinite(e_ref)
    b = metrics.cycle_boundaries(z, contact)
    assert e_ref == pytest.approx(cycle_energy(power, b, dt)[0])
    W = LossWeights()
    W.energy, W.apex, W.landing, W.failure, W.z_fail, W.tilt_fail = 1.0, 0.0, 0.0, 0.0, 0.05, 0.5
    arr = lambda x, dtype=float: wp.array(np.asarray(x, np.float32), dtype=dtype)  # noqa: E731
    tgt = wp.array(np.array([[0.0, 0.0, 1.2]], np.float32), dtype=wp.vec3)
    quat = wp.array(np.array([[0.0, 0.0, 0.0, 1.0]], np.float32), dtype=wp.quat)
    m0, m1 = wp.zeros(1, dtype=LossMemory), wp.zeros(1, dtype=LossMemory)
    pos = lambda k: wp.array(np.array([[0.0, 0.0, z[k]]], np.float32), dtype=wp.vec3)  # noqa: E731
    wp.launch(loss_reset, dim=1, inputs=[pos(0), arr(contact[:1])], outputs=[m0])
    for k in range(1, T):
        wp.launch(
            loss_track, dim=1, inputs=[dt, W, m0, pos(k), quat, arr(contact[k : k + 1]), arr(power[k : k + 1]), tgt], outputs=[m1]
        )
        m0, m1 = m1, m0
    loss_env, terms, loss = wp.zeros(1, dtype=float), wp.zeros(1, dtype=wp.vec4), wp.zeros(1, dtype=float)
    wp.launch(loss_final, dim=1, inputs=[W, m0, tgt], outputs=[loss_env, terms, loss])
    assert float(terms.numpy()[0][0]) == pytest.approx(e_ref, rel=1e-5)
