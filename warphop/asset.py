"""Load the hopper's USD asset into typed parameters.

The USD stage in ``assets/usd/`` is the only source of the robot's physical numbers. This module
reads it with the standard UsdPhysics schemas (bodies, masses, the prismatic leg joint and its
linear drive, collision shapes, physics materials, the physics scene) and the ``warphop:``
attributes for what UsdPhysics cannot express (rotor thrust map, yaw coefficient, spin, motor
chain). Every problem raises :class:`AssetError` naming the file, the prim and the attribute.

Conventions (see docs/asset.md):
  * Z up, SI units; the body prim's origin is its centre of mass.
  * Leg compression ``q_s`` is the prismatic joint position: the leg moves along body +Z as the
    spring compresses.
  * The foot contact point is the lowest point of the foot's collision sphere.
  * The main body's collision prims (``Cube`` or ``Sphere`` with ``PhysicsCollisionAPI``) become
    contact points: a box's eight corners (radius 0), a sphere's centre with its radius.
"""

from __future__ import annotations

import dataclasses
import math
import os
from importlib import resources

__all__ = [
    "AssetError",
    "AttributeReader",
    "HopperAsset",
    "RotorSpec",
    "default_asset_path",
    "load_asset",
    "open_stage",
    "body_collision_points",
]


class AssetError(ValueError):
    """A USD asset that cannot describe the hopper. The message names file, prim and attribute."""

    def __init__(self, path: str, prim: str | None, attribute: str | None, problem: str):
        self.path, self.prim, self.attribute, self.problem = path, prim, attribute, problem
        where = path
        if prim:
            where += f": prim {prim}"
        if attribute:
            where += f", attribute '{attribute}'"
        super().__init__(f"{where}: {problem}")


@dataclasses.dataclass(frozen=True)
class RotorSpec:
    """One rotor, read from an Xform child of the body carrying ``warphop:`` attributes."""

    prim: str
    """USD prim path of the rotor."""
    index: int
    """Motor index 0..3 (paper's M1..M4)."""
    position: tuple[float, float, float]
    """Rotor hub in the body frame [m]."""
    thrust_coeffs: tuple[float, float, float]
    """(c2, c1, c0): F = c2 u^2 + c1 u + c0 [N], u in [0, 1]."""
    yaw_coeff: float
    """K_tau [N m]: reaction torque magnitude per u^2."""
    spin: int
    """+1 or -1; tau_z contribution is -spin * K_tau * u^2."""


@dataclasses.dataclass(frozen=True)
class HopperAsset:
    """Every physical number of the hopper, as read from USD (SI units, body frame unless noted)."""

    path: str
    gravity: tuple[float, float, float]
    """World gravity [m/s^2] from the PhysicsScene."""
    body_prim: str
    body_mass: float
    body_inertia: tuple[float, float, float]
    """Principal inertia about the body COM [kg m^2]."""
    leg_prim: str
    leg_mass: float
    leg_inertia: tuple[float, float, float]
    leg_com: tuple[float, float, float]
    """Leg COM in the leg frame [m] (leg frame = body frame at q_s = 0)."""
    joint_prim: str
    joint_axis: str
    joint_lower: float
    """Lower compression limit [m]."""
    joint_upper: float
    """Upper compression limit [m]."""
    spring_stiffness: float
    """k_s [N/m]."""
    spring_damping: float
    """d_s [N s/m]."""
    joint_max_force: float
    """Drive force limit [N]."""
    joint_max_velocity: float
    """Joint speed limit [m/s]."""
    contact_threshold: float
    """c_t = 1[q_s > threshold] [m]."""
    foot_prim: str
    foot_center: tuple[float, float, float]
    """Foot sphere centre in the leg frame [m]."""
    foot_radius: float
    friction_static: float
    friction_dynamic: float
    restitution: float
    rotors: tuple[RotorSpec, ...]
    motor_time_constant: float
    """Nominal tau_m [s] (``warphop:motorTimeConstant``): play, evaluation, tests."""
    motor_time_constant_range: tuple[float, float]
    """Training range of tau_m [s] (``warphop:motorTimeConstantRange``), uniform."""
    motor_delay_steps: int
    """Nominal command delay d [control steps of ``control_dt``] (``warphop:motorDelaySteps``)."""
    motor_delay_range: tuple[int, int]
    """Training range of d [control steps], uniform integers, inclusive (``warphop:motorDelayRange``)."""
    control_dt: float
    thrust_effectiveness_range: tuple[float, float]
    """Training range of the thrust effectiveness eta_F (``warphop:thrustEffectivenessRange``), uniform."""
    torque_effectiveness_range: tuple[float, float]
    """Training range of each torque effectiveness eta_tau,x/y/z (``warphop:torqueEffectivenessRange``)."""
    actuation_prim: str = "/Hopper"
    """Prim carrying the actuation attributes (the articulation root)."""
    body_collision_prims: tuple[str, ...] = ()
    """The main body's collision prims (``Cube`` / ``Sphere`` with ``PhysicsCollisionAPI``)."""
    body_collision_points: tuple[tuple[float, float, float, float], ...] = ()
    """The main body's ground-contact points in the body frame, (x, y, z, radius) [m]: the corners
    of each collision box (radius 0) and the centre and radius of each collision sphere. Empty when
    the body has no collision prim (then only the foot touches the ground)."""
    body_friction_static: float = 0.0
    body_friction_dynamic: float = 0.0
    """Coulomb coefficients of the body-ground pair (body and ground materials averaged)."""
    body_restitution: float = 0.0
    extra: dict = dataclasses.field(default_factory=dict, compare=False)
    """Any other ``warphop:`` attributes of the root prim (name -> value), for later subsystems."""

    @property
    def actuation(self):
        """The actuation distribution of paper §II-C read from this asset
        (:class:`warphop.actuation.ActuationDistribution`): every consumer draws from it."""
        from warphop.actuation import ActuationDistribution

        return ActuationDistribution.from_asset(self)

    @property
    def total_mass(self) -> float:
        return self.body_mass + self.leg_mass

    @property
    def foot_offset(self) -> float:
        """Foot contact point below the body COM at q_s = 0 [m] (positive, 0.295 m for the paper's robot)."""
        return -(self.foot_center[2] - self.foot_radius)

    @property
    def g(self) -> float:
        return math.sqrt(sum(c * c for c in self.gravity))


def body_collision_points(prim, to_body) -> list[tuple[float, float, float, float]]:
    """Contact points of one body collision prim in the body frame, (x, y, z, radius) [m].

    A ``Cube`` gives its eight corners under ``to_body`` (the prim's local-to-body
    ``Gf.Matrix4d``, row-vector convention: scale, rotation and translation are honoured), radius
    0; a ``Sphere`` its centre and its radius times the transform's (uniform) scale. Returns None
    for any other prim type.
    """
    from pxr import Gf, UsdGeom

    if prim.IsA(UsdGeom.Cube):
        h = 0.5 * float(UsdGeom.Cube(prim).GetSizeAttr().Get())
        pts = []
        for sx in (-1.0, 1.0):
            for sy in (-1.0, 1.0):
                for sz in (-1.0, 1.0):
                    c = to_body.Transform(Gf.Vec3d(sx * h, sy * h, sz * h))
                    pts.append((float(c[0]), float(c[1]), float(c[2]), 0.0))
        return pts
    if prim.IsA(UsdGeom.Sphere):
        r = float(UsdGeom.Sphere(prim).GetRadiusAttr().Get())
        c = to_body.ExtractTranslation()
        scale = to_body.TransformDir(Gf.Vec3d(1.0, 0.0, 0.0)).GetLength()
        return [(float(c[0]), float(c[1]), float(c[2]), r * scale)]
    return None


def default_asset_path() -> str:
    """Path of the shipped hopper asset (``assets/usd/hopper.usda``)."""
    return str(resources.files("warphop.assets") / "usd" / "hopper.usda")


# --------------------------------------------------------------------------------------------
# reading helpers


class AttributeReader:
    """Typed, validated reads of authored USD attributes; failures raise AssetError naming the prim."""

    def __init__(self, path: str):
        self.path = path

    def fail(self, prim, attribute, problem):
        raise AssetError(self.path, str(prim.GetPath()) if hasattr(prim, "GetPath") else prim, attribute, problem)

    def attr(self, prim, name: str, *, required: bool = True, default=None):
        a = prim.GetAttribute(name)
        if not a or not a.HasAuthoredValue():
            # schema fallbacks (e.g. physics:mass = 0) do not count as authored values
            if required:
                self.fail(prim, name, "missing (must be authored)")
            return default
        value = a.Get()
        if value is None:
            self.fail(prim, name, "has no value")
        return value

    def num(self, prim, name, *, positive=False, nonnegative=False, required=True, default=None):
        v = self.attr(prim, name, required=required, default=default)
        if v is None:
            return None
        try:
            v = float(v)
        except (TypeError, ValueError):
            self.fail(prim, name, f"must be a number, got {v!r}")
        if not math.isfinite(v):
            self.fail(prim, name, f"must be finite, got {v}")
        if positive and v <= 0:
            self.fail(prim, name, f"must be positive, got {v}")
        if nonnegative and v < 0:
            self.fail(prim, name, f"must be non-negative, got {v}")
        return v

    def array(self, prim, name):
        """A variable-length array of finite numbers."""
        v = self.attr(prim, name)
        try:
            vals = tuple(float(c) for c in v)
        except TypeError:
            self.fail(prim, name, f"must be an array of numbers, got {v!r}")
        if not all(math.isfinite(c) for c in vals):
            self.fail(prim, name, "must be finite")
        return vals

    def vec(self, prim, name, n, *, positive=False, required=True, default=None):
        v = self.attr(prim, name, required=required, default=default)
        if v is None:
            return None
        try:
            vals = tuple(float(c) for c in v)
        except TypeError:
            self.fail(prim, name, f"must be a {n}-vector, got {v!r}")
        if len(vals) != n:
            self.fail(prim, name, f"must have {n} components, got {len(vals)}")
        if not all(math.isfinite(c) for c in vals):
            self.fail(prim, name, f"must be finite, got {vals}")
        if positive and any(c <= 0 for c in vals):
            self.fail(prim, name, f"every component must be positive, got {vals}")
        return vals


def _range(r: AttributeReader, prim, name: str, *, positive: bool) -> tuple[float, float]:
    """A (low, high) pair with low <= high (and both > 0 when ``positive``)."""
    lo, hi = r.vec(prim, name, 2)
    if positive and (lo <= 0 or hi <= 0):
        r.fail(prim, name, f"must be positive, got ({lo:g}, {hi:g})")
    if lo > hi:
        r.fail(prim, name, f"inverted range ({lo:g}, {hi:g}): low must not exceed high")
    return lo, hi


def open_stage(path: str | os.PathLike | None = None):
    """Open a USD stage (the shipped asset when ``path`` is None). Returns (path, stage).

    Raises:
        AssetError: the file does not exist or is not USD.
    """
    from pxr import Sdf, Usd

    path = os.fspath(path) if path is not None else default_asset_path()
    if not os.path.isfile(path):
        raise AssetError(path, None, None, "file not found")
    try:
        layer = Sdf.Layer.FindOrOpen(path)
        stage = Usd.Stage.Open(layer) if layer else None
    except Exception as exc:  # pxr raises Tf errors of its own type
        raise AssetError(path, None, None, f"not a readable USD file ({str(exc).strip().splitlines()[-1]})") from None
    if stage is None:
        raise AssetError(path, None, None, "not a readable USD file")
    return path, stage


def load_asset(path: str | os.PathLike | None = None) -> HopperAsset:
    """Read and validate a hopper USD stage.

    Args:
        path: ``.usda``/``.usdc``/``.usd`` file; the shipped asset when ``None``.

    Raises:
        AssetError: the file is not USD, or a prim/attribute is missing or invalid.
    """
    from pxr import Usd, UsdGeom, UsdPhysics, UsdShade

    path, stage = open_stage(path)
    r = AttributeReader(path)

    up = UsdGeom.GetStageUpAxis(stage)
    if up != UsdGeom.Tokens.z:
        raise AssetError(path, "/", "upAxis", f"must be 'Z', got {up!r}")
    mpu = UsdGeom.GetStageMetersPerUnit(stage)
    if abs(mpu - 1.0) > 1e-9:
        raise AssetError(path, "/", "metersPerUnit", f"must be 1, got {mpu}")

    # ---- physics scene: gravity
    scenes = [p for p in stage.Traverse() if p.IsA(UsdPhysics.Scene)]
    if not scenes:
        raise AssetError(path, None, "PhysicsScene", "no UsdPhysics.Scene prim (gravity is read from it)")
    scene = scenes[0]
    gdir = r.vec(scene, "physics:gravityDirection", 3)
    gmag = r.num(scene, "physics:gravityMagnitude", positive=True)
    norm = math.sqrt(sum(c * c for c in gdir))
    if norm <= 0:
        r.fail(scene, "physics:gravityDirection", "must be non-zero")
    gravity = tuple(gmag * c / norm for c in gdir)
    if abs(gravity[0]) > 1e-9 or abs(gravity[1]) > 1e-9 or gravity[2] >= 0:
        r.fail(scene, "physics:gravityDirection", f"must point along world -Z (the ground is the plane z = 0), got {gdir}")

    # ---- bodies: exactly two rigid bodies, the one with rotors is the main body
    bodies = [p for p in stage.Traverse() if p.HasAPI(UsdPhysics.RigidBodyAPI)]
    joints = [p for p in stage.Traverse() if p.IsA(UsdPhysics.PrismaticJoint)]
    if not joints:
        raise AssetError(path, None, "PhysicsPrismaticJoint", "missing leg joint (no UsdPhysics.PrismaticJoint prim)")
    if len(joints) > 1:
        raise AssetError(path, str(joints[1].GetPath()), None, "more than one prismatic joint; expected one leg joint")
    joint = joints[0]
    jschema = UsdPhysics.PrismaticJoint(joint)
    t0 = jschema.GetBody0Rel().GetTargets()
    t1 = jschema.GetBody1Rel().GetTargets()
    if len(t0) != 1:
        r.fail(joint, "physics:body0", "must target exactly one rigid body (the main body)")
    if len(t1) != 1:
        r.fail(joint, "physics:body1", "must target exactly one rigid body (the leg)")
    body = stage.GetPrimAtPath(t0[0])
    leg = stage.GetPrimAtPath(t1[0])
    for prim, rel in ((body, "physics:body0"), (leg, "physics:body1")):
        if not prim or not prim.IsValid():
            r.fail(joint, rel, "targets a prim that does not exist")
        if not prim.HasAPI(UsdPhysics.RigidBodyAPI):
            r.fail(prim, "PhysicsRigidBodyAPI", f"{rel} target is not a rigid body")
    if len(bodies) != 2:
        raise AssetError(path, None, "PhysicsRigidBodyAPI", f"expected 2 rigid bodies (body, leg), found {len(bodies)}")

    def mass_props(prim):
        if not prim.HasAPI(UsdPhysics.MassAPI):
            r.fail(prim, "PhysicsMassAPI", "missing (mass and inertia must be authored)")
        m = r.num(prim, "physics:mass", positive=True)
        inertia = r.vec(prim, "physics:diagonalInertia", 3, positive=True)
        com = r.vec(prim, "physics:centerOfMass", 3, required=False, default=(0.0, 0.0, 0.0))
        rot = r.attr(prim, "physics:principalAxes", required=False, default=None)
        if rot is not None:
            im = rot.GetImaginary()
            if abs(rot.GetReal() - 1.0) > 1e-6 or any(abs(c) > 1e-6 for c in im):
                r.fail(prim, "physics:principalAxes", "principal axes must be aligned with the body frame (identity)")
        # triangle inequality of a physical inertia tensor
        a, b, c = inertia
        if a + b < c * (1 - 1e-6) or a + c < b * (1 - 1e-6) or b + c < a * (1 - 1e-6):
            r.fail(prim, "physics:diagonalInertia", f"violates the triangle inequality: {inertia}")
        return m, inertia, com

    body_m, body_I, body_com = mass_props(body)
    if any(abs(c) > 1e-9 for c in body_com):
        r.fail(body, "physics:centerOfMass", f"the body origin must be its COM (0, 0, 0), got {body_com}")
    leg_m, leg_I, leg_com = mass_props(leg)
    if abs(leg_com[0]) > 1e-9 or abs(leg_com[1]) > 1e-9:
        r.fail(leg, "physics:centerOfMass", f"the leg COM must lie on the joint axis (x = y = 0), got {leg_com}")

    # the leg frame must coincide with the body frame at q_s = 0
    cache = UsdGeom.XformCache()
    Xb = cache.GetLocalToWorldTransform(body)
    Xl = cache.GetLocalToWorldTransform(leg)
    rel = Xl * Xb.GetInverse()
    if any(abs(rel[i][j] - (1.0 if i == j else 0.0)) > 1e-6 for i in range(4) for j in range(4)):
        r.fail(leg, "xformOp", "the leg frame must coincide with the body frame at zero compression")

    # ---- joint
    axis = jschema.GetAxisAttr().Get()
    if axis != "Z":
        r.fail(joint, "physics:axis", f"the leg slides along body Z, got {axis!r}")
    for name in ("physics:localPos0", "physics:localPos1"):
        v = r.vec(joint, name, 3, required=False, default=(0.0, 0.0, 0.0))
        if any(abs(c) > 1e-9 for c in v):
            r.fail(joint, name, f"must be (0, 0, 0) (joint frame at the body COM), got {v}")
    lower = r.num(joint, "physics:lowerLimit")
    upper = r.num(joint, "physics:upperLimit")
    if not upper > lower:
        r.fail(joint, "physics:upperLimit", f"inverted joint range: lower {lower} >= upper {upper}")
    if abs(lower) > 1e-9:
        r.fail(joint, "physics:lowerLimit", f"zero preload: compression range must start at 0, got {lower}")
    if not joint.HasAPI(UsdPhysics.DriveAPI, "linear"):
        r.fail(joint, "PhysicsDriveAPI:linear", "missing (the spring is a linear drive)")
    ks = r.num(joint, "drive:linear:physics:stiffness", positive=True)
    ds = r.num(joint, "drive:linear:physics:damping", nonnegative=True)
    target = r.num(joint, "drive:linear:physics:targetPosition", required=False, default=0.0)
    if abs(target) > 1e-12:
        r.fail(joint, "drive:linear:physics:targetPosition", f"zero preload: must be 0, got {target}")
    fmax = r.num(joint, "drive:linear:physics:maxForce", positive=True)
    vmax = r.num(joint, "warphop:maxJointVelocity", positive=True)
    cth = r.num(joint, "warphop:contactThreshold", nonnegative=True)

    # ---- foot: the collision sphere under the leg
    feet = [p for p in Usd.PrimRange(leg) if p.HasAPI(UsdPhysics.CollisionAPI)]
    if len(feet) != 1 or not feet[0].IsA(UsdGeom.Sphere):
        r.fail(leg, "PhysicsCollisionAPI", "the leg needs exactly one collision Sphere (the foot)")
    foot = feet[0]
    radius = r.num(foot, "radius", positive=True)
    Xf = cache.GetLocalToWorldTransform(foot) * Xl.GetInverse()
    foot_center = tuple(float(c) for c in Xf.ExtractTranslation())
    if abs(foot_center[0]) > 1e-9 or abs(foot_center[1]) > 1e-9 or foot_center[2] >= 0:
        r.fail(foot, "xformOp:translate", f"foot must lie on the leg axis below the body, got {foot_center}")

    def material(prim):
        mat, _ = UsdShade.MaterialBindingAPI(prim).ComputeBoundMaterial("physics")
        if not mat or not mat.GetPrim().HasAPI(UsdPhysics.MaterialAPI):
            r.fail(prim, "material:binding:physics", "no physics material bound")
        mp = mat.GetPrim()
        return (
            r.num(mp, "physics:staticFriction", nonnegative=True),
            r.num(mp, "physics:dynamicFriction", nonnegative=True),
            r.num(mp, "physics:restitution", nonnegative=True),
        )

    foot_mat = material(foot)
    grounds = [p for p in stage.Traverse() if p.HasAPI(UsdPhysics.CollisionAPI) and p.IsA(UsdGeom.Plane)]
    if not grounds:
        raise AssetError(path, None, "PhysicsCollisionAPI", "no ground: expected a collision Plane")
    ground_mat = material(grounds[0])
    # combine as PhysX's default 'average' mode
    mu_s = 0.5 * (foot_mat[0] + ground_mat[0])
    mu_d = 0.5 * (foot_mat[1] + ground_mat[1])
    rest = 0.5 * (foot_mat[2] + ground_mat[2])

    # ---- main body collision: boxes and spheres under the body (not under the leg)
    body_cols, body_points = [], []
    for p in Usd.PrimRange(body):
        if not p.HasAPI(UsdPhysics.CollisionAPI) or str(p.GetPath()).startswith(str(leg.GetPath()) + "/"):
            continue
        pts = body_collision_points(p, cache.GetLocalToWorldTransform(p) * Xb.GetInverse())
        if pts is None:
            r.fail(p, "PhysicsCollisionAPI", f"body collision prims must be Cube or Sphere, got {p.GetTypeName()}")
        if p.IsA(UsdGeom.Sphere) and not pts[0][3] > 0:
            r.fail(p, "radius", f"must be positive, got {pts[0][3]}")
        body_cols.append(str(p.GetPath()))
        body_points.extend(pts)
    body_mu_s = body_mu_d = body_rest = 0.0
    if body_cols:
        mats = [material(stage.GetPrimAtPath(c)) for c in body_cols]
        if any(m != mats[0] for m in mats[1:]):
            r.fail(
                stage.GetPrimAtPath(body_cols[1]),
                "material:binding:physics",
                "every body collision prim must bind the same physics material",
            )
        body_mu_s = 0.5 * (mats[0][0] + ground_mat[0])
        body_mu_d = 0.5 * (mats[0][1] + ground_mat[1])
        body_rest = 0.5 * (mats[0][2] + ground_mat[2])

    # ---- rotors: Xform descendants of the body with warphop:thrustCoeffs
    rotors = []
    for p in Usd.PrimRange(body):
        if not any(n.startswith("warphop:") for n in p.GetPropertyNames()):
            continue
        if p == body:
            continue
        idx = r.attr(p, "warphop:motorIndex")
        coeffs = r.vec(p, "warphop:thrustCoeffs", 3)
        kyaw = r.num(p, "warphop:yawCoeff", nonnegative=True)
        spin = r.attr(p, "warphop:spin")
        if spin not in (1, -1):
            r.fail(p, "warphop:spin", f"must be +1 or -1, got {spin!r}")
        Xr = cache.GetLocalToWorldTransform(p) * Xb.GetInverse()
        pos = tuple(float(c) for c in Xr.ExtractTranslation())
        rotors.append(RotorSpec(str(p.GetPath()), int(idx), pos, coeffs, kyaw, int(spin)))
    if len(rotors) != 4:
        r.fail(body, "warphop:thrustCoeffs", f"expected 4 rotor prims with warphop: attributes, found {len(rotors)}")
    rotors.sort(key=lambda s: s.index)
    if [s.index for s in rotors] != [0, 1, 2, 3]:
        r.fail(body, "warphop:motorIndex", f"rotor indices must be 0, 1, 2, 3, got {[s.index for s in rotors]}")
    for s in rotors:
        c2, c1, c0 = s.thrust_coeffs
        # the map must be monotone increasing on [0, 1] for the command to mean anything
        if c1 <= 0 or c1 + 2 * c2 <= 0:
            r.fail(
                stage.GetPrimAtPath(s.prim),
                "warphop:thrustCoeffs",
                f"thrust map must increase on u in [0, 1], got {s.thrust_coeffs}",
            )

    # ---- motor chain and actuation distribution (paper §II-C) on the articulation root
    root = body.GetParent()
    tau = r.num(root, "warphop:motorTimeConstant", positive=True)
    tau_rng = _range(r, root, "warphop:motorTimeConstantRange", positive=True)
    if not tau_rng[0] <= tau <= tau_rng[1]:
        r.fail(
            root,
            "warphop:motorTimeConstant",
            f"nominal {tau:g} s lies outside warphop:motorTimeConstantRange ({tau_rng[0]:g}, {tau_rng[1]:g})",
        )
    delay = r.attr(root, "warphop:motorDelaySteps")
    if not (isinstance(delay, int) and delay >= 0):
        r.fail(root, "warphop:motorDelaySteps", f"must be a non-negative integer, got {delay!r}")
    raw = r.attr(root, "warphop:motorDelayRange")
    try:
        delay_rng = tuple(int(c) for c in raw)
    except (TypeError, ValueError):
        r.fail(root, "warphop:motorDelayRange", f"must be a pair of integers, got {raw!r}")
    if len(delay_rng) != 2 or delay_rng[0] < 0 or delay_rng[0] > delay_rng[1]:
        r.fail(root, "warphop:motorDelayRange", f"must be an increasing pair of non-negative ints, got {delay_rng}")
    if not delay_rng[0] <= delay <= delay_rng[1]:
        r.fail(root, "warphop:motorDelaySteps", f"nominal {delay} steps lies outside warphop:motorDelayRange {delay_rng}")
    eff_f = _range(r, root, "warphop:thrustEffectivenessRange", positive=True)
    eff_t = _range(r, root, "warphop:torqueEffectivenessRange", positive=True)
    dt = r.num(root, "warphop:controlDt", positive=True)

    known = {
        "warphop:motorTimeConstant",
        "warphop:motorTimeConstantRange",
        "warphop:motorDelaySteps",
        "warphop:motorDelayRange",
        "warphop:controlDt",
        "warphop:thrustEffectivenessRange",
        "warphop:torqueEffectivenessRange",
    }
    extra = {}
    for a in root.GetAttributes():
        n = a.GetName()
        if n.startswith("warphop:") and n not in known and a.HasAuthoredValue():
            extra[n] = a.Get()

    return HopperAsset(
        path=path,
        gravity=gravity,
        body_prim=str(body.GetPath()),
        body_mass=body_m,
        body_inertia=body_I,
        leg_prim=str(leg.GetPath()),
        leg_mass=leg_m,
        leg_inertia=leg_I,
        leg_com=leg_com,
        joint_prim=str(joint.GetPath()),
        joint_axis=axis,
        joint_lower=lower,
        joint_upper=upper,
        spring_stiffness=ks,
        spring_damping=ds,
        joint_max_force=fmax,
        joint_max_velocity=vmax,
        contact_threshold=cth,
        foot_prim=str(foot.GetPath()),
        foot_center=foot_center,
        foot_radius=radius,
        friction_static=mu_s,
        friction_dynamic=mu_d,
        restitution=rest,
        rotors=tuple(rotors),
        motor_time_constant=tau,
        motor_time_constant_range=tau_rng,
        motor_delay_steps=int(delay),
        motor_delay_range=delay_rng,
        control_dt=dt,
        thrust_effectiveness_range=eff_f,
        torque_effectiveness_range=eff_t,
        actuation_prim=str(root.GetPath()),
        extra=extra,
        body_collision_prims=tuple(body_cols),
        body_collision_points=tuple(body_points),
        body_friction_static=body_mu_s,
        body_friction_dynamic=body_mu_d,
        body_restitution=body_rest,
    )
