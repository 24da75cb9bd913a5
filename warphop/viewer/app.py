"""The interactive viewer: a viser server, its GUI and scene, and the simulation thread.

Threading model (docs/viewer.md):

* One *simulation thread* owns the simulators and the scene. Each tick it applies pending
  requests (reset, new hoppers, playback), advances every live hopper by the frames that the
  wall clock and the speed factor call for, then pushes poses, trails and plots to viser.
* viser runs GUI callbacks in its own thread pool. They validate the input and change the shared
  state (:attr:`Viewer.settings`, pause, speed, requests) under :attr:`Viewer.lock`, an RLock
  that the simulation thread also holds while it steps, so a callback never sees a half-stepped
  frame. Slow work (building a controller, loading a file) happens in the callback *outside* the
  lock; only the swap happens inside.
* Everything the browser shows is server state that viser replays to each new connection, so a
  browser disconnecting or reconnecting changes nothing in the simulation.
* Bad input (a missing file, a NaN, an unknown controller) never raises out of a callback: it is
  shown in the GUI's error box and the previous value stays in force.
"""

from __future__ import annotations

import collections
import dataclasses
import glob
import importlib.util
import logging
import math
import os
import threading
import time
from importlib import resources

import numpy as np

from warphop.asset import load_asset
from warphop.viewer.config import ViewerConfig
from warphop.viewer.geometry import _cone_frustum, leg_pose, load_visuals
from warphop.viewer.live import (LiveHopper, RunSettings, actuation_distribution, draw_randomisation,
                                 randomisation_hints)
from warphop.viewer.playback import Playback

__all__ = ["ViewerConfig", "Viewer", "default_lineup", "controller_presets"]

log = logging.getLogger("warphop.viewer")

PALETTE = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75),
           (227, 119, 194), (127, 127, 127))
"""Lane colours (trail, target, plot line), one per hopper in order."""


# --------------------------------------------------------------------------------------------
# controller lineup


def _asset_dir() -> str:
    return str(resources.files("warphop.assets"))


def _display_path(path: str) -> str:
    """``path`` relative to the working directory when it lies below it (shorter specs in the GUI)."""
    rel = os.path.relpath(path)
    return path if rel.startswith("..") else rel


def _shipped_policy() -> str | None:
    """The shipped PPO policy (``assets/policy/*.pt`` first, then ``.onnx``), as a controller spec."""
    root = _asset_dir()
    # the names warphop.rl.policy ships first, then anything else that looks like a policy
    for pattern in ("policy/ppo_hopper.pt", "policy/ppo_hopper.onnx", "policy/*.pt", "policy/*.onnx", "*ppo*.pt",
                    "*ppo*.onnx"):
        for path in sorted(glob.glob(os.path.join(root, pattern))):
            if "estimator" in os.path.basename(path):  # assets/power_estimator.pt is not a policy
                continue
            return ("onnx:" if path.endswith(".onnx") else "ppo:") + _display_path(path)
    return None


def _factory_available(prefix: str) -> bool:
    from warphop.controllers import CONTROLLER_FACTORIES

    entry = CONTROLLER_FACTORIES.get(prefix)
    if not entry:
        return False
    try:
        return importlib.util.find_spec(entry.partition(":")[0]) is not None
    except (ImportError, ValueError):
        return False


def default_lineup() -> tuple[list[str], list[str]]:
    """The default hoppers: PPO (shipped policy), APG (``assets/policy/apg_hopper.pt``, trained by
    ``warphop train --algo apg``), hand-tuned PID, gradient-tuned PID.

    Each one is included only when its pieces exist (the policy files, the PID module, the tuned
    gains ``assets/pid_tuned.json``), so the viewer picks them up as they are shipped without code
    changes. Returns (specs, notes): ``notes`` say what is missing; with nothing available the
    lineup is the scripted hopper.
    """
    specs, notes = [], []
    policy = _shipped_policy()
    if policy and _factory_available(policy.partition(":")[0]):
        specs.append(policy)
    else:
        notes.append("PPO: " + ("no policy shipped in assets/policy/" if not policy else "its loader is not installed"))
    apg = os.path.join(_asset_dir(), "policy", "apg_hopper.pt")
    if os.path.isfile(apg) and _factory_available("ppo"):
        specs.append("ppo:" + _display_path(apg))
    if _factory_available("pid"):
        specs.append("pid")
        tuned = os.path.join(_asset_dir(), "pid_tuned.json")
        if os.path.isfile(tuned):
            specs.append("pid:" + _display_path(tuned))
        else:
            notes.append("gradient-tuned PID: no assets/pid_tuned.json yet")
    else:
        notes.append("PID: warphop.pid is not installed")
    if not specs:
        specs = ["scripted:1.3"]
        notes.append("showing the scripted hopper instead")
    return specs, notes


def controller_presets(lineup: list[str]) -> list[str]:
    """Dropdown choices: the lineup, whatever else is available, and the always-present ones."""
    out = list(dict.fromkeys(lineup))
    policy = _shipped_policy()
    for s in ([policy] if policy else []) + (["pid"] if _factory_available("pid") else []):
        if s not in out:
            out.append(s)
    for s in ("scripted:1.3", "zero", "off"):
        if s not in out:
            out.append(s)
    return out


def _hex(c) -> str:
    return "#%02x%02x%02x" % tuple(c)


def _finite(x) -> float:
    """``float(x)``, raising ValueError for anything that is not a finite number."""
    v = float(x)
    if not math.isfinite(v):
        raise ValueError(f"{x!r} is not a finite number")
    return v


# --------------------------------------------------------------------------------------------


class _HopperNodes:
    """The scene nodes of one hopper (live or playback) in its lane."""

    def __init__(self, scene, prefix: str, visuals, x_offset: float, color, label: str):
        self.prefix = prefix
        self.lane = scene.add_frame(prefix, position=(x_offset, 0.0, 0.0), show_axes=False)
        self.body = scene.add_frame(f"{prefix}/body", show_axes=False)
        self.leg = scene.add_frame(f"{prefix}/leg", show_axes=False)
        for k, part in enumerate(visuals.parts):
            parent = self.body if part.body == "body" else self.leg
            scene.add_mesh_simple(f"{parent.name}/part{k}", part.vertices, part.faces, color=part.color,
                                  flat_shading=part.faces.shape[0] <= 12)
        v, f = _cone_frustum(0.07, 0.07, 0.004)
        self.contact = scene.add_mesh_simple(f"{prefix}/contact", v.astype(np.float32), f.astype(np.uint32),
                                             color=(255, 80, 30), visible=False, cast_shadow=False)
        v, f = _cone_frustum(0.12, 0.12, 0.003)
        self.target = scene.add_mesh_simple(f"{prefix}/target", v.astype(np.float32), f.astype(np.uint32),
                                            color=color, opacity=0.35, cast_shadow=False, receive_shadow=False)
        # the pole is drawn pale so that it does not read as the trail
        pale = tuple(int(c + 0.6 * (255 - c)) for c in color)
        self.pole = scene.add_line_segments(f"{prefix}/target_pole", np.zeros((1, 2, 3), np.float32), pale,
                                            thickness=1.0, thickness_units="screen")
        self.trail = scene.add_line_segments(f"{prefix}/trail", np.zeros((1, 2, 3), np.float32), color,
                                             thickness=2.5, thickness_units="screen", visible=False)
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
            tr = tr[(len(tr) - 1) % 3::3] if len(tr) > 60 else tr  # keeps the newest sample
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


class Viewer:
    """The ``warphop view`` server.

    Example::

        viewer = Viewer(ViewerConfig(port=8080, controllers=["scripted:1.3", "off"]))
        viewer.start()            # returns; the simulation runs in its own thread
        ...                       # open http://127.0.0.1:8080
        viewer.stop()

    The public methods (:meth:`pause`, :meth:`reset`, :meth:`set_target`, ...) are what the GUI
    calls; they are thread-safe and raise ValueError for bad input (the GUI shows the message).

    Raises (constructor): AssetError for a bad asset, ControllerSpecError or OSError for a
    controller of ``config.controllers`` that cannot be built.
    """

    def __init__(self, config: ViewerConfig | None = None):
        import viser

        self.config = cfg = config or ViewerConfig()
        self.asset = load_asset(cfg.asset)
        self.visuals = load_visuals(self.asset.path)
        self.lock = threading.RLock()
        self.settings = RunSettings(init_pos=tuple(cfg.init_pos), target=tuple(cfg.target), seed=int(cfg.seed))
        self.paused = bool(cfg.start_paused)
        self.speed = float(cfg.speed)
        self.mode = "live"
        """``"live"`` or ``"playback"``."""
        self.errors: collections.deque[str] = collections.deque(maxlen=6)
        """Latest error messages shown in the GUI (newest last)."""
        self.notices: list[str] = []
        """Information about the lineup (missing policy or gains) shown in the GUI."""
        self.reset_count = 0
        self.achieved_speed = 0.0
        self._step_requests = 0
        self._debt = 0.0  # simulated seconds owed to the wall clock
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._pending_playback: Playback | None = None
        self._leave_playback = False
        self.playback: Playback | None = None
        self._pb_time = 0.0
        self._pb_playing = False
        self._pb_speed = 1.0
        self._plots_dirty = True
        self._lanes_dirty = False

        if cfg.controllers:
            specs = list(cfg.controllers)
        else:
            specs, self.notices = default_lineup()
        self.hoppers: list[LiveHopper] = []
        for spec in specs:
            if cfg.controllers:
                self.hoppers.append(self._make_hopper(spec))  # an explicit spec that fails is the caller's error
                continue
            try:
                self.hoppers.append(self._make_hopper(spec))
            except Exception as exc:  # a shipped piece that does not load must not stop the viewer
                self.notices.append(f"{spec}: not loaded ({type(exc).__name__}: {exc})")
        if not self.hoppers:
            self.hoppers.append(self._make_hopper("scripted:1.3"))
        for h in self.hoppers:
            if h.note:
                self.notices.append(h.note)
        self.presets = controller_presets([h.spec for h in self.hoppers])

        self.server = viser.ViserServer(host=cfg.host, port=cfg.port, label="warphop", verbose=cfg.verbose)
        self.port = self.server.get_port()
        self.live_nodes: list[_HopperNodes] = []
        self.playback_nodes: list[_HopperNodes] = []
        self._plots: dict[str, object] = {}
        self._build_scene()
        self._build_gui()
        with self.lock:
            self._reset_locked()
        if cfg.trajectory:
            try:
                self.load_trajectory(cfg.trajectory)
            except Exception as exc:
                self._error(str(exc))

    # ------------------------------------------------------------------------------------------
    # lifecycle

    def start(self) -> "Viewer":
        """Start the simulation thread (returns at once)."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._loop, name="warphop-viewer-sim", daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the simulation thread and the server."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10.0)
        self.server.stop()

    def serve_forever(self) -> None:
        """Start and block until interrupted (Ctrl-C)."""
        self.start()
        try:
            while self._thread.is_alive():
                self._thread.join(0.5)
        except KeyboardInterrupt:
            pass
        finally:
            self.stop()

    @property
    def url(self) -> str:
        host = "127.0.0.1" if self.config.host in ("0.0.0.0", "") else self.config.host
        return f"http://{host}:{self.port}"

    # ------------------------------------------------------------------------------------------
    # public, thread-safe controls (the GUI calls these)

    def pause(self, paused: bool = True) -> None:
        with self.lock:
            self.paused = bool(paused)
            self._debt = 0.0
        self._sync_pause_button()

    def step(self, frames: int = 1) -> None:
        """Advance ``frames`` frames of 10 ms (meant for the paused state)."""
        with self.lock:
            self._step_requests += int(frames)

    def reset(self) -> None:
        """Restart every live hopper from the same initial state with the current settings."""
        with self.lock:
            self._reset_locked()

    def set_speed(self, speed: float) -> None:
        s = _finite(speed)
        if not 0.01 <= s <= 20.0:
            raise ValueError(f"speed {s} outside [0.01, 20]")
        with self.lock:
            self.speed = s

    def set_target(self, x: float | None = None, y: float | None = None, z: float | None = None) -> None:
        """Command a new (x*, y*, apex z*) [m] to every live hopper, effective at once."""
        with self.lock:
            tx, ty, tz = self.settings.target
            tx = tx if x is None else _finite(x)
            ty = ty if y is None else _finite(y)
            tz = tz if z is None else _finite(z)
            if not 0.3 < tz < 3.0:
                raise ValueError(f"apex height {tz} m outside (0.3, 3.0)")
            if abs(tx) > 5.0 or abs(ty) > 5.0:
                raise ValueError(f"xy target ({tx}, {ty}) m farther than 5 m from the lane origin")
            self.settings.target = (tx, ty, tz)
            for h in self.hoppers:
                h.set_target(self.settings.target)

    def target(self) -> tuple[float, float, float]:
        with self.lock:
            return tuple(self.settings.target)

    def set_randomisation(self, delay: bool | None = None, tau: bool | None = None,
                          effectiveness: bool | None = None, seed: int | None = None) -> None:
        """Domain-randomisation toggles; they take effect on the next reset."""
        with self.lock:
            s = self.settings
            if delay is not None:
                s.randomize_delay = bool(delay)
            if tau is not None:
                s.randomize_tau = bool(tau)
            if effectiveness is not None:
                s.randomize_effectiveness = bool(effectiveness)
            if seed is not None:
                v = _finite(seed)
                if v != int(v):
                    raise ValueError(f"seed must be an integer, got {seed}")
                s.seed = int(v)

    def set_spring(self, stiffness: float | None = None, damping: float | None = None) -> None:
        """Spring k_s [N/m] and d_s [N s/m] overrides (None: keep); they take effect on the next reset."""
        ks = None if stiffness is None else _finite(stiffness)
        kd = None if damping is None else _finite(damping)
        if ks is not None and not 0.0 < ks <= 1e5:
            raise ValueError(f"spring stiffness {ks} N/m must lie in (0, 1e5]")
        if kd is not None and not 0.0 <= kd <= 1e3:
            raise ValueError(f"spring damping {kd} N s/m must lie in [0, 1e3]")
        with self.lock:
            if ks is not None:
                self.settings.spring_stiffness = ks
            if kd is not None:
                self.settings.spring_damping = kd

    def set_controller(self, index: int, spec: str) -> None:
        """Replace hopper ``index``'s controller and restart every hopper (identical starts).

        The controller is built before the lock is taken (loading a policy can take seconds);
        a spec that fails raises and leaves the old hopper running.
        """
        spec = spec.strip()
        if not spec:
            raise ValueError("empty controller spec")
        if not 0 <= index < len(self.hoppers):
            raise ValueError(f"no hopper {index}")
        hopper = self._make_hopper(spec)
        with self.lock:
            self.hoppers[index] = hopper
            if hopper.note:
                self.notices.append(hopper.note)
            self._reset_locked()
            self._lanes_dirty = True

    def load_trajectory(self, path: str) -> Playback:
        """Switch to playback of a trajectory file (the live simulation waits meanwhile)."""
        path = os.path.expanduser(str(path).strip())
        if not path:
            raise ValueError("no trajectory file given")
        pb = Playback(path, weight=self.asset.total_mass * self.asset.g)
        with self.lock:
            self._pending_playback = pb
        return pb

    def leave_playback(self) -> None:
        with self.lock:
            self._leave_playback = True

    def seek(self, t: float) -> None:
        with self.lock:
            self._pb_time = _finite(t)

    def state_summary(self) -> dict:
        """A consistent snapshot of what the simulation is doing (tests and status line)."""
        with self.lock:
            return {
                "mode": self.mode, "paused": self.paused, "speed": self.speed, "reset_count": self.reset_count,
                "target": tuple(self.settings.target), "settings": dataclasses.asdict(self.settings),
                "hoppers": [{"spec": h.spec, "name": h.name, "time": h.time, "error": h.error,
                             "target": tuple(float(x) for x in h.target),
                             "controller_target": None if h.controller.target is None
                             else tuple(float(x) for x in np.asarray(h.controller.target).reshape(-1, 3)[0]),
                             "leg_ke": float(h.sim.model.leg_ke.numpy()[0]),
                             "leg_kd": float(h.sim.model.leg_kd.numpy()[0]),
                             "motor_delay": int(h.sim.actuation.motor_delay.numpy()[0]),
                             "motor_tau": float(h.sim.actuation.motor_tau.numpy()[0])}
                            for h in self.hoppers],
                "playback": None if self.playback is None else {"path": self.playback.path, "time": self._pb_time},
                "errors": list(self.errors),
            }

    # ------------------------------------------------------------------------------------------
    # internals

    def _make_hopper(self, spec: str) -> LiveHopper:
        return LiveHopper(spec, self.asset, device=self.config.device, history_s=self.config.window_s)

    def _reset_locked(self) -> None:
        rng = np.random.default_rng(self.settings.seed + self.reset_count)
        draw = draw_randomisation(self.settings, self.asset, rng)
        for h in self.hoppers:
            h.reset(self.settings, draw)
        self.reset_count += 1
        self._debt = 0.0
        self._step_requests = 0

    def _error(self, message: str) -> None:
        log.warning("%s", message)
        self.errors.append(message)
        self._show_errors()

    def _show_errors(self) -> None:
        if not hasattr(self, "_error_md"):
            return
        if self.errors:
            self._error_md.content = "**Error**\n\n" + "\n\n".join(f"- {e}" for e in self.errors)
        self._error_md.visible = bool(self.errors)
        self._dismiss.visible = bool(self.errors)

    def _guard(self, fn, revert=None):
        """Wrap a GUI callback: exceptions become GUI errors (and ``revert()`` restores the widget)."""
        def cb(event):
            if getattr(event, "client", None) is None:
                # an assignment from the server (e.g. a revert) re-enters here; it is not user input
                return
            try:
                fn(event)
            except Exception as exc:  # bad input must never take the server down
                self._error(str(exc) or type(exc).__name__)
                if revert is not None:
                    try:
                        revert()
                    except Exception:  # pragma: no cover - reverting is best effort
                        pass
        return cb

    def _x_offset(self, i: int, n: int) -> float:
        return (i - 0.5 * (n - 1)) * self.config.lane_spacing

    # -- scene ---------------------------------------------------------------------------------
    def _build_scene(self) -> None:
        sc = self.server.scene
        sc.configure_default_lights(True, cast_shadow=self.config.shadows)
        lx, ly = self.visuals.ground_size
        lx, ly = min(lx, 40.0), min(ly, 40.0)  # the plane is a collision proxy; keep the drawn one finite
        v = np.array([[-lx / 2, -ly / 2, 0], [lx / 2, -ly / 2, 0], [lx / 2, ly / 2, 0], [-lx / 2, ly / 2, 0]],
                     np.float32)
        sc.add_mesh_simple("/ground", v, np.array([[0, 1, 2], [0, 2, 3]], np.uint32), color=self.visuals.ground_color,
                           cast_shadow=False, receive_shadow=0.3)
        sc.add_grid("/ground_grid", width=lx, height=ly, cell_size=0.25, section_size=1.0, position=(0, 0, 0.001),
                    plane="xy")
        self._make_live_nodes()
        n = len(self.hoppers)
        span = max(1.0, (n - 1) * self.config.lane_spacing)
        # a three-quarter view from the front, close enough that a 0.3 m robot fills its lane
        self.server.initial_camera.position = (0.0, -1.1 - 0.8 * span, 1.35)
        self.server.initial_camera.look_at = (0.0, 0.0, 0.65)

    def _make_live_nodes(self) -> None:
        for nodes in self.live_nodes:
            nodes.remove()
        n = len(self.hoppers)
        self.live_nodes = [
            _HopperNodes(self.server.scene, f"/live/h{i}", self.visuals, self._x_offset(i, n),
                         PALETTE[i % len(PALETTE)], h.name)
            for i, h in enumerate(self.hoppers)
        ]

    def _make_playback_nodes(self, pb: Playback) -> None:
        for nodes in self.playback_nodes:
            nodes.remove()
        n = pb.num_envs
        self.playback_nodes = [
            _HopperNodes(self.server.scene, f"/playback/e{i}", self.visuals, self._x_offset(i, n),
                         PALETTE[i % len(PALETTE)], pb.label(i))
            for i in range(n)
        ]

    # -- GUI -----------------------------------------------------------------------------------
    def _build_gui(self) -> None:
        gui = self.server.gui
        self._status_md = gui.add_markdown("starting ...")
        self._notice_md = gui.add_markdown("", visible=False)
        self._error_md = gui.add_markdown("", visible=False)
        self._dismiss = gui.add_button("Dismiss errors", visible=False, color="red")

        @self._dismiss.on_click
        def _(_event):
            self.errors.clear()
            self._show_errors()

        tabs = gui.add_tab_group()
        with tabs.add_tab("Live"):
            self._build_live_gui(gui)
        with tabs.add_tab("Playback"):
            self._build_playback_gui(gui)
        # dock the controls on the right so the 3D canvas shrinks to the space between the two
        # panels and the hoppers are centred in what is visible (a floating panel covers them)
        try:
            gui.main_panel.dock_right()
        except Exception:  # placement is cosmetic
            pass
        add_panel = getattr(gui, "add_panel", None)
        if add_panel is not None:  # a separate, movable window keeps the plots visible beside the controls
            panel = add_panel()
            self._plots_container = panel.add_tab("Plots")
            try:
                panel.dock_left()
                panel.set_width(380)
            except Exception:  # placement is cosmetic
                pass
        else:  # pragma: no cover - older viser
            self._plots_container = tabs.add_tab("Plots")
        with self._plots_container:
            self._cycle_md = gui.add_markdown("")
        self._show_notices()

    def _show_notices(self) -> None:
        if self.notices:
            self._notice_md.content = "**Lineup**: " + "; ".join(self.notices)
        self._notice_md.visible = bool(self.notices)

    def _build_live_gui(self, gui) -> None:
        cfg = self.config
        with gui.add_folder("Simulation"):
            self._pause_btn = gui.add_button("Resume" if self.paused else "Pause")
            self._step_btn = gui.add_button("Step", hint="advance 10 ms (while paused)")
            self._reset_btn = gui.add_button("Reset", hint="restart all hoppers; applies randomisation and spring")
            self._speed = gui.add_slider("Speed", min=0.1, max=4.0, step=0.1, initial_value=min(max(cfg.speed, 0.1), 4.0),
                                         hint="simulated time per wall-clock time")
        self._pause_btn.on_click(self._guard(lambda e: self.pause(not self.paused)))
        self._step_btn.on_click(self._guard(lambda e: self.step(1)))
        self._reset_btn.on_click(self._guard(lambda e: self.reset()))
        self._speed.on_update(self._guard(lambda e: self.set_speed(self._speed.value),
                                          revert=lambda: setattr(self._speed, "value", self.speed)))

        with gui.add_folder("Target"):
            tx, ty, tz = self.settings.target
            self._apex = gui.add_number("Apex height [m]", initial_value=float(tz), min=0.35, max=2.9, step=0.05,
                                        hint="commanded apex z* (effective at once)")
            self._xy = gui.add_vector2("Target x y [m]", initial_value=(float(tx), float(ty)), step=0.05,
                                       hint="commanded landing point in each hopper's lane")
        self._apex.on_update(self._guard(lambda e: self.set_target(z=self._apex.value),
                                         revert=lambda: setattr(self._apex, "value", self.settings.target[2])))
        self._xy.on_update(self._guard(lambda e: self.set_target(x=self._xy.value[0], y=self._xy.value[1]),
                                       revert=lambda: setattr(self._xy, "value", tuple(self.settings.target[:2]))))

        with gui.add_folder("Hoppers"):
            gui.add_markdown("One `--controller` spec per hopper: `ppo:FILE.pt`, `onnx:FILE.onnx`, `pid`, "
                             "`pid:GAINS.json`, `scripted:APEX`, `constant:U`, `zero`, `off`. Apply restarts all.")
            self._spec_inputs = []
            for i, h in enumerate(self.hoppers):
                color = _hex(PALETTE[i % len(PALETTE)])
                preset = gui.add_dropdown(f"Preset {i + 1}", options=self.presets,
                                          initial_value=h.spec if h.spec in self.presets else self.presets[0])
                text = gui.add_text(f"Hopper {i + 1}", initial_value=h.spec, hint=f"lane colour {color}")
                apply = gui.add_button(f"Apply {i + 1}")
                self._spec_inputs.append(text)

                def on_preset(event, text=text, preset=preset):
                    text.value = preset.value

                def on_apply(event, i=i, text=text):
                    self._status_md.content = f"building `{text.value}` ..."
                    self.set_controller(i, text.value)

                preset.on_update(self._guard(on_preset))
                apply.on_click(self._guard(on_apply, revert=lambda i=i, text=text: setattr(
                    text, "value", self.hoppers[i].spec)))

        with gui.add_folder("Randomisation (on reset)"):
            h = randomisation_hints(actuation_distribution(self.settings, self.asset))
            self._rand_delay = gui.add_checkbox("Random delay", self.settings.randomize_delay, hint=h["delay"])
            self._rand_tau = gui.add_checkbox("Random tau_m", self.settings.randomize_tau, hint=h["tau"])
            self._rand_eff = gui.add_checkbox("Random effectiveness", self.settings.randomize_effectiveness,
                                              hint=h["effectiveness"])
            self._seed = gui.add_number("Seed", initial_value=int(self.settings.seed), step=1)
        self._rand_delay.on_update(self._guard(lambda e: self.set_randomisation(delay=self._rand_delay.value)))
        self._rand_tau.on_update(self._guard(lambda e: self.set_randomisation(tau=self._rand_tau.value)))
        self._rand_eff.on_update(self._guard(lambda e: self.set_randomisation(effectiveness=self._rand_eff.value)))
        self._seed.on_update(self._guard(lambda e: self.set_randomisation(seed=self._seed.value),
                                         revert=lambda: setattr(self._seed, "value", self.settings.seed)))

        with gui.add_folder("Spring (on reset)"):
            a = self.asset
            self._ks = gui.add_number("k_s [N/m]", initial_value=float(a.spring_stiffness), min=1.0, max=1e5, step=1.0)
            self._kd = gui.add_number("d_s [N s/m]", initial_value=float(a.spring_damping), min=0.0, max=1e3, step=0.1)
            self._spring_default = gui.add_button("Asset spring values")
        self._ks.on_update(self._guard(lambda e: self.set_spring(stiffness=self._ks.value),
                                       revert=lambda: setattr(self._ks, "value", self._spring_value("ke"))))
        self._kd.on_update(self._guard(lambda e: self.set_spring(damping=self._kd.value),
                                       revert=lambda: setattr(self._kd, "value", self._spring_value("kd"))))

        def asset_spring(_event):
            with self.lock:
                self.settings.spring_stiffness = None
                self.settings.spring_damping = None
            self._ks.value = float(self.asset.spring_stiffness)
            self._kd.value = float(self.asset.spring_damping)
        self._spring_default.on_click(self._guard(asset_spring))

    def _spring_value(self, which: str) -> float:
        s, a = self.settings, self.asset
        if which == "ke":
            return float(a.spring_stiffness if s.spring_stiffness is None else s.spring_stiffness)
        return float(a.spring_damping if s.spring_damping is None else s.spring_damping)

    def _build_playback_gui(self, gui) -> None:
        gui.add_markdown("Load a trajectory `.npz` (the format of `warphop.trajectory`), e.g. from `warphop simulate --out`.")
        self._pb_path = gui.add_text("Trajectory file", initial_value=self.config.trajectory or "")
        self._pb_load = gui.add_button("Load")
        self._pb_info = gui.add_markdown("no file loaded")
        self._pb_slider = gui.add_slider("Time [s]", min=0.0, max=1.0, step=0.01, initial_value=0.0, disabled=True)
        self._pb_play = gui.add_checkbox("Play", False, disabled=True)
        self._pb_speed_slider = gui.add_slider("Playback speed", min=0.1, max=4.0, step=0.1, initial_value=1.0)
        self._pb_back = gui.add_button("Back to live", disabled=True)
        self._pb_load.on_click(self._guard(lambda e: self.load_trajectory(self._pb_path.value)))
        self._pb_slider.on_update(self._guard(lambda e: self.seek(self._pb_slider.value)))

        def play(_e):
            with self.lock:
                self._pb_playing = bool(self._pb_play.value)
        self._pb_play.on_update(self._guard(play))

        def pb_speed(_e):
            with self.lock:
                self._pb_speed = _finite(self._pb_speed_slider.value)
        self._pb_speed_slider.on_update(self._guard(pb_speed))
        self._pb_back.on_click(self._guard(lambda e: self.leave_playback()))

    def _sync_pause_button(self) -> None:
        if hasattr(self, "_pause_btn"):
            self._pause_btn.label = "Resume" if self.paused else "Pause"

    # -- plots ---------------------------------------------------------------------------------
    _PLOTS = (("z", "height z [m]"), ("power", "plant power [W]"), ("fz_mg", "F_z / (m g)"),
              ("qs", "spring compression q_s [m]"))

    def _rebuild_plots(self, labels: list[str]) -> None:
        import viser.uplot as up

        for h in self._plots.values():
            h.remove()
        self._plots = {}
        x = np.zeros(2)
        with self._plots_container:
            for key, title in self._PLOTS:
                series = [up.Series(label="t [s]")] + [
                    up.Series(label=lab[:24], stroke=_hex(PALETTE[i % len(PALETTE)]), width=1.5)
                    for i, lab in enumerate(labels)]
                self._plots[key] = self.server.gui.add_uplot(
                    data=(x,) + tuple(np.zeros(2) for _ in labels), series=tuple(series), title=title,
                    scales={"x": up.Scale(time=False, auto=True), "y": up.Scale(auto=True)},
                    legend=up.Legend(show=True), aspect=2.0)
        self._plots_dirty = False

    def _update_plots_live(self) -> None:
        sigs = [h.signals() for h in self.hoppers]
        n = max(len(s) for s in sigs)
        if n < 2:
            return
        t = next(s for s in sigs if len(s) == n)[:, 0]
        cols = {"z": 1, "power": 2, "fz_mg": 3, "qs": 4}
        for key, handle in self._plots.items():
            ys = []
            for s in sigs:
                if len(s) == n:
                    ys.append(s[:, cols[key]])
                elif len(s):  # a stopped hopper's window lags: put it on the common time axis
                    ys.append(np.interp(t, s[:, 0], s[:, cols[key]]))
                else:
                    ys.append(np.zeros(n))
            handle.data = (t,) + tuple(ys)
        rows = ["| hopper | P cycle [W] | P avg 3 [W] | F_z/mg avg | period [s] | apex [m] |",
                "| --- | ---: | ---: | ---: | ---: | ---: |"]
        for i, h in enumerate(self.hoppers):
            c = h.cycles.summary()
            f = lambda v, d=2: "–" if not np.isfinite(v) else f"{v:.{d}f}"  # noqa: E731
            mark = "" if h.fell_at is None else f" (fell {h.fell_at:.1f} s)"
            rows.append(f"| {i + 1} {h.name[:18]}{mark} | {f(c['power_last'])} | {f(c['power_mean'])} | "
                        f"{f(c['fz_mg_mean'])} | {f(c['period'])} | {f(c['apex_last'])} |")
        self._cycle_md.content = ("**Cycle averages** (between successive lowest points, paper §III-B)\n\n"
                                  + "\n".join(rows))

    def _update_plots_playback(self, k: int) -> None:
        pb = self.playback
        s = pb.signals(k, self.config.window_s)
        if len(s["t"]) < 2:
            return
        for key, handle in self._plots.items():
            handle.data = (s["t"],) + tuple(s[key][:, i] for i in range(pb.num_envs))
        self._cycle_md.content = (f"**Playback** t = {pb.t[k]:.2f} s" +
                                  ("" if pb.has_power else " (file has no power_plant)"))

    # -- the simulation thread -----------------------------------------------------------------
    def _loop(self) -> None:
        last = time.perf_counter()
        next_render = next_plot = next_status = 0.0
        sim_acc, wall_acc = 0.0, 0.0
        last_plot_key = None
        while not self._stop.is_set():
            tick = time.perf_counter()
            wall = min(tick - last, 0.25)  # a stall (debugger, laptop sleep) is not time owed
            last = tick
            try:
                with self.lock:
                    self._apply_requests()
                    frames = 0
                    if self.mode == "live":
                        if not self.paused:
                            self._debt += wall * self.speed
                        cap = self.config.max_frames_per_tick
                        stepped = min(self._step_requests, cap)  # Step requests beyond the cap wait
                        self._step_requests -= stepped
                        frames = int(self._debt / 0.01 + 1e-9)
                        self._debt -= frames * 0.01
                        if frames + stepped > cap:  # behind the clock: drop the debt, do not spiral
                            frames, self._debt = cap - stepped, 0.0
                        frames += stepped
                        for _ in range(frames):
                            for h in self.hoppers:
                                h.advance_frame()
                        for h in self.hoppers:
                            if h.error and h.error not in self.errors:
                                self._error(h.error)
                        snaps = [h.snapshot() for h in self.hoppers]
                        for h, sn, nodes in zip(self.hoppers, snaps, self.live_nodes):
                            sn["key"] = (self.reset_count, h.step_count, tuple(sn["target"]))
                            nodes.set_label(self._hopper_label(h))
                        plot_key = (self.mode, self.reset_count, tuple(h.step_count for h in self.hoppers))
                    else:
                        if self._pb_playing:
                            self._pb_time += wall * self._pb_speed
                            if self._pb_time > self.playback.t[-1]:
                                self._pb_time = float(self.playback.t[0])  # loop
                        k = self.playback.index_at(self._pb_time)
                        snaps = self.playback.frame(k)
                        for sn in snaps:
                            sn["key"] = (id(self.playback), k)
                        plot_key = (self.mode, id(self.playback), k)
                    sim_acc += frames * 0.01
                    wall_acc += wall
                    now = time.perf_counter()
                    if now >= next_render:
                        next_render = now + 1.0 / self.config.render_hz
                        self._render(snaps)
                    if now >= next_plot and (plot_key != last_plot_key or self._plots_dirty):
                        next_plot = now + 1.0 / self.config.plot_hz
                        last_plot_key = plot_key
                        if self._plots_dirty:
                            labels = ([h.name for h in self.hoppers] if self.mode == "live"
                                      else [self.playback.label(i) for i in range(self.playback.num_envs)])
                            self._rebuild_plots(labels)
                        if self.mode == "live":
                            self._update_plots_live()
                        else:
                            self._update_plots_playback(k)
                            if self._pb_playing:
                                self._pb_slider.value = float(self.playback.t[k])
                    if now >= next_status:
                        next_status = now + 0.25
                        if wall_acc > 0.5:
                            self.achieved_speed = sim_acc / wall_acc
                            sim_acc = wall_acc = 0.0
                        self._update_status()
            except Exception as exc:  # the thread must outlive any one bad frame
                log.exception("viewer tick failed")
                self._error(f"simulation thread: {type(exc).__name__}: {exc}")
                time.sleep(0.2)
            spent = time.perf_counter() - tick
            self._stop.wait(max(0.0, 1.0 / 60.0 - spent))

    def _apply_requests(self) -> None:
        if self._lanes_dirty:
            self._lanes_dirty = False
            for nodes, h in zip(self.live_nodes, self.hoppers):
                nodes.set_label(h.name)
            self._show_notices()
            self._plots_dirty = True
        if self._pending_playback is not None:
            pb, self._pending_playback = self._pending_playback, None
            self.playback = pb
            self.mode = "playback"
            self._make_playback_nodes(pb)
            for nodes in self.live_nodes:
                nodes.set_visible(False)
            self._pb_time, self._pb_playing = float(pb.t[0]), False
            self._pb_play.value = False
            self._pb_slider.min = float(pb.t[0])
            self._pb_slider.max = float(max(pb.t[-1], pb.t[0] + pb.dt))
            self._pb_slider.step = float(pb.dt)
            self._pb_slider.value = float(pb.t[0])
            for w in (self._pb_slider, self._pb_play, self._pb_back):
                w.disabled = False
            self._pb_info.content = pb.describe()
            self._plots_dirty = True
        if self._leave_playback:
            self._leave_playback = False
            if self.mode == "playback":
                self.mode = "live"
                for nodes in self.playback_nodes:
                    nodes.remove()
                self.playback_nodes = []
                for nodes in self.live_nodes:
                    nodes.set_visible(True)
                for w in (self._pb_slider, self._pb_play, self._pb_back):
                    w.disabled = True
                self._pb_playing = False
                self._plots_dirty = True

    def _render(self, snaps: list[dict]) -> None:
        nodes = self.live_nodes if self.mode == "live" else self.playback_nodes
        with self.server.atomic():
            for n, s in zip(nodes, snaps):
                n.update(s)

    @staticmethod
    def _hopper_label(h: LiveHopper) -> str:
        if h.error:
            return f"{h.name} (stopped: error)"
        return h.name if h.fell_at is None else f"{h.name} (fell at {h.fell_at:.1f} s)"

    def _update_status(self) -> None:
        if self.mode == "live":
            t = self.hoppers[0].time if self.hoppers else 0.0
            state = "paused" if self.paused else f"running x{self.speed:.1f} (achieved x{self.achieved_speed:.2f})"
            r = self.hoppers[0].randomisation if self.hoppers else None
            rs = (f"d = {r.motor_delay}, tau_m = {r.motor_tau:.3f} s, eta_F = {r.eff_force:.3f}" if r else "")
            s = self.settings
            ks = self._spring_value("ke")
            kd = self._spring_value("kd")
            self._status_md.content = (
                f"**Live** t = {t:.2f} s, {state}  \n"
                f"target ({s.target[0]:.2f}, {s.target[1]:.2f}, {s.target[2]:.2f}) m; {rs}; "
                f"next reset k_s = {ks:g} N/m, d_s = {kd:g} N s/m")
        else:
            pb = self.playback
            self._status_md.content = (f"**Playback** t = {self._pb_time:.2f} / {pb.t[-1]:.2f} s, "
                                       f"{'playing' if self._pb_playing else 'stopped'}")
