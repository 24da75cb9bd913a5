"""``warphop min-energy-hop``: the taped open-loop rollout's gradient matches finite differences, a
tiny optimisation lowers its objective, its verified result meets the apex constraint and uses less
energy than the reference pulse, the command is seeded, and bad input is refused by flag."""

import json

import numpy as np
import pytest
import torch

from warphop.cli import main as cli_main
from warphop.tuning.min_energy import (
    MinEnergyConfig,
    OpenLoopRollout,
    PulseController,
    SequenceController,
    flight_apexes,
    hop_objective,
    optimize_height,
    verify_sequence,
)

TINY = dict(height=0.7, hops=1, lead_in=1, iters=12, starts=2, lr=0.05, log_every=100)


def _pulse_commands(z0, steps, trigger_z=0.35, u=0.9, duration=0.1):
    """The command record of a height-triggered pulse from rest at z0, shape (steps,)."""
    from warphop.rollout import run_rollout
    from warphop.tuning.min_energy import _make_sim

    sim = _make_sim(1)
    arr = run_rollout(sim, PulseController(trigger_z, u, duration), steps * sim.dt, init_pos=(0, 0, z0), plant=False)
    return arr["u_target"][1:, 0, 0].astype(np.float64)


def test_gradient_matches_central_differences_in_flight():
    """d objective / d theta through simulator, plant and the augmented Lagrangian, against
    central differences. The perturbed commands act only after the last lift-off, so the contact
    mode sequence is the same for every perturbation. The last d commands act beyond the horizon,
    so their gradient is exactly zero."""
    torch.manual_seed(0)
    steps, z0 = 100, 0.7
    u = _pulse_commands(z0, steps)
    roll = OpenLoopRollout(steps, 1)
    roll.set_initial((0.0, 0.0, z0))
    rec = roll.forward(torch.tensor(u[:, None], dtype=torch.float32), tape=False)
    c = rec["contact"].numpy()[:, 0]
    lift = int(np.nonzero((c[:-1] > 0.5) & (c[1:] < 0.5))[0][-1]) + 1  # first flight sample after the stance
    apex = flight_apexes(c, rec["z"].numpy()[:, 0])[1][0]
    assert lift + 20 < apex < steps - 10
    u[lift:] = 0.5  # commands in the final flight that the plant and the lag feel
    theta0 = torch.logit(torch.tensor(u[:, None], dtype=torch.float32).clamp(1e-3, 1 - 1e-3))
    lam = torch.tensor([[3.0, -2.0, 1.5]])

    def objective(theta, grad=False):
        theta = theta.clone().requires_grad_(grad)
        uu = torch.sigmoid(theta)
        rec = roll.forward(uu, tape=grad)
        leaves = {k: rec[k].requires_grad_(grad) for k in ("z", "power", "u_real", "rotor")}
        obj = hop_objective(rec, z0, 0, 1, roll.dt, 3000.0, lam, 500.0)
        if not grad:
            return float(obj["loss"].sum()), obj["apex_index"].copy()
        obj["loss"].sum().backward()
        du = roll.backward({k: v.grad for k, v in leaves.items()})
        uu.backward(du)
        return float(obj["loss"].sum().detach()), theta.grad.numpy()[:, 0].copy()

    L0, g = objective(theta0, grad=True)
    d = roll.actuation["delay_steps"]
    assert np.all(g[-d:] == 0.0) and np.all(np.isfinite(g))
    rng = np.random.default_rng(1)
    window = np.arange(lift, apex - d - 1)
    for _ in range(2):
        v = np.zeros(steps)
        v[window] = rng.choice([-1.0, 1.0], len(window))
        eps = 0.02
        vt = torch.tensor(v[:, None], dtype=torch.float32)
        Lp, ip = objective(theta0 + eps * vt)
        Lm, im = objective(theta0 - eps * vt)
        assert np.array_equal(ip, im)  # the same apex samples: no event moved
        fd = (Lp - Lm) / (2 * eps)
        an = float(g @ v)
        assert abs(an) > 1e-2
        assert abs(fd - an) <= 0.05 * abs(an), (fd, an)


@pytest.fixture(scope="module")
def tiny_result():
    return optimize_height(MinEnergyConfig(**TINY, rho=1e4, al_every=0), 0.7)


def test_optimisation_lowers_the_objective(tiny_result):
    """Without multiplier updates the objective of each start is one fixed function: Adam lowers it."""
    loss = np.array([h["loss"] for h in tiny_result["history"]])  # (iters + 1, starts)
    assert loss.shape == (TINY["iters"] + 1, TINY["starts"])
    assert np.all(loss[-1] < loss[0]), loss[[0, -1]]
    e = np.array([h["energy_per_hop"] for h in tiny_result["history"]])
    assert e[-1].min() < e[0].min()


def test_verified_result_meets_the_apex_and_beats_the_reference_pulse(tiny_result):
    r, ref = tiny_result, tiny_result["reference_pulse"]
    assert r["feasible"] and r["feasible_hops"]
    assert r["apex_error_max_m"] <= MinEnergyConfig().apex_tol
    assert ref["feasible_hops"] and ref["apex_error_max_m"] <= MinEnergyConfig().apex_tol
    assert r["energy_per_hop_J"] < ref["energy_per_hop_J"]
    assert 0 < r["cycle_power_W"] < ref["cycle_power_W"]
    # the reported numbers are a re-run of the stored sequence (independent of the optimiser's recording)
    again, _ = verify_sequence(np.asarray(r["u_target"]), 0.7, TINY["lead_in"], TINY["hops"])
    assert again["energy_per_hop_J"] == pytest.approx(r["energy_per_hop_J"], rel=1e-4)
    split = r["by_duty"]
    assert sum(v["energy_J"] for v in split.values()) == pytest.approx(r["energy_per_hop_J"], rel=1e-9)
    assert sum(r["energy_each_hop_J"]) / TINY["hops"] == pytest.approx(r["energy_per_hop_J"], rel=1e-9)
    # the optimiser's own energy of that iterate agrees with the re-run
    best = r["starts"][r["start"]]
    assert best["optimizer_energy_per_hop_J"] == pytest.approx(r["energy_per_hop_J"], rel=1e-3)


def test_replayed_pulse_reproduces_the_closed_loop_pulse():
    """The open-loop replay of a pulse's command record is the same trajectory (the starts rely on it)."""
    from warphop.rollout import run_rollout
    from warphop.tuning.min_energy import _make_sim

    u = _pulse_commands(0.7, 80)
    a = run_rollout(_make_sim(1), PulseController(0.35, 0.9, 0.1), 0.8, init_pos=(0, 0, 0.7), plant=False)
    b = run_rollout(_make_sim(1), SequenceController(u), 0.8, init_pos=(0, 0, 0.7), plant=False)
    assert np.array_equal(a["p"], b["p"])


def test_cli_writes_json_and_png_and_is_seeded(tmp_path, capsys):
    args = [
        "min-energy-hop",
        "--height",
        "0.7",
        "--hops",
        "1",
        "--lead-in",
        "1",
        "--iters",
        "3",
        "--starts",
        "2",
        "--seed",
        "5",
        "--json",
    ]
    assert cli_main(args + ["--out-dir", str(tmp_path / "a")]) == 0
    first = json.loads(capsys.readouterr().out)
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == [
        "min_energy.json",
        "min_energy_0p70.png",
        "min_energy_history.csv",
    ]
    saved = json.loads((tmp_path / "a" / "min_energy.json").read_text())
    assert saved["command"].startswith("warphop min-energy-hop")
    assert saved["results"][0]["u_target"] == first["results"][0]["u_target"]
    rows = (tmp_path / "a" / "min_energy_history.csv").read_text().splitlines()
    assert len(rows) == 1 + 2 * 2  # header + (iterations 0 and 3, the last) x starts
    assert (tmp_path / "a" / "min_energy_0p70.png").read_bytes()[:4] == b"\x89PNG"
    assert cli_main(args) == 0
    second = json.loads(capsys.readouterr().out)
    r1, r2 = first["results"][0], second["results"][0]
    assert r1["u_target"] == r2["u_target"] and r1["energy_per_hop_J"] == r2["energy_per_hop_J"]
    assert set(r1) >= {
        "energy_per_hop_J",
        "cycle_power_W",
        "apexes_m",
        "hop_period_s",
        "thrust_ratio_mean",
        "apex_error_max_m",
        "feasible",
    }


@pytest.mark.parametrize(
    "argv, flag",
    [
        (["--height", "0.2"], "--height"),
        (["--height", "3.5"], "--height"),
        (["--heights", "1.0", "0.1"], "--heights"),
        (["--lead-in", "-1"], "--lead-in"),
        (["--al-every", "-2"], "--al-every"),
        (["--ref-u", "1.5"], "--ref-u"),
        (["--iterations", "0"], "--iterations"),
        (["--starts", "0"], "--starts"),
        (["--hops", "-1"], "--hops"),
        (["--height", "nan"], "--height"),
    ],
)
def test_bad_input_is_refused_naming_the_flag(tmp_path, capsys, argv, flag):
    out = tmp_path / "never"
    assert cli_main(["min-energy-hop", *argv, "--out-dir", str(out)]) == 2
    err = capsys.readouterr().err
    assert flag in err and argv[-1] in err, err
    assert not out.exists()


def test_config_validation_names_the_flag():
    with pytest.raises(ValueError, match="--starts"):
        MinEnergyConfig(starts=0).validate(0.295)
    with pytest.raises(ValueError, match="--height 0.29"):
        MinEnergyConfig(height=0.29).validate(0.295)
