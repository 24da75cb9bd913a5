"""Body-ground contact: the main body's collision box touches the ground, as the foot does.

The asset's ``/Hopper/Body/Collision`` box bounds the frame, arms and propeller discs; its eight
corners are the body's contact points (docs/dynamics.md, "Body-ground contact"). Checked here:

* a hopper dropped upside down or on its side from 0.5 m comes to rest on its body, above the
  ground up to the penetration its contact model allows under the robot's weight, in the fused
  kernel and in the Newton backend (without body contact it falls through the floor);
* while the body stays clear of the ground, the body-contact kernel gives the foot-only kernel's
  numbers bit for bit: a seeded PID rollout and the gradient of a taped hop;
* with the body sliding on the ground upside down (four corners in contact throughout, one contact
  mode), taped gradients match central finite differences.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import warp as wp

import warphop
from warphop.diff import DiffRollout, loss_position
from warphop.sim import SimConfig, Simulator

S2 = math.sqrt(0.5)
UPSIDE_DOWN = (0.0, 1.0, 0.0, 0.0)  # 180 deg about body x (w, x, y, z)
ON_ITS_SIDE = (S2, S2, 0.0, 0.0)  # 90 deg about body x
DROP_HEIGHT = 0.5  # body COM [m]
TRANSIENT_PENETRATION = 2e-3  # the foot's bound at touchdown (docs/dynamics.md), here at impact


def _rotation(q_wxyz: np.ndarray) -> np.ndarray:
    w, x, y, z = np.moveaxis(np.asarray(q_wxyz, np.float64), -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def point_heights(asset, body_p: np.ndarray, body_q_wxyz: np.ndarray) -> np.ndarray:
    """Height above the ground of every body contact point [m], shape (..., points)."""
    pts = np.asarray(asset.body_collision_points, np.float64)
    R = _rotation(body_q_wxyz)
    return body_p[..., 2:3] + np.einsum("...j,kj->...k", R[..., 2, :], pts[:, :3]) - pts[:, 3]


def _drop(sim, steps: int) -> dict:
    """Drop upside down (env 0) and on its side (env 1) from 0.5 m at rest, rotors off."""
    s0, s1 = sim.state(), sim.state()
    sim.reset(s0, pos=(0.0, 0.0, DROP_HEIGHT), quat_wxyz=np.array([UPSIDE_DOWN, ON_ITS_SIDE]))
    c = sim.control()
    c.rotors_on = False
    frames = []
    for _ in range(steps):
        sim.step(s0, s1, c)
        s0, s1 = s1, s0
        frames.append(s0.numpy())
    return {k: np.stack([f[k] for f in frames]) for k in ("body_p", "body_v", "body_q", "body_w", "foot_p")}


def _assert_rests_on_its_body(asset, tr: dict, dt: float, rest_penetration: float, rest_speed: float):
    h = point_heights(asset, tr["body_p"], tr["body_q"])  # (T, 2, 8)
    foot = tr["foot_p"][..., 2]
    last = slice(-int(round(1.0 / dt)), None)  # the last second
    # never through the floor: impact within the foot's touchdown bound, at rest within the
    # penetration the weight causes
    assert h.min() > -TRANSIENT_PENETRATION and foot.min() > -TRANSIENT_PENETRATION
    assert h[last].min() >= -rest_penetration, (h[last].min(), rest_penetration)
    assert foot[last].min() >= -rest_penetration
    # resting on the body: a corner touches the ground; upside down the four top corners do
    assert np.all(h[-1].min(axis=1) < 1e-3)
    top = np.asarray(asset.body_collision_points)[:, 2] > 0
    assert np.all(np.abs(h[-1, 0, top]) < 1e-3), h[-1, 0]
    # at rest: the positions move by less than 0.2 mm over the last second (the fused kernel's
    # two PGS sweeps leave a creep of ~0.04 mm/s on eight corners), the stored velocities are the
    # integrator's half-kick residue (h g / 2 = 6 mm/s at the fused kernel's 1.25 ms substep)
    assert np.abs(tr["body_p"][last] - tr["body_p"][-1]).max() < 2e-4
    assert np.linalg.norm(tr["body_v"][last], axis=-1).max() < rest_speed
    assert np.linalg.norm(tr["body_w"][last], axis=-1).max() < 0.05


def test_fused_hopper_dropped_upside_down_or_on_its_side_comes_to_rest_on_its_body(asset):
    sim = Simulator(num_envs=2, asset=asset)
    cfg = sim.config
    h = sim.dt / sim.substeps
    # The contact is rigid: an unconverged PGS (2 sweeps) leaves at most the substep's gravity
    # increment g h uncancelled, and Baumgarte removes the fraction beta of a penetration d per
    # substep (a velocity beta d / h), so at rest d <= g h^2 / beta = 77 um: the stiffness
    # beta m / h^2 under the weight m g.
    rest_penetration = asset.g * h * h / cfg.baumgarte
    tr = _drop(sim, 300)
    _assert_rests_on_its_body(asset, tr, sim.dt, rest_penetration, rest_speed=0.01)
    # upside down it lies on the top face of the box: the COM 0.021 m above the ground
    top_z = max(p[2] for p in asset.body_collision_points)
    assert abs(tr["body_p"][-1, 0, 2] - top_z) < 1e-3


def test_without_body_collision_the_hopper_falls_through_the_floor(asset):
    sim = Simulator(num_envs=2, asset=asset, config=SimConfig(body_collision=False))
    tr = _drop(sim, 60)
    assert point_heights(asset, tr["body_p"], tr["body_q"]).min() < -0.1


@pytest.mark.newton
def test_newton_hopper_dropped_upside_down_or_on_its_side_comes_to_rest_on_its_body(asset):
    pytest.importorskip("newton")
    from warphop.newton_backend import NewtonSimulator

    sim = NewtonSimulator(num_envs=2, asset=asset)
    # penalty contact: the whole weight on one corner's spring
    rest_penetration = asset.total_mass * asset.g / sim.config.contact_ke
    tr = _drop(sim, 300)
    _assert_rests_on_its_body(asset, tr, sim.dt, rest_penetration, rest_speed=0.01)


@pytest.mark.newton
def test_newton_import_check_compares_the_body_collision_points(asset):
    pytest.importorskip("newton")
    from warphop.newton_backend import NewtonSimulator

    NewtonSimulator(num_envs=1, asset=asset)  # agrees with the shipped asset
    moved = tuple((x, y, z - 0.01, r) for x, y, z, r in asset.body_collision_points)
    with pytest.raises(RuntimeError, match="body contact points"):
        NewtonSimulator(num_envs=1, asset=dataclasses.replace(asset, body_collision_points=moved))


def test_body_collision_box_bounds_the_visual_geometry_of_the_body(asset):
    from warphop.viewer.geometry import load_visuals

    pts = np.asarray(asset.body_collision_points)
    assert asset.body_collision_prims == ("/Hopper/Body/Collision",) and pts.shape == (8, 4)
    assert np.all(pts[:, 3] == 0.0)  # box corners
    assert asset.body_friction_dynamic == asset.friction_dynamic and asset.body_restitution == 0.0
    v = np.concatenate([p.vertices for p in load_visuals().parts if p.body == "body"])
    # frame, arms and propeller discs lie inside the box, and the box is no larger than they are
    assert np.all(v >= pts[:, :3].min(axis=0) - 1e-6) and np.all(v <= pts[:, :3].max(axis=0) + 1e-6)
    np.testing.assert_allclose(v.min(axis=0), pts[:, :3].min(axis=0), atol=1e-6)
    np.testing.assert_allclose(v.max(axis=0), pts[:, :3].max(axis=0), atol=1e-6)


def test_a_body_collision_prim_other_than_a_box_or_sphere_is_rejected(tmp_path):
    from warphop.asset import AssetError, default_asset_path

    text = open(default_asset_path()).read()
    assert text.count('def Cube "Collision"') == 1
    bad = tmp_path / "hopper.usda"
    bad.write_text(text.replace('def Cube "Collision"', 'def Cylinder "Collision"'))
    with pytest.raises(AssetError, match="Collision.*must be Cube or Sphere"):
        warphop.load_asset(bad)


# ------------------------------------------------------------------------------------------------
# unchanged while the body is clear of the ground


def test_pid_hopping_is_bit_for_bit_unchanged_while_the_body_stays_clear(asset):
    from warphop.pid.controller import PIDController
    from warphop.rollout import run_rollout

    out = {}
    for on in (True, False):
        sim = Simulator(num_envs=4, asset=asset, config=SimConfig(body_collision=on))
        init = np.array([[0.0, 0.0, 1.0], [0.2, -0.1, 0.8], [0.0, 0.3, 1.3], [-0.2, 0.0, 0.9]])
        out[on] = run_rollout(
            sim,
            PIDController(seed=3),
            duration=4.0,
            init_pos=init,
            target=(0.0, 0.0, 1.2),
            init_quat_wxyz=(0.998, 0.05, -0.03, 0.0),
            plant=False,
        )
    tr = out[True]
    assert point_heights(asset, tr["p"], tr["q"]).min() > 0.05  # the body never came near the ground
    assert np.all((np.diff(tr["contact"], axis=0) > 0).sum(axis=0) >= 3)  # every hopper hopped, 3+ touchdowns
    for k, v in tr.items():
        np.testing.assert_array_equal(v, out[False][k], err_msg=k)


def _hop_gradients(body_collision: bool) -> dict:
    sim = Simulator(num_envs=2, config=SimConfig(requires_grad=True, body_collision=body_collision))
    K = 80
    ro = DiffRollout(sim, K)
    ro.reset(pos=np.array([[0.0, 0.0, 0.9], [0.0, 0.0, 1.1]]), quat_wxyz=(0.999, 0.03, 0.0, 0.0))
    u = np.zeros((K, 2, 4), np.float32)
    u[30:45] = 0.9
    u[45:] = 0.3
    ro.set_commands(u)
    loss = ro.forward()
    ro.backward()
    return {
        "loss": np.array(loss),
        "u": ro.u_seq.grad.numpy().copy(),
        "ke": sim.model.leg_ke.grad.numpy().copy(),
        "kd": sim.model.leg_kd.grad.numpy().copy(),
        "p0": ro.states[0].body_p.grad.numpy().copy(),
        "q0": ro.states[0].body_q.grad.numpy().copy(),
        "w0": ro.states[0].body_w.grad.numpy().copy(),
        "contact": ro.trajectory("contact"),
        "p": ro.trajectory("body_p"),
        "q": ro.trajectory("body_q"),
    }


def test_gradient_of_a_hop_clear_of_the_ground_is_unchanged_by_body_collision(asset):
    on, off = _hop_gradients(True), _hop_gradients(False)
    q_wxyz = on["q"][..., [3, 0, 1, 2]]
    assert point_heights(asset, on["p"], q_wxyz).min() > 0.05
    c = on["contact"]
    assert np.all(c.max(axis=0) == 1) and np.all(c[-1] == 0)  # touchdown, stance and lift-off in the window
    assert np.any(on["u"] != 0)
    for k in on:
        np.testing.assert_array_equal(on[k], off[k], err_msg=k)


# ------------------------------------------------------------------------------------------------
# gradients through body contact


def test_gradient_with_the_body_sliding_on_the_ground_matches_finite_differences(asset):
    """Upside down on the four top corners, sliding at 2 m/s: thrust presses the body onto the
    ground, so more thrust means more friction and a shorter slide."""
    K = 8
    sim = Simulator(num_envs=1, asset=asset, config=SimConfig(requires_grad=True))
    sim.model.set_motor_delay(0)  # every command acts within the window
    ro = DiffRollout(sim, K)
    top_z = max(p[2] for p in asset.body_collision_points)
    reset = dict(pos=(0.0, 0.0, top_z), vel=(2.0, 0.6, 0.0), quat_wxyz=UPSIDE_DOWN, u0=0.3)
    ro.reset(**reset)
    u = np.random.default_rng(0).uniform(0.25, 0.45, (K, 1, 4)).astype(np.float32)
    ro.set_commands(u)

    def fn(r):
        wp.launch(
            loss_position,
            dim=1,
            inputs=[r.states[-1].body_p, r.states[-1].leg_q, wp.vec3(1.0, 1.0, 1.0), 0.0],
            outputs=[r.loss],
            device=r.sim.device,
        )

    ro.forward(fn)
    # one contact mode: the four top corners on the ground and sliding throughout
    h = point_heights(asset, ro.trajectory("body_p")[:, 0], ro.trajectory("body_q")[:, 0][:, [3, 0, 1, 2]])
    top = np.asarray(asset.body_collision_points)[:, 2] > 0
    assert np.abs(h[:, top]).max() < 1e-4
    assert ro.trajectory("body_v")[-1, 0, 0] > 0.2
    ro.backward()
    g_u = ro.u_seq.grad.numpy().reshape(K, 1, 4)
    g_v = ro.states[0].body_v.grad.numpy()[0]
    assert np.all(np.isfinite(g_u)) and np.all(np.isfinite(g_v))

    def fd(set_param, base, eps):
        vals = []
        for sgn in (+1, -1):
            set_param(base + sgn * eps)
            vals.append(ro.forward(fn))
        set_param(base)
        return (vals[0] - vals[1]) / (2 * eps)

    for idx in [(0, 0, 0), (2, 0, 1), (4, 0, 2), (6, 0, 3)]:

        def set_u(x, idx=idx):
            uu = u.copy()
            uu[idx] = x
            ro.set_commands(uu)

        ref = fd(set_u, u[idx], 0.03)
        assert g_u[idx] < -1e-5  # more thrust, more friction, a shorter slide
        assert abs(g_u[idx] - ref) < 2e-2 * abs(ref), (idx, g_u[idx], ref)

    def set_vx(x):
        ro.reset(**(reset | {"vel": (x, 0.6, 0.0)}))

    ref = fd(set_vx, 2.0, 0.05)
    assert abs(g_v[0] - ref) < 1e-2 * abs(ref), (g_v[0], ref)
