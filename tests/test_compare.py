"""`warphop compare`: paired starts across controllers, the table and the figure."""

from __future__ import annotations

import json

import numpy as np

from warphop.compare import compare, default_lineup
from warphop.rl.evaluate import evaluate


def test_controllers_see_identical_starts_and_the_outputs_are_written(tmp_path):
    a, _ = evaluate("pid", heights=(1.1, 1.4), per_height=2, seed=5, duration=0.3)
    b, _ = evaluate("scripted:1.3", heights=(1.1, 1.4), per_height=2, seed=5, duration=0.3)
    np.testing.assert_array_equal(a["p"][0], b["p"][0])  # same seeded drops for both controllers
    np.testing.assert_array_equal(a["target"][0], b["target"][0])
    c, _ = evaluate("pid", heights=(1.1, 1.4), per_height=2, seed=6, duration=0.3)
    assert not np.array_equal(a["p"][0], c["p"][0])

    table = compare(["ppo", "pid"], heights=(1.3,), per_height=1, seed=0, duration=6.0, out_dir=tmp_path)
    rows = table["controllers"]
    assert set(rows) == {"ppo", "pid"} and rows["ppo"]["label"] == "PPO"
    for r in rows.values():
        assert r["sustained_fraction"] in (0.0, 1.0)
        assert 5.0 < r["cycle_power_mean"] < 40.0  # hopping, not hovering (~50 W) or idle
        assert 0.2 < r["cycle_thrust_ratio_mean"] < 1.0
        assert np.isfinite(r["apex_error_mean"]) and "1.30" in r["per_target"]
    saved = json.loads((tmp_path / "compare.json").read_text())
    assert saved["controllers"]["pid"]["cycle_power_mean"] == rows["pid"]["cycle_power_mean"]
    assert (tmp_path / "compare.png").stat().st_size > 10_000
    assert len((tmp_path / "compare.csv").read_text().splitlines()) == 3


def test_default_lineup_names_the_shipped_files():
    lineup = default_lineup()
    assert lineup[0] == "ppo" and "pid" in lineup  # the policy and the paper's PID ship in assets/
    assert any(s.startswith("pid:") and s.endswith("pid_tuned.json") for s in lineup)
