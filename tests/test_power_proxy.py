"""The Power Proxy ablation (paper §II-J): k is fitted on the signal both arms read, the delayed
target command u_target[t-d] the ESCs see; it is stored in the estimator's record and read from
there; on fresh commands the proxy and the estimator agree in the sense k was fitted for."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch

from warphop.env import EnvConfig, HopperEnv
from warphop.power.estimator import EstimatorFileError, default_estimator_path, load_estimator
from warphop.power.proxy import PROXY_SIGNAL, compute_k, estimate_terminal, proxy_sequences, record_path, recorded_k, write_k


def test_recorded_k_is_what_the_command_computes_bit_for_bit():
    """compute_k is bit for bit reproducible on one machine; the recorded k (written on another)
    is what it computes up to the last digits, where CPUs with other vector units round the
    estimator's matrix products differently (a relative 1e-10 here)."""
    rec = json.load(open(record_path()))["power_proxy"]
    res, again = compute_k(), compute_k()
    assert res["k_hex"] == again["k_hex"]
    assert res["k_w"] == float.fromhex(res["k_hex"]) and recorded_k() == float.fromhex(rec["k_hex"])
    assert abs(res["k_w"] / recorded_k() - 1.0) < 1e-7, (res["k_hex"], rec["k_hex"])
    assert rec["signal"] == PROXY_SIGNAL and rec["delay_steps"] == 3


def test_proxy_and_estimator_mean_power_agree_on_fresh_commands():
    """k = mean(P_hat) / mean(s), s = sum u^2, is the zero-mean-residual (1/s-weighted least squares)
    fit of P_hat ~ k s. On 2048 sequences the record never saw (another seed), the ratio estimate
    differs from the recorded k only by sampling error: its standard error (delta method,
    SE = std(P_hat - k s) / (sqrt(n) mean(s))) from this sample, combined with the record's own
    (4096 sequences, so SE / sqrt(2)), bounds the difference at 4 standard errors."""
    k = recorded_k()
    model = load_estimator(None)
    n = 2048
    u = proxy_sequences(n=n, seed=12345)
    p = estimate_terminal(model, u)
    s = (u[-1].astype(np.float64) ** 2).sum(1)
    k_test = p.mean() / s.mean()
    se = np.std(p - k_test * s, ddof=1) / (np.sqrt(n) * s.mean())
    se_both = se * np.sqrt(1.0 + n / 4096)
    assert abs(k_test - k) < 4 * se_both, (k_test, k, se_both)
    # the same statement for the mean powers: the proxy's mean P matches the estimator's
    assert abs((k * s).mean() - p.mean()) < 4 * se_both * s.mean()
    assert 4 * se_both < 0.03 * k  # the bound is under 3 % of k (about 0.13 W standard error)


def test_env_power_arms_read_the_same_delayed_command():
    """Full (estimator) and Power Proxy envs on the same actions: both read u_target[t - d] (zero
    before the first command arrives), so changing only the delay (2 vs 4 steps) shifts both alike."""
    envs = {
        v: HopperEnv(EnvConfig(num_envs=2, seed=4, variant=v, randomize=False, obs_noise_std=0.0))
        for v in ("full", "power_proxy")
    }
    for e in envs.values():
        e.auto_reset = False
        e._act["delay"][:] = torch.tensor([2, 4], dtype=torch.int32)
    k = envs["power_proxy"].cfg.proxy_k
    assert k == recorded_k()
    g = torch.Generator().manual_seed(0)
    actions = torch.rand(12, 2, 4, generator=g) * 2 - 1
    u_target = 0.5 * actions.clamp(-1, 1) + 0.5
    seen = []
    for t in range(12):
        for e in envs.values():
            e.step(actions[t])
        full, proxy = envs["full"].power_input.clone(), envs["power_proxy"].power_input.clone()
        assert torch.equal(full, proxy)
        for i, d in enumerate((2, 4)):
            want = u_target[t - d, i] if t >= d else torch.zeros(4)
            torch.testing.assert_close(full[i], want)
        torch.testing.assert_close(envs["power_proxy"].power_hat, k * (proxy * proxy).sum(1))
        seen.append(full)
    # the estimator arm's P_hat is the estimator on exactly that sequence
    from warphop.power.estimator import BatchedPowerEstimator

    est = BatchedPowerEstimator(None, 2, dt=0.01)
    est.reset(u0=0.0)
    for u in seen:
        p = est.update(u)
    torch.testing.assert_close(envs["full"].power_hat, p)


def test_env_reads_k_from_the_estimators_record_and_refuses_a_missing_or_foreign_one(tmp_path):
    pt = tmp_path / "est.pt"
    shutil.copy(default_estimator_path(), pt)
    with pytest.raises(EstimatorFileError, match="warphop power proxy --write"):
        HopperEnv(EnvConfig(num_envs=1, variant="power_proxy", estimator=str(pt)))
    res = compute_k(str(pt), n=256, steps=50)
    path = write_k(res, str(pt))
    assert path == str(tmp_path / "est.json")
    env = HopperEnv(EnvConfig(num_envs=1, variant="power_proxy", estimator=str(pt)))
    assert env.cfg.proxy_k == res["k_w"]
    assert HopperEnv(EnvConfig(num_envs=1, variant="power_proxy", proxy_k=20.0)).cfg.proxy_k == 20.0  # explicit
    rec = json.load(open(path))
    rec["power_proxy"]["signal"] = "realized motor command"
    json.dump(rec, open(path, "w"))
    with pytest.raises(EstimatorFileError, match=r"est\.json.*realized motor command"):
        recorded_k(str(pt))
