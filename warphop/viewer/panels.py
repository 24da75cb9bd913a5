"""The viewer's GUI panels: messages (status, lineup notices, errors), the live controls, playback
and the plots with the cycle table.

Each panel builds its widgets on viser's GUI API (``server.gui``) and wires them to the public,
thread-safe methods of :class:`warphop.viewer.app.Viewer`; callbacks run in viser's thread pool
and go through :func:`guard`, so bad input becomes a message in the error box, never an exception
in the server. The panels hold no simulation state: :class:`~warphop.viewer.app.Viewer` owns it,
and its simulation thread calls the panels' update methods.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Callable

import numpy as np

from warphop.viewer.live import actuation_distribution, randomisation_hints
from warphop.viewer.scene import hex_color, lane_color

if TYPE_CHECKING:  # the app imports this module; the type alone is needed here
    from warphop.viewer.app import Viewer
    from warphop.viewer.live import LiveHopper
    from warphop.viewer.playback import Playback

__all__ = ["finite", "guard", "MessagesPanel", "LivePanel", "PlaybackPanel", "PlotsPanel", "PLOTS"]


def finite(x) -> float:
    """``float(x)``, raising ValueError for anything that is not a finite number."""
    v = float(x)
    if not math.isfinite(v):
        raise ValueError(f"{x!r} is not a finite number")
    return v


def guard(report: Callable[[str], None], fn, revert=None):
    """Wrap a GUI callback: exceptions go to ``report`` (the error box) and ``revert()`` restores
    the widget."""

    def cb(event):
        if getattr(event, "client", None) is None:
            # an assignment from the server (e.g. a revert) re-enters here; it is not user input
            return
        try:
            fn(event)
        except Exception as exc:  # bad input must never take the server down
            report(str(exc) or type(exc).__name__)
            if revert is not None:
                try:
                    revert()
                except Exception:  # pragma: no cover - reverting is best effort
                    pass

    return cb


class MessagesPanel:
    """The top of the controls: the status line, the lineup notices and the error box with its
    **Dismiss errors** button (``on_dismiss`` runs on a click)."""

    def __init__(self, gui, on_dismiss: Callable[[], None]):
        self.status = gui.add_markdown("starting ...")
        self._notice = gui.add_markdown("", visible=False)
        self._error = gui.add_markdown("", visible=False)
        self._dismiss = gui.add_button("Dismiss errors", visible=False, color="red")

        @self._dismiss.on_click
        def _(_event):
            on_dismiss()

    def show_status(self, text: str) -> None:
        self.status.content = text

    def show_notices(self, notices: list[str]) -> None:
        if notices:
            self._notice.content = "**Lineup**: " + "; ".join(notices)
        self._notice.visible = bool(notices)

    def show_errors(self, errors) -> None:
        """The latest error messages (newest last); none hides the box."""
        if errors:
            self._error.content = "**Error**\n\n" + "\n\n".join(f"- {e}" for e in errors)
        self._error.visible = bool(errors)
        self._dismiss.visible = bool(errors)


class LivePanel:
    """The **Live** tab: simulation (pause, step, reset, speed), target, one controller spec per
    hopper, domain randomisation and the spring (both applied on the next reset)."""

    def __init__(self, viewer: "Viewer", gui, messages: MessagesPanel):
        v = viewer
        g = lambda fn, revert=None: guard(v.report_error, fn, revert)  # noqa: E731
        with gui.add_folder("Simulation"):
            self._pause_btn = gui.add_button("Resume" if v.paused else "Pause")
            step_btn = gui.add_button("Step", hint="advance 10 ms (while paused)")
            reset_btn = gui.add_button("Reset", hint="restart all hoppers; applies randomisation and spring")
            speed = gui.add_slider(
                "Speed",
                min=0.1,
                max=4.0,
                step=0.1,
                initial_value=min(max(v.config.speed, 0.1), 4.0),
                hint="simulated time per wall-clock time",
            )
        self._pause_btn.on_click(g(lambda e: v.pause(not v.paused)))
        step_btn.on_click(g(lambda e: v.step(1)))
        reset_btn.on_click(g(lambda e: v.reset()))
        speed.on_update(g(lambda e: v.set_speed(speed.value), revert=lambda: setattr(speed, "value", v.speed)))

        with gui.add_folder("Target"):
            tx, ty, tz = v.settings.target
            apex = gui.add_number(
                "Apex height [m]",
                initial_value=float(tz),
                min=0.35,
                max=2.9,
                step=0.05,
                hint="commanded apex z* (effective at once)",
            )
            xy = gui.add_vector2(
                "Target x y [m]",
                initial_value=(float(tx), float(ty)),
                step=0.05,
                hint="commanded landing point in each hopper's lane",
            )
        apex.on_update(g(lambda e: v.set_target(z=apex.value), revert=lambda: setattr(apex, "value", v.settings.target[2])))
        xy.on_update(
            g(
                lambda e: v.set_target(x=xy.value[0], y=xy.value[1]),
                revert=lambda: setattr(xy, "value", tuple(v.settings.target[:2])),
            )
        )

        with gui.add_folder("Hoppers"):
            gui.add_markdown(
                "One `--controller` spec per hopper: `ppo:FILE.pt`, `onnx:FILE.onnx`, `pid`, "
                "`pid:GAINS.json`, `scripted:APEX`, `constant:U`, `zero`, `off`. Apply restarts all."
            )
            self.spec_inputs = []
            for i, h in enumerate(v.hoppers):
                color = hex_color(lane_color(i))
                preset = gui.add_dropdown(
                    f"Preset {i + 1}", options=v.presets, initial_value=h.spec if h.spec in v.presets else v.presets[0]
                )
                text = gui.add_text(f"Hopper {i + 1}", initial_value=h.spec, hint=f"lane colour {color}")
                apply = gui.add_button(f"Apply {i + 1}")
                self.spec_inputs.append(text)

                def on_preset(event, text=text, preset=preset):
                    text.value = preset.value

                def on_apply(event, i=i, text=text):
                    messages.show_status(f"building `{text.value}` ...")
                    v.set_controller(i, text.value)

                preset.on_update(g(on_preset))
                apply.on_click(g(on_apply, revert=lambda i=i, text=text: setattr(text, "value", v.hoppers[i].spec)))

        with gui.add_folder("Randomisation (on reset)"):
            s = v.settings
            h = randomisation_hints(actuation_distribution(s, v.asset))
            rand_delay = gui.add_checkbox("Random delay", s.randomize_delay, hint=h["delay"])
            rand_tau = gui.add_checkbox("Random tau_m", s.randomize_tau, hint=h["tau"])
            rand_eff = gui.add_checkbox("Random effectiveness", s.randomize_effectiveness, hint=h["effectiveness"])
            seed = gui.add_number("Seed", initial_value=int(s.seed), step=1)
        rand_delay.on_update(g(lambda e: v.set_randomisation(delay=rand_delay.value)))
        rand_tau.on_update(g(lambda e: v.set_randomisation(tau=rand_tau.value)))
        rand_eff.on_update(g(lambda e: v.set_randomisation(effectiveness=rand_eff.value)))
        seed.on_update(g(lambda e: v.set_randomisation(seed=seed.value), revert=lambda: setattr(seed, "value", v.settings.seed)))

        with gui.add_folder("Spring (on reset)"):
            a = v.asset
            ks = gui.add_number("k_s [N/m]", initial_value=float(a.spring_stiffness), min=1.0, max=1e5, step=1.0)
            kd = gui.add_number("d_s [N s/m]", initial_value=float(a.spring_damping), min=0.0, max=1e3, step=0.1)
            spring_default = gui.add_button("Asset spring values")
        ks.on_update(g(lambda e: v.set_spring(stiffness=ks.value), revert=lambda: setattr(ks, "value", v.next_spring()[0])))
        kd.on_update(g(lambda e: v.set_spring(damping=kd.value), revert=lambda: setattr(kd, "value", v.next_spring()[1])))

        def asset_spring(_event):
            v.use_asset_spring()
            ks.value = float(v.asset.spring_stiffness)
            kd.value = float(v.asset.spring_damping)

        spring_default.on_click(g(asset_spring))

    def sync_pause(self, paused: bool) -> None:
        """The pause button's label for the current state."""
        self._pause_btn.label = "Resume" if paused else "Pause"


class PlaybackPanel:
    """The **Playback** tab: load a trajectory file, a time slider, play and playback speed, and
    the way back to the live simulation."""

    def __init__(self, viewer: "Viewer", gui, initial_path: str | None = None):
        v = viewer
        g = lambda fn: guard(v.report_error, fn)  # noqa: E731
        gui.add_markdown("Load a trajectory `.npz` (the format of `warphop.trajectory`), e.g. from `warphop simulate --out`.")
        path = gui.add_text("Trajectory file", initial_value=initial_path or "")
        load = gui.add_button("Load")
        self._info = gui.add_markdown("no file loaded")
        self._slider = gui.add_slider("Time [s]", min=0.0, max=1.0, step=0.01, initial_value=0.0, disabled=True)
        self._play = gui.add_checkbox("Play", False, disabled=True)
        speed = gui.add_slider("Playback speed", min=0.1, max=4.0, step=0.1, initial_value=1.0)
        self._back = gui.add_button("Back to live", disabled=True)
        load.on_click(g(lambda e: v.load_trajectory(path.value)))
        self._slider.on_update(g(lambda e: v.seek(self._slider.value)))
        self._play.on_update(g(lambda e: v.play(bool(self._play.value))))
        speed.on_update(g(lambda e: v.set_playback_speed(speed.value)))
        self._back.on_click(g(lambda e: v.leave_playback()))

    def opened(self, pb: "Playback") -> None:
        """A file is in playback: the slider spans its time axis [s], stopped at its start."""
        self._play.value = False
        self._slider.min = float(pb.t[0])
        self._slider.max = float(max(pb.t[-1], pb.t[0] + pb.dt))
        self._slider.step = float(pb.dt)
        self._slider.value = float(pb.t[0])
        for w in (self._slider, self._play, self._back):
            w.disabled = False
        self._info.content = pb.describe()

    def closed(self) -> None:
        """Back to live: the playback controls are disabled."""
        for w in (self._slider, self._play, self._back):
            w.disabled = True

    def show_time(self, t: float) -> None:
        """Move the slider to the played time ``t`` [s]."""
        self._slider.value = float(t)


PLOTS = (("z", "height z [m]"), ("power", "plant power [W]"), ("fz_mg", "F_z / (m g)"), ("qs", "spring compression q_s [m]"))
"""The rolling plots, (signal key, title); the keys index ``LiveHopper.signals`` columns 1-4 and
``Playback.signals``."""


class PlotsPanel:
    """The **Plots** window: one rolling plot per :data:`PLOTS` entry, one line per hopper in its
    lane colour, and the cycle-average table (live) or the played time (playback)."""

    def __init__(self, gui, container):
        self._gui = gui
        self._container = container
        self._plots: dict[str, object] = {}
        with container:
            self._cycle_md = gui.add_markdown("")

    def rebuild(self, labels: list[str]) -> None:
        """New plots for these lines (the hoppers' or the file's environments' labels)."""
        import viser.uplot as up

        for h in self._plots.values():
            h.remove()
        self._plots = {}
        x = np.zeros(2)
        with self._container:
            for key, title in PLOTS:
                series = [up.Series(label="t [s]")] + [
                    up.Series(label=lab[:24], stroke=hex_color(lane_color(i)), width=1.5) for i, lab in enumerate(labels)
                ]
                self._plots[key] = self._gui.add_uplot(
                    data=(x,) + tuple(np.zeros(2) for _ in labels),
                    series=tuple(series),
                    title=title,
                    scales={"x": up.Scale(time=False, auto=True), "y": up.Scale(auto=True)},
                    legend=up.Legend(show=True),
                    aspect=2.0,
                )

    def update_live(self, hoppers: list["LiveHopper"]) -> None:
        """The live hoppers' rolling windows and their cycle averages (paper §III-B)."""
        sigs = [h.signals() for h in hoppers]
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
        rows = [
            "| hopper | P cycle [W] | P avg 3 [W] | F_z/mg avg | period [s] | apex [m] |",
            "| --- | ---: | ---: | ---: | ---: | ---: |",
        ]
        for i, h in enumerate(hoppers):
            c = h.cycles.summary()
            f = lambda v, d=2: "–" if not np.isfinite(v) else f"{v:.{d}f}"  # noqa: E731
            mark = "" if h.fell_at is None else f" (fell {h.fell_at:.1f} s)"
            rows.append(
                f"| {i + 1} {h.name[:18]}{mark} | {f(c['power_last'])} | {f(c['power_mean'])} | "
                f"{f(c['fz_mg_mean'])} | {f(c['period'])} | {f(c['apex_last'])} |"
            )
        self._cycle_md.content = "**Cycle averages** (between successive lowest points, paper §III-B)\n\n" + "\n".join(rows)

    def update_playback(self, pb: "Playback", k: int, window_s: float) -> None:
        """The file's signals in the ``window_s`` [s] up to its frame ``k``."""
        s = pb.signals(k, window_s)
        if len(s["t"]) < 2:
            return
        for key, handle in self._plots.items():
            handle.data = (s["t"],) + tuple(s[key][:, i] for i in range(pb.num_envs))
        self._cycle_md.content = f"**Playback** t = {pb.t[k]:.2f} s" + ("" if pb.has_power else " (file has no power_plant)")
