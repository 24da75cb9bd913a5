"""Gradients of taped rollouts against central finite differences.

Segments with a fixed contact mode: a flight segment, a stance segment and a whole hop whose
contact flags stay those of the nominal run under the perturbations. Across a change of the
contact mode the gradient is the one-sided derivative of the discrete map (docs/dynamics.md).

The kernels run in float32, whose rounding over hundreds of substeps puts ~1e-7 m of noise on a
position; finite-difference steps are therefore as large as the segment allows (0.02-0.04 in u, 1 %
in k_s within one phase; 2e-3 along blocks of commands across a whole hop, where larger steps
move a touchdown into another substep) and the O(eps^2) truncation error stays negligible.
"""

import numpy as np
import warp as wp

from conftest import make_sim
from warphop.diff import DiffRollout, loss_position


def _rollout(num_envs, steps, reset, u):
    sim = make_sim(num_envs=num_envs, requires_grad=True)
    ro = DiffRollout(sim, steps)
    ro.reset(**reset)
    ro.set_commands(u)
    return sim, ro


def _loss_fn(c=(0.3, -0.2, 1.0), c_leg=2.0):
    def fn(ro):
        wp.launch(
            loss_position,
            dim=ro.sim.num_envs,
            inputs=[ro.states[-1].body_p, ro.states[-1].leg_q, wp.vec3(*c), float(c_leg)],
            outputs=[ro.loss],
            device=ro.sim.device,
        )

    return fn


def _fd_commands(ro, u, idx, fn, eps):
    vals = []
    for sgn in (+1, -1):
        up = u.copy()
        up[idx] += sgn * eps
        ro.set_commands(up)
        vals.append(ro.forward(fn))
    ro.set_commands(u)
    return (vals[0] - vals[1]) / (2 * eps)


def _rel_err(a, b):
    return abs(a - b) / max(abs(b), 1e-8)


def test_flight_gradient_wrt_commands():
    """Thrust commands in flight: d(final pose functional)/du against central differences."""
    K = 30
    rng = np.random.default_rng(1)
    u = rng.uniform(0.45, 0.85, (K, 1, 4)).astype(np.float32)
    sim, ro = _rollout(1, K, dict(pos=(0, 0, 0.6), vel=(0, 0, 1.5), omega=(0.3, -0.2, 0.1), u0=0.6), u)
    fn = _loss_fn()
    ro.forward(fn)
    assert ro.trajectory("foot_p")[:, 0, 2].min() > 0.05  # really airborne
    ro.backward()
    g = ro.u_seq.grad.numpy().reshape(K, 1, 4)
    assert np.all(np.isfinite(g))
    for idx in [(2, 0, 0), (10, 0, 1), (10, 0, 3), (20, 0, 2)]:
        fd = _fd_commands(ro, u, idx, fn, eps=4e-2)
        assert abs(g[idx]) > 1e-4
        assert _rel_err(g[idx], fd) < 1e-2, (idx, g[idx], fd)


def _stance_case():
    # the foot touches the ground at t = 0 moving down at 2 m/s: 40 ms of stance, no lift-off
    return dict(pos=(0.0, 0.0, 0.2951), vel=(0.3, 0.0, -2.0), quat_wxyz=(1.0, 0.02, -0.01, 0.0), u0=0.2)


def test_stance_gradient_wrt_commands_and_spring_stiffness():
    K = 4
    u = np.full((K, 1, 4), 0.3, np.float32)
    u[:, 0, 0] = 0.35
    sim, ro = _rollout(1, K, _stance_case(), u)
    sim.model.set_motor_delay(0)  # let every command act within the 40 ms window
    fn = _loss_fn(c=(1.0, -1.0, 1.0), c_leg=-1.0)  # terms of one sign: no cancellation in the FD
    ro.forward(fn)
    qs = ro.trajectory("leg_q")[:, 0]
    assert np.all(qs[1:] > 0.005)  # compressed throughout: one contact mode
    ro.backward()
    g_u = ro.u_seq.grad.numpy().reshape(K, 1, 4)
    g_k = float(sim.model.leg_ke.grad.numpy()[0])
    g_d = float(sim.model.leg_kd.grad.numpy()[0])
    for idx in [(0, 0, 0), (1, 0, 2)]:
        fd = _fd_commands(ro, u, idx, fn, eps=2e-2)
        assert _rel_err(g_u[idx], fd) < 1e-2, (idx, g_u[idx], fd)
    for arr, g, eps in ((sim.model.leg_ke, g_k, 6.0), (sim.model.leg_kd, g_d, 0.05)):
        base = arr.numpy().copy()
        vals = []
        for sgn in (+1, -1):
            arr.assign(base + sgn * eps)
            vals.append(ro.forward(fn))
        arr.assign(base)
        fd = (vals[0] - vals[1]) / (2 * eps)
        assert g > 0  # a stiffer (more damped) spring compresses less: q_s enters with weight -1
        assert _rel_err(g, fd) < 1e-2, (g, fd)


def test_gradient_through_a_whole_hop_matches_finite_differences():
    """Drop, touchdown, stance, lift-off and flight in one rollout (4 drop heights, a small sideways
    velocity and tilt, so friction and attitude enter): the taped gradient of the final pose
    functional along command directions that act before touchdown, in stance (collective and
    roll) and after lift-off, and with respect to k_s and d_s, in sign and magnitude against
    central differences (within 5 %, 2 % for d_s). Each environment gets its own directions,
    timed by its own contact steps (environments do not interact), and the steps are small enough
    that no touchdown or lift-off moves: the contact flags of every perturbed run equal the
    nominal ones. The differences are taken per environment in float64 from the final states."""
    K, N, d = 100, 4, 3
    u = np.full((K, N, 4), 0.25, np.float32)
    reset = dict(pos=np.c_[np.zeros((N, 2)), np.linspace(0.9, 1.35, N)], vel=(0.2, -0.1, 0.0), quat_wxyz=(1.0, 0.02, -0.01, 0.0))
    sim, ro = _rollout(N, K, reset, u)
    c, c_leg = np.array([0.3, -0.2, 1.0]), 2.0
    fn = _loss_fn(tuple(c), c_leg)

    def per_env():
        p, q = ro.states[-1].body_p.numpy().astype(np.float64), ro.states[-1].leg_q.numpy().astype(np.float64)
        return p @ c + c_leg * q

    def flags():
        return np.stack([np.r_[s.ground.numpy(), s.contact.numpy()] for s in ro.states])

    ro.forward(fn)
    nominal = flags()
    ro.backward()
    g_u = ro.u_seq.grad.numpy().reshape(K, N, 4).astype(np.float64)
    g_k = sim.model.leg_ke.grad.numpy().astype(np.float64)
    g_d = sim.model.leg_kd.grad.numpy().astype(np.float64)
    for s in ro.states[::10]:
        for a in (s.body_p, s.body_v, s.body_q, s.leg_q):
            assert np.all(np.isfinite(a.grad.numpy()))
    ground = nominal[:, :N] > 0
    td = [int(np.nonzero(ground[:, e])[0][0]) for e in range(N)]
    lo = [int(np.nonzero(ground[:, e])[0][-1]) for e in range(N)]
    assert all(0 < a < b < K - 30 for a, b in zip(td, lo))  # one stance each, then flight
    assert not any(ground[b + 1 :, e].any() for e, b in enumerate(lo))

    def direction(kind):  # commands act d = 3 steps after they are set (the motor delay)
        D = np.zeros((K, N, 4))
        for e in range(N):
            if kind == "before touchdown":
                D[td[e] - d - 15 : td[e] - d, e] = 1.0
            elif kind == "stance collective":
                D[td[e] - d : lo[e] - d, e] = 1.0
            elif kind == "stance roll":
                D[td[e] - d : lo[e] - d, e] = (1.0, -1.0, -1.0, 1.0)
            else:
                D[lo[e] : lo[e] + 20, e] = (1.0, 0.5, -0.3, 0.2)
        return D

    def central(perturb, eps):
        vals = []
        for sgn in (+1, -1):
            perturb(sgn * eps)
            ro.forward(fn)
            vals.append(per_env())
            np.testing.assert_array_equal(flags(), nominal)  # no contact event moved
        perturb(0.0)
        return (vals[0] - vals[1]) / (2 * eps)

    def check(name, tape, fd, rel):
        assert np.all(np.sign(tape) == np.sign(fd)), (name, tape, fd)
        assert np.all(np.abs(tape - fd) <= rel * np.abs(fd)), (name, tape, fd)

    for kind in ("before touchdown", "stance collective", "stance roll", "after lift-off"):
        D = direction(kind)
        fd = central(lambda x: ro.set_commands((u + x * D).astype(np.float32)), 2e-3)
        check(kind, (g_u * D).sum(axis=(0, 2)), fd, 0.05)
    for name, arr, g, eps, rel in (("k_s", sim.model.leg_ke, g_k, 1.0, 0.05), ("d_s", sim.model.leg_kd, g_d, 0.02, 0.02)):
        base = arr.numpy().copy()
        check(name, g, central(lambda x: arr.assign(base + x), eps), rel)


def test_apex_gradient_wrt_pulse_matches_fd():
    """Apex height after a thrust pulse (rotors already spinning in flight): d apex / d pulse level."""
    K = 80
    u = np.full((K, 1, 4), 0.3, np.float32)
    u[:15] = 0.9
    sim, ro = _rollout(1, K, dict(pos=(0, 0, 1.0), vel=(0, 0, 1.0), u0=0.6), u)
    ro.forward(_loss_fn())
    z = ro.trajectory("body_p")[:, 0, 2]
    k_apex = int(np.argmax(z))
    assert 5 < k_apex < K  # apex inside the window

    def apex_loss(r):
        wp.launch(
            loss_position,
            dim=1,
            inputs=[r.states[k_apex].body_p, r.states[k_apex].leg_q, wp.vec3(0.0, 0.0, 1.0), 0.0],
            outputs=[r.loss],
        )

    ro.forward(apex_loss)
    ro.backward()
    g = ro.u_seq.grad.numpy().reshape(K, 1, 4)[:15, 0].sum()
    vals = []
    for sgn in (+1, -1):
        up = u.copy()
        up[:15] += sgn * 5e-3
        ro.set_commands(up)
        ro.forward(_loss_fn())
        vals.append(ro.trajectory("body_p")[:, 0, 2].max())
    fd = (vals[0] - vals[1]) / (2 * 5e-3)
    assert g > 0 and _rel_err(g, fd) < 2e-2, (g, fd)


def test_repeated_backward_gives_the_same_gradient():
    """backward() twice on one forward pass must not accumulate (the per-step State gradients are
    cleared, not only the tape's)."""
    K = 20
    u = np.full((K, 1, 4), 0.6, np.float32)
    sim, ro = _rollout(1, K, dict(pos=(0, 0, 0.8), vel=(0, 0, 0.5), u0=0.6), u)
    fn = _loss_fn()
    ro.forward(fn)
    ro.backward()
    g1 = ro.u_seq.grad.numpy().copy()
    ro.backward()
    g2 = ro.u_seq.grad.numpy()
    assert np.abs(g1).max() > 1e-4
    np.testing.assert_allclose(g2, g1, rtol=1e-6, atol=1e-9)
