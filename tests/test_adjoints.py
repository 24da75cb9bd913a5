"""Hand-written adjoints (``wp.func_grad``) against Warp's own automatic adjoint of the same code.

Each function with a hand-written adjoint is registered a second time from the same Python source
without it (its "autodiff twin"). On random inputs that reach every branch (stops acting or not,
clamps saturated or not, motors conducting or not) both are run on a tape with the same random
output adjoints; every input's gradient must agree to float32 rounding: 1e-4 of the largest
gradient, because the twin's own adjoint of the OCV table lookup subtracts two products of
neighbouring table values (~7 bits of cancellation) where the hand-written one takes the table
difference first. Nine injected errors (dropped terms, flipped signs) showed as 3.7e-4 or more. The plant substep's twin
calls :func:`electrical` with its hand-written adjoint, which the electrical test checks on its
own. Finite differences check the differentiated rollouts as a whole (tests/test_gradients.py,
tests/test_pid_tune.py).
"""

import numpy as np
import pytest
import warp as wp

from conftest import make_sim
from warphop.kernels import dynamics as dyn
from warphop.kernels import plant as pk

N = 512


def _twin(fn):
    """The same Warp function without its hand-written adjoint."""
    return wp.func(fn.func, name=fn.key + "_autodiff", module="unique")


def _arr(x, dtype):
    return wp.array(np.ascontiguousarray(x, dtype=np.float32), dtype=dtype, requires_grad=True)


def _unit_quats(rng, n):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _run(kernel, P, inputs, out_specs, out_adj, scalars=()):
    """Launch on a tape, back-propagate the given output adjoints; returns the input gradients."""
    outs = [wp.zeros(N, dtype=t, requires_grad=True) for t in out_specs]
    tape = wp.Tape()
    with tape:
        wp.launch(kernel, dim=N, inputs=[P, *scalars, *inputs], outputs=outs)
    tape.backward(grads={o: wp.array(a, dtype=o.dtype) for o, a in zip(outs, out_adj)})
    return [x.grad.numpy().copy() for x in inputs], [o.numpy() for o in outs]


def _assert_grads_match(got, ref, names):
    for g, r, name in zip(got, ref, names):
        scale = np.max(np.abs(r)) + 1e-12
        err = np.max(np.abs(g - r)) / scale
        assert err < 1e-4, f"d/d{name}: hand-written adjoint differs from Warp's by {err:.2e} (relative to max |grad|)"


# ------------------------------------------------------------------------------------------------
# dynamics


def _predict_kernel(fn):
    @wp.kernel(module="unique")
    def k(
        P: dyn.HopperParams,
        h: float,
        ke: wp.array(dtype=float),
        kd: wp.array(dtype=float),
        Fz: wp.array(dtype=float),
        tau: wp.array(dtype=wp.vec3),
        q: wp.array(dtype=wp.quat),
        w: wp.array(dtype=wp.vec3),
        v: wp.array(dtype=wp.vec3),
        qs: wp.array(dtype=float),
        qsd: wp.array(dtype=float),
        oR: wp.array(dtype=wp.mat33),
        oA: wp.array(dtype=wp.vec3),
        oal: wp.array(dtype=wp.vec3),
        oqdd: wp.array(dtype=float),
        ove: wp.array(dtype=wp.vec3),
        owe: wp.array(dtype=wp.vec3),
        oqe: wp.array(dtype=float),
    ):
        i = wp.tid()
        R, A, al, qdd, ve, we, qe = fn(P, ke[i], kd[i], Fz[i], tau[i], h, q[i], w[i], v[i], qs[i], qsd[i])
        oR[i] = R
        oA[i] = A
        oal[i] = al
        oqdd[i] = qdd
        ove[i] = ve
        owe[i] = we
        oqe[i] = qe

    return k


def _advance_kernel(fn):
    @wp.kernel(module="unique")
    def k(
        P: dyn.HopperParams,
        h: float,
        p: wp.array(dtype=wp.vec3),
        q: wp.array(dtype=wp.quat),
        qs: wp.array(dtype=float),
        R: wp.array(dtype=wp.mat33),
        A: wp.array(dtype=wp.vec3),
        al: wp.array(dtype=wp.vec3),
        qdd: wp.array(dtype=float),
        ve: wp.array(dtype=wp.vec3),
        we: wp.array(dtype=wp.vec3),
        qe: wp.array(dtype=float),
        Ls: wp.array(dtype=float),
        op: wp.array(dtype=wp.vec3),
        ov: wp.array(dtype=wp.vec3),
        oq: wp.array(dtype=wp.quat),
        ow: wp.array(dtype=wp.vec3),
        oqs: wp.array(dtype=float),
        oqsd: wp.array(dtype=float),
    ):
        i = wp.tid()
        a, b, c, d, e, f = fn(P, h, p[i], q[i], qs[i], R[i], A[i], al[i], qdd[i], ve[i], we[i], qe[i], Ls[i])
        op[i] = a
        ov[i] = b
        oq[i] = c
        ow[i] = d
        oqs[i] = e
        oqsd[i] = f

    return k


@pytest.fixture(scope="module")
def sim_params():
    sim = make_sim(num_envs=1)
    return sim.model.params, sim


def test_substep_predict_adjoint_matches_warps_autodiff(sim_params):
    P, sim = sim_params
    rng = np.random.default_rng(0)
    a = sim.asset
    h = 0.00125
    qs = rng.uniform(a.joint_lower, a.joint_upper, N)
    qsd = rng.normal(0, 2.0, N)
    # spring stiffnesses from soft to ones that saturate the drive limit at full compression
    ke = rng.uniform(0.2, 3.0, N) * a.joint_max_force / max(a.joint_upper - a.joint_lower, 1e-3)
    ke[::3] = a.spring_stiffness
    assert np.any(np.abs(ke * qs) > a.joint_max_force) and np.any(np.abs(ke * qs) < a.joint_max_force)
    inputs = [
        (rng.uniform(0.5, 2, N) * ke, float),
        (np.abs(rng.normal(a.spring_damping, 1.0, N)), float),
        (rng.uniform(0, 12, N), float),
        (rng.normal(0, 0.05, (N, 3)), wp.vec3),
        (_unit_quats(rng, N), wp.quat),
        (rng.normal(0, 4, (N, 3)), wp.vec3),
        (rng.normal(0, 2, (N, 3)), wp.vec3),
        (qs, float),
        (qsd, float),
    ]
    inputs[0] = (ke, float)
    names = ["ke", "kd", "Fz", "tau", "q", "w", "v", "qs", "qsd"]
    specs = [wp.mat33, wp.vec3, wp.vec3, float, wp.vec3, wp.vec3, float]
    shapes = [(N, 3, 3), (N, 3), (N, 3), (N,), (N, 3), (N, 3), (N,)]
    adj = [rng.normal(size=s).astype(np.float32) for s in shapes]
    res = []
    for fn in (dyn.substep_predict, _twin(dyn.substep_predict)):
        arrs = [_arr(x, t) for x, t in inputs]
        res.append(_run(_predict_kernel(fn), P, arrs, specs, adj, scalars=(h,)))
    (g_hand, o_hand), (g_ref, o_ref) = res
    for a_, b_ in zip(o_hand, o_ref):
        np.testing.assert_array_equal(a_, b_)  # same forward code
    _assert_grads_match(g_hand, g_ref, names)


def test_substep_advance_adjoint_matches_warps_autodiff(sim_params):
    P, sim = sim_params
    rng = np.random.default_rng(1)
    a = sim.asset
    h = 0.00125
    q = _unit_quats(rng, N)
    R = np.stack([wp.quat_to_matrix(wp.quat(*x)) for x in q]).reshape(N, 3, 3)
    qs = rng.uniform(a.joint_lower, a.joint_upper, N)
    qsd_e = rng.normal(0, 3.0, N)
    qsd_e[::4] = rng.choice([-1, 1], len(qsd_e[::4])) * a.joint_max_velocity * 1.2  # speed clamp acts
    qsd_e[1::4] = (a.joint_upper + 0.01 - qs[1::4]) / h  # position clamp at the upper stop
    qdd = rng.normal(0, 50, N)
    Ls = rng.choice([-1.0, 0.0, 1.0], N) * rng.uniform(0, 0.1, N)  # stops acting, either sign, or not
    inputs = [
        (rng.normal(0, 1, (N, 3)), wp.vec3),
        (q, wp.quat),
        (qs, float),
        (R, wp.mat33),
        (rng.normal(0, 10, (N, 3)), wp.vec3),
        (rng.normal(0, 20, (N, 3)), wp.vec3),
        (qdd, float),
        (rng.normal(0, 2, (N, 3)), wp.vec3),
        (rng.normal(0, 5, (N, 3)), wp.vec3),
        (qsd_e, float),
        (Ls, float),
    ]
    names = ["p", "q", "qs", "R", "Ac_w", "alc", "qddc", "v_e", "w_e", "qsd_e", "Ls"]
    specs = [wp.vec3, wp.vec3, wp.quat, wp.vec3, float, float]
    shapes = [(N, 3), (N, 3), (N, 4), (N, 3), (N,), (N,)]
    adj = [rng.normal(size=s).astype(np.float32) for s in shapes]
    res = []
    for fn in (dyn.substep_advance, _twin(dyn.substep_advance)):
        arrs = [_arr(x, t) for x, t in inputs]
        res.append(_run(_advance_kernel(fn), P, arrs, specs, adj, scalars=(h,)))
    (g_hand, o_hand), (g_ref, o_ref) = res
    for a_, b_ in zip(o_hand, o_ref):
        np.testing.assert_array_equal(a_, b_)
    # every branch was reached: stop kick cancelled, speed and position clamps active
    kick = 0.5 * qdd * h
    assert np.any((Ls > 0) & (kick < 0)) and np.any((Ls < 0) & (kick > 0))
    assert np.any(np.abs(o_ref[5]) == np.float32(a.joint_max_velocity)) and np.any(o_ref[4] == np.float32(a.joint_upper))
    _assert_grads_match(g_hand, g_ref, names)


def _stops_kernel(fn):
    @wp.kernel(module="unique")
    def k(
        P: dyn.HopperParams,
        inv_h: float,
        R: wp.array(dtype=wp.mat33),
        qs: wp.array(dtype=float),
        qd: wp.array(dtype=float),
        ve: wp.array(dtype=wp.vec3),
        oqd: wp.array(dtype=float),
        ove: wp.array(dtype=wp.vec3),
        oLs: wp.array(dtype=float),
    ):
        i = wp.tid()
        a, b, c = fn(P, R[i], qs[i], qd[i], ve[i], inv_h)
        oqd[i] = a
        ove[i] = b
        oLs[i] = c

    return k


def test_stops_airborne_adjoint_matches_warps_autodiff(sim_params):
    P, sim = sim_params
    rng = np.random.default_rng(5)
    a = sim.asset
    h = 0.00125
    q = _unit_quats(rng, N)
    R = np.stack([wp.quat_to_matrix(wp.quat(*x)) for x in q]).reshape(N, 3, 3)
    qs = rng.uniform(a.joint_lower, a.joint_upper, N)
    # joint rates that would carry the leg past either stop within the substep, and ones that would not
    qd = rng.normal(0, 2.0, N)
    qd[::3] = (a.joint_lower - qs[::3]) / h - rng.uniform(0.1, 5.0, len(qd[::3]))
    qd[1::3] = (a.joint_upper - qs[1::3]) / h + rng.uniform(0.1, 5.0, len(qd[1::3]))
    inputs = [(R, wp.mat33), (qs, float), (qd, float), (rng.normal(0, 2, (N, 3)), wp.vec3)]
    adj = [
        rng.normal(size=(N,)).astype(np.float32),
        rng.normal(size=(N, 3)).astype(np.float32),
        rng.normal(size=(N,)).astype(np.float32),
    ]
    res = []
    for fn in (dyn.stops_airborne, _twin(dyn.stops_airborne)):
        arrs = [_arr(x, t) for x, t in inputs]
        res.append(_run(_stops_kernel(fn), P, arrs, [float, wp.vec3, float], adj, scalars=(1.0 / h,)))
    (g_hand, o_hand), (g_ref, o_ref) = res
    for a_, b_ in zip(o_hand, o_ref):
        np.testing.assert_array_equal(a_, b_)
    Ls = o_ref[2]
    assert np.any(Ls > 0) and np.any(Ls < 0) and np.any(Ls == 0)  # lower stop, upper stop, none
    _assert_grads_match(g_hand, g_ref, ["R", "qs", "qd", "v_e"])


# ------------------------------------------------------------------------------------------------
# electrical plant


def _electrical_kernel(fn):
    @wp.kernel(module="unique")
    def k(
        P: pk.PlantParams,
        D: wp.array(dtype=wp.vec4),
        W: wp.array(dtype=wp.vec4),
        ocv: wp.array(dtype=float),
        oV: wp.array(dtype=float),
        oI: wp.array(dtype=float),
        oi: wp.array(dtype=wp.vec4),
    ):
        i = wp.tid()
        V, I, im = fn(P, D[i], W[i], ocv[i])
        oV[i] = V
        oI[i] = I
        oi[i] = im

    return k


def _plant_substep_kernel(fn):
    @wp.kernel(module="unique")
    def k(
        P: pk.PlantParams,
        table: wp.array(dtype=float),
        h: float,
        D: wp.array(dtype=wp.vec4),
        W: wp.array(dtype=wp.vec4),
        soc: wp.array(dtype=float),
        oW: wp.array(dtype=wp.vec4),
        osoc: wp.array(dtype=float),
    ):
        i = wp.tid()
        W2, s2 = fn(P, table, D[i], W[i], soc[i], h)
        oW[i] = W2
        osoc[i] = s2

    return k


@pytest.fixture(scope="module")
def plant():
    from warphop.power import PowerPlant

    return PowerPlant(None, 1, "cpu")


def _plant_inputs(rng, plant):
    k_e = plant.params.k_e
    D = rng.uniform(0, 1, (N, 4))
    D[::5, 1] = 0.0  # a motor off
    # rotor speeds around the no-load speed at the duty: some motors conduct, some coast
    W = D * 4.2 / k_e * rng.uniform(0.7, 1.15, (N, 4))
    return D, W


def test_electrical_adjoint_matches_warps_autodiff(plant):
    rng = np.random.default_rng(2)
    D, W = _plant_inputs(rng, plant)
    ocv = rng.uniform(3.5, 4.2, N)
    adj = [
        rng.normal(size=(N,)).astype(np.float32),
        rng.normal(size=(N,)).astype(np.float32),
        rng.normal(size=(N, 4)).astype(np.float32),
    ]
    res = []
    for fn in (pk.electrical, _twin(pk.electrical)):
        arrs = [_arr(D, wp.vec4), _arr(W, wp.vec4), _arr(ocv, float)]
        res.append(_run(_electrical_kernel(fn), plant.params, arrs, [float, float, wp.vec4], adj))
    (g_hand, o_hand), (g_ref, o_ref) = res
    i_motor = o_ref[2]
    assert np.any(i_motor == 0.0) and np.any(i_motor > 0.0)  # both conducting and coasting motors
    _assert_grads_match(g_hand, g_ref, ["D", "W", "ocv"])


def test_plant_substep_adjoint_matches_warps_autodiff(plant):
    rng = np.random.default_rng(3)
    D, W = _plant_inputs(rng, plant)
    soc = rng.uniform(0.05, 1.0, N)
    soc[::7] = 1.0  # the full battery: the table lookup's clamp edge
    adj = [rng.normal(size=(N, 4)).astype(np.float32), rng.normal(size=(N,)).astype(np.float32)]
    res = []
    for fn in (pk.plant_substep, _twin(pk.plant_substep)):
        arrs = [_arr(D, wp.vec4), _arr(W, wp.vec4), _arr(soc, float)]
        res.append(_run(_plant_substep_kernel(fn), plant.params, arrs, [wp.vec4, float], adj, scalars=(plant.ocv_table, 1.0e-3)))
    (g_hand, o_hand), (g_ref, o_ref) = res
    for a_, b_ in zip(o_hand, o_ref):
        np.testing.assert_array_equal(a_, b_)
    _assert_grads_match(g_hand, g_ref, ["D", "W", "soc"])


# ------------------------------------------------------------------------------------------------
# PID controller


def _pid_kernel(fn):
    from warphop.kernels import pid as kp

    @wp.kernel(module="unique")
    def k(
        C: kp.PIDConsts,
        G: wp.array(dtype=kp.PIDGains),
        m: wp.array(dtype=kp.PIDMemory),
        p: wp.array(dtype=wp.vec3),
        v: wp.array(dtype=wp.vec3),
        q: wp.array(dtype=wp.quat),
        w: wp.array(dtype=wp.vec3),
        target: wp.array(dtype=wp.vec3),
        nz: wp.array(dtype=kp.PIDNoise),
        ou: wp.array(dtype=wp.vec4),
        om: wp.array(dtype=kp.PIDMemory),
        od: wp.array(dtype=kp.PIDDebug),
    ):
        i = wp.tid()
        u, m2, d = fn(G[i], C, m[i], p[i], v[i], q[i], w[i], target[i], nz[i])
        ou[i] = u
        om[i] = m2
        od[i] = d

    return k


def _struct_array(dtype, fields: dict):
    arr = wp.zeros(N, dtype=dtype, requires_grad=True)
    host = arr.numpy()
    for k, x in fields.items():
        host[k] = np.asarray(x, np.float32).reshape(host[k].shape)
    arr.assign(host)
    return arr


@pytest.mark.parametrize("temperature", [0.5, 0.0])
def test_pid_update_adjoint_matches_warps_autodiff(sim_params, temperature):
    """Relaxed (gates with gradients) and exact (gates flat, the continuous parts still carry one)."""
    from warphop.kernels import pid as kp
    from warphop.pid.config import GAIN_KEYS, PIDConfig, RelaxConfig
    from warphop.pid.controller import make_consts

    _, sim = sim_params
    rng = np.random.default_rng(4)
    C = make_consts(sim.asset, 0.005, noise_std=0.01, relax=RelaxConfig(temperature=temperature))
    cfg = PIDConfig()
    gains = {k: getattr(cfg, k) * rng.uniform(0.8, 1.2, N) for k in GAIN_KEYS}
    masses = rng.dirichlet([1.0, 1.0, 1.0], N)
    mem = dict(
        contact=rng.uniform(0, 1, N),
        air=masses[:, 0],
        stance=masses[:, 1],
        pulse=masses[:, 2],
        t_pulse=rng.uniform(0, 0.2, N),
        hopped=rng.uniform(0, 1, N),
        pulse_s=rng.uniform(0.1, 0.2, N),
        i_apex=rng.uniform(-0.05, 0.05, N),
        z_max=rng.uniform(0.3, 1.5, N),
        i_term=rng.normal(0, 150, (N, 3)),
        w_prev=rng.normal(0, 60, (N, 3)),
    )
    p = np.c_[rng.normal(0, 0.3, (N, 2)), rng.uniform(0.3, 1.5, N)]
    p[::3, 2] = rng.uniform(0.27, 0.31, len(p[::3]))  # around the contact thresholds
    v = np.c_[rng.normal(0, 1.0, (N, 2)), rng.uniform(-4, 4, N)]
    v[1::3, 2] = rng.normal(0, 0.1, len(v[1::3]))  # around the rebound and descent gates
    tilt = rng.normal(0, 0.15, (N, 3)) * [1, 1, 0] + [0, 0, 1] * rng.uniform(-np.pi, np.pi, (N, 1))
    half = np.linalg.norm(tilt, axis=1, keepdims=True) / 2
    q = np.c_[np.sin(half) * tilt / np.maximum(2 * half, 1e-9), np.cos(half)]
    w = rng.normal(0, 1.0, (N, 3))
    target = np.c_[rng.uniform(-0.3, 0.3, (N, 2)), rng.uniform(0.8, 1.5, N)]
    noise = dict(
        vb=rng.normal(size=(N, 3)),
        w=rng.normal(size=(N, 3)),
        q=rng.normal(size=(N, 4)),
        dp=rng.normal(size=(N, 3)),
        z=rng.normal(size=N),
    )
    adj_u = rng.normal(size=(N, 4)).astype(np.float32)
    adj_m = {k: rng.normal(size=np.shape(x)) for k, x in mem.items()}
    res = []
    for fn in (kp.pid_update, _twin(kp.pid_update)):
        G = _struct_array(kp.PIDGains, gains)
        M = _struct_array(kp.PIDMemory, mem)
        vecs = [_arr(p, wp.vec3), _arr(v, wp.vec3), _arr(q, wp.quat), _arr(w, wp.vec3)]
        ins = [G, M, *vecs, wp.array(target, dtype=wp.vec3), _struct_array(kp.PIDNoise, noise)]
        ou = wp.zeros(N, dtype=wp.vec4, requires_grad=True)
        om = wp.zeros(N, dtype=kp.PIDMemory, requires_grad=True)
        od = wp.zeros(N, dtype=kp.PIDDebug)  # the debug output carries no gradient
        tape = wp.Tape()
        with tape:
            wp.launch(_pid_kernel(fn), dim=N, inputs=[C, *ins], outputs=[ou, om, od])
        tape.backward(grads={ou: wp.array(adj_u, dtype=wp.vec4), om: _struct_array(kp.PIDMemory, adj_m)})
        res.append((G.grad.numpy(), M.grad.numpy(), [x.grad.numpy() for x in vecs], ou.numpy()))
    (gG, gM, gv, u_hand), (rG, rM, rv, u_ref) = res
    np.testing.assert_array_equal(u_hand, u_ref)
    assert np.any(u_ref == 0.0) and np.any((u_ref > 0.0) & (u_ref < 1.0))  # PWM clipped and not
    _assert_grads_match([gG[k] for k in GAIN_KEYS], [rG[k] for k in GAIN_KEYS], GAIN_KEYS)
    _assert_grads_match([gM[k] for k in mem], [rM[k] for k in mem], [f"memory.{k}" for k in mem])
    _assert_grads_match(gv, rv, ["p", "v", "q", "w"])
    if temperature > 0:  # the gates pass gradients to their thresholds
        assert np.any(rG["contact_on_z"] != 0.0) and np.any(rG["rebound_vz"] != 0.0)
    else:
        assert np.all(rG["contact_on_z"] == 0.0) and np.all(rG["rebound_vz"] == 0.0)
