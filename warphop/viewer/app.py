"""The interactive viewer: a viser server, its GUI and scene, and the simulation thread.

:class:`Viewer` composes the pieces: the controller lineup (:mod:`warphop.viewer.lineup`), the 3D
scene (:mod:`warphop.viewer.scene`), the GUI panels (:mod:`warphop.viewer.panels`) and the live
hoppers (:mod:`warphop.viewer.live`) or a file in playback (:mod:`warphop.viewer.playback`); it owns
all state and the simulation thread.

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
import logging
import os
import threading
import time

import numpy as np

from warphop.asset import load_asset
from warphop.viewer.config import ViewerConfig
from warphop.viewer.geometry import load_visuals
from warphop.viewer.lineup import controller_presets, default_lineup
from warphop.viewer.live import LiveHopper, RunSettings, draw_randomisation
from warphop.viewer.panels import LivePanel, MessagesPanel, PlaybackPanel, PlotsPanel, finite
from warphop.viewer.playback import Playback
from warphop.viewer.scene import HopperNodes, build_stage, make_lane_nodes

__all__ = ["ViewerConfig", "Viewer", "default_lineup", "controller_presets"]

log = logging.getLogger("warphop.viewer")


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
        self.live_nodes: list[HopperNodes] = []
        self.playback_nodes: list[HopperNodes] = []
        self.messages: MessagesPanel | None = None
        self.live_panel: LivePanel | None = None
        self.playback_panel: PlaybackPanel | None = None
        self.plots: PlotsPanel | None = None
        self._build_scene()
        self._build_gui()
        with self.lock:
            self._reset_locked()
        if cfg.trajectory:
            try:
                self.load_trajectory(cfg.trajectory)
            except Exception as exc:
                self.report_error(str(exc))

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
        s = finite(speed)
        if not 0.01 <= s <= 20.0:
            raise ValueError(f"speed {s} outside [0.01, 20]")
        with self.lock:
            self.speed = s

    def set_target(self, x: float | None = None, y: float | None = None, z: float | None = None) -> None:
        """Command a new (x*, y*, apex z*) [m] to every live hopper, effective at once."""
        with self.lock:
            tx, ty, tz = self.settings.target
            tx = tx if x is None else finite(x)
            ty = ty if y is None else finite(y)
            tz = tz if z is None else finite(z)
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

    def set_randomisation(
        self, delay: bool | None = None, tau: bool | None = None, effectiveness: bool | None = None, seed: int | None = None
    ) -> None:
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
                v = finite(seed)
                if v != int(v):
                    raise ValueError(f"seed must be an integer, got {seed}")
                s.seed = int(v)

    def set_spring(self, stiffness: float | None = None, damping: float | None = None) -> None:
        """Spring k_s [N/m] and d_s [N s/m] overrides (None: keep); they take effect on the next reset."""
        ks = None if stiffness is None else finite(stiffness)
        kd = None if damping is None else finite(damping)
        if ks is not None and not 0.0 < ks <= 1e5:
            raise ValueError(f"spring stiffness {ks} N/m must lie in (0, 1e5]")
        if kd is not None and not 0.0 <= kd <= 1e3:
            raise ValueError(f"spring damping {kd} N s/m must lie in [0, 1e3]")
        with self.lock:
            if ks is not None:
                self.settings.spring_stiffness = ks
            if kd is not None:
                self.settings.spring_damping = kd

    def use_asset_spring(self) -> None:
        """Drop the spring overrides: the next reset applies the asset's k_s and d_s."""
        with self.lock:
            self.settings.spring_stiffness = None
            self.settings.spring_damping = None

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
            self._pb_time = finite(t)

    def play(self, playing: bool = True) -> None:
        """Play (or stop) the file in playback."""
        with self.lock:
            self._pb_playing = bool(playing)

    def set_playback_speed(self, speed: float) -> None:
        """Ratio of played to wall-clock time in playback."""
        s = finite(speed)
        with self.lock:
            self._pb_speed = s

    def next_spring(self) -> tuple[float, float]:
        """The spring (k_s [N/m], d_s [N s/m]) the next reset applies: the overrides, else the asset's."""
        s, a = self.settings, self.asset
        return (
            float(a.spring_stiffness if s.spring_stiffness is None else s.spring_stiffness),
            float(a.spring_damping if s.spring_damping is None else s.spring_damping),
        )

    def state_summary(self) -> dict:
        """A consistent snapshot of what the simulation is doing (tests and status line)."""
        with self.lock:
            return {
                "mode": self.mode,
                "paused": self.paused,
                "speed": self.speed,
                "reset_count": self.reset_count,
                "target": tuple(self.settings.target),
                "settings": dataclasses.asdict(self.settings),
                "hoppers": [
                    {
                        "spec": h.spec,
                        "name": h.name,
                        "time": h.time,
                        "error": h.error,
                        "target": tuple(float(x) for x in h.target),
                        "controller_target": None
                        if h.controller.target is None
                        else tuple(float(x) for x in np.asarray(h.controller.target).reshape(-1, 3)[0]),
                        "leg_ke": float(h.sim.model.leg_ke.numpy()[0]),
                        "leg_kd": float(h.sim.model.leg_kd.numpy()[0]),
                        "motor_delay": int(h.sim.actuation.motor_delay.numpy()[0]),
                        "motor_tau": float(h.sim.actuation.motor_tau.numpy()[0]),
                    }
                    for h in self.hoppers
                ],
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

    def report_error(self, message: str) -> None:
        """Show ``message`` in the GUI's error box (and log it); the GUI callbacks report here."""
        log.warning("%s", message)
        self.errors.append(message)
        self._show_errors()

    def _show_errors(self) -> None:
        if self.messages is not None:
            self.messages.show_errors(self.errors)

    def dismiss_errors(self) -> None:
        self.errors.clear()
        self._show_errors()

    # -- scene ---------------------------------------------------------------------------------
    def _build_scene(self) -> None:
        build_stage(self.server, self.visuals, len(self.hoppers), self.config.lane_spacing, self.config.shadows)
        self._make_live_nodes()

    def _make_live_nodes(self) -> None:
        for nodes in self.live_nodes:
            nodes.remove()
        self.live_nodes = make_lane_nodes(
            self.server.scene, "/live/h", self.visuals, [h.name for h in self.hoppers], self.config.lane_spacing
        )

    def _make_playback_nodes(self, pb: Playback) -> None:
        for nodes in self.playback_nodes:
            nodes.remove()
        self.playback_nodes = make_lane_nodes(
            self.server.scene, "/playback/e", self.visuals, [pb.label(i) for i in range(pb.num_envs)], self.config.lane_spacing
        )

    # -- GUI -----------------------------------------------------------------------------------
    def _build_gui(self) -> None:
        gui = self.server.gui
        self.messages = MessagesPanel(gui, on_dismiss=self.dismiss_errors)
        tabs = gui.add_tab_group()
        with tabs.add_tab("Live"):
            self.live_panel = LivePanel(self, gui, self.messages)
        with tabs.add_tab("Playback"):
            self.playback_panel = PlaybackPanel(self, gui, self.config.trajectory)
        # dock the controls on the right so the 3D canvas shrinks to the space between the two
        # panels and the hoppers are centred in what is visible (a floating panel covers them)
        try:
            gui.main_panel.dock_right()
        except Exception:  # placement is cosmetic
            pass
        add_panel = getattr(gui, "add_panel", None)
        if add_panel is not None:  # a separate, movable window keeps the plots visible beside the controls
            panel = add_panel()
            plots_container = panel.add_tab("Plots")
            try:
                panel.dock_left()
                panel.set_width(380)
            except Exception:  # placement is cosmetic
                pass
        else:  # pragma: no cover - older viser
            plots_container = tabs.add_tab("Plots")
        self.plots = PlotsPanel(gui, plots_container)
        self.messages.show_notices(self.notices)

    def _sync_pause_button(self) -> None:
        if self.live_panel is not None:
            self.live_panel.sync_pause(self.paused)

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
                                self.report_error(h.error)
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
                            labels = (
                                [h.name for h in self.hoppers]
                                if self.mode == "live"
                                else [self.playback.label(i) for i in range(self.playback.num_envs)]
                            )
                            self.plots.rebuild(labels)
                            self._plots_dirty = False
                        if self.mode == "live":
                            self.plots.update_live(self.hoppers)
                        else:
                            self.plots.update_playback(self.playback, k, self.config.window_s)
                            if self._pb_playing:
                                self.playback_panel.show_time(self.playback.t[k])
                    if now >= next_status:
                        next_status = now + 0.25
                        if wall_acc > 0.5:
                            self.achieved_speed = sim_acc / wall_acc
                            sim_acc = wall_acc = 0.0
                        self._update_status()
            except Exception as exc:  # the thread must outlive any one bad frame
                log.exception("viewer tick failed")
                self.report_error(f"simulation thread: {type(exc).__name__}: {exc}")
                time.sleep(0.2)
            spent = time.perf_counter() - tick
            self._stop.wait(max(0.0, 1.0 / 60.0 - spent))

    def _apply_requests(self) -> None:
        if self._lanes_dirty:
            self._lanes_dirty = False
            for nodes, h in zip(self.live_nodes, self.hoppers):
                nodes.set_label(h.name)
            self.messages.show_notices(self.notices)
            self._plots_dirty = True
        if self._pending_playback is not None:
            pb, self._pending_playback = self._pending_playback, None
            self.playback = pb
            self.mode = "playback"
            self._make_playback_nodes(pb)
            for nodes in self.live_nodes:
                nodes.set_visible(False)
            self._pb_time, self._pb_playing = float(pb.t[0]), False
            self.playback_panel.opened(pb)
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
                self.playback_panel.closed()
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
            rs = f"d = {r.motor_delay}, tau_m = {r.motor_tau:.3f} s, eta_F = {r.eff_force:.3f}" if r else ""
            s = self.settings
            ks, kd = self.next_spring()
            self.messages.show_status(
                f"**Live** t = {t:.2f} s, {state}  \n"
                f"target ({s.target[0]:.2f}, {s.target[1]:.2f}, {s.target[2]:.2f}) m; {rs}; "
                f"next reset k_s = {ks:g} N/m, d_s = {kd:g} N s/m"
            )
        else:
            pb = self.playback
            self.messages.show_status(
                f"**Playback** t = {self._pb_time:.2f} / {pb.t[-1]:.2f} s, " f"{'playing' if self._pb_playing else 'stopped'}"
            )
