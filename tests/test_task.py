"""warphop.task: one task definition. Each reward formula is written once (warphop.task) and both
backends run its code; a modified task (a weight doubled, a term removed, a formula replaced)
changes the env's reward kernel and the differentiable mirror alike, and the two still agree at
every gate; the env's step and the closed loop's step agree term by term on the same inputs; the
PID loss and the metrics measure the same energy per hop."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch
import warp as wp

from warphop import metrics, task
from warphop.task import PARAMS, TASK, TERM_NAMES, TERMS, Task, cycle_energy, m, term_formulas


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
    with pytest.raises(KeyError, match="no_such_term"):
        term_formulas(("survival", "no_such_term"))
    with pytest.raises(ValueError, match="not a term of this task"):
        TASK.without("hover").with_formula("hover", _steep_hover)
    with pytest.raises(TypeError, match="hover"):
        TASK.with_formula("hover", lambda P, x: 0.0 * x.hov)


def test_each_formula_is_written_once_and_both_backends_run_its_code():
    """The kernel's wp.func and the torch callable of every term, and of the shared quantities,
    are the one function of warphop.task with other globals (the same code object); neither
    backend's source reads a reward parameter, so neither holds a formula of its own."""
    import inspect
    import re

    from warphop.kernels import env as K
    from warphop.tuning import differentiable as D

    for t in TERMS:
        assert K.TERM_FUNCS[t.name].func.__code__ is t.formula.__code__, t.name
        assert D.TORCH_TERMS[t.name].__code__ is t.formula.__code__, t.name
        assert K.warp_formula(t.formula) is K.TERM_FUNCS[t.name] and D.torch_formula(t.formula) is D.TORCH_TERMS[t.name]
    assert K.reward_inputs.func.__code__ is task.reward_inputs.__code__
    assert D.torch_formula(task.reward_inputs).__code__ is task.reward_inputs.__code__
    reads = re.compile(r"\bP(?:\.|\[[\"'])(" + "|".join(PARAMS) + r")\b")
    for mod in (K, D):
        assert not reads.findall(inspect.getsource(mod)), mod.__name__
    assert set(reads.findall(inspect.getsource(task))) == set(PARAMS)  # every number is read there


def _steep_hover(P, x):
    """A replacement of the hover term (test-local): a smooth penalty of slow flight above z_hov."""
    return -P.dt * P.lambda_hov * x.air * m.gt(x.z, P.z_hov) * m.exp(-m.abs(x.vz) / P.v_hov)


def _double_survival(P, x):
    return 2.0 * P.dt * P.w_surv * (1.0 - x.term)


def test_a_replaced_formula_changes_env_and_mirror_alike():
    """Task.with_formula swaps a term's formula: the env's kernel and the torch mirror both follow
    it (and agree), the other columns stay bit for bit, the base task's kernel is unaffected, and
    the mirror of the new formula is differentiable in its parameters."""
    _, base, _, _ = _env_and_mirror(TASK)
    task2 = TASK.with_formula("hover", _steep_hover).with_formula("survival", _double_survival)
    assert task2.formulas["hover"] is _steep_hover and task2.term("hover").formula is _steep_hover
    assert task2.without("lazy").formulas["survival"] is _double_survival  # edits keep the formulas
    env, got, mirror, st = _env_and_mirror(task2)
    np.testing.assert_allclose(mirror.numpy(), got.numpy(), rtol=1e-5, atol=1e-6)
    h, s = TERM_NAMES.index("hover"), TERM_NAMES.index("survival")
    for j in range(len(TERM_NAMES)):
        if j not in (h, s):
            assert torch.equal(got[:, j], base[:, j]), TERM_NAMES[j]
    assert torch.equal(got[:, s], 2 * base[:, s])
    z, vz, c = (st["body_p"][:, 2].double(), st["body_v"][:, 2].double(), st["contact"].double())
    want = -env.dt * PARAMS["lambda_hov"] * (1 - c) * (z > PARAMS["z_hov"]) * torch.exp(-vz.abs() / PARAMS["v_hov"])
    np.testing.assert_allclose(got[:, h].numpy(), want.numpy(), rtol=1e-5, atol=1e-7)
    assert not torch.equal(got[:, h], base[:, h]) and (got[:, h] != 0).any()
    _, again, _, _ = _env_and_mirror(TASK)  # the paper's kernel still has the paper's formulas
    assert torch.equal(again, base)
    # the mirror is torch: d(sum of the hover column)/d lambda_hov = its sum / lambda_hov
    from warphop.tuning import differentiable as D

    P = env.task.param_dict(env.dt, env.asset.g)
    lam = torch.tensor(P["lambda_hov"], requires_grad=True)
    P["lambda_hov"] = lam
    prev = torch.rand(env.action.shape[0], 4, generator=torch.Generator().manual_seed(1))
    cols, _, _ = D.reward_terms(
        P,
        st,
        st["contact"],
        env.target,
        env.action,
        prev,
        env.power_hat,
        env.d_xy_prev,
        terms=task2.terms,
        formulas=task2.formulas,
    )
    (g,) = torch.autograd.grad(cols[:, h].sum(), lam)
    assert g.item() == pytest.approx(cols[:, h].sum().item() / P["lambda_hov"].item(), rel=1e-5)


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
        P,
        st,
        st["contact"],
        env.target,
        env.action,
        prev,
        env.power_hat,
        dxy_prev,
        terms=env.task.terms,
        formulas=env.task.formulas,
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
