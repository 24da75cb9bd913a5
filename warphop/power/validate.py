"""Fig. 10 of the paper on plant records the estimator never saw.

(A) independent 1.3 m hopping record: measured P_elec vs the history-aware estimator vs the static
    quartic scaled by the label-informed beta_oracle; (B) MAE over samples with P_elec >= P_th;
(C) held-out MAE / RMSE / R^2 of the static D = 1..4 estimators (fitted on the estimator's own
    training bench record, ridge chosen on its last 15%) and the history-aware estimator.
"""

from __future__ import annotations

import json
import os

import numpy as np

from warphop.power.baselines import beta_oracle, fit_static, metrics, threshold_mae
from warphop.power.bench import bench_schedule, load_record, simulate_log, write_log, PLANT_DT
from warphop.power.estimator import load_estimator, predict
from warphop.power.records import heldout_record, hopping_record

__all__ = ["fit_record", "run_validation"]


def fit_record(path: str, seed: int, hold_s: float = 1.5, asset=None):
    """Regenerate the bench record the estimator was trained on (same seed -> same log)."""
    pwm, _ = bench_schedule(seed, hold_s=hold_s)
    log, _ = simulate_log(pwm, PLANT_DT, seed, asset=asset)
    write_log(path, log, comment=f"warphop power bench (simulated plant), seed {seed}")
    return load_record(path)


def run_validation(
    out_dir: str = "out/power_validation",
    estimator: str | None = None,
    fit_csv: str | None = None,
    hop_seconds: float = 35.1,
    heldout_samples: int = 1082,
    plots: bool = True,
    model=None,
    hop_controller: str = "scripted",
) -> dict:
    os.makedirs(out_dir, exist_ok=True)
    model = model if model is not None else load_estimator(estimator)
    info = getattr(model, "info", {}) or {}
    if fit_csv is None:
        fit_csv = os.path.join(out_dir, "fit_bench.csv")
        fit = fit_record(fit_csv, int(info.get("seed", 0)), float(info.get("hold_s", 1.5)))
    else:
        fit = load_record(fit_csv)
    hop, hop_info, sim = hopping_record(
        os.path.join(out_dir, "hop_1p3m.csv"), seed=1001, duration=hop_seconds, controller=hop_controller
    )
    hop = hop.slice(0, min(len(hop), 1754))
    held = heldout_record(os.path.join(out_dir, "heldout.csv"), seed=1002, n_samples=heldout_samples)

    statics = {d: fit_static(fit.u, fit.power, d) for d in (1, 2, 3, 4)}
    # (C) held-out
    table = {"history_aware": metrics(predict(model, held.u), held.power)}
    for d, m in statics.items():
        table[f"static_d{d}"] = metrics(m(held.u), held.power) | {"ridge": m.ridge}
    # (A), (B) hopping record
    p_ha = predict(model, hop.u)
    p_q = statics[4](hop.u)
    beta = beta_oracle(p_q, hop.power)
    p_qb = beta * p_q
    ths = np.arange(0.0, max(5.0, float(hop.power.max())), 5.0)
    res = {
        "heldout": table,
        "hopping_1p3m": {
            "record": hop_info | {"samples": len(hop)},
            "beta_oracle": beta,
            "history_aware": metrics(p_ha, hop.power),
            "static_d4_beta": metrics(p_qb, hop.power),
            "above_40w": {
                "n": int((hop.power >= 40).sum()),
                "history_aware_mae": threshold_mae(p_ha, hop.power, [40.0])[0]["mae"],
                "static_d4_beta_mae": threshold_mae(p_qb, hop.power, [40.0])[0]["mae"],
            },
            "threshold_mae": {
                "history_aware": threshold_mae(p_ha, hop.power, ths),
                "static_d4_beta": threshold_mae(p_qb, hop.power, ths),
            },
        },
        "records": {
            "fit": {"samples": len(fit), "source": os.path.basename(fit_csv)},
            "heldout": {"samples": len(held)},
            "hopping": {"samples": len(hop)},
        },
        "static_coeffs": {f"static_d{d}": m.coeffs.tolist() for d, m in statics.items()},
        "units": "watts",
    }
    with open(os.path.join(out_dir, "fig9.json"), "w") as f:
        json.dump(res, f, indent=2)
    if plots:
        _plots(out_dir, hop, p_ha, p_qb, beta, res, held)
    return res


def _plots(out_dir, hop, p_ha, p_qb, beta, res, held):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 3.6))
    m = (hop.t >= 10) & (hop.t <= 16)
    ax.plot(hop.t[m], hop.power[m], "k", lw=1.4, label="measured (plant) $P_{elec}$")
    ax.plot(hop.t[m], p_ha[m], "tab:blue", lw=1.1, label="history-aware estimator")
    ax.plot(hop.t[m], p_qb[m], "tab:orange", lw=1.1, ls="--", label=f"static quartic x beta_oracle={beta:.2f}")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("power [W]")
    ax.set_title("(A) independent 1.3 m hopping record (segment)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(os.path.join(out_dir, "fig9a_hopping.png"), dpi=120)
    plt.close(fig)

    tm = res["hopping_1p3m"]["threshold_mae"]
    fig, ax = plt.subplots(figsize=(6, 3.6))
    for key, lab, col in (
        ("history_aware", "history-aware", "tab:blue"),
        ("static_d4_beta", "static quartic x beta", "tab:orange"),
    ):
        xs = [r["p_th"] for r in tm[key] if r["mae"] is not None]
        ys = [r["mae"] for r in tm[key] if r["mae"] is not None]
        ax.plot(xs, ys, "o-", color=col, label=lab, ms=3)
    ax2 = ax.twinx()
    ax2.bar([r["p_th"] for r in tm["history_aware"]], [r["n"] for r in tm["history_aware"]], width=3, alpha=0.15, color="gray")
    ax2.set_ylabel("samples >= P_th")
    ax.set_xlabel("threshold $P_{th}$ [W]")
    ax.set_ylabel("MAE [W]")
    ax.set_title("(B) MAE over samples with $P_{elec} \\geq P_{th}$")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(os.path.join(out_dir, "fig9b_threshold.png"), dpi=120)
    plt.close(fig)

    tab = res["heldout"]
    keys = ["static_d1", "static_d2", "static_d3", "static_d4", "history_aware"]
    fig, ax = plt.subplots(figsize=(6, 3.6))
    x = np.arange(len(keys))
    ax.bar(x - 0.2, [tab[k]["mae"] for k in keys], 0.4, label="MAE")
    ax.bar(x + 0.2, [tab[k]["rmse"] for k in keys], 0.4, label="RMSE")
    ax.set_xticks(x, ["D=1", "D=2", "D=3", "D=4", "history-aware"])
    ax.set_ylabel("error [W]")
    ax.set_title(f"(C) held-out record ({len(held)} samples)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(os.path.join(out_dir, "fig9c_heldout.png"), dpi=120)
    plt.close(fig)
