"""warphop report: the verdict rules (warphop/report.py RULES), the calibrated rows, and the
committed REPORT.md's freshness against git history.

Nothing here runs an experiment: the rules are checked on constructed rows and on the shipped
results in docs/figures/experiments/.
"""

from __future__ import annotations

import json
import pathlib
import re
import shutil
import subprocess

import pytest

from conftest import ROOT

from warphop import report

RESULTS = pathlib.Path(ROOT) / "docs" / "figures" / "experiments"
CALIBRATED = {("fig7_endurance", "pid-hop endurance"), ("fig7_endurance", "pid-hover endurance")}


def _shipped():
    """(experiment, comparison row) of every shipped result row that has a paper number."""
    rows = []
    for name in report.NAMES:
        p = RESULTS / name / f"{name}.json"
        if p.is_file():
            rows += [(name, c) for c in json.loads(p.read_text())["comparisons"] if c["paper"] is not None]
    return rows


def test_calibrated_rows_read_calibrated_whatever_their_value():
    for name, q in CALIBRATED:
        rule = report.rule_for(name, {"quantity": q})
        assert rule is not None and rule.kind == "calibrated", q
        assert rule.basis, "a calibrated row says which calibration fixes it"
        for ours in (11.49, 0.0, -5.0, 1e6, [3.58, 0.1], float("nan"), None):
            assert rule.judge(11.49, ours) == "calibrated", (q, ours)
    assert report.verdict(3.58, 3.58, calibrated=True) == "calibrated"
    assert report.verdict(3.58, 100.0, tol=0.01, calibrated=True) == "calibrated"
    assert report.verdict(None, 1.0, calibrated=True) == "(no paper number)"


def test_the_shipped_calibrated_rows_are_the_calibration_targets():
    """The battery capacity is the paper's PID-hop power times its endurance, the hover draw is
    calibrated: those two endurance rows and no others read "calibrated"."""
    rows = _shipped()
    if not rows:
        pytest.skip("no shipped results in docs/figures/experiments/")
    marked = {(n, c["quantity"]) for n, c in rows if report.rule_for(n, c).kind == "calibrated"}
    assert marked == CALIBRATED
    from warphop.power.plant import load_plant_spec

    cap = load_plant_spec().battery_capacity_wh
    assert cap == pytest.approx(report.PAPER_PID_HOP_W * 11.49 / 60, rel=0.02)


def test_every_shipped_row_is_judged_by_a_rule_of_the_report():
    rows = _shipped()
    if not rows:
        pytest.skip("no shipped results in docs/figures/experiments/")
    missing = [(n, c["quantity"]) for n, c in rows if report.rule_for(n, c) is None]
    assert not missing, f"rows without a rule in warphop/report.py RULES: {missing}"
    for _, _, rule in report.RULES:
        assert rule.basis, f"every rule states its basis: {rule}"
        assert rule.kind in ("rel", "abs", "upper", "equal", "calibrated")
        assert (rule.tol is not None) == (rule.kind in ("rel", "abs"))


def _outside(rule, paper: float) -> list[float]:
    """Values just outside the rule's tolerance on both sides (above only for a bound)."""
    if rule.kind == "abs":
        return [paper + 1.01 * rule.tol, paper - 1.01 * rule.tol]
    if rule.kind == "rel":
        return [paper + 1.01 * rule.tol * abs(paper), paper - 1.01 * rule.tol * abs(paper)]
    if rule.kind == "upper":
        return [paper * 1.01]
    return []


def test_a_row_outside_its_tolerance_does_not_agree():
    for name, prefix, rule in report.RULES:
        if rule.kind in ("calibrated", "equal"):
            continue
        paper = 0.055 if rule.kind == "upper" else 1.043
        for ours in _outside(rule, paper):
            assert rule.judge(paper, ours) != "agrees", (name, prefix, ours)
        assert rule.judge(paper, paper) == "agrees", (name, prefix)
    eq = report.rule_for("table4_power_proxy", {"quantity": "Full: sustained target hopping"})
    assert eq.judge("5/5", "5/5") == "agrees" and eq.judge("5/5", "4/5") == "differs"


def test_table4_apex_error_is_judged_by_its_stated_tolerance():
    rule = report.rule_for("table4_power_proxy", {"quantity": "Full: mean seed-level median apex error"})
    assert rule.kind == "abs" and rule.tol == 0.025
    assert rule.text("m") == "0.025 m"
    assert rule.judge(0.043, 0.043 + 0.024) == "agrees"
    assert rule.judge(0.043, 0.043 + 0.026) == "close"
    assert rule.judge(0.043, 0.043 + 0.08) == "differs"


def test_the_report_prints_each_rows_tolerance_and_verdict(tmp_path):
    """A constructed Fig. 8 result: the calibrated rows read "calibrated" at any value, a row beyond its
    tolerance does not agree, and the summary carries the tolerance column."""
    res = {
        "experiment": "fig7_endurance",
        "mode": "test",
        "command": "python experiments/fig7_endurance.py --test",
        "config": {"battery_wh": 3.1},
        "comparisons": [
            {"quantity": "pid-hop endurance", "paper": 11.49, "ours": 99.0, "unit": "min", "note": ""},
            {"quantity": "pid-hover endurance", "paper": 3.58, "ours": 0.5, "unit": "min", "note": ""},
            {"quantity": "ppo-hop end voltage", "paper": 2.24, "ours": 2.60, "unit": "V", "note": "", "tol": 1.0},
            {"quantity": "ppo-hop endurance", "paper": 18.16, "ours": 18.2, "unit": "min", "note": ""},
        ],
        "data": {"conditions": {}},
    }
    (tmp_path / "fig7_endurance").mkdir()
    (tmp_path / "fig7_endurance" / "fig7_endurance.json").write_text(json.dumps(res))
    out = tmp_path / "R.md"
    report.write_report(tmp_path, out, pathlib.Path(ROOT), names=["fig7_endurance"])
    text = out.read_text()
    summary = text[text.index("## Summary") : text.index("## Verdict rules")]
    assert "| result | quantity | paper | ours | tolerance | verdict |" in summary
    assert "| Fig. 8 | pid-hop endurance | 11.49 min | 99.00 min | calibrated | calibrated |" in summary
    assert "| Fig. 8 | pid-hover endurance | 3.580 min | 0.500 min | calibrated | calibrated |" in summary
    # the report's rule (0.15 V) wins over the 1.0 V the result wrote: 0.36 V off does not agree
    assert "| Fig. 8 | ppo-hop end voltage | 2.240 V | 2.600 V | 0.15 V | close |" in summary
    assert "| Fig. 8 | ppo-hop endurance | 18.16 min | 18.20 min | 10 % | agrees |" in summary
    assert "16.26 W x 11.49 min" in text  # the calibration sentence, computed from the result's battery


# ---- REPORT.md at HEAD ------------------------------------------------------------------------


def _git(*args) -> subprocess.CompletedProcess:
    return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, timeout=60)


def test_report_md_is_not_older_than_the_policy_and_the_experiments():
    """REPORT.md names the commit it was generated at; no later commit may change assets/policy/ or
    experiments/ (regenerate with `warphop report --from-existing`, or `warphop report` to rerun)."""
    text = (pathlib.Path(ROOT) / "REPORT.md").read_text()
    m = re.search(r"at commit ([0-9a-f]{7,40})\b", text.split("\n\n")[1] if "\n\n" in text else text)
    assert m, "REPORT.md does not name the commit it was generated at ('at commit <hash>' in its second paragraph)"
    recorded = m.group(1)
    if shutil.which("git") is None or _git("rev-parse", "--is-inside-work-tree").stdout.strip() != "true":
        pytest.skip(
            "no git history (not a git checkout, or no git): REPORT.md's freshness against the newest commit "
            "touching assets/policy/ or experiments/ cannot be checked; run the suite in a clone"
        )
    if _git("rev-parse", "--is-shallow-repository").stdout.strip() == "true":
        pytest.skip(
            "shallow clone: REPORT.md's commit and the newest commit touching assets/policy/ or experiments/ "
            "cannot be compared without the full history (in CI: check out with fetch-depth 0)"
        )
    newest = _git("log", "-1", "--format=%H", "--", "assets/policy", "experiments").stdout.strip()
    assert newest, "git log finds no commit touching assets/policy/ or experiments/"
    assert _git("cat-file", "-e", f"{recorded}^{{commit}}").returncode == 0, (
        f"REPORT.md names commit {recorded}, which this checkout's history does not contain: regenerate it "
        "with `warphop report --from-existing` and commit it"
    )
    if _git("merge-base", "--is-ancestor", newest, recorded).returncode != 0:
        subject = _git("log", "-1", "--format=%h %s", newest).stdout.strip()
        pytest.fail(
            f"REPORT.md was generated at {recorded[:12]}, before commit {subject[:120]} changed "
            "assets/policy/ or experiments/: regenerate it with `warphop report --from-existing` (or "
            "`warphop report` to rerun the experiments) and commit it"
        )
    header = text.split("\n\n")[1]
    assert (
        "uncommitted changes" not in header
    ), f"REPORT.md was generated from a working tree with uncommitted inputs: {header[:300]}"
