"""Triangle meshes of the hopper's visual geometry, read from the USD asset.

The viewer draws exactly what ``assets/usd/hopper.usda`` describes: every ``UsdGeom`` gprim
(Cube, Sphere, Cylinder, Capsule, Cone, Mesh) under the two rigid bodies, tessellated here and
expressed in its body's frame, so one pose update per body moves all of its parts. The ground
is the stage's collision ``Plane``. Nothing here depends on viser, so tests can check the
geometry without a browser.

Frames: the main body's frame is its COM (the asset's convention); the leg's frame coincides
with it at zero compression and slides along body +Z by q_s (docs/asset.md).
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np

__all__ = ["VisualPart", "HopperVisuals", "load_visuals", "leg_pose"]


@dataclasses.dataclass
class VisualPart:
    """One tessellated gprim in its rigid body's frame."""

    prim: str
    """USD prim path it came from."""
    body: str
    """``"body"`` or ``"leg"``: the rigid body whose frame ``vertices`` are in."""
    vertices: np.ndarray
    """(V, 3) float32 [m], body frame."""
    faces: np.ndarray
    """(F, 3) uint32 vertex indices, counter-clockwise seen from outside."""
    color: tuple[int, int, int]
    """RGB 0..255 from ``primvars:displayColor`` (grey when not authored)."""


@dataclasses.dataclass
class HopperVisuals:
    """Everything the viewer draws of the asset."""

    parts: list[VisualPart]
    ground_size: tuple[float, float]
    """(length along x, width along y) of the ground plane [m]."""
    ground_color: tuple[int, int, int]

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned (min, max) corners of all parts at zero compression, body frame [m]."""
        v = np.concatenate([p.vertices for p in self.parts])
        return v.min(axis=0), v.max(axis=0)


# --------------------------------------------------------------------------------------------
# unit primitives (USD's own parameterisations, axis along +Z before the axis permutation)


def _box(size: float):
    h = 0.5 * size
    v = np.array([[x, y, z] for x in (-h, h) for y in (-h, h) for z in (-h, h)], np.float64)
    # vertex index = 4*ix + 2*iy + iz; two triangles per face, outward winding
    f = np.array(
        [
            [0, 1, 3],
            [0, 3, 2],  # -x
            [4, 6, 7],
            [4, 7, 5],  # +x
            [0, 4, 5],
            [0, 5, 1],  # -y
            [2, 3, 7],
            [2, 7, 6],  # +y
            [0, 2, 6],
            [0, 6, 4],  # -z
            [1, 5, 7],
            [1, 7, 3],  # +z
        ]
    )
    return v, f


def _sphere(radius: float, n_lat: int = 12, n_lon: int = 18):
    v = [[0.0, 0.0, radius]]
    for i in range(1, n_lat):
        th = np.pi * i / n_lat
        for j in range(n_lon):
            ph = 2 * np.pi * j / n_lon
            v.append([radius * np.sin(th) * np.cos(ph), radius * np.sin(th) * np.sin(ph), radius * np.cos(th)])
    v.append([0.0, 0.0, -radius])
    f = []
    ring = lambda i, j: 1 + (i - 1) * n_lon + (j % n_lon)  # noqa: E731
    for j in range(n_lon):
        f.append([0, ring(1, j), ring(1, j + 1)])
    for i in range(1, n_lat - 1):
        for j in range(n_lon):
            a, b, c, d = ring(i, j), ring(i, j + 1), ring(i + 1, j), ring(i + 1, j + 1)
            f += [[a, c, d], [a, d, b]]
    last = len(v) - 1
    for j in range(n_lon):
        f.append([last, ring(n_lat - 1, j + 1), ring(n_lat - 1, j)])
    return np.array(v), np.array(f)


def _cone_frustum(r_bottom: float, r_top: float, height: float, n: int = 24):
    """Closed frustum from z = -h/2 (radius r_bottom) to +h/2 (r_top); a cylinder or a cone."""
    h = 0.5 * height
    ang = 2 * np.pi * np.arange(n) / n
    c, s = np.cos(ang), np.sin(ang)
    bottom = np.stack([r_bottom * c, r_bottom * s, np.full(n, -h)], 1)
    top = np.stack([r_top * c, r_top * s, np.full(n, h)], 1)
    v = np.concatenate([bottom, top, [[0, 0, -h], [0, 0, h]]])
    f = []
    for j in range(n):
        k = (j + 1) % n
        f += [[j, k, n + k], [j, n + k, n + j]]  # side
        f.append([2 * n, k, j])  # bottom cap (faces -z)
        f.append([2 * n + 1, n + j, n + k])  # top cap (faces +z)
    return v, np.array(f)


def _capsule(radius: float, height: float, n_lat: int = 6, n_lon: int = 18):
    """USD capsule: a cylinder of ``height`` with hemispherical caps of ``radius``."""
    v, f = _sphere(radius, 2 * n_lat, n_lon)
    v = v.copy()
    v[:, 2] += np.where(v[:, 2] >= 0, 0.5 * height, -0.5 * height)
    return v, f


# permutation taking a +Z-axis primitive to USD's ``axis`` token
_AXIS = {
    "Z": np.eye(3),
    "X": np.array([[0, 0, 1], [1, 0, 0], [0, 1, 0]], np.float64),  # (x, y, z) -> (z, x, y): old z becomes x
    "Y": np.array([[0, 1, 0], [0, 0, 1], [1, 0, 0]], np.float64),
}


def _primitive(prim):
    """(vertices, faces) of a gprim in its own local frame, or None for unsupported types."""
    from pxr import UsdGeom

    def get(name, default):
        a = prim.GetAttribute(name)
        v = a.Get() if a and a.HasAuthoredValue() else None
        return default if v is None else v

    axis = str(get("axis", "Z"))
    if prim.IsA(UsdGeom.Cube):
        return _box(float(get("size", 2.0)))
    if prim.IsA(UsdGeom.Sphere):
        return _sphere(float(get("radius", 1.0)))
    if prim.IsA(UsdGeom.Cylinder):
        r = float(get("radius", 1.0))
        v, f = _cone_frustum(r, r, float(get("height", 2.0)))
    elif prim.IsA(UsdGeom.Cone):
        v, f = _cone_frustum(float(get("radius", 1.0)), 0.0, float(get("height", 2.0)))
    elif prim.IsA(UsdGeom.Capsule):
        v, f = _capsule(float(get("radius", 0.5)), float(get("height", 1.0)))
    elif prim.IsA(UsdGeom.Mesh):
        pts = np.asarray(get("points", []), np.float64).reshape(-1, 3)
        counts = list(get("faceVertexCounts", []))
        idx = list(get("faceVertexIndices", []))
        tris, k = [], 0
        for c in counts:  # fan-triangulate polygons
            poly = idx[k : k + c]
            tris += [[poly[0], poly[i], poly[i + 1]] for i in range(1, c - 1)]
            k += c
        if str(get("orientation", "rightHanded")) == "leftHanded":
            tris = [[a, c_, b] for a, b, c_ in tris]
        return pts, np.asarray(tris, np.int64).reshape(-1, 3)
    else:
        return None
    return v @ _AXIS[axis].T, f


def _color(prim) -> tuple[int, int, int]:
    from pxr import UsdGeom

    pv = UsdGeom.PrimvarsAPI(prim).GetPrimvar("displayColor")
    val = pv.Get() if pv else None
    if val is None or len(val) == 0:
        return (160, 160, 165)
    c = np.clip(np.asarray(val[0], np.float64), 0.0, 1.0)
    return tuple(int(round(255 * x)) for x in c)


def load_visuals(path: str | os.PathLike | None = None) -> HopperVisuals:
    """Tessellate the asset's visual gprims into body-frame meshes.

    Args:
        path: the USD file (the shipped asset when None).

    Raises:
        AssetError: the file is not a hopper asset (the same validation as :func:`load_asset`).
    """
    from pxr import Usd, UsdGeom, UsdPhysics

    from warphop.asset import load_asset, open_stage

    asset = load_asset(path)  # validates; gives the body and leg prim paths
    _, stage = open_stage(asset.path)
    cache = UsdGeom.XformCache()
    parts = []
    for key, body_path in (("body", asset.body_prim), ("leg", asset.leg_prim)):
        body = stage.GetPrimAtPath(body_path)
        to_body = cache.GetLocalToWorldTransform(body).GetInverse()
        for prim in Usd.PrimRange(body):
            if not prim.IsA(UsdGeom.Gprim):
                continue
            # a gprim under the leg belongs to the leg even though the leg is under the stage root;
            # a gprim under the body never sits under the leg (asset layout), so no double count
            if key == "body" and str(prim.GetPath()).startswith(asset.leg_prim + "/"):
                continue
            img = UsdGeom.Imageable(prim)
            if img.ComputeVisibility() == UsdGeom.Tokens.invisible:
                continue
            if img.ComputePurpose() in (UsdGeom.Tokens.guide, UsdGeom.Tokens.proxy):
                continue
            mesh = _primitive(prim)
            if mesh is None or len(mesh[1]) == 0:
                continue
            v, f = mesh
            # USD matrices act on row vectors: p_body = p_local * M
            M = np.array(cache.GetLocalToWorldTransform(prim) * to_body, np.float64)
            vh = np.concatenate([v, np.ones((len(v), 1))], axis=1) @ M
            if np.linalg.det(M[:3, :3]) < 0:  # a mirroring transform flips the winding
                f = f[:, ::-1]
            parts.append(
                VisualPart(
                    str(prim.GetPath()), key, vh[:, :3].astype(np.float32), np.ascontiguousarray(f, dtype=np.uint32), _color(prim)
                )
            )
    ground_size, ground_color = (20.0, 20.0), (140, 145, 153)
    for prim in stage.Traverse():
        if prim.IsA(UsdGeom.Plane) and prim.HasAPI(UsdPhysics.CollisionAPI):
            p = UsdGeom.Plane(prim)
            ground_size = (float(p.GetLengthAttr().Get()), float(p.GetWidthAttr().Get()))
            ground_color = _color(prim)
            break
    return HopperVisuals(parts, ground_size, ground_color)


def leg_pose(body_p: np.ndarray, body_q_wxyz: np.ndarray, leg_q: float) -> np.ndarray:
    """World position [m] of the leg frame: the body COM moved q_s along body +Z.

    Args:
        body_p: (3,) body COM, world [m]. body_q_wxyz: (4,) orientation (w, x, y, z). leg_q: q_s [m].
    """
    w, x, y, z = body_q_wxyz
    # third column of the rotation matrix: body +Z in world
    ez = np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
    return np.asarray(body_p, np.float64) + leg_q * ez
