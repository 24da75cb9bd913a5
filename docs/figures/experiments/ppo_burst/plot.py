"""The learning curve of the shipped PPO policy from its run record (docs/ppo.md, "The shipped policy").

python docs/figures/experiments/ppo_burst/plot.py   # from the checkout; writes learning_curve.png beside it
"""

import json

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from warphop.compare import model_limit

PID_PLAY_1P2_W = 13.82
"""The hand-tuned PID's cycle power at 1.2 m, `warphop play --controller pid --target 0 0 1.2` (docs/ppo.md)."""

rec = json.load(open("assets/policy/ppo_hopper.training.json"))
limit = ((model_limit() or {}).get("per_target") or {}).get("1.20", {}).get("cycle_power_W")
h = rec["history"]
wall = {r["iteration"]: r["wall_s"] / 60 for r in h}
it = [r["iteration"] for r in h]
sel = [(int(c["checkpoint"][6:-3]), c) for c in rec["selection"] if c["checkpoint"].startswith("model_")]
sel = [(k, c) for k, c in sel if k - 1 in wall or k == 0]
t_sel = [wall.get(k - 1, 0.0) for k, _ in sel]
fig, ax = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
t = [wall[i] for i in it]
ax[0, 0].plot(t_sel, [c["cycle_power_mean"] for _, c in sel], "o-", label="selection protocol: cycle power [W]")
ax[0, 0].axhline(PID_PLAY_1P2_W * 0.8, ls="--", c="gray", label="20 % below the hand-tuned PID (play, 1.2 m)")
if limit:
    ax[0, 0].axhline(limit, ls=":", c="k", label="minimum-energy hop, 1.2 m")
ax[0, 0].set_ylabel("W")
ax[0, 0].legend(fontsize=8)
ax[0, 1].plot(t_sel, [c["apex_error_mean"] for _, c in sel], "o-", c="C1")
ax[0, 1].axhline(0.06, ls="--", c="gray")
ax[0, 1].set_ylabel("selection protocol: apex error [m]")
ax[1, 0].plot(t, [r["reward_per_s"] for r in h], label="reward per second (rollouts)")
ax[1, 0].plot(t, [r["reward_per_s/air_power"] for r in h], label="air-power term per second")
ax[1, 0].plot(t, [10 * r["thrust_ratio"] for r in h], label="10 x F_z/(m g) (rollouts)")
ax[1, 0].legend(fontsize=8)
ax[1, 1].semilogy(t, [max(r["loss/value"], 1e-3) for r in h], label="value loss")
ax[1, 1].semilogy(t, [max(r["loss/kl"], 1e-5) for r in h], label="KL after the update")
ax[1, 1].semilogy(t, [r["noise_std"] for r in h], label="collective noise std")
ax[1, 1].legend(fontsize=8)
for a in ax[1]:
    a.set_xlabel("PPO wall time [min] (2-core VM, 1 torch thread)")
shipped = rec["checkpoint"].removesuffix(".pt")
fig.suptitle(f"ppo_hopper: the burst preset, seed 42, to the shipped checkpoint ({shipped})")
fig.tight_layout()
fig.savefig("docs/figures/experiments/ppo_burst/learning_curve.png", dpi=110)
