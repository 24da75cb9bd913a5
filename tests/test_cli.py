"""The command line: simulate writes the trajectory format; bad input exits non-zero, naming it."""

import json
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT
from warphop.trajectory import REQUIRED_KEYS, TrajectoryError, load_trajectory


def _run(*args):
    return subprocess.run([sys.executable, "-m", "warphop.cli", *args], capture_output=True, text=True, cwd=ROOT)


def test_simulate_passive_drop_touchdown_speed(tmp_path):
    """A drop from 1.2 m touches down at the free-fall speed, 4.21 m/s +- 0.5 %, read at the first contact
    substep."""
    out = tmp_path / "drop.npz"
    r = _run("simulate", "--controller", "off", "--init-pos", "0", "0", "1.2", "--duration", "2",
             "--out", str(out), "--json")
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    td = summary["envs"][0]["touchdown_speeds"][0]
    assert td == pytest.approx(4.21, rel=0.005)
    arrays, meta = load_trajectory(out)
    assert set(REQUIRED_KEYS) <= set(arrays)
    T = len(arrays["t"])
    assert T == 201 and arrays["p"].shape == (T, 1, 3) and arrays["q"].shape == (T, 1, 4)
    np.testing.assert_allclose(np.linalg.norm(arrays["q"][:, 0], axis=1), 1.0, atol=1e-5)
    assert arrays["q"][0, 0] == pytest.approx([1, 0, 0, 0])  # (w, x, y, z)
    assert meta["controller"] == "off" and meta["backend"] == "fused" and meta["substeps"] == 8
    assert np.all(arrays["thrust"] == 0)  # rotors off entirely


def test_simulate_constant_per_motor(tmp_path):
    out = tmp_path / "c.npz"
    r = _run("simulate", "--controller", "constant:0.7,0.6,0.7,0.6", "--init-pos", "0", "0", "1.0",
             "--duration", "0.5", "--num-envs", "3", "--out", str(out))
    assert r.returncode == 0, r.stderr
    a, _ = load_trajectory(out)
    assert a["u_target"].shape == (51, 3, 4)
    np.testing.assert_allclose(a["u_target"][1, 0], [0.7, 0.6, 0.7, 0.6], atol=1e-6)
    # M1, M3 faster than M2, M4: tau_z = -K (u1^2 + u3^2 - u2^2 - u4^2) < 0, yaw rate negative
    assert a["w"][-1, 0, 2] < 0


@pytest.mark.parametrize("args, fragment", [
    (["--controller", "constant:1.5"], "outside [0, 1]"),
    (["--controller", "constant:0.1,0.2"], "1 or 4"),
    (["--controller", "warp-drive"], "unknown controller"),
    (["--controller", "scripted:9"], "outside (0.3, 3.0)"),
    (["--duration", "nan"], "--duration"),
    (["--num-envs", "0"], "--num-envs"),
    (["--init-pos", "0", "0"], "--init-pos"),
])
def test_simulate_bad_flags(args, fragment):
    r = _run("simulate", *args)
    assert r.returncode == 2
    assert fragment in r.stderr


def test_trajectory_loader_rejects_bad_files(tmp_path):
    bad = tmp_path / "bad.npz"
    np.savez(bad, t=np.arange(3.0))
    with pytest.raises(TrajectoryError, match="meta"):
        load_trajectory(bad)
    txt = tmp_path / "x.npz"
    txt.write_text("not numpy")
    with pytest.raises(TrajectoryError, match="not a trajectory"):
        load_trajectory(txt)


def test_rollouts_record_plant_and_estimated_power(tmp_path):
    """Every rollout records the plant's power, battery voltage, soc and the estimator's P_hat."""
    out = tmp_path / "hover.npz"
    r = _run("simulate", "--controller", "constant:0.669", "--duration", "1.5", "--out", str(out))
    assert r.returncode == 0, r.stderr
    a, _ = load_trajectory(out)
    for k in ("power_plant", "power_est", "battery_voltage", "soc"):
        assert a[k].shape == (151, 1), k
    # the plant is calibrated to about 50 W for four motors at hover (docs/power.md); the estimator agrees at steady state
    assert a["power_plant"][-1, 0] == pytest.approx(50, rel=0.1)
    assert a["power_est"][-1, 0] == pytest.approx(a["power_plant"][-1, 0], rel=0.05)
    assert np.all(np.diff(a["soc"][:, 0]) <= 0) and a["soc"][-1, 0] < 1.0


def test_scripted_hopper_keeps_hopping_near_its_apex():
    """``scripted:1.3`` hops repeatedly; every apex after the first lies within 0.25 m of 1.3 m."""
    r = _run("simulate", "--controller", "scripted:1.3", "--duration", "10", "--num-envs", "2", "--json",
             "--no-progress")
    assert r.returncode == 0, r.stderr
    envs = json.loads(r.stdout)["envs"]
    ap = envs[0]["apex_heights"]
    assert len(ap) >= 6
    assert all(abs(h - 1.3) < 0.25 for h in ap[1:]), ap
    assert envs[1]["apex_heights"] == ap  # vectorised: identical starts give identical hops
