"""The viewer's 3D scene: the ground, the camera, and one set of nodes per hopper in its lane.

Every hopper, live or played back, is drawn in its own lane along world x (``lane_offset``), in
its lane's colour (``PALETTE``); it is simulated at the origin of that lane, so all lanes start
identically. The functions take viser's scene API (``server.scene``) and never import viser.
"""

from __future__ import annotations

import numpy as np

from warphop.viewer.geometry import _cone_frustum, leg_pose

__all__ = ["PALETTE", "lane_color", "hex_color", "lane_offset", "HopperNodes", "make_lane_nodes", "build_stage"]

PALETTE = (
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
)
"""Lane colours (trail, target, plot line), one per hopper in order."""


def lane_color(i: int) -> tuple[int, int, int]:
    """RGB colour of lane ``i`` (the palette repeats beyond eight lanes)."""
    return PALETTE[i % len(PALETTE)]


def hex_color(c) -> str:
    """``#rrggbb`` of an RGB triple (0-255)."""
    return "#%02x%02x%02x" % tuple(c)


def lane_offset(i: int, n: int, spacing: float) -> float:
    """World x of lane ``i`` of ``n`` [m], the lanes centred on the origin ``spacing`` apart."""
    return (i - 0.5 * (n - 1)) * spacing


class HopperNodes:
    """The scene nodes of one hopper (live or playback) in its lane."""

    def __init__(self, scene, prefix: str, visuals, x_offset: float, color, label: str):
        self.prefix = prefix
        self.lane = scene.add_frame(prefix, position=(x_offset, 0.0, 0.0), show_axes=False)
        self.body = scene.add_frame(f"{prefix}/body", show_axes=False)
        self.leg = scene.add_frame(f"{prefix}/leg", show_axes=False)
        for k, part in enumerate(visuals.parts):
            parent = self.body if part.body == "body" else self.leg
            scene.add_mesh_simple(
                f"{parent.name}/part{k}", part.vertices, part.faces, color=part.color, flat_shading=part.faces.shape[0] <= 12
            )
        v, f = _cone_frustum(0.07, 0.07, 0.004)
        self.contact = scene.add_mesh_simple(
            f"{prefix}/contact", v.astype(np.float32), f.astype(np.uint32), color=(255, 80, 30), visible=False, cast_shadow=False
        )
        v, f = _cone_frustum(0.12, 0.12, 0.003)
        self.target = scene.add_mesh_simple(
            f"{prefix}/target",
            v.astype(np.float32),
            f.astype(np.uint32),
            color=color,
            opacity=0.35,
            cast_shadow=False,
            receive_shadow=False,
        )
        # the pole is drawn pale so that it does not read as the trail
        pale = tuple(int(c + 0.6 * (255 - c)) for c in color)
        self.pole = scene.add_line_segments(
            f"{prefix}/target_pole", np.zeros((1, 2, 3), np.float32), pale, thickness=1.0, thickness_units="screen"
        )
        self.trail = scene.add_line_segments(
            f"{prefix}/trail", np.zeros((1, 2, 3), np.float32), color, thickness=2.5, thickness_units="screen", visible=False
        )
        self.label = scene.add_label(f"{prefix}/label", label, position=(0.0, -0.35, 0.02), anchor="top-center")
        self._label_text = label
        self._target = None
        self._key = None

    def update(self, snap: dict) -> None:
        """Move the nodes to a snapshot (p, q (w, x, y, z), qs, contact, foot, target, trail)."""
        if "p" not in snap or (snap.get("key") is not None and snap["key"] == self._key):
            return  # unchanged (paused): send nothing, so idle browsers stop redrawing
        self._key = snap.get("key")
        p, q = snap["p"], snap["q"]
        self.body.position = p
        self.body.wxyz = q
        self.leg.position = leg_pose(p, q, snap["qs"])
        self.leg.wxyz = q
        self.contact.position = (float(snap["foot"][0]), float(snap["foot"][1]), 0.002)
        self.contact.visible = bool(snap["contact"])
        tgt = tuple(float(x) for x in snap["target"])
        if tgt != self._target:
            self._target = tgt
            self.target.position = tgt
            self.pole.points = np.array([[[tgt[0], tgt[1], 0.0], tgt]], np.float32)
        tr = np.asarray(snap.get("trail", ()))
        if len(tr) >= 2:
            # every third 10 ms sample: smooth enough at hopping speeds, and a third of the bytes and
            # of the browser's geometry rebuild (the trail is the costliest node to update)
            tr = tr[(len(tr) - 1) % 3 :: 3] if len(tr) > 60 else tr  # keeps the newest sample
            self.trail.points = np.stack([tr[:-1], tr[1:]], axis=1).astype(np.float32)
            self.trail.visible = True
        else:
            self.trail.visible = False

    def set_label(self, text: str) -> None:
        if text != self._label_text:
            self._label_text = text
            self.label.text = text

    def set_visible(self, visible: bool) -> None:
        self.lane.visible = visible

    def remove(self) -> None:
        self.lane.remove()


def make_lane_nodes(scene, prefix: str, visuals, labels: list[str], spacing: float) -> list[HopperNodes]:
    """One :class:`HopperNodes` per label, under ``{prefix}{i}``, lane ``i`` of ``len(labels)``."""
    n = len(labels)
    return [
        HopperNodes(scene, f"{prefix}{i}", visuals, lane_offset(i, n, spacing), lane_color(i), label)
        for i, label in enumerate(labels)
    ]


def build_stage(server, visuals, lanes: int, spacing: float, shadows: bool = True) -> None:
    """The static scene: lights, the ground (the asset's plane, drawn at most 40 m a side) with a
    grid, and the initial camera framing ``lanes`` lanes ``spacing`` [m] apart."""
    sc = server.scene
    sc.configure_default_lights(True, cast_shadow=shadows)
    lx, ly = visuals.ground_size
    lx, ly = min(lx, 40.0), min(ly, 40.0)  # the plane is a collision proxy; keep the drawn one finite
    v = np.array([[-lx / 2, -ly / 2, 0], [lx / 2, -ly / 2, 0], [lx / 2, ly / 2, 0], [-lx / 2, ly / 2, 0]], np.float32)
    sc.add_mesh_simple(
        "/ground",
        v,
        np.array([[0, 1, 2], [0, 2, 3]], np.uint32),
        color=visuals.ground_color,
        cast_shadow=False,
        receive_shadow=0.3,
    )
    sc.add_grid("/ground_grid", width=lx, height=ly, cell_size=0.25, section_size=1.0, position=(0, 0, 0.001), plane="xy")
    span = max(1.0, (lanes - 1) * spacing)
    # a three-quarter view from the front, close enough that a 0.3 m robot fills its lane
    server.initial_camera.position = (0.0, -1.1 - 0.8 * span, 1.35)
    server.initial_camera.look_at = (0.0, 0.0, 0.65)
