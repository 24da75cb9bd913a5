"""``warphop pid-tune``: a tiny run lowers the loss and writes a gains file that
``--controller pid:FILE`` loads; bad input fails with exit code 2; the shipped tuned gains load."""

import json
import os

import numpy as np
import pytest

from conftest import ROOT
from warphop.cli import main as cli_main
from warphop.pid.config import GAIN_KEYS, PIDConfig, load_gains
from warphop.pid.controller import controller_from_spec
from warphop.pid.tune import TUNED_KEYS, LogGains, TuneConfig, bench, evaluate, sample_batch, select_gains, tune

SHIPPED = os.path.join(ROOT, "assets", "pid_tuned.json")


def test_a_tiny_tuning_run_lowers_the_loss():
    """One fixed batch, so the iterations are comparable: the optimised (relaxed) loss falls."""
    res = tune(TuneConfig(iters=6, num_envs=16, horizon=2.0, resample=False, lr=0.05, select_every=0))
    loss = [h["loss_relaxed"] for h in res["history"]]
    assert loss[-1] < loss[0] and min(loss[1:]) < 0.9 * loss[0], loss
    tuned = res["config"]
    assert any(getattr(tuned, k) != getattr(PIDConfig(), k) for k in TUNED_KEYS)
    for k in set(GAIN_KEYS) - set(TUNED_KEYS):  # untuned gains stay the paper's
        assert getattr(tuned, k) == getattr(PIDConfig(), k), k


def test_selection_keeps_the_least_energy_among_gains_that_track_the_apex_as_well():
    """The rule of ``TuneConfig.select_every``, checked against an independent evaluation: the
    chosen candidate tracks the apex and survives no worse than the initial gains, and no such
    candidate uses less energy per hop; a candidate that saves energy by hopping lower is refused."""
    init = PIDConfig()
    cands = [
        (0, init),
        (1, PIDConfig(pulse_u=0.75)),  # weaker pulse: less energy, apexes fall short
        (2, PIDConfig(aerial_u=0.13)),
        (3, PIDConfig(pulse_u=0.95)),
    ]  # stronger pulse: more energy
    cfg = TuneConfig(val_envs=16, eval_duration=4.0, val_seed=123)
    chosen, sel = select_gains(cands, init, cfg)
    ev = evaluate({"init": init} | {f"c{k}": c for k, c in cands}, TuneConfig(eval_envs=16, eval_duration=4.0, eval_seed=123))[
        "controllers"
    ]
    ref = ev["init"]
    feasible = [
        k for k, _ in cands if ev[f"c{k}"]["apex_mae_m"] <= ref["apex_mae_m"] and ev[f"c{k}"]["fail_rate"] <= ref["fail_rate"]
    ]
    assert 1 not in feasible  # the low pulse is refused, though it is the cheapest
    assert ev["c1"]["energy_per_hop_J"] < min(ev[f"c{k}"]["energy_per_hop_J"] for k in feasible)
    best = min(feasible, key=lambda k: ev[f"c{k}"]["energy_per_hop_J"])
    assert sel["chosen_iter"] == best and chosen == dict(cands)[best]
    assert [r["feasible"] for r in sel["candidates"]] == [k in feasible for k, _ in cands]


def test_cli_writes_curve_and_gains_that_load(tmp_path, capsys):
    out = tmp_path / "run"
    gains = tmp_path / "g.json"
    assert (
        cli_main(
            [
                "pid-tune",
                "--iters",
                "2",
                "--num-envs",
                "8",
                "--horizon",
                "1.5",
                "--eval-envs",
                "4",
                "--eval-duration",
                "2",
                "--val-envs",
                "4",
                "--out-dir",
                str(out),
                "--gains-out",
                str(gains),
                "--json",
            ]
        )
        == 0
    )
    summary = json.loads(capsys.readouterr().out)
    for f in ("loss_curve.png", "loss_curve.csv", "loss_curve.json", "evaluation.json", "selection.json"):
        assert (out / f).stat().st_size > 0, f
    rows = (out / "loss_curve.csv").read_text().splitlines()
    assert rows[0].startswith("iter,temperature,loss_relaxed,loss_exact") and len(rows) == 3
    cfg = load_gains(gains)
    assert cfg == controller_from_spec(str(gains)).config
    assert set(summary["evaluation"]["controllers"]) == {"hand", "tuned"}
    meta = json.loads(gains.read_text())["meta"]
    assert meta["made_by"].startswith("warphop pid-tune --iters 2") and meta["iterations"] == 2
    assert meta["selection"]["chosen_iter"] in (0, 2) and summary["selection"]["val_envs"] == 4
    assert cli_main(["simulate", "--controller", f"pid:{gains}", "--duration", "0.2", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["meta"]["dt"] == 0.005


def test_several_seeds_keep_the_run_with_the_least_validation_energy(tmp_path, capsys):
    out = tmp_path / "run"
    assert (
        cli_main(
            [
                "pid-tune",
                "--iters",
                "3",
                "--num-envs",
                "8",
                "--horizon",
                "2",
                "--eval-envs",
                "4",
                "--eval-duration",
                "3",
                "--val-envs",
                "8",
                "--seeds",
                "0",
                "1",
                "--out-dir",
                str(out),
                "--no-eval",
                "--no-progress",
                "--json",
            ]
        )
        == 0
    )
    summary = json.loads(capsys.readouterr().out)
    rows = summary["seeds"]
    assert [r["seed"] for r in rows] == [0, 1] and sum(r["chosen"] for r in rows) == 1
    met = [r for r in rows if r["constraint_met"]]
    chosen = next(r for r in rows if r["chosen"])
    assert chosen["val_energy_per_hop_J"] == min(r["val_energy_per_hop_J"] for r in met)
    meta = json.loads((out / "pid_tuned.json").read_text())["meta"]
    assert meta["seed"] == chosen["seed"] and meta["selection"]["chosen_iter"] == chosen["chosen_iter"]
    # the written gains against an independent evaluation on the validation batch (seed val_seed,
    # 8 rollouts of 3 s): the recorded energy and apex error are theirs, and they track the apex
    # and survive no worse than the paper's gains they started from
    vcfg = TuneConfig(eval_envs=8, eval_duration=3.0, eval_seed=TuneConfig().val_seed)
    ev = evaluate({"paper": PIDConfig(), "written": load_gains(out / "pid_tuned.json")}, vcfg)["controllers"]
    assert ev["written"]["energy_per_hop_J"] == pytest.approx(chosen["val_energy_per_hop_J"], rel=1e-6)
    assert ev["written"]["apex_mae_m"] == pytest.approx(chosen["val_apex_mae_m"], rel=1e-6)
    assert ev["written"]["apex_mae_m"] <= ev["paper"]["apex_mae_m"]
    assert ev["written"]["fail_rate"] <= ev["paper"]["fail_rate"]
    assert cli_main(["pid-tune", "--seeds", "0", "1", "--select-every", "0", "--out-dir", str(out)]) == 2
    assert "--seeds needs the validation selection" in capsys.readouterr().err


def test_bad_input_is_a_clear_error(tmp_path, capsys):
    assert (
        cli_main(["pid-tune", "--init", str(tmp_path / "nope.json"), "--iters", "1", "--no-eval", "--out-dir", str(tmp_path)])
        == 2
    )
    assert "nope.json" in capsys.readouterr().err
    with pytest.raises(ValueError, match="tuned_keys"):
        TuneConfig(tuned_keys=("pulse_u", "warp_drive")).validate()
    with pytest.raises(ValueError, match="target_z"):
        TuneConfig(target_z=(1.5, 1.0)).validate()
    with pytest.raises(ValueError, match="select_every"):
        TuneConfig(select_every=-1).validate()
    with pytest.raises(ValueError, match="log coordinates"):
        LogGains(PIDConfig(), ("stance_u",))


def test_parametrisation_respects_bounds_and_batches_are_seeded():
    p = LogGains(PIDConfig(), TUNED_KEYS)
    p.theta[:] = 50.0
    cfg = p.config()
    assert cfg.pulse_u == 1.0 and cfg.aerial_u == 0.6 and cfg.rate_kp == pytest.approx(8 * 1.8)
    p.theta[:] = -50.0
    cfg = p.config()
    assert cfg.pulse_u == pytest.approx(0.3) and cfg.rebound_vz == pytest.approx(-0.5)
    a = sample_batch(32, TuneConfig(), np.random.default_rng(1))
    b = sample_batch(32, TuneConfig(), np.random.default_rng(1))
    np.testing.assert_array_equal(a["init_pos"], b["init_pos"])
    assert np.all(np.hypot(a["init_pos"][:, 0], a["init_pos"][:, 1]) <= 0.3)
    assert np.all((a["target"][:, 2] >= 1.0) & (a["target"][:, 2] <= 1.5))
    np.testing.assert_allclose(np.linalg.norm(a["init_quat_wxyz"], axis=1), 1.0, rtol=1e-6)


def test_bench_reports_gradient_over_forward():
    r = bench(num_envs=4, horizon=0.2, repeats=1)
    assert r["control_steps"] == 40 and r["gradient_s"] > r["forward_relaxed_s"] > 0
    assert r["gradient_over_forward_exact"] == pytest.approx(r["gradient_s"] / r["forward_exact_s"])
    k = r["kernel_only"]  # packed launches replayed: the same gradient as the tape, kernel time alone
    assert k["gradient_matches_tape"]
    assert {"pid_step", "loss_track"} <= set(k["per_kernel"]) and k["adjoint_s"] > 0 < k["forward_s"]
    assert k["forward_s"] == pytest.approx(sum(v["forward_s"] for v in k["per_kernel"].values()), rel=0.5)


@pytest.mark.skipif(not os.path.exists(SHIPPED), reason="assets/pid_tuned.json not shipped yet")
def test_shipped_tuned_gains_load_and_differ_from_the_paper():
    cfg = load_gains(SHIPPED)
    assert cfg != PIDConfig()
    meta = json.loads(open(SHIPPED).read())["meta"]
    assert meta["made_by"].startswith("warphop pid-tune") and meta["evaluation"]["controllers"]["tuned"]
    assert controller_from_spec(SHIPPED).config == cfg
