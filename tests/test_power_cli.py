"""``warphop power ...`` commands: --help, --json outputs, error exits."""

import json
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PY = sys.executable


def run(*args, cwd=ROOT):
    return subprocess.run([PY, "-m", "warphop.power.cli", *args], cwd=cwd, capture_output=True, text=True, timeout=300)


@pytest.mark.parametrize("sub", ["bench", "train", "validate", "proxy", "calibrate"])
def test_help(sub):
    r = run(sub, "--help")
    assert r.returncode == 0 and "usage" in r.stdout


def test_validate_json_table(tmp_path):
    r = run("validate", "--test", "--no-plots", "--json", "--out-dir", str(tmp_path))
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    for k in ("history_aware", "static_d1", "static_d2", "static_d3", "static_d4"):
        assert set(res["heldout"][k]) >= {"mae", "rmse", "r2"}
    assert res["units"] == "watts"


def test_train_tiny_and_bad_data(tmp_path):
    out = tmp_path / "e.pt"
    r = run("train", "--epochs", "2", "--hold", "0.3", "--out", str(out), "--work-dir", str(tmp_path), "--no-proxy", "--json")
    assert r.returncode == 0, r.stderr
    rec = json.loads(r.stdout)
    assert rec["epochs"] == 2 and rec["n_val"] > 0 and os.path.isfile(tmp_path / "e.json")
    bad = tmp_path / "bad.csv"
    bad.write_text("time,pwm1,pwm2,pwm4,voltage,current\n0,0,0,0,4.1,0.1\n")
    r = run("train", "--data", str(bad), "--out", str(tmp_path / "x.pt"))
    assert r.returncode == 2 and "missing column" in r.stderr
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"\x00" * 64)
    r = run("proxy", "--estimator", str(junk))
    assert r.returncode == 2 and "corrupt or foreign" in r.stderr
