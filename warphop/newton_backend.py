"""Newton cross-check backend: the same USD asset stepped by a Newton solver.

:class:`NewtonSimulator` mirrors :class:`warphop.sim.Simulator` (``state()``, ``control()``,
``reset()``, ``step(state_in, state_out, control)``, ``State.numpy()`` with the same keys) but
integrates the hopper with Newton (``newton.solvers.SolverFeatherstone``, default, or
``SolverSemiImplicit``) instead of warphop's fused kernel. It exists to cross-check the fused
kernel's physics against an independent engine, not for training or gradients (it needs
about 12x smaller physics steps and is ~100x slower on the CPU).

Model construction
    * The robot comes from ``newton.ModelBuilder().add_usd(path)`` on the SAME ``.usda`` that
      :func:`warphop.asset.load_asset` reads: masses, inertias, the leg COM, the prismatic joint
      axis and limits, and the spring as the joint's linear drive (``joint_target_ke`` = k_s,
      ``joint_target_kd`` = d_s, target 0) all come from Newton's own USD importer. The import
      is checked against :class:`~warphop.asset.HopperAsset` (``_check_import``) so that a
      disagreement between the two readers fails loudly.
    * The ground is the USD's collision ``Plane`` (imported by ``add_usd`` with everything but
      the plane ignored, so it is added once, as a static shape shared by all worlds); its
      physics material gives mu = 1.5. No ``add_ground_plane`` is needed: the imported plane is a
      usable ground at z = 0 (checked at build time).
    * ``ModelBuilder.replicate`` puts ``num_envs`` robots in one Model, one world each, so robots
      never collide with each other. Body ``2 i`` is env i's main body, ``2 i + 1`` its leg.
    * The foot sphere, the main body's collision box (``/Hopper/Body/Collision``, the bounds of
      frame, arms and propeller discs) and the plane collide; the USD's visual geometry has no
      CollisionAPI and is not loaded. Newton's importer filters the body-leg pair (joint
      parent), so only robot-ground contacts arise; its plane-box test keeps the four deepest
      corners. The import check compares the body shapes' corners (spheres: centre and radius)
      and friction with :attr:`~warphop.asset.HopperAsset.body_collision_points`.

Contact and joint-stop parameters (Newton's penalty model; these are numerics, not robot
physics, so they live here and not in the USD). Newton's rigid contact
(``newton/_src/solvers/semi_implicit/kernels_contact.py``) is a spring-damper
``f_n = -ke d - kd min(v_n, 0)`` active for penetration ``d < 0`` (damping only while
approaching), plus regularised Coulomb friction ``|f_t| <= mu f_n`` with viscous slope ``kf``;
the pair's ke/kd/kf/mu are the averages of the two shapes' values, so foot and ground get the
same numbers. Joint stops are ``ke (limit - q) - kd qd`` while violated (drive off meanwhile).
    * ``contact_ke = 1e5 N/m``: penetration ~0.4 mm at a 4.2 m/s touchdown and under the ~45 N
      peak stance force of a 1.2 m drop (the design bound: < 2 mm);
    * ``contact_kd = 100 N s/m`` = m_leg / h at h = 0.1 ms: Newton integrates the damper
      explicitly, and ``kd h / m_leg = 1`` removes the 10 g foot's approach speed in one substep
      (dead-beat). Larger kd overshoots (150 N s/m bounces the foot back up at 2 m/s, restitution
      0.5); ``kd h / m_leg >= 2`` diverges. With 1e5 / 100 the foot's rebound after touchdown is
      < 0.05 m/s: zero restitution, as in the fused kernel. Scale kd with h if you change
      ``substeps``;
    * ``body_contact_kd = 300 N s/m``, the damping of a body-ground pair (the body shape gets
      ``2 * 300 - contact_kd`` so the pair's mean is 300): the body lands on up to four corners of
      its box, each with its own spring-damper, and Newton integrates them explicitly, so
      ``4 kd h / M = 0.66`` for the 183 g robot landing flat (stable: 600 N s/m, 1.3, bounces
      the robot back up at 3.8 m/s from a 0.5 m upside-down drop), and ``kd h / m_eff < 1`` for
      one corner (effective mass >= 0.05 kg). With 300 the upside-down drop leaves the ground at
      < 0.01 m/s (zero restitution, as the fused kernel's); at rest each corner carries its
      share of the weight on ``contact_ke`` (M g / (4 ke) = 4.5 um penetration flat on four);
    * ``contact_kf = 100 N s/m`` (friction slope, ``kf h / m_eff < 1`` for the foot's ~14 g
      tangential effective mass), mu = 1.5 from the USD materials;
    * joint stops ``limit_ke = 1e5 N/m``, ``limit_kd = 80 N s/m`` (the import's defaults, 1e4 /
      10, are soft and elastic): about 1.3x critical for the joint's reduced mass
      m_b m_l / (m_b + m_l) = 9.5 g and ``kd h / m < 1``, so the leg does not bounce off its
      stops (inelastic, as in the fused kernel);
    * ``angular_damping = 0`` for both solvers (their default, 0.05 1/s, would damp free flight;
      the fused kernel has none; Featherstone 1.8 stores but does not use it);
    * semi-implicit only: the prismatic joint itself is a penalty spring
      (``joint_attach_ke = 1e3``, ``joint_attach_kd = 10``), softened from Newton's default 1e4
      because the leg's 1e-5 kg m^2 inertia makes the angular attachment the stiffest mode.

The spring's 200 N force limit and the 12 m/s joint speed limit are not enforced by these Newton
solvers (Featherstone ignores ``joint_effort_limit`` / ``joint_velocity_limit``); a 1.2 m drop
stays far below both (~45 N, ~4.2 m/s).

Substeps. Both solvers are explicit (symplectic Euler) in the contact and stop forces, so the
substep must resolve the foot's contact mode (10 g on 1e5 N/m, omega ~ 3200 rad/s) and keep
``kd h / m`` small: the default is ``substeps = 100`` per 10 ms control step (h = 0.1 ms). With
these parameters 50 substeps still runs but the foot bounces (kd h / m = 2), and 30 or fewer
diverge. ``tests/test_newton.py`` shows the default matches the fused kernel's touchdown speed,
stance time and apex to < 1%. At warphop's own 8 substeps (h = 1.25 ms) the leg's stop spring
alone (omega h ~ 4) diverges within ~5 control steps, in flight: ``bench_newton`` still reports
the throughput there, since it measures cost, not accuracy, and says whether the state stayed
finite.

Collision detection runs once per control step (``collide_every = "control"``, default) or
once per substep (``"substep"``). Newton keeps contacts within the shapes' contact gap
(0.1 m from the USD import) and evaluates their penetration from the current body poses at
every substep, so one detection per 10 ms step is exact for a sphere on a plane as long as the
foot moves less than the gap in 10 ms (10 m/s).

Motor chain and rotor wrench: the same as the fused kernel (paper eq. 6-8): delay d steps
(per environment, ``motor_delay``, default the asset's ``warphop:motorDelaySteps``) through a
history buffer, first-order lag ``u = alpha u_target[t-d] + (1 - alpha) u`` with
``alpha = dt / (tau_m + dt)``, thrust map ``F_i = c2 u^2 + c1 u + c0``, wrench
``F_z = sum F_i / eta_F``, ``tau_x = sum y_i F_i / eta_x``, ``tau_y = -sum x_i F_i / eta_y``,
``tau_z = -sum spin_i K_i u_i^2 / eta_z``, computed once per control step in body coordinates
(all numbers from :class:`~warphop.asset.HopperAsset`) and applied at every substep to the main
body's ``State.body_f`` after rotating it to world with the current orientation. Newton 1.8's
``body_f`` is (force [N], torque [N m]), both world frame, referenced to the body COM (the
body origin here); ``body_qd`` is (COM linear velocity, angular velocity), both world frame
(``newton/_src/sim/state.py``); ``body_q`` is the body origin's transform with an (x, y, z, w)
quaternion. ``control.rotors_on = False`` applies no rotor force at all.
"""

from __future__ import annotations

import math
import time
from typing import Sequence

import numpy as np

import warphop  # noqa: F401  (configures Warp's kernel cache before newton initialises Warp)
import warp as wp

from warphop.asset import HopperAsset, load_asset
from warphop.kernels import newton_coupling
from warphop.sim import STATE_FIELDS, Actuation, Control, SimConfig, allocate_state, initial_conditions, make_params

__all__ = ["NewtonConfig", "NewtonSimulator", "NewtonState", "bench_newton"]

_SOLVERS = ("featherstone", "semi_implicit")


class NewtonConfig:
    """Numerical parameters of the Newton backend (see the module docstring for the reasons)."""

    def __init__(
        self,
        contact_ke: float = 1.0e5,
        contact_kd: float = 100.0,
        contact_kf: float = 100.0,
        body_contact_kd: float = 300.0,
        limit_ke: float = 1.0e5,
        limit_kd: float = 80.0,
        joint_attach_ke: float = 1.0e3,
        joint_attach_kd: float = 10.0,
        angular_damping: float = 0.0,
        collide_every: str = "control",
    ):
        if collide_every not in ("control", "substep"):
            raise ValueError(f"collide_every must be 'control' or 'substep', got {collide_every!r}")
        self.contact_ke = float(contact_ke)
        self.contact_kd = float(contact_kd)
        self.contact_kf = float(contact_kf)
        self.body_contact_kd = float(body_contact_kd)
        self.limit_ke = float(limit_ke)
        self.limit_kd = float(limit_kd)
        self.joint_attach_ke = float(joint_attach_ke)
        self.joint_attach_kd = float(joint_attach_kd)
        self.angular_damping = float(angular_damping)
        self.collide_every = collide_every

    def as_dict(self) -> dict:
        return dict(self.__dict__)


# ------------------------------------------------------------------------------------------------
# host side


class NewtonState:
    """warphop-style state of N hoppers backed by one ``newton.State``.

    The arrays have the same names, shapes and meanings as :class:`warphop.sim.State`
    (``body_q`` is ``wp.quat`` x, y, z, w; :meth:`numpy` gives w, x, y, z). ``sim_state`` is the
    underlying Newton state (the solver's own variables); the warphop arrays are refreshed from it
    after every :meth:`NewtonSimulator.step` and :meth:`NewtonSimulator.reset`.
    """

    FIELDS = tuple(STATE_FIELDS)

    def __init__(self, sim: "NewtonSimulator"):
        self.sim_state = sim.model.state()
        allocate_state(self, sim.num_envs, sim.history_len, sim.device)

    def numpy(self) -> dict[str, np.ndarray]:
        """Host copies of every field; quaternions converted to (w, x, y, z)."""
        out = {f: getattr(self, f).numpy().copy() for f in self.FIELDS}
        out["body_q"] = out["body_q"][:, [3, 0, 1, 2]]
        return out


class NewtonSimulator:
    """N hoppers loaded from the USD through Newton and stepped by a Newton solver.

    Example::

        sim = NewtonSimulator(num_envs=1)
        s0, s1 = sim.state(), sim.state()
        sim.reset(s0, pos=(0, 0, 1.2))
        c = sim.control()
        for _ in range(100):
            sim.step(s0, s1, c)
            s0, s1 = s1, s0
    """

    def __init__(
        self,
        num_envs: int = 1,
        asset: HopperAsset | str | None = None,
        substeps: int = 100,
        solver: str = "featherstone",
        device: str | None = "cpu",
        config: NewtonConfig | None = None,
    ):
        import newton

        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        if substeps < 1:
            raise ValueError(f"substeps must be >= 1, got {substeps}")
        if solver not in _SOLVERS:
            raise ValueError(f"solver must be one of {_SOLVERS}, got {solver!r}")
        if not isinstance(asset, HopperAsset):
            asset = load_asset(asset)
        self.asset = asset
        self.num_envs = int(num_envs)
        self.substeps = int(substeps)
        self.solver_name = solver
        self.config = config or NewtonConfig()
        self.device = wp.get_device(device)
        self.dt = asset.control_dt
        self.sim_dt = self.dt / self.substeps
        cfg = self.config

        # ---- the robot, from the USD, minus the ground
        robot = newton.ModelBuilder()
        res = robot.add_usd(asset.path, ignore_paths=self._ground_paths(), load_visual_shapes=False)
        self._check_import(robot, res)
        for s in range(robot.shape_count):
            robot.shape_material_ke[s] = cfg.contact_ke
            # the pair's kd is the mean of the shape's and the ground's (contact_kd)
            robot.shape_material_kd[s] = (
                cfg.contact_kd if robot.shape_body[s] == 1 else 2.0 * cfg.body_contact_kd - cfg.contact_kd
            )
            robot.shape_material_kf[s] = cfg.contact_kf
        for j in range(robot.joint_dof_count):
            robot.joint_limit_ke[j] = cfg.limit_ke if robot.joint_limit_ke[j] > 0 else 0.0
            robot.joint_limit_kd[j] = cfg.limit_kd if robot.joint_limit_kd[j] > 0 else 0.0
        self.bodies_per_env = robot.body_count
        self.coords_per_env = len(robot.joint_q)
        self.dofs_per_env = len(robot.joint_qd)
        self._robot_builder = robot

        # ---- the ground: the USD's collision plane, once, shared by every world
        ground = newton.ModelBuilder()
        ground.add_usd(asset.path, ignore_paths=[self._robot_path()])
        planes = [s for s in range(ground.shape_count) if ground.shape_body[s] == -1]
        if len(planes) != 1:
            raise RuntimeError(
                f"{asset.path}: expected the USD ground plane to import as one static shape, " f"got {ground.shape_count} shapes"
            )
        g = planes[0]
        ground.shape_material_ke[g] = cfg.contact_ke
        ground.shape_material_kd[g] = cfg.contact_kd
        ground.shape_material_kf[g] = cfg.contact_kf
        tf = ground.shape_transform[g]
        if abs(float(tf.p[2])) > 1e-9:
            raise RuntimeError(f"{asset.path}: the ground plane must be z = 0, imported at z = {float(tf.p[2])}")

        builder = newton.ModelBuilder()
        builder.add_builder(ground)
        builder.replicate(robot, self.num_envs)
        self.model = builder.finalize(device=self.device)
        self.model.gravity.assign(np.tile(np.asarray(asset.gravity, np.float32), (self.model.gravity.shape[0], 1)))

        if solver == "featherstone":
            self.solver = newton.solvers.SolverFeatherstone(self.model, angular_damping=cfg.angular_damping)
        else:
            self.solver = newton.solvers.SolverSemiImplicit(
                self.model,
                angular_damping=cfg.angular_damping,
                joint_attach_ke=cfg.joint_attach_ke,
                joint_attach_kd=cfg.joint_attach_kd,
            )
        self.pipeline = newton.CollisionPipeline(self.model)
        self.contacts = self.pipeline.contacts()
        self._newton_control = self.model.control()  # spring target 0 (the drive's targetPosition)
        self._scratch = (self.model.state(), self.model.state())

        # ---- per-environment motor / effectiveness arrays: the fused simulator's own class
        self.actuation = Actuation(asset, self.num_envs, self.device)
        self.motor_tau, self.motor_delay = self.actuation.motor_tau, self.actuation.motor_delay
        self.eff_force, self.eff_torque = self.actuation.eff_force, self.actuation.eff_torque
        self.max_delay, self.history_len = self.actuation.max_delay, self.actuation.history_len
        self.set_motor_delay = self.actuation.set_motor_delay
        n, d = self.num_envs, self.device
        self._wrench = wp.zeros(n, dtype=wp.spatial_vector, device=d)
        # the rotor and motor parameters, as the fused kernel sees them (same struct, same functions)
        self._params = make_params(asset, SimConfig())

    # -- import checks ----------------------------------------------------------------------
    def _robot_path(self) -> str:
        """Prim path of the articulation root (the main body's parent prim)."""
        return self.asset.body_prim.rsplit("/", 1)[0] or self.asset.body_prim

    def _ground_paths(self) -> list[str]:
        """Prim paths of the USD's collision planes (the ground), found as warphop.asset finds them."""
        from pxr import Usd, UsdGeom, UsdPhysics

        stage = Usd.Stage.Open(self.asset.path)
        planes = [str(p.GetPath()) for p in stage.Traverse() if p.HasAPI(UsdPhysics.CollisionAPI) and p.IsA(UsdGeom.Plane)]
        if not planes:
            raise RuntimeError(f"{self.asset.path}: no collision Plane (ground) in the USD")
        return planes

    def _check_import(self, robot, res) -> None:
        """Newton's USD importer and warphop's loader must agree on the robot's physics."""
        a = self.asset
        bm = res["path_body_map"]
        problems = []
        if a.body_prim not in bm or a.leg_prim not in bm:
            raise RuntimeError(f"{a.path}: Newton's add_usd did not import {a.body_prim} and {a.leg_prim} " f"(got {sorted(bm)})")
        if bm[a.body_prim] != 0 or bm[a.leg_prim] != 1 or robot.body_count != 2:
            raise RuntimeError(f"{a.path}: expected bodies (body, leg) = (0, 1), got {bm}")

        def close(name, x, y, tol=1e-6):
            if not np.allclose(np.asarray(x, np.float64), np.asarray(y, np.float64), rtol=1e-5, atol=tol):
                problems.append(f"{name}: newton {np.asarray(x).tolist()} vs warphop {np.asarray(y).tolist()}")

        close("body mass", robot.body_mass[0], a.body_mass)
        close("leg mass", robot.body_mass[1], a.leg_mass)
        close("body inertia", np.diag(np.asarray(robot.body_inertia[0]).reshape(3, 3)), a.body_inertia, 1e-9)
        close("leg inertia", np.diag(np.asarray(robot.body_inertia[1]).reshape(3, 3)), a.leg_inertia, 1e-9)
        close("leg com", list(robot.body_com[1]), a.leg_com)
        jt = [int(t) for t in robot.joint_type]
        import newton

        if jt != [int(newton.JointType.FREE), int(newton.JointType.PRISMATIC)]:
            problems.append(f"joint types {jt}: expected FREE root + PRISMATIC leg")
        else:
            k = 6  # the prismatic dof after the 6 free dofs
            close("joint axis", list(robot.joint_axis[k]), (0.0, 0.0, 1.0))
            close("joint limits", (robot.joint_limit_lower[k], robot.joint_limit_upper[k]), (a.joint_lower, a.joint_upper))
            close("spring k_s", robot.joint_target_ke[k], a.spring_stiffness)
            close("spring d_s", robot.joint_target_kd[k], a.spring_damping)
        body_pts = []
        for s in range(robot.shape_count):
            if robot.shape_body[s] != 0:
                continue
            tf = robot.shape_transform[s]
            c = np.asarray(tf.p, np.float64)
            x, y, z, w = (float(v) for v in tf.q)
            rot = np.array(
                [
                    [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                    [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                    [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
                ]
            )
            sc = np.asarray(robot.shape_scale[s], np.float64)
            if int(robot.shape_type[s]) == int(newton.GeoType.BOX):
                for corner in np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1], indexing="ij")).reshape(3, -1).T:
                    body_pts.append((*(c + rot @ (corner * sc)), 0.0))
            elif int(robot.shape_type[s]) == int(newton.GeoType.SPHERE):
                body_pts.append((*c, sc[0]))
            else:
                problems.append(f"body collision shape {s} has type {robot.shape_type[s]}: expected a box or a sphere")
            close("body mu", robot.shape_material_mu[s], a.body_friction_dynamic)
        if body_pts or a.body_collision_points:
            if len(body_pts) != len(a.body_collision_points):
                problems.append(f"body contact points: newton {len(body_pts)} vs warphop {len(a.body_collision_points)}")
            else:
                close(
                    "body contact points",
                    sorted(np.round(body_pts, 9).tolist()),
                    sorted(np.round(np.asarray(a.body_collision_points, np.float64), 9).tolist()),
                    1e-6,
                )
        feet = [s for s in range(robot.shape_count) if robot.shape_body[s] == 1]
        if len(feet) != 1:
            problems.append(f"expected one collision shape on the leg, got {len(feet)}")
        else:
            f = feet[0]
            close("foot centre", list(robot.shape_transform[f].p), a.foot_center)
            close("foot radius", robot.shape_scale[f][0], a.foot_radius)
            close("foot mu", robot.shape_material_mu[f], a.friction_dynamic)
        if problems:
            raise RuntimeError(f"{a.path}: Newton's USD import disagrees with warphop's loader: " + "; ".join(problems))

    # -- allocation ------------------------------------------------------------------------
    def state(self) -> NewtonState:
        return NewtonState(self)

    def control(self) -> Control:
        """The fused simulator's :class:`warphop.sim.Control` (same fields, same meaning)."""
        return Control(self.actuation)

    # -- initial conditions -----------------------------------------------------------------
    def reset(
        self,
        state: NewtonState,
        pos: Sequence[float] | np.ndarray = (0.0, 0.0, 1.0),
        vel: Sequence[float] | np.ndarray = (0.0, 0.0, 0.0),
        quat_wxyz: Sequence[float] | np.ndarray = (1.0, 0.0, 0.0, 0.0),
        omega: Sequence[float] | np.ndarray = (0.0, 0.0, 0.0),
        u0: float | np.ndarray = 0.0,
    ) -> None:
        """Same contract as :meth:`warphop.sim.Simulator.reset` (``omega`` in the body frame)."""
        import newton

        n = self.num_envs
        pos, vel, q, om, u0 = initial_conditions(n, pos, vel, quat_wxyz, omega, u0)
        d = self.device
        ns = state.sim_state
        wp.launch(
            newton_coupling.reset_free_joints,
            dim=n,
            inputs=[
                wp.array(pos, dtype=wp.vec3, device=d),
                wp.array(vel, dtype=wp.vec3, device=d),
                wp.array(q, dtype=wp.quat, device=d),
                wp.array(om, dtype=wp.vec3, device=d),
                self.coords_per_env,
                self.dofs_per_env,
            ],
            outputs=[ns.joint_q, ns.joint_qd],
            device=d,
        )
        newton.eval_fk(self.model, ns.joint_q, ns.joint_qd, ns)
        ns.clear_forces()
        u4 = np.repeat(u0[:, None], 4, axis=1)
        state.motor_u.assign(u4)
        state.motor_hist.assign(np.repeat(u4[:, None, :], self.history_len, axis=1))
        state.rotor_thrust.zero_()
        self._readout(state)

    # -- stepping ---------------------------------------------------------------------------
    def _readout(self, state: NewtonState) -> None:
        a = self.asset
        ns = state.sim_state
        wp.launch(
            newton_coupling.read_state,
            dim=self.num_envs,
            inputs=[
                ns.body_q,
                ns.body_qd,
                self.model.body_com,
                self.bodies_per_env,
                -a.foot_offset,
                wp.vec3(*a.foot_center),
                a.foot_radius,
                a.contact_threshold,
            ],
            outputs=[
                state.body_p,
                state.body_v,
                state.body_q,
                state.body_w,
                state.leg_q,
                state.leg_qd,
                state.foot_p,
                state.contact,
                state.ground,
            ],
            device=self.device,
        )

    def step(self, state_in: NewtonState, state_out: NewtonState, control: Control, dt: float | None = None) -> None:
        """Advance one control step (``asset.control_dt``) with ``substeps`` Newton steps."""
        if dt is not None and not math.isclose(dt, self.dt, rel_tol=1e-9):
            raise ValueError(f"dt is fixed by the asset's warphop:controlDt = {self.dt} s, got {dt}")
        if state_in is state_out:
            raise ValueError("step needs distinct state_in and state_out")
        d = self.device
        wp.launch(
            newton_coupling.motor_chain_wrench,
            dim=self.num_envs,
            inputs=[
                self._params,
                control.u_target,
                1.0 if control.rotors_on else 0.0,
                self.motor_tau,
                self.motor_delay,
                self.eff_force,
                self.eff_torque,
                state_in.motor_u,
                state_in.motor_hist,
            ],
            outputs=[state_out.motor_u, state_out.motor_hist, state_out.rotor_thrust, self._wrench],
            device=d,
        )
        per_substep = self.config.collide_every == "substep"
        S = self.substeps
        src = state_in.sim_state
        for k in range(S):
            dst = state_out.sim_state if k == S - 1 else self._scratch[k % 2]
            if per_substep or k == 0:
                self.pipeline.collide(src, self.contacts)
            wp.launch(
                newton_coupling.apply_rotor_wrench,
                dim=self.num_envs,
                inputs=[self._wrench, src.body_q, self.bodies_per_env],
                outputs=[src.body_f],
                device=d,
            )
            self.solver.step(src, dst, self._newton_control, self.contacts, self.sim_dt)
            src = dst
        # the output state carries no stale applied force
        state_out.sim_state.body_f.zero_()
        self._readout(state_out)


# ------------------------------------------------------------------------------------------------
# benchmark


def bench_newton(
    num_envs: int,
    control_steps: int,
    substeps: int,
    solver: str = "featherstone",
    device: str | None = "cpu",
    config: NewtonConfig | None = None,
) -> dict:
    """Throughput of the Newton backend on a hopping-like workload.

    Environments are dropped from COM heights spread evenly over 0.8-1.5 m with the rotors on at a
    constant u = 0.15. The first control step is timed separately (``compile_s``: kernel
    compilation or cache loading, collision-pipeline set-up); ``steps_per_s`` is
    ``num_envs * control_steps / wall seconds`` over the following ``control_steps`` steps.

    With the default contact and joint-stop parameters Newton is unstable at warphop's 8 substeps
    (the leg's stop spring diverges within ~5 control steps, in flight, before any touchdown; see
    the module docstring): the number is then the cost of 8 substeps, not a valid simulation. The
    result carries ``finite`` (no NaN in the final state) so a caller can tell the two apart.
    ``config`` overrides the contact / stop parameters (e.g. soft ones that are stable at 8
    substeps).
    """
    sim = NewtonSimulator(num_envs=num_envs, substeps=substeps, solver=solver, device=device, config=config)
    s0, s1 = sim.state(), sim.state()
    z = np.linspace(0.8, 1.5, num_envs, dtype=np.float32)
    pos = np.stack([np.zeros_like(z), np.zeros_like(z), z], axis=1)
    sim.reset(s0, pos=pos, u0=0.15)
    c = sim.control()
    c.u_target.fill_(wp.vec4(0.15, 0.15, 0.15, 0.15))
    wp.synchronize_device(sim.device)
    t0 = time.perf_counter()
    sim.step(s0, s1, c)
    wp.synchronize_device(sim.device)
    compile_s = time.perf_counter() - t0
    s0, s1 = s1, s0
    t0 = time.perf_counter()
    for _ in range(control_steps):
        sim.step(s0, s1, c)
        s0, s1 = s1, s0
    wp.synchronize_device(sim.device)
    wall = time.perf_counter() - t0
    p = s0.body_p.numpy()
    return {
        "steps_per_s": num_envs * control_steps / wall,
        "compile_s": compile_s,
        "wall_s": wall,
        "num_envs": num_envs,
        "control_steps": control_steps,
        "substeps": substeps,
        "solver": solver,
        "device": str(sim.device),
        "finite": bool(np.all(np.isfinite(p))),
        "max_abs_z": float(np.nanmax(np.abs(p[:, 2]))) if np.any(np.isfinite(p)) else float("nan"),
    }
