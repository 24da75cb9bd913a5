"""`warphop compare`: paired starts across controllers, the table and the figure."""

from __future__ import annotations

import json
import math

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

    # against the shipped results: the headline comparison (docs/figures/experiments/headline_compare,
    # 1.0-1.5 m, 4 starts each) has both controllers sustain every start at 1.2 m; Fig. 3's shipped
    # record at the same height (PPO 8.8 W, F_z/(m g) 0.344; PID 14.0 W, 0.442) sets cycle power and
    # thrust ratio within 5 % (other starts: the drops differ, the commanded apex is the same)
    root = "docs/figures/experiments/"
    head = json.loads(open(root + "headline_compare/compare.json").read())["controllers"]
    fig2 = json.loads(open(root + "fig2_power_cycles/fig2_power_cycles.json").read())["data"]["stacks"]
    ref = {
        "ppo": (next(r for k, r in head.items() if k.startswith("ppo") and "apg" not in k), fig2["PPO"]),
        "pid": (head["pid"], fig2["PID"]),
    }
    table = compare(["ppo", "pid"], heights=(1.2,), per_height=2, seed=0, duration=6.0, out_dir=tmp_path)
    rows = table["controllers"]
    assert set(rows) == {"ppo", "pid"} and rows["ppo"]["label"] == "PPO"
    for spec, r in rows.items():
        h, f2 = ref[spec]
        assert h["per_target"]["1.20"]["sustained_fraction"] == 1.0
        assert r["sustained_fraction"] == 1.0 and r["per_target"]["1.20"]["n"] == 2
        p_ref = float(np.mean(f2["cycle_power_w"]))
        f_ref = float(np.mean(f2["cycle_thrust_ratio"]))
        assert abs(r["cycle_power_mean"] / p_ref - 1) < 0.05, (spec, r["cycle_power_mean"], p_ref)
        assert abs(r["cycle_thrust_ratio_mean"] / f_ref - 1) < 0.05, (spec, r["cycle_thrust_ratio_mean"], f_ref)
        assert abs(r["apex_mean"] - 1.2) < 0.1, (spec, r["apex_mean"])
    # the shipped policy's goals at 1.2 m (docs/ppo.md, "The shipped policy"): at least 20 % less
    # cycle power than the hand-tuned PID on the same starts, at a mean F_z/(m g) of at most 0.36
    assert rows["ppo"]["cycle_power_mean"] < 0.8 * rows["pid"]["cycle_power_mean"], rows
    assert rows["ppo"]["cycle_thrust_ratio_mean"] <= 0.36, rows["ppo"]
    saved = json.loads((tmp_path / "compare.json").read_text())
    assert saved["controllers"]["pid"]["cycle_power_mean"] == rows["pid"]["cycle_power_mean"]
    assert (tmp_path / "compare.png").stat().st_size > 10_000
    assert len((tmp_path / "compare.csv").read_text().splitlines()) == 3


def test_the_sustained_fraction_counts_every_start():
    """Two starts at 1.2 m, which the PID sustains (every start at 1.2 m in the shipped headline
    comparison), and two at 3.5 m, which no controller can sustain: an apex within 0.25 m of 3.5 m
    means a flight of at least 2 sqrt(2 (3.25 - 0.295) / g) = 1.55 s, longer than the criterion's
    1.5 s between apexes (thrust, upward while the body tilts less than 90 degrees, beyond which the
    start counts as fallen, only lengthens a flight). The table must read 1/2 overall, 1 and 0 per
    commanded height."""
    from warphop.metrics import SustainedCriterion

    crit = SustainedCriterion()
    assert 2 * math.sqrt(2 * (3.5 - crit.apex_tol - 0.295) / 9.81) > crit.max_gap
    rows = compare(["pid"], heights=(1.2, 3.5), per_height=2, seed=0, duration=6.0)["controllers"]
    r = rows["pid"]
    assert r["sustained_fraction"] == 0.5
    assert r["per_target"]["1.20"]["sustained_fraction"] == 1.0 and r["per_target"]["3.50"]["sustained_fraction"] == 0.0
    assert [r["per_target"][h]["n"] for h in ("1.20", "3.50")] == [2, 2]


def test_default_lineup_names_the_shipped_files():
    lineup = default_lineup()
    assert lineup[0] == "ppo" and "pid" in lineup  # the policy and the paper's PID ship in assets/
    assert any(s.startswith("pid:") and s.endswith("pid_tuned.json") for s in lineup)


def test_default_lineup_adds_the_apg_policy_when_one_is_shipped(tmp_path):
    import shutil

    from warphop.rl.policy import default_policy_path

    (tmp_path / "policy").mkdir()
    assert default_lineup(tmp_path) == ["pid"]
    shutil.copyfile(default_policy_path(), tmp_path / "policy" / "ppo_hopper.pt")
    shutil.copyfile(default_policy_path(), tmp_path / "policy" / "apg_hopper.pt")
    lineup = default_lineup(tmp_path)
    assert lineup[0].endswith("ppo_hopper.pt") and lineup[1] == f"ppo:{tmp_path / 'policy' / 'apg_hopper.pt'}"
    (tmp_path / "pid_burst.json").write_text("{}")
    assert default_lineup(tmp_path)[-1] == f"pid:{tmp_path / 'pid_burst.json'}"


def test_rows_are_labelled_by_the_learner_that_wrote_the_checkpoint():
    from warphop.compare import _label
    from warphop.rl.policy import default_policy_path

    assert _label(f"ppo:{default_policy_path()}") == "PPO"
    assert _label(f"ppo:{default_policy_path().with_name('apg_hopper.pt')}") == "APG"
    assert _label("pid") == "PID (hand-tuned)"
    assert _label("pid:assets/pid_tuned.json") == "PID (gradient-tuned)"
    assert _label("pid:assets/pid_burst.json") == "PID (burst-shaped)"
    assert _label("pid:out/my_gains.json") == "PID (my_gains.json)"


def test_compare_reports_the_models_limit_from_a_min_energy_result(tmp_path):
    from warphop.compare import LIMIT_FILE, model_limit

    shipped = model_limit()  # the shipped docs/figures/min_energy result (tests run from the checkout)
    assert shipped is not None and set(shipped["per_target"]) >= {"1.20"}
    raw = json.loads(LIMIT_FILE.read_text())
    r12 = next(r for r in raw["results"] if abs(r["target_m"] - 1.2) < 1e-9)
    assert shipped["per_target"]["1.20"]["cycle_power_W"] == r12["cycle_power_W"]
    # every controller in the headline comparison uses more power than the open-loop limit
    head = json.loads(open("docs/figures/experiments/headline_compare/compare.json").read())
    assert all(c["cycle_power_mean"] > shipped["cycle_power_mean_W"] for c in head["controllers"].values())
    # only feasible results count; a malformed file is refused naming it
    raw["results"][0]["feasible"] = False
    (tmp_path / "m.json").write_text(json.dumps(raw))
    assert f"{raw['results'][0]['target_m']:.2f}" not in model_limit(tmp_path / "m.json")["per_target"]
    (tmp_path / "bad.json").write_text('{"results": [{"target": 1}]}')
    import pytest

    with pytest.raises(ValueError, match="bad.json"):
        model_limit(tmp_path / "bad.json")
    assert model_limit(tmp_path / "absent.json") is None
