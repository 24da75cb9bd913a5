"""The browser viewer (docs/viewer.md): geometry from USD, live hoppers, cycles, and the page itself.

The browser test drives the real page in headless Chromium (Debian's package, through
Playwright with ``executable_path``): it waits for the scene, checks the robot's pixels, clicks
Pause and Reset, types a new apex height and checks that the simulation received it, reloads
the page (nothing changes), and feeds bad input (the server keeps running).
"""

from __future__ import annotations

import math
import os
import time

import numpy as np
import pytest

import warphop
from warphop.viewer.geometry import leg_pose, load_visuals
from warphop.viewer.live import CycleTracker, LiveHopper, RunSettings, draw_randomisation
from warphop.viewer.playback import Playback


def test_visuals_come_from_the_usd_gprims(asset):
    vis = load_visuals()
    prims = {p.prim: p for p in vis.parts}
    # every visual gprim of the asset, each on its own rigid body
    assert {"/Hopper/Body/Frame", "/Hopper/Body/ArmA", "/Hopper/Body/ArmB", "/Hopper/Leg/Rod", "/Hopper/Leg/Foot"} <= set(prims)
    assert sum(1 for p in prims if p.endswith("/Prop")) == 4
    assert prims["/Hopper/Leg/Foot"].body == "leg" and prims["/Hopper/Body/Frame"].body == "body"
    # the foot's lowest point is the contact point 0.295 m below the COM; propellers sit on the rotors
    assert prims["/Hopper/Leg/Foot"].vertices[:, 2].min() == pytest.approx(-asset.foot_offset, abs=1e-4)
    for r in asset.rotors:
        prop = next(p for p in vis.parts if p.prim.startswith(r.prim + "/"))
        np.testing.assert_allclose(prop.vertices[:, :2].mean(axis=0), r.position[:2], atol=1e-4)
    assert prims["/Hopper/Body/M1/Prop"].color == (217, 77, 64)  # primvars:displayColor
    for p in vis.parts:
        assert p.faces.max() < len(p.vertices) and p.faces.dtype == np.uint32
    # the leg frame slides along body +Z with the compression
    q = np.array([math.cos(0.3), math.sin(0.3), 0.0, 0.0])  # roll 0.6 rad
    lp = leg_pose(np.zeros(3), q, 0.05)
    assert lp == pytest.approx([0.0, -0.05 * math.sin(0.6), 0.05 * math.cos(0.6)], abs=1e-9)


def test_cycle_tracker_matches_the_batch_definition():
    """Cycles run between the lowest points of successive stances; means over [b_k, b_k+1)."""
    dt = 0.01
    t = np.arange(0, 3.0, dt)
    period = 0.5
    phase = (t % period) / period
    contact = phase < 0.2  # stance in the first 20% of each cycle
    z = np.where(contact, 0.3 - 0.02 * np.sin(np.pi * phase / 0.2), 0.3 + np.sin(np.pi * (phase - 0.2) / 0.8))
    power = 10.0 + np.sin(2 * np.pi * t / period)  # cycle mean 10 W
    tr = CycleTracker()
    for k in range(1, len(t)):
        tr.update(t[k], z[k], bool(contact[k]), power[k], 0.5)
    assert len(tr.cycles) == 5  # six stances (lift-offs at 0.1, 0.6, ..., 2.6 s)
    for c in tr.cycles:
        assert c["duration"] == pytest.approx(period, abs=dt)
        assert c["power"] == pytest.approx(10.0, abs=0.05)
        assert c["fz_mg"] == pytest.approx(0.5)
    assert [h for _, h in tr.apexes] == pytest.approx([1.3] * len(tr.apexes), abs=1e-3)
    s = tr.summary()
    assert s["cycles"] == 5 and s["period"] == pytest.approx(period, abs=dt)


def test_live_hopper_reset_applies_randomisation_and_spring(asset):
    h = LiveHopper("scripted:1.3", asset)
    s = RunSettings(
        spring_stiffness=500.0,
        spring_damping=1.5,
        randomize_delay=True,
        randomize_tau=True,
        randomize_effectiveness=True,
        target=(0.1, 0.0, 1.2),
    )
    draw = draw_randomisation(s, asset, np.random.default_rng(3))
    h.reset(s, draw)
    assert h.sim.model.leg_ke.numpy()[0] == pytest.approx(500.0)
    assert h.sim.model.leg_kd.numpy()[0] == pytest.approx(1.5)
    lo, hi = asset.motor_delay_range
    assert lo <= h.sim.actuation.motor_delay.numpy()[0] <= hi
    assert asset.motor_time_constant_range[0] <= h.sim.actuation.motor_tau.numpy()[0] <= asset.motor_time_constant_range[1]
    assert 0.95 <= h.sim.actuation.eff_force.numpy()[0] <= 1.05
    assert draw == draw_randomisation(s, asset, np.random.default_rng(3))  # reproducible from the seed
    assert h.controller.target_apex == pytest.approx(1.2) and h.controller.target[0] == pytest.approx([0.1, 0, 1.2])
    for _ in range(150):
        h.advance_frame()
    assert h.error is None and h.time == pytest.approx(1.5)
    sig = h.signals()
    assert sig.shape == (151, 8) and np.all(np.isfinite(sig))
    assert sig[:, 2].max() > 20.0  # the pulse draws tens of watts of plant power
    # back to nominal: toggles off, overrides cleared
    h.reset(RunSettings(), draw_randomisation(RunSettings(), asset, np.random.default_rng(0)))
    assert h.sim.model.leg_ke.numpy()[0] == pytest.approx(asset.spring_stiffness)
    assert h.sim.actuation.motor_delay.numpy()[0] == asset.motor_delay_steps


def test_policy_controllers_run_in_a_live_hopper(asset):
    """A PPO/ONNX policy controller (here a constant policy) drives a viewer hopper."""
    torch = pytest.importorskip("torch")
    pytest.importorskip("rsl_rl")
    from warphop.rl.policy import PolicyController

    c = PolicyController(lambda o: torch.full((len(o), 4), 0.2), "const-policy")
    h = LiveHopper("ppo:const-policy", asset, controller=c)
    h.reset(RunSettings(), draw_randomisation(RunSettings(), asset, np.random.default_rng(0)))
    for _ in range(20):
        h.advance_frame()
    assert h.error is None and h.name == "const-policy"
    np.testing.assert_allclose(h.control.u_target.numpy()[0], 0.6)  # u = 0.5 a + 0.5


def test_playback_reads_the_trajectory_format(tmp_path, asset):
    from warphop.controllers import parse_controller
    from warphop.power.rollout import run_rollout
    from warphop.trajectory import TrajectoryError, save_trajectory

    sim = warphop.Simulator(num_envs=2, asset=asset)
    arrays = run_rollout(sim, parse_controller("scripted:1.3"), 1.0)
    save_trajectory(tmp_path / "r.npz", arrays, {"controller": "scripted:1.3"})
    pb = Playback(tmp_path / "r.npz", weight=asset.total_mass * asset.g)
    assert pb.num_envs == 2 and pb.num_samples == 101
    assert pb.index_at(0.504) == 50 and pb.index_at(99.0) == 100
    fr = pb.frame(50)
    assert fr[1]["p"] == pytest.approx(arrays["p"][50, 1]) and fr[0]["q"] == pytest.approx(arrays["q"][50, 0])
    sig = pb.signals(100, 0.5)
    assert sig["z"].shape == (51, 2) and np.all(sig["power"] > 0)
    with pytest.raises(TrajectoryError, match="file not found"):
        Playback(tmp_path / "missing.npz")


def test_default_lineup_names_what_is_missing():
    from warphop.viewer.lineup import controller_presets, default_lineup

    specs, notes = default_lineup()
    assert specs
    known = ("ppo:", "onnx:", "pid", "scripted")
    assert all(s.startswith(known) for s in specs)
    if specs == ["scripted:1.3"]:
        assert any("instead" in n for n in notes)
    presets = controller_presets(specs)
    assert presets[: len(specs)] == specs and "off" in presets


def test_default_lineup_shows_the_apg_policy_beside_ppo_when_shipped(tmp_path, monkeypatch):
    import shutil

    import warphop.viewer.lineup as lineup
    from warphop.rl.policy import default_policy_path

    (tmp_path / "policy").mkdir()
    shutil.copyfile(default_policy_path(), tmp_path / "policy" / "ppo_hopper.pt")
    monkeypatch.setattr(lineup, "_asset_dir", lambda: str(tmp_path))
    specs, _ = lineup.default_lineup()
    assert specs[0].endswith("ppo_hopper.pt") and not any("apg_hopper" in s for s in specs)
    shutil.copyfile(default_policy_path(), tmp_path / "policy" / "apg_hopper.pt")
    specs, _ = lineup.default_lineup()
    assert specs[0].endswith("ppo_hopper.pt") and specs[1] == f"ppo:{tmp_path / 'policy' / 'apg_hopper.pt'}"
    assert "pid" in specs


def test_view_command_line_rejects_bad_controllers():
    import subprocess
    import sys

    from conftest import ROOT

    r = subprocess.run(
        [sys.executable, "-m", "warphop.cli", "view", "--controllers", "scripted:1.3", "warp-drive"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert r.returncode == 2 and "unknown controller" in r.stderr
    r = subprocess.run(
        [sys.executable, "-m", "warphop.cli", "view", "--help"], capture_output=True, text=True, cwd=ROOT, timeout=120
    )
    assert r.returncode == 0 and "--host" in r.stdout and "127.0.0.1" in r.stdout


# --------------------------------------------------------------------------------------------
# the page in a browser


def _wait(pred, timeout=15.0, what="condition"):
    t0 = time.time()
    while time.time() - t0 < timeout:
        if pred():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def _project(camera, point, width, height):
    """Pixel (u, v) of a world point for viser's camera (OpenCV frame: +z forward, +y down)."""
    import viser.transforms as vtf

    R = vtf.SO3(np.asarray(camera.wxyz)).as_matrix()  # world_from_camera rotation
    pc = R.T @ (np.asarray(point, float) - np.asarray(camera.position))
    f = 0.5 * height / math.tan(0.5 * camera.fov)
    return width / 2 + f * pc[0] / pc[2], height / 2 + f * pc[1] / pc[2]


def _input(page, label: str):
    """The input in the GUI row labelled ``label`` (viser's text inputs do not link label and input)."""
    return (
        page.locator("label", has_text=label)
        .first.locator("xpath=ancestor::div[contains(@class, 'mantine-Flex-root')][1]//input")
        .first
    )


def _png(path):
    import matplotlib.image as mpimg

    return (mpimg.imread(path)[..., :3] * 255).astype(np.int16)


@pytest.fixture(scope="module")
def chromium():
    pytest.importorskip("playwright.sync_api", reason="playwright is in the test extra (pip install -e '.[test]')")
    from warphop.viewer.browser import find_chromium

    exe = find_chromium()
    if exe is None:
        pytest.skip("no Chromium executable: `make test` installs Debian's chromium; or set WARPHOP_CHROMIUM")
    return exe


def test_viewer_in_headless_chromium(chromium, tmp_path):
    pytest.importorskip("viser")
    from warphop.viewer.app import Viewer, ViewerConfig
    from warphop.viewer.browser import dismiss_notifications, open_page, scene_box, wait_for_viewer

    # no shadows and fewer updates: a software-rendered browser on a shared 2-core machine
    viewer = Viewer(ViewerConfig(port=0, controllers=["scripted:1.3", "off"], shadows=False, render_hz=15.0, plot_hz=2.0)).start()
    try:
        W, H = 1024, 640
        with open_page(viewer.url, size=(W, H), executable=chromium) as page:
            wait_for_viewer(page)
            _wait(lambda: viewer.state_summary()["hoppers"][0]["time"] > 0.5, what="the simulation to run")
            assert len(viewer.server.get_clients()) == 1
            dismiss_notifications(page)

            # Pause through the GUI
            page.get_by_role("button", name="Pause").click(timeout=60000)
            _wait(lambda: viewer.state_summary()["paused"], what="pause")
            t_paused = viewer.state_summary()["hoppers"][0]["time"]
            page.get_by_role("button", name="Resume").wait_for(timeout=30000)
            time.sleep(0.6)
            assert viewer.state_summary()["hoppers"][0]["time"] == t_paused  # nothing advances while paused

            # the robot is on screen: pixels differ from the scene without it, around its projection
            time.sleep(0.5)
            page.screenshot(path=str(tmp_path / "with.png"))
            for n in viewer.live_nodes:
                n.set_visible(False)
            time.sleep(1.0)
            page.screenshot(path=str(tmp_path / "without.png"))
            for n in viewer.live_nodes:
                n.set_visible(True)
            a, b = _png(tmp_path / "with.png"), _png(tmp_path / "without.png")
            assert a.shape[:2] == (H, W)
            diff = np.abs(a - b).sum(axis=-1) > 30
            cam = next(iter(viewer.server.get_clients().values())).camera
            body = viewer.state_summary()["hoppers"][0]
            snap = viewer.hoppers[0].snapshot()
            world = np.asarray(snap["p"]) + np.asarray(viewer.live_nodes[0].lane.position)
            box = scene_box(page)  # the docked plots panel narrows the 3D canvas
            u, v = _project(cam, world, box["width"], box["height"])
            u, v = u + box["x"], v + box["y"]
            assert 0 <= u < W and 0 <= v < H, (u, v, body)
            r = 40  # the body's frame, arms and propellers span about this many pixels around the COM
            win = diff[max(0, int(v) - r) : int(v) + r, max(0, int(u) - r) : int(u) + r]
            assert win.sum() > 150, f"few robot pixels near its projection ({u:.0f}, {v:.0f}): {win.sum()}"
            # and not just noise: the robot's pixels are darker than the empty scene there
            assert a[diff].mean() < b[diff].mean()

            # Reset through the GUI: every hopper restarts at t = 0 (still paused)
            n_reset = viewer.state_summary()["reset_count"]
            page.get_by_role("button", name="Reset").click()
            _wait(lambda: viewer.state_summary()["reset_count"] == n_reset + 1, what="reset")
            st = viewer.state_summary()
            assert st["paused"] and all(h["time"] == 0.0 for h in st["hoppers"])

            # Step while paused
            page.get_by_role("button", name="Step").click()
            _wait(lambda: viewer.state_summary()["hoppers"][0]["time"] == pytest.approx(0.01), what="one step")

            # a new apex height typed into the GUI reaches every controller
            box = _input(page, "Apex height [m]")
            box.fill("1.6")
            box.press("Enter")
            _wait(
                lambda: all(h["controller_target"][2] == pytest.approx(1.6) for h in viewer.state_summary()["hoppers"]),
                what="the new target",
            )
            assert viewer.hoppers[0].controller.target_apex == pytest.approx(1.6)

            # a reconnect changes nothing: same pause, target, time, reset count
            before = viewer.state_summary()
            page.reload()
            wait_for_viewer(page)
            _wait(lambda: len(viewer.server.get_clients()) == 1, what="the reconnect")
            time.sleep(0.5)
            after = viewer.state_summary()
            for k in ("paused", "target", "reset_count"):
                assert after[k] == before[k]
            assert after["hoppers"][0]["time"] == before["hoppers"][0]["time"]
            assert _input(page, "Apex height [m]").input_value() == "1.6"

            # bad input: a missing trajectory file and an unknown controller show errors, the server lives on
            page.get_by_role("tab", name="Playback").click()
            _input(page, "Trajectory file").fill(str(tmp_path / "missing.npz"))
            page.get_by_role("button", name="Load").click()
            page.get_by_text("file not found").first.wait_for(timeout=30000)
            page.get_by_role("tab", name="Live").click()
            _input(page, "Hopper 2").fill("warp-drive")
            page.get_by_role("button", name="Apply 2").click()
            page.get_by_text("unknown controller").first.wait_for(timeout=30000)
            assert viewer.hoppers[1].spec == "off"
            page.get_by_role("button", name="Resume").click()
            _wait(lambda: viewer.state_summary()["hoppers"][0]["time"] > 0.3, what="running after bad input")
            assert viewer._thread.is_alive()
        # the browser is gone: the simulation is not affected
        t = viewer.state_summary()["hoppers"][0]["time"]
        _wait(lambda: viewer.state_summary()["hoppers"][0]["time"] > t + 0.2, what="running without a browser")
    finally:
        viewer.stop()
    out = os.environ.get("WARPHOP_VIEWER_SCREENSHOT")
    if out:  # docs/figures/viewer.png is made by `warphop view --screenshot`; this keeps the test's view too
        import shutil

        shutil.copy(tmp_path / "with.png", out)


def test_playback_in_the_viewer(tmp_path, asset):
    """Playback without a browser: load, seek, back to live; GUI-level errors keep the old state."""
    pytest.importorskip("viser")
    from warphop.controllers import parse_controller
    from warphop.power.rollout import run_rollout
    from warphop.trajectory import save_trajectory
    from warphop.viewer.app import Viewer, ViewerConfig

    sim = warphop.Simulator(num_envs=3, asset=asset)
    save_trajectory(tmp_path / "r.npz", run_rollout(sim, parse_controller("scripted:1.3"), 1.0), {"controller": "scripted:1.3"})
    viewer = Viewer(ViewerConfig(port=0, controllers=["off"])).start()
    try:
        viewer.load_trajectory(str(tmp_path / "r.npz"))
        _wait(lambda: viewer.state_summary()["mode"] == "playback", what="playback")
        assert len(viewer.playback_nodes) == 3
        viewer.seek(0.5)
        time.sleep(0.2)
        k = viewer.playback.index_at(0.5)
        np.testing.assert_allclose(viewer.playback_nodes[1].body.position, viewer.playback.arrays["p"][k, 1], atol=1e-6)
        with pytest.raises(ValueError):
            viewer.set_target(z=float("nan"))
        with pytest.raises(ValueError):
            viewer.set_spring(stiffness=-1.0)
        assert viewer.target() == (0.0, 0.0, 1.3)
        viewer.leave_playback()
        _wait(lambda: viewer.state_summary()["mode"] == "live", what="back to live")
        assert viewer.playback_nodes == []
    finally:
        viewer.stop()
