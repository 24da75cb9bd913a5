"""experiments/: every paper-result script's --test mode (structure and sanity of its figure and table),
the sweep runner's Ray and sequential paths, and `warphop report` on those outputs.

The scripts run in this process (their main(argv)), so Warp and torch load once. Without a shipped
policy the PPO slot is the scripted hopper (--test only), so nothing here needs files outside the repo;
with assets/policy/ppo_hopper.pt present the scripts use it.
"""

from __future__ import annotations

import importlib
import json
import math
import os
import pathlib
import sys
import types

import pytest

from conftest import ROOT

EXP = pathlib.Path(ROOT) / "experiments"


@pytest.fixture(scope="module")
def runner(tmp_path_factory):
    """run(name, *extra) -> result dict of experiments/<name>.py --test (memoised per name)."""
    import torch

    threads = torch.get_num_threads()  # the scripts set 1 thread; give later tests theirs back
    sys.path.insert(0, str(EXP))
    base = tmp_path_factory.mktemp("experiments")
    done = {}

    def run(name, *extra):
        if name not in done:
            mod = importlib.import_module(name)
            argv = ["--test", "--out-dir", str(base / name), "--no-progress", *extra]
            if name in ("fig8_reward_ablation", "table4_power_proxy"):
                argv += ["--runs-dir", str(base / "ablation_runs"), "--backend", "sequential"]
            assert mod.main(argv) == 0
            res = json.loads((base / name / f"{name}.json").read_text())
            done[name] = (res, base / name)
        return done[name]

    run.base = base
    yield run
    sys.path.remove(str(EXP))
    torch.set_num_threads(threads)


def _finite(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _check_common(res, out, name):
    assert res["experiment"] == name and res["mode"] == "test"
    assert res["command"].startswith(f"python experiments/{name}.py") and "--test" in res["command"]
    assert res["comparisons"], "every experiment compares with the paper"
    for c in res["comparisons"]:
        assert set(c) >= {"quantity", "paper", "ours", "unit"}
    for f in res["figures"]:
        p = out / f
        assert p.is_file() and p.stat().st_size > 5000, f"{f} not written"
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for f in res["tables"]:
        assert (out / f).is_file() and (out / f).stat().st_size > 0
    assert str(ROOT) not in res["command"], "no machine paths in the recorded command"


def _shipped(name):
    """The shipped full-scale result of experiments/<name>.py (docs/figures/experiments/<name>/)."""
    return json.loads((pathlib.Path(ROOT) / "docs" / "figures" / "experiments" / name / f"{name}.json").read_text())


def _same_controller(res, shipped, lab):
    """Whether the --test run's controller in slot ``lab`` is the one the shipped result used (the
    PPO slot holds the scripted hopper when no policy is shipped)."""
    return res["config"]["controllers"].get(lab) == shipped["config"]["controllers"].get(lab)


def test_fig2_power_cycles(runner):
    res, out = runner("fig2_power_cycles")
    _check_common(res, out, "fig2_power_cycles")
    stacks = res["data"]["stacks"]
    assert len(stacks) == 2 and "PID" in stacks
    shipped = _shipped("fig2_power_cycles")
    for lab, tab in stacks.items():
        assert tab["cycles"] == 2 and len(tab["boundaries_s"]) == 3
        assert tab["boundaries_s"] == sorted(tab["boundaries_s"]) and tab["boundaries_s"][0] >= 1.0
        # physics: a hop cycle averages less thrust than the weight (the ground carries the rest)
        # and less power than the plant's 50 W hover
        assert all(_finite(f) and 0.2 < f < 1.0 for f in tab["cycle_thrust_ratio"])
        assert all(_finite(p) and 2.0 < p < 50.0 for p in tab["cycle_power_w"])
        if _same_controller(res, shipped, lab):
            # the same protocol, seed and controller as the shipped record (which starts at 2 s): a
            # cycle that starts where one of the record's starts is the same cycle of the same
            # deterministic run and matches it to 1 %; an earlier one (the drop's transient) lies
            # within 20 % of the record's mean power and 10 % of its mean F_z/(m g)
            ref = shipped["data"]["stacks"][lab]
            p_ref = sum(ref["cycle_power_w"]) / len(ref["cycle_power_w"])
            f_ref = sum(ref["cycle_thrust_ratio"]) / len(ref["cycle_thrust_ratio"])
            matched = 0
            for i, (p, f) in enumerate(zip(tab["cycle_power_w"], tab["cycle_thrust_ratio"])):
                j = next((k for k, b in enumerate(ref["boundaries_s"][:-1]) if abs(b - tab["boundaries_s"][i]) < 1e-6), None)
                if j is not None:
                    matched += 1
                    assert abs(p / ref["cycle_power_w"][j] - 1) < 0.01, (lab, i, p, ref["cycle_power_w"][j])
                    assert abs(f / ref["cycle_thrust_ratio"][j] - 1) < 0.01, (lab, i, f, ref["cycle_thrust_ratio"][j])
                else:
                    assert abs(p / p_ref - 1) < 0.20, (lab, tab["cycle_power_w"], p_ref)
                    assert abs(f / f_ref - 1) < 0.10, (lab, tab["cycle_thrust_ratio"], f_ref)
            assert matched >= 1, (lab, tab["boundaries_s"], ref["boundaries_s"])
    assert len(res["comparisons"]) == 6  # power and thrust per stack, two reductions
    assert (out / "fig2_ppo.npz").is_file() and (out / "fig2_pid.npz").is_file()


def test_fig3_descent_velocity(runner):
    res, out = runner("fig3_descent_velocity")
    _check_common(res, out, "fig3_descent_velocity")
    shipped = _shipped("fig3_descent_velocity")
    assert [c["quantity"] for c in res["comparisons"]] == [
        "PPO touchdown v_z",
        "PID touchdown v_z",
        "touchdown kinetic-energy ratio PPO/PID",
    ]  # no identity rows
    g_h = 9.81 * 0.01 / 8  # one physics substep of gravity
    for lab, tab in res["data"]["stacks"].items():
        assert tab["n"] == 2 and len(tab["v_mean"]) == len(tab["phase"]) == 101
        assert tab["phase"][0] == 0.0 and tab["phase"][-1] == 1.0
        assert tab["touchdown_read"] == "first contact substep"
        v_td, _ = tab["v_touchdown_mps"]
        # thrust only brakes the fall: free fall from the apex is at least as fast, to within the one
        # substep the body falls on after the foot meets the ground
        assert tab["ballistic_v_mps"][0] <= v_td + g_h, (lab, tab["ballistic_v_mps"], v_td)
        assert abs(tab["v_mean"][0]) < 0.05  # the phase axis starts at the apex (v_z = 0 within g dt / 2)
        if _same_controller(res, shipped, lab):
            # the shipped ten cycles of the same protocol (PPO -3.64, PID -3.50 m/s, SD 0.02-0.04;
            # touchdown at 95 % of the way to maximum compression): the first two within 0.15 m/s
            ref = shipped["data"]["stacks"][lab]
            assert abs(v_td - ref["v_touchdown_mps"][0]) < 0.15, (lab, v_td, ref["v_touchdown_mps"])
            assert abs(tab["touchdown_phase"][0] - ref["touchdown_phase"][0]) < 0.02, (lab, tab["touchdown_phase"])


def test_fig4_apex_tracking(runner):
    res, out = runner("fig4_apex_tracking")
    _check_common(res, out, "fig4_apex_tracking")
    for lab, rows in res["data"]["stacks"].items():
        assert [r["height_m"] for r in rows] == [0.8, 1.0, 1.2, 1.4]
        for r in rows:
            assert 1 <= r["n"] <= 2 and len(r["apexes_m"]) == r["n"]
            # every apex within the sustained-hopping tolerance (0.25 m) of its command: the shipped
            # 20-apex means lie within 0.13 m (PPO) and 0.10 m (PID) of theirs
            assert all(abs(z - r["height_m"]) < 0.25 for z in r["apexes_m"]), (lab, r)
        # the apex follows the command: each 0.2 m step of the command raises the mean apex by
        # more than 0.1 m (shipped: 0.16-0.18 m for PPO, 0.17-0.28 m for PID); for PPO only within
        # the commanded apexes it was trained on (1.0-1.5 m, §II-L): at 0.8 m it overshoots
        means = [sum(r["apexes_m"]) / r["n"] for r in rows]
        if lab == "PPO":
            means = [m for m, r in zip(means, rows) if r["height_m"] >= 1.0]
        assert all(b - a > 0.1 for a, b in zip(means, means[1:])), (lab, means)
    assert sum(c["quantity"].startswith("PPO apex at") for c in res["comparisons"]) == 4


def test_fig5_landing(runner):
    res, out = runner("fig5_landing")
    _check_common(res, out, "fig5_landing")
    trials = res["data"]["trials"]
    assert len(trials) == 2
    for lab, per_h in trials.items():
        assert list(per_h) == ["0.8", "1.0", "1.2", "1.4"]
        errs = []
        for h, tr in per_h.items():
            assert len(tr) == 3
            for t in tr:
                if t["error_m"] is not None:
                    assert abs(math.hypot(t["dx_m"], t["dy_m"]) - t["error_m"]) < 1e-9
                    errs.append(t["error_m"])
        # the shipped 80 trials per stack: largest error 0.37 m (PPO) and 0.25 m (PID), medians per
        # height 0.08-0.18 m; the paper's errors reach 0.40 m
        assert len(errs) >= 10 and all(0.0 <= e < 0.4 for e in errs), (lab, errs)
        assert sorted(errs)[len(errs) // 2] < 0.2, (lab, errs)
    assert res["config"]["randomize_actuation"] is True
    assert (out / "fig6_landing_error.png").is_file()


def test_fig7_endurance(runner):
    res, out = runner("fig7_endurance")
    _check_common(res, out, "fig7_endurance")
    cond = res["data"]["conditions"]
    assert list(cond) == ["ppo-hop", "ppo-hop-adapt", "pid-hop", "pid-hover"]
    assert cond["ppo-hop-adapt"]["controller"].startswith("adapt:ppo:")
    from warphop.power.plant import load_plant_spec

    import numpy as np

    spec = load_plant_spec()
    e_cap, ocv = spec.battery_capacity_wh, spec.ocv_table()
    shipped = _shipped("fig7_endurance")["data"]["conditions"]
    for c, r in cond.items():
        assert r["soc0"] == 0.01 and 0 < r["simulated_s"] <= 20.0 + 1e-6
        assert _finite(r["endurance_min"]) and r["endurance_min"] > 0
        assert r["final_soc"] <= r["soc0"]
        assert 0.7 < r["thrust_derating_final"] <= 1.0
        assert len(r["envelope"]["v_mid"]) == len(r["envelope"]["t_min"])
        # energy balance of the plant (d soc/dt = -OCV I / E_cap, terminal power V I = (OCV - R I) I):
        # the terminal energy is at most the charge spent, and above 60 % of it at these currents
        spent = e_cap * (r["soc0"] - r["final_soc"])
        assert _finite(r["energy_wh"]) and 0.6 * spent < r["energy_wh"] <= spent * (1 + 1e-3), (c, r["energy_wh"], spent)
        # under load the terminal voltage stays below the open-circuit voltage of the charge it
        # started with (3.34 V at soc 0.01); above 2.5 V (a choice; the shipped runs end at 2.64-3.27 V)
        ocv0 = float(np.interp(r["soc0"], np.linspace(0.0, 1.0, len(ocv)), ocv))
        assert _finite(r["end_voltage_v"]) and 2.5 < r["end_voltage_v"] < ocv0, (c, r["end_voltage_v"], ocv0)
        # the PID's mean power within 15 % of the shipped full-battery run of the same condition
        # (PID hop about 13 W, hover about 49 W); not the PPO hop's: its gait breaks down as the
        # battery sags (docs/ppo.md, the shipped policy's endurance), so on an almost empty battery
        # it is not the full-battery run's
        if c in shipped and not c.startswith("ppo-hop"):
            assert abs(r["mean_power_w"] / shipped[c]["mean_power_w"] - 1) < 0.15, (c, r["mean_power_w"])
    # an almost empty battery: hover (the plant's calibrated 50 W) fails first, and within seconds
    assert cond["pid-hover"]["failed"] and cond["pid-hover"]["endurance_min"] < cond["pid-hop"]["endurance_min"]
    assert abs(cond["pid-hover"]["mean_power_w"] / 50.0 - 1) < 0.10


def test_fig7_adapt_options_reach_the_adapted_condition_and_a_bad_one_is_refused_naming_it(tmp_path):
    from warphop.controllers import ControllerSpecError

    sys.path.insert(0, str(EXP))
    try:
        fig7 = importlib.import_module("fig7_endurance")
        common = ["--test", "--no-progress", "--conditions", "ppo-hop-adapt", "--runs", "1", "--max-min", "0.05"]
        assert fig7.main([*common, "--out-dir", str(tmp_path / "a"), "--adapt-options", "ki=0.1"]) == 0
        res = json.loads((tmp_path / "a" / "fig7_endurance.json").read_text())
        assert res["data"]["conditions"]["ppo-hop-adapt"]["controller"].startswith("adapt:ki=0.1:ppo:")
        with pytest.raises(ControllerSpecError, match="'kp=0.1' is not one of"):
            fig7.main([*common, "--out-dir", str(tmp_path / "b"), "--adapt-options", "kp=0.1"])
    finally:
        sys.path.remove(str(EXP))


def test_fig7_derating_matches_the_plant():
    """The derating table is the plant's steady-state thrust ratio: 1 at full charge, falling with soc."""
    sys.path.insert(0, str(EXP))
    try:
        fig7 = importlib.import_module("fig7_endurance")
        from warphop.power.plant import load_plant_spec

        soc, d = fig7.derating_table(load_plant_spec(), n=11)
    finally:
        sys.path.remove(str(EXP))
    assert abs(d[-1] - 1.0) < 1e-9 and all(b >= a for a, b in zip(d, d[1:]))
    assert 0.7 < d[0] < 0.9


def test_fig8_reward_ablation(runner):
    res, out = runner("fig8_reward_ablation")
    _check_common(res, out, "fig8_reward_ablation")
    runs = res["data"]["runs"]
    assert sorted((r["variant"], r["seed"]) for r in runs) == sorted(
        (v, s) for v in ("full", "no_energy", "no_efficiency") for s in (42, 43)
    )
    for r in runs:
        assert _finite(r["eval"]["dz_steady_m"]) and r["eval"]["dz_steady_m"] >= 0
        assert r["overrides"]["max_iterations"] == 1 and r["overrides"]["num_envs"] == 8
        assert len(r["eval"]["t"]) == len(r["eval"]["z"])
    assert set(res["data"]["medians_m"]) == {"full", "no_energy", "no_efficiency"}
    # the intermediate checkpoint (iteration 0: the behaviour-cloned start) is evaluated too
    assert all([c["iteration"] for c in r["checkpoints"]] == [0] for r in runs)
    assert set(res["data"]["medians_by_iteration_m"]["full"]) == {"0"}
    assert res["config"]["backend"] == "sequential"
    assert (runner.base / "ablation_runs" / "full_s42" / "policy.pt").is_file()


def test_a_retrained_ablation_run_keeps_no_checkpoint_of_the_old_run(tmp_path):
    """A run folder left by a longer, older training (model_50.pt) is emptied of training outputs
    before the run is retrained, so the checkpoint evaluation cannot pick up a stale file; files
    that are not training outputs stay."""
    sys.path.insert(0, str(EXP))
    try:
        ablation = importlib.import_module("_ablation")
    finally:
        sys.path.remove(str(EXP))
    run = tmp_path / "full_s42"
    run.mkdir()
    for name in (
        "model_0.pt",
        "model_50.pt",
        "policy.pt",
        "config.json",
        "sweep_job.json",
        "history.jsonl",
        "events.out.tfevents.1.vm.2.0",
        "notes.txt",
    ):
        (run / name).write_text("old")
    ablation.clear_run(run)
    assert sorted(f.name for f in run.iterdir()) == ["notes.txt"]
    ablation.clear_run(tmp_path / "new_s1")
    assert (tmp_path / "new_s1").is_dir()


def test_jobs_of_one_run_folder_wait_for_each_other_and_run_folders_are_absolute(tmp_path):
    """Two jobs of one run folder (the same variant and seed twice, or Fig. 9 and Table IV at once)
    hold its lock one after the other; a relative run folder is refused (in a Ray worker it would
    resolve against the worker's copy of experiments/)."""
    import threading

    sys.path.insert(0, str(EXP))
    try:
        ablation = importlib.import_module("_ablation")
    finally:
        sys.path.remove(str(EXP))
    run = tmp_path / "full_s42"
    first_in, release, second_in = threading.Event(), threading.Event(), threading.Event()

    def first():
        with ablation.run_lock(run):
            first_in.set()
            release.wait(10)

    def second():
        first_in.wait(10)
        with ablation.run_lock(run):
            second_in.set()

    threads = [threading.Thread(target=first), threading.Thread(target=second)]
    for t in threads:
        t.start()
    assert first_in.wait(10) and not second_in.wait(0.3)  # the second job waits ...
    release.set()
    assert second_in.wait(10)  # ... until the first is done
    for t in threads:
        t.join(10)
    assert run.is_dir()
    with pytest.raises(ValueError, match="absolute"):
        ablation.train_and_evaluate("full", 42, "out/experiments/ablation_runs/full_s42")


def test_an_interrupted_retrain_is_not_taken_for_a_finished_run(tmp_path):
    """The finished run's config is the one its completion marker recorded; an old marker without
    one counts only if config.json is not newer (an interrupted retrain writes config.json first)."""
    import dataclasses
    import os

    from warphop.rl.config import preset

    sys.path.insert(0, str(EXP))
    try:
        ablation = importlib.import_module("_ablation")
    finally:
        sys.path.remove(str(EXP))
    cfg = preset("cpu", seed=42)
    other = preset("cpu", seed=42, max_iterations=60)
    run = tmp_path / "full_s42"
    run.mkdir()
    marker, cj = run / "sweep_job.json", run / "config.json"
    marker.write_text(json.dumps({"job": {}, "record": {}, "train": dataclasses.asdict(cfg)}))
    assert ablation._same_config(run, cfg) and not ablation._same_config(run, other)
    # an old-format marker (no config) with an older run's config.json: reused only when it matches
    marker.write_text(json.dumps({"job": {}, "record": {}}))
    cj.write_text(json.dumps({"train": dataclasses.asdict(other)}))
    os.utime(cj, (1_000_000, 1_000_000))
    assert ablation._same_config(run, other)
    # ... and a retrain of the new config that was killed after writing config.json is not finished
    cj.write_text(json.dumps({"train": dataclasses.asdict(cfg)}))
    os.utime(marker, (1_000_000, 1_000_000))
    assert not ablation._same_config(run, cfg)


def test_table4_power_proxy_reuses_the_full_runs(runner):
    runner("fig8_reward_ablation")
    res, out = runner("table4_power_proxy")
    _check_common(res, out, "table4_power_proxy")
    runs = res["data"]["runs"]
    assert len(runs) == 4
    assert all(r["reused"] for r in runs if r["variant"] == "full")  # trained once, by fig8
    assert not any(r["reused"] for r in runs if r["variant"] == "power_proxy")
    tab = res["data"]["table"]
    for v in ("full", "power_proxy"):
        assert tab[v]["n"] == 2 and 0 <= tab[v]["sustained"] <= 2
        assert _finite(tab[v]["energy_est_j"]) and tab[v]["energy_est_j"] > 0
    assert len(res["comparisons"]) == 8


# what legitimately differs between two sweeps of the same jobs: timings, where the runs and the
# command went, which backend ran them, whether a finished run was reused
_NOT_COMPARED = {"command", "backend", "runs_dir", "reused", "train_wall_s", "wall_time_s"}


def _differences(a, b, where="") -> list[str]:
    """Field-by-field differences of two JSON values (exact: floats equal, NaN equals NaN)."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = [f"{where}.{k}: only in one" for k in sorted(set(a) ^ set(b)) if k not in _NOT_COMPARED]
        for k in sorted(set(a) & set(b) - _NOT_COMPARED):
            out += _differences(a[k], b[k], f"{where}.{k}")
        return out
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{where}: {len(a)} vs {len(b)} items"]
        return [d for i, (x, y) in enumerate(zip(a, b)) for d in _differences(x, y, f"{where}[{i}]")]
    if isinstance(a, float) and isinstance(b, float) and a != a and b != b:
        return []
    return [] if type(a) is type(b) and a == b else [f"{where}: {a!r} vs {b!r}"]


def test_fig8_on_a_two_worker_ray_cluster_matches_the_sequential_sweep(runner, tmp_path):
    """Fig. 9's --test sweep (3 variants x 2 seeds) through a real local Ray cluster of 2 CPUs: the
    jobs train and evaluate in Ray worker processes that import the job function from the shipped
    copy of experiments/, into fresh run folders, and the result equals the sequential sweep's
    field by field; only the fields in _NOT_COMPARED may differ."""
    ray = pytest.importorskip("ray", reason="Ray is not installed (pip install -e .[sweep]; make test installs it)")
    seq, _ = runner("fig8_reward_ablation")  # the sequential sweep, in this process
    sweep = importlib.import_module("_sweep")  # the runner fixture put experiments/ on sys.path
    fig8 = importlib.import_module("fig8_reward_ablation")
    out, runs = tmp_path / "fig8_ray", tmp_path / "runs"
    ray.init(num_cpus=2, runtime_env=sweep.runtime_env(), include_dashboard=False)
    try:
        assert ray.cluster_resources()["CPU"] == 2
        assert fig8.main(["--test", "--out-dir", str(out), "--no-progress", "--runs-dir", str(runs), "--backend", "ray"]) == 0
    finally:
        ray.shutdown()
    res = json.loads((out / "fig8_reward_ablation.json").read_text())
    assert res["config"]["backend"] == "ray (local)"
    assert len(res["data"]["runs"]) == 6 and not any(r["reused"] for r in res["data"]["runs"])
    # every run was trained in a Ray worker, not here, and by more than one worker: tensorboard
    # names its event file events.out.tfevents.<time>.<host>.<pid>.<n> after the training process
    pids = {int(f.name.split(".")[-2]) for f in runs.glob("*/events.out.tfevents.*")}
    assert len(list(runs.glob("*/policy.pt"))) == 6 and len(pids) >= 2 and os.getpid() not in pids, pids
    assert _differences(res, seq) == []


def test_fig9_estimator(runner):
    res, out = runner("fig9_estimator")
    _check_common(res, out, "fig9_estimator")
    h = res["data"]["heldout"]
    assert h["history_aware"]["n"] == 200
    for k in ("history_aware", "static_d1", "static_d4"):
        assert _finite(h[k]["mae"]) and 0 < h[k]["mae"] < h[k]["rmse"] + 1e-9
    # the paper's ordering (Fig. 10(C)), which the shipped result reproduces (0.95 < 1.47 < 5.05 W):
    # the history-aware estimator beats the static quartic, which beats the static linear map
    assert h["history_aware"]["mae"] < h["static_d4"]["mae"] < h["static_d1"]["mae"], h
    assert h["history_aware"]["mae"] < 2.0 and h["history_aware"]["r2"] > 0.9, h["history_aware"]  # paper 1.61 W
    assert (out / "fig9.json").is_file()


def test_headline_compare(runner):
    res, out = runner("headline_compare")
    _check_common(res, out, "headline_compare")
    rows = res["data"]["controllers"]
    assert "pid" in rows and len(rows) >= 2
    shipped = _shipped("headline_compare")["data"]["controllers"]
    for spec, r in rows.items():
        # between the idle rotors and the plant's 50 W hover (3 s are too short for whole cycles)
        assert _finite(r["cycle_power_mean"]) and 2.0 < r["cycle_power_mean"] < 50.0, (spec, r["cycle_power_mean"])
        if spec in shipped:  # the shipped comparison: every start at 1.2 m sustained, within 0.04 m
            assert shipped[spec]["per_target"]["1.20"]["sustained_fraction"] == 1.0
            assert r["sustained_fraction"] == 1.0 and r["apex_error_mean"] < 0.1, (spec, r)
    assert (out / "compare.json").is_file() and (out / "compare.csv").is_file()


def test_report_from_existing(runner, tmp_path):
    from warphop import report
    from warphop.cli import main

    for name in report.NAMES:
        runner(name)
    out = tmp_path / "REPORT.md"
    assert main(["report", "--from-existing", "--results-dir", str(runner.base), "--out", str(out)]) == 0
    text = out.read_text()
    for _, ref, title, _, _ in report.EXPERIMENTS:
        assert f"## {ref}: {title}" in text
    for paper_number in ("11.27", "16.26", "0.781", "18.16", "24.78", "1.61"):
        assert paper_number in text
    assert "python experiments/fig2_power_cycles.py" in text
    assert "Not available" not in text
    assert "![fig2_power_cycles.png](" in text
    # every table row has the same number of cells as its header (no stray | from the text)
    for block in text.split("\n\n"):
        rows = [ln for ln in block.splitlines() if ln.startswith("|")]
        if rows:
            n = rows[0].replace("\\|", "").count("|")
            assert all(r.replace("\\|", "").count("|") == n for r in rows), block[:200]


def test_report_marks_missing_results(tmp_path):
    from warphop.report import write_report

    loaded = write_report(tmp_path / "none", tmp_path / "R.md", pathlib.Path(ROOT))
    assert all(v is None for v in loaded.values())
    assert "Not available" in (tmp_path / "R.md").read_text()


def test_verdict():
    from warphop.report import verdict

    assert verdict(11.27, 11.5) == "agrees"
    assert verdict(11.27, 14.0) == "close"
    assert verdict(0.287, 0.44) == "differs"
    assert verdict([0.852, 0.021], [0.86, 0.02]) == "agrees"
    assert verdict("5/5", "5/5") == "agrees" and verdict("0/5", "2/5") == "differs"
    assert verdict(None, 1.0) == "(no paper number)" and verdict(1.0, None) == "missing"
    assert verdict(0.852, 0.90, tol=0.03) == "close" and verdict(0.852, 0.87, tol=0.03) == "agrees"
    assert verdict(0.852, 1.0, tol=0.03) == "differs"
    assert verdict(0.055, 0.04, bound="upper") == "agrees" and verdict(0.055, 0.09, bound="upper") == "differs"


# ---- the sweep runner ---------------------------------------------------------------------------


def _square(x, y=1):
    return x * x + y


@pytest.fixture()
def sweep():
    sys.path.insert(0, str(EXP))
    try:
        yield importlib.import_module("_sweep")
    finally:
        sys.path.remove(str(EXP))


def test_sweep_sequential_without_ray(sweep, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    seen = []
    res, backend = sweep.run_jobs(_square, [{"x": 2}, {"x": 3, "y": 0}], progress=lambda k, n: seen.append((k, n)))
    assert res == [5, 9] and backend == "sequential" and seen == [(1, 2), (2, 2)]
    with pytest.raises(RuntimeError, match="pip install -e .\\[sweep\\]"):
        sweep.run_jobs(_square, [{"x": 1}], backend="ray")
    with pytest.raises(RuntimeError, match="Ray is not installed"):
        sweep.run_jobs(_square, [{"x": 1}], address="ray://head:10001")


def _fake_ray(calls):
    """Just enough of Ray's API (init / remote / wait / get / shutdown), finishing jobs in reverse order."""
    ray = types.ModuleType("ray")
    state = {"up": False}

    class Ref:
        def __init__(self, value):
            self.value = value

    def init(address=None, runtime_env=None, **kw):
        calls.append(("init", address, runtime_env))
        state["up"] = True

    def remote(num_cpus=1):
        calls.append(("remote", num_cpus))

        def wrap(fn):
            return types.SimpleNamespace(remote=lambda **kw: Ref(fn(**kw)))

        return wrap

    def wait(refs, num_returns=1):
        return refs[-num_returns:], refs[:-num_returns]

    ray.init = init
    ray.is_initialized = lambda: state["up"]
    ray.remote = remote
    ray.wait = wait
    ray.get = lambda ref: ref.value
    ray.shutdown = lambda: (calls.append(("shutdown",)), state.update(up=False))
    return ray


def test_sweep_ray_local_and_cluster(sweep, monkeypatch):
    calls = []
    monkeypatch.setitem(sys.modules, "ray", _fake_ray(calls))
    jobs = [{"x": i} for i in range(4)]
    res, backend = sweep.run_jobs(_square, jobs, cpus_per_job=2)
    assert res == [1, 2, 5, 10]  # job order, although they finished in reverse
    assert backend == "ray (local)"
    init = next(c for c in calls if c[0] == "init")
    assert init[1] is None and pathlib.Path(init[2]["working_dir"]) == EXP
    assert ("remote", 2) in calls and calls[-1] == ("shutdown",)
    calls.clear()
    res, backend = sweep.run_jobs(_square, jobs[:2], address="ray://head:10001")
    assert res == [1, 2] and backend == "ray (ray://head:10001)"
    assert next(c for c in calls if c[0] == "init")[1] == "ray://head:10001"
    res, backend = sweep.run_jobs(_square, jobs[:1], backend="sequential")
    assert backend == "sequential"


def test_ppo_levers_arms_start_from_one_actor_and_record_every_iteration(runner):
    import torch

    from warphop.rl.checkpoint import load_checkpoint

    res, out = runner("ppo_levers")
    arms = [r["arm"] for r in res["rows"]]
    assert len(arms) == 2
    first = [load_checkpoint(out / "runs" / f"{a}_s42" / "model_0.pt")["actor_state_dict"] for a in arms]
    clone = load_checkpoint(ROOT + "/assets/policy/pid_clone.pt")["actor_state_dict"]
    for sd in first:  # model_0 follows a critic-only update: every arm still holds the clone's actor
        assert all(torch.equal(sd[k], clone[k]) for k in clone if not k.startswith("distribution"))
    lines = (out / "ppo_levers.csv").read_text().splitlines()
    assert len(lines) == 1 + 2 * 2 and "reward_per_s/air_power" in lines[0]  # 2 arms x 2 iterations


def test_ppo_update_check_scores_on_common_random_numbers():
    sys.path.insert(0, str(EXP))
    try:
        import ppo_update_check as U
    finally:
        sys.path.remove(str(EXP))
    from warphop.rl.policy import load_actor_model

    actor, _ = load_actor_model(ROOT + "/assets/policy/pid_clone.pt")
    a = U.score(actor, 0.05, env_seed=7, num_envs=8, steps=40, noise_seed=7)
    b = U.score(actor, 0.05, env_seed=7, num_envs=8, steps=40, noise_seed=7)
    c = U.score(actor, 0.05, env_seed=7, num_envs=8, steps=40, noise_seed=8)
    assert a == b  # the same actor on the same numbers scores the same: differences are the update's
    assert a["reward_per_s"] != c["reward_per_s"]
    assert abs(sum(a["terms"].values()) - a["reward_per_s"]) < 1e-9


def test_apg_levers_arms_share_their_start_and_validate_on_one_batch(runner):
    res, out = runner("apg_levers")
    arms = res["arms"]
    assert [a["arm"] for a in arms] == ["adam_lr1e-4", "trust_collective"]
    first = [next(r for r in a["history"] if "val_power_W" in r) for a in arms]
    # the first validation follows a critic-only window: both arms still hold the clone's actor
    assert first[0]["val_power_W"] == first[1]["val_power_W"] > 0
    last = [[r for r in a["history"] if "val_power_W" in r][-1] for a in arms]
    assert last[0]["val_power_W"] != last[1]["val_power_W"]  # the actors moved, differently
    lines = (out / "apg_levers.csv").read_text().splitlines()
    assert len(lines) == 1 + sum(len([r for r in a["history"] if "val_power_W" in r]) for a in arms)


def test_apg_gradients_match_finite_differences_on_short_windows(runner):
    res, out = runner("apg_gradients")
    assert [r["horizon"] for r in res["rows"]] == [4, 8]
    for r in res["rows"]:
        assert r["fd_ratio"]["0.001"] == pytest.approx(1.0, abs=0.05)  # the simulator's derivative is exact
        assert r["grad_norm_min"] <= r["grad_norm"] <= r["grad_norm_max"] and r["rel_spread"] >= 0
        assert 0 < r["time_warp_backward_s"] < r["time_backward_s"]  # the adjoint launches were timed
    assert (out / "apg_gradients.png").stat().st_size > 0


def test_apg_vs_ppo_starts_both_learners_from_one_clone_and_compares_at_equal_wall_time(runner):
    res, out = runner("apg_vs_ppo")
    assert res["ppo_label"] == "PPO (collective)"  # the default recipe, from the PID clone as APG's defaults
    ppo, apg = res["curves"][res["ppo_label"]], res["curves"]["APG"]
    assert ppo[0]["checkpoint"] == apg[0]["checkpoint"] == "model_0.pt"
    # model_0 of both runs is the PID clone's actor: the same protocol scores them identically
    for key in ("sustained_fraction", "apex_error_mean", "cycle_power_mean"):
        assert ppo[0][key] == apg[0][key]
    assert ppo[0]["cycle_power_mean"] > 0
    for rows in (ppo, apg):
        assert [r["wall_s"] for r in rows] == sorted(r["wall_s"] for r in rows)
    for label, best in res["at_equal_wall"].items():
        picked = next(r for r in res["curves"][label] if r["checkpoint"] == best["checkpoint"])
        assert picked["wall_s"] <= res["equal_wall_s"] + 1e-9
    assert res["reference"]["pid_W"] > 0 and (out / "apg_vs_ppo.png").stat().st_size > 0


def test_apg_vs_ppo_places_checkpoints_of_resumed_runs_at_the_segments_wall_time(runner):
    """A record whose history has no per-iteration clock, in two ``--resume`` segments (80
    iterations in 1600 s, then 40 in 400 s): a checkpoint of the second segment lies after the whole
    first one, at the second's pace; a history clock is read as it is."""
    mod = importlib.import_module("apg_vs_ppo")
    ppo = {
        "wall_time_s": 400.0,  # the last segment's, as a resumed run records it
        "history": [{"iteration": i} for i in range(120)],
        "segments": [{"iterations": [0, 79], "wall_s": 1600.0}, {"iterations": [80, 119], "wall_s": 400.0}],
    }
    assert mod.checkpoint_wall(ppo, 0) == 0.0
    assert mod.checkpoint_wall(ppo, 40) == pytest.approx(800.0)
    assert mod.checkpoint_wall(ppo, 80) == pytest.approx(1600.0)
    assert mod.checkpoint_wall(ppo, 100) == pytest.approx(1800.0)
    assert mod.checkpoint_wall(ppo, 120) == pytest.approx(2000.0)
    apg = {"wall_time_s": 9.0, "history": [{"iteration": i, "wall_s": 2.0 * i + 1} for i in range(10)]}
    assert mod.checkpoint_wall(apg, 5) == 9.0


def test_derating_robustness_every_controller_hops_at_unit_effectiveness_and_none_at_two_thirds_thrust(runner):
    """experiments/derating_robustness.py --test: at eta = 1 every hopper of every controller is
    still hopping after 6 s; with thrust and torques divided by 1.5 none reaches the 1.2 m command
    after t = 2 s, so each fails at the 2 s mark."""
    res, out = runner("derating_robustness")
    assert res["name"] == "derating_robustness" and res["mode"] == "test"
    assert (out / "derating_robustness.png").stat().st_size > 0
    assert set(res["rows"]) == set(res["controllers"]) and len(res["rows"]) >= 3
    assert not any(v.startswith("ppo:/") for v in res["controllers"].values())  # relative paths only
    for rows in res["rows"].values():
        by_eta = {r["eta"]: r for r in rows}
        assert by_eta[1.0]["hopping_fraction"] == 1.0 and by_eta[1.0]["failure_s"] == [None] * 4
        assert by_eta[1.5]["hopping_fraction"] == 0.0 and all(f == 2.0 for f in by_eta[1.5]["failure_s"])


def test_derating_robustness_two_thirds_torque_alone_keeps_the_pid_hopping_where_two_thirds_thrust_alone_drops_it(tmp_path):
    """--derate splits the battery's weakening: with the torques divided by 1.5 (thrust nominal) the
    hand-tuned PID still reaches the command for 6 s, with the thrust divided by 1.5 (torques
    nominal) it does not; each run records which channel it derated."""
    import torch

    threads = torch.get_num_threads()  # the script sets 1 thread; give later tests theirs back
    sys.path.insert(0, str(EXP))
    try:
        mod = importlib.import_module("derating_robustness")
        res = {}
        for derate in ("torque", "thrust"):
            out = tmp_path / derate
            argv = ["--test", "--out-dir", str(out), "--no-progress", "--only-extra", "--extra", "pid", "--etas", "1.5"]
            argv += ["--derate", derate]
            assert mod.main(argv) == 0
            res[derate] = json.loads((out / "derating_robustness.json").read_text())
    finally:
        sys.path.remove(str(EXP))
        torch.set_num_threads(threads)
    assert [res[d]["config"]["derate"] for d in ("torque", "thrust")] == ["torque", "thrust"]
    assert res["torque"]["rows"]["pid"][0]["hopping_fraction"] == 1.0
    assert res["thrust"]["rows"]["pid"][0]["hopping_fraction"] == 0.0


def test_reward_rates_a_pid_acting_from_the_simulator_drives_its_motors_and_its_terms_sum_to_its_rate(runner):
    """experiments/reward_rates.py --test (``fixed_set_reward`` with a PID teacher): every
    controller stays alive for the 0.5 s at difficulty 0, each row's per-term rates sum to its total
    rate, and the hand-tuned PID's commands reach the motors: its estimated power is several times
    that of the same resets with every motor off (the estimator's idle draw, about 1 W)."""
    import torch

    from warphop.rl.evaluate import fixed_set_reward

    res, out = runner("reward_rates")
    assert (out / "reward_rates.png").stat().st_size > 0
    rows = {r["label"]: r for r in res["rows"]}
    for r in rows.values():
        assert r["alive_fraction"] == 1.0
        assert sum(r["terms"].values()) == pytest.approx(r["reward_per_s"], rel=1e-9)
    steps = int(round(res["duration_s"] * 100))
    off = fixed_set_reward(lambda obs: -torch.ones(obs.batch_size[0], 4), res["seed"], res["num_envs"], steps=steps)
    assert rows["PID (hand-tuned)"]["power_hat_W"] > 3.0 * off["power_hat_W"]


def test_pid_burst_search_best_is_the_least_power_feasible_draw_and_one_seed_repeats_it(runner, tmp_path):
    """experiments/pid_burst_search.py --test: every draw has the burst shape (full-duty stance, the
    contact band raised, the 5 mm hysteresis); the best is the feasible draw of least power; the
    gains file it writes loads as the PID and holds the best draw's gains; a second run with the
    same seed repeats every draw's score."""
    from warphop.pid.config import load_gains

    res, out = runner("pid_burst_search")
    assert res["name"] == "pid_burst_search" and (out / "pid_burst_search.png").stat().st_size > 0
    draws = res["draws"]
    assert len(draws) == res["config"]["global"] + res["config"]["rounds"] * res["config"]["local"]
    for d in draws:
        g = d["gains"]
        assert g["stance_u"] == 1.0 and g["contact_off_z"] == pytest.approx(g["contact_on_z"] + 0.005)
        assert 0.30 <= g["contact_on_z"] <= 0.37 and g["pulse_max_s"] >= g["pulse_s"]
    ok = [d for d in draws if d["feasible"]]
    if ok:
        assert res["best"]["power_w"] == min(d["power_w"] for d in ok)
    sys.path.insert(0, str(EXP))
    try:
        mod = importlib.import_module("pid_burst_search")
        gains = tmp_path / "g.json"
        assert mod.main(["--test", "--out-dir", str(tmp_path), "--no-progress", "--gains-out", str(gains)]) == 0
    finally:
        sys.path.remove(str(EXP))
    again = json.loads((tmp_path / "pid_burst_search.json").read_text())
    assert [d["power_w"] for d in again["draws"]] == [d["power_w"] for d in draws]
    if ok:
        cfg = load_gains(gains)
        assert all(getattr(cfg, k) == pytest.approx(v) for k, v in res["best"]["gains"].items())
