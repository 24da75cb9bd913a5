"""Bench protocol, CSV schema, real-log loading and malformed-log errors."""

import numpy as np
import pytest

from warphop.power.bench import (
    COLUMNS,
    NODES,
    BenchLogError,
    bench_schedule,
    eulerian_circuit,
    load_log,
    load_record,
    resample,
    run_bench,
)


def test_circuit_covers_all_36_ordered_transitions_once():
    seq = eulerian_circuit(list(NODES), np.random.default_rng(3))
    pairs = list(zip(seq[:-1], seq[1:]))
    assert len(pairs) == 36 and len(set(pairs)) == 36
    assert set(pairs) == {(a, b) for a in NODES for b in NODES}


def test_schedule_perturbations_within_bounds():
    pwm, seq = bench_schedule(5, dt=0.01)
    seg = 30  # 0.3 s at 10 ms
    assert len(pwm) == len(seq) * 5 * seg
    for h, node in enumerate(seq):
        block = pwm[h * 5 * seg : (h + 1) * 5 * seg]
        assert np.all(block >= 0) and np.all(np.abs(block - node) <= 50 + 1e-9)
        common = block.mean(axis=1)
        if node > 50:  # unclipped: the common part is within +-30 (+ per-motor mean within +-20)
            assert np.all(np.abs(common - node) <= 50)
    # perturbations actually vary between motors and segments
    assert np.std(pwm[:, 0] - pwm[:, 1]) > 5


def test_bench_log_schema_rate_and_seed(tmp_path):
    a, b, c = tmp_path / "a.csv", tmp_path / "b.csv", tmp_path / "c.csv"
    s = run_bench(str(a), seed=4, hold_s=0.3)
    run_bench(str(b), seed=4, hold_s=0.3)
    run_bench(str(c), seed=5, hold_s=0.3)
    assert a.read_text() == b.read_text()
    assert a.read_text() != c.read_text()
    log = load_log(str(a))
    dt = np.diff(log["time"])
    assert 19.0 < 1e3 * dt.mean() < 21.0 and dt.std() > 1e-3  # ~50 Hz with jitter
    assert s["transitions"] == 36
    rec = load_record(str(a))
    assert np.allclose(np.diff(rec.t), 0.02)
    assert np.all((rec.u >= 0) & (rec.u <= 1))


def test_a_logged_and_reloaded_record_matches_the_plant_it_logged(tmp_path):
    """The CSV round trip (logger, file, loader, 20 ms resampling) against the plant's own time
    series: voltage, current and the measured power P_elec = V_bat I of §II-G agree with the
    plant's within the logger's noise (2 mV, 10 mA, 1.25 mV/mA quantisation) on most samples;
    only the few samples across a PWM step, where the 50 Hz readings are interpolated, differ more."""
    from warphop.power.bench import PLANT_DT, simulate_log, write_log

    pwm, _ = bench_schedule(4, hold_s=0.3)
    log, plant = simulate_log(pwm, PLANT_DT, seed=4)
    write_log(str(tmp_path / "a.csv"), log)
    rec = load_record(str(tmp_path / "a.csv"))
    t = rec.t + log["time"][0]  # the record starts at the first logged sample
    for key, noise in (("voltage", 0.002), ("current", 0.010), ("power", 0.05)):
        ref = np.interp(t, plant["t"], plant[key])
        err = np.abs(getattr(rec, key) - ref)
        assert np.median(err) < 2 * noise, (key, np.median(err))
        assert np.mean(err < 10 * noise) > 0.85, (key, np.mean(err < 10 * noise))
    # the mean power (the energy over the run) within 1 % of the plant's
    ref_p = np.interp(t, plant["t"], plant["power"])
    assert abs(rec.power.mean() / ref_p.mean() - 1) < 0.01
    assert 15.0 < ref_p.mean() < 40.0  # the node circuit spends most of its time at 200-800 counts


def _write(p, header, rows, comments=()):
    with open(p, "w") as f:
        for c in comments:
            f.write(f"# {c}\n")
        f.write(",".join(header) + "\n")
        for r in rows:
            f.write(",".join(str(x) for x in r) + "\n")
    return str(p)


GOOD = [[0.00, 0, 0, 0, 0, 4.19, 0.15], [0.02, 500, 500, 510, 490, 3.95, 6.2], [0.041, 500, 500, 510, 490, 3.9, 7.1]]


def test_real_bench_log_loads(tmp_path):
    # a real INA260 log: different column order, an extra column, comments
    hdr = ["current", "time", "voltage", "pwm4", "pwm3", "pwm2", "pwm1", "power_ina260"]
    rows = [[r[6], r[0], r[5], r[4], r[3], r[2], r[1], r[5] * r[6]] for r in GOOD]
    rec = resample(load_log(_write(tmp_path / "real.csv", hdr, rows, ["INA260 bench, 2026-01-01"])))
    assert rec.u.shape == (3, 4)
    assert rec.u[1, 2] == pytest.approx(0.51)


@pytest.mark.parametrize(
    "case,match",
    [
        ("missing", r"missing column.*pwm3"),
        ("nonmono", r"row 4, column 'time'.*increase"),
        ("nan", r"row 3, column 'voltage'.*not finite"),
        ("millivolts", r"column 'voltage'.*outside.*wrong units"),
        ("milliamps", r"column 'current'.*outside.*wrong units"),
        ("fraction", None),
        ("text", r"column 'pwm1'.*not a number"),
    ],
)
def test_malformed_logs_fail_clearly(tmp_path, case, match):
    hdr, rows = list(COLUMNS), [list(r) for r in GOOD]
    if case == "missing":
        hdr = [h for h in hdr if h != "pwm3"]
        rows = [r[:3] + r[4:] for r in rows]
    elif case == "nonmono":
        rows[2][0] = 0.01
    elif case == "nan":
        rows[1][5] = "nan"
    elif case == "millivolts":
        rows = [r[:5] + [r[5] * 1000, r[6]] for r in rows]
    elif case == "milliamps":
        rows = [r[:6] + [r[6] * 1000 + 200] for r in rows]
    elif case == "text":
        rows[0][1] = "high"
    p = _write(tmp_path / f"{case}.csv", hdr, rows)
    if case == "fraction":  # pwm as a fraction in [0, 1] is inside the counts range: loads (u ~ 0)
        assert load_log(p)["pwm"].max() <= 1000
        return
    with pytest.raises(BenchLogError, match=match):
        load_log(p)
    with pytest.raises(BenchLogError, match="file not found"):
        load_log(str(tmp_path / "absent.csv"))


def test_a_hopping_record_from_any_controller_keeps_each_motor_command_delayed_by_the_motor_delay():
    import numpy as np

    import warphop
    from warphop.power.records import hopping_pwm

    pwm, sim = hopping_pwm(duration=0.3, controller="constant:0.5,0.6,0.7,0.8")
    d = int(warphop.Simulator(num_envs=1).asset.motor_delay_steps)
    assert pwm.shape[1] == 4 and np.all(pwm[:d] == 0)  # nothing reaches the drivers before the delay
    np.testing.assert_array_equal(pwm[d + 1 :], np.tile([500.0, 600.0, 700.0, 800.0], (len(pwm) - d - 1, 1)))
    assert len(sim["t"]) == len(pwm) and sim["apexes"] == []  # no flight phase between two contacts
