"""Features (eq. 16), temporal split, checkpoints, batched evaluator, the shipped estimator vs static
baselines, and the Power Proxy's reproducibility."""

import json
import os

import numpy as np
import pytest
import torch

from warphop.power.baselines import beta_oracle, fit_static, metrics
from warphop.power.estimator import (
    BatchedPowerEstimator,
    EstimatorFileError,
    PowerMLP,
    TrainConfig,
    load_estimator,
    predict,
    save_estimator,
    temporal_split,
    train_estimator,
)
from warphop.power.features import NUM_FEATURES, features

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_features_hand_computed():
    # 3 samples; motor i at step t has u = 0.1 * (t + 1) + 0.01 * i
    u = np.array([[0.1 * (t + 1) + 0.01 * i for i in range(4)] for t in range(3)])
    z = features(u)
    assert z.shape == (3, NUM_FEATURES) == (3, 49)
    # t = 2: history u_{t-9..t}: u_0 held before the start (7 copies + u_0), then u_1, u_2
    hist = z[2, :40].reshape(10, 4)
    np.testing.assert_allclose(hist[:8], np.tile(u[0], (8, 1)))
    np.testing.assert_allclose(hist[8], u[1])
    np.testing.assert_allclose(hist[9], u[2])
    # means over 15 and 25 samples (13 resp. 23 copies of u_0)
    np.testing.assert_allclose(z[2, 40:44], (13 * u[0] + u[1] + u[2]) / 15)
    np.testing.assert_allclose(z[2, 44:48], (23 * u[0] + u[1] + u[2]) / 25)
    # s_0 = 0, s_t = s_{t-1} + 1e-4 sum_i u_{i,t}: s_2 = 1e-4 (0.26 + 0.46 + ... ) by hand
    assert z[0, 48] == 0.0
    assert z[1, 48] == pytest.approx(1e-4 * (0.2 + 0.21 + 0.22 + 0.23))
    assert z[2, 48] == pytest.approx(1e-4 * (0.86 + 1.26))
    # stride 2 (100 Hz env): same windows in seconds, same s rate
    z2 = features(np.repeat(u, 2, axis=0), stride=2)
    np.testing.assert_allclose(z2[5, :48], z[2, :48])


def test_temporal_split_has_no_leakage():
    tr, va = temporal_split(1000, 0.15)
    assert len(va) == 150 and tr.max() < va.min() and len(np.intersect1d(tr, va)) == 0
    assert np.array_equal(np.concatenate([tr, va]), np.arange(1000))
    rng = np.random.default_rng(0)
    u = rng.uniform(0, 0.8, (400, 4))
    p = 30 * (u**2).sum(1) + rng.normal(0, 0.3, 400)
    p2 = p.copy()
    p2[340:] += 1000.0  # corrupt only the validation labels (last 15% = 60 samples)
    # one thread: MKL's multi-threaded sgemm may split its work differently from call to call
    # (MKL_DYNAMIC follows the machine's load), which changes the last bits of the losses; the
    # equality below is about what the training sees, not about thread scheduling
    cfg = TrainConfig(epochs=3, seed=1, threads=1)
    m1, h1 = train_estimator(u, p, cfg)
    m2, h2 = train_estimator(u, p2, cfg)
    # normalisation and the training trajectory see only the training split
    assert torch.equal(m1.x_min, m2.x_min) and torch.equal(m1.x_max, m2.x_max)
    assert torch.equal(m1.p_scale, m2.p_scale)
    assert h1["train_loss"] == h2["train_loss"]
    assert h1["val_loss"] != h2["val_loss"]
    assert h1["train_range"] == [0, 339] and h1["val_range"] == [340, 399]


def test_training_picks_lowest_validation_checkpoint_and_is_seeded():
    rng = np.random.default_rng(1)
    u = rng.uniform(0, 0.8, (600, 4))
    p = 30 * (u**2).sum(1)
    before = torch.get_num_threads()
    cfg = TrainConfig(epochs=6, seed=3, threads=1 if before > 1 else 2)
    m, h = train_estimator(u, p, cfg)
    assert torch.get_num_threads() == before  # no global state left behind for the next test
    assert h["best_epoch"] == int(np.argmin(h["val_loss"])) + 1
    m2, h2 = train_estimator(u, p, cfg)
    assert h["val_loss"] == h2["val_loss"]
    for a, b in zip(m.state_dict().values(), m2.state_dict().values()):
        assert torch.equal(a, b)


def test_checkpoint_round_trip_and_bad_files(tmp_path):
    m = PowerMLP()
    path = tmp_path / "e.pt"
    save_estimator(str(path), m, {"seed": 7})
    ck = torch.load(str(path), weights_only=True)
    assert ck["format"].startswith("warphop.power_estimator")
    m2 = load_estimator(str(path))
    assert m2.info["seed"] == 7
    z = torch.rand(5, 49)
    assert torch.equal(m(z), m2(z))
    bad = tmp_path / "corrupt.pt"
    bad.write_bytes(path.read_bytes()[:500])
    with pytest.raises(EstimatorFileError, match="corrupt or foreign"):
        load_estimator(str(bad))
    foreign = tmp_path / "foreign.pt"
    torch.save({"weights": torch.zeros(3)}, str(foreign))
    with pytest.raises(EstimatorFileError, match="not a warphop power estimator"):
        load_estimator(str(foreign))
    txt = tmp_path / "text.pt"
    txt.write_text("hello")
    with pytest.raises(EstimatorFileError):
        load_estimator(str(txt))
    with pytest.raises(EstimatorFileError, match="not found"):
        load_estimator(str(tmp_path / "absent.pt"))


def test_batched_evaluator_matches_offline_features():
    model = load_estimator()
    rng = np.random.default_rng(2)
    N, T = 6, 80
    u = rng.uniform(0, 1, (T, N, 4)).astype(np.float32)
    u0 = np.float32(0.3)
    est = BatchedPowerEstimator(model, N, dt=0.01)
    est.reset(u0=u0)
    out = np.stack([est.update(torch.from_numpy(u[t])).numpy() for t in range(T)])
    for n in range(N):
        series = np.concatenate([np.full((1, 4), u0), u[:, n]])
        ref = predict(model, series, stride=2)[1:]
        np.testing.assert_allclose(out[:, n], ref, rtol=1e-4, atol=1e-3)
    # partial reset only touches the selected environments
    before = est.buf.clone()
    est.reset(torch.tensor([1, 3]), u0=0.0)
    assert torch.equal(est.buf[0], before[0]) and torch.all(est.buf[1] == 0) and est.s[3] == 0


@pytest.fixture(scope="module")
def heldout_comparison(tmp_path_factory):
    from warphop.power.records import heldout_record
    from warphop.power.validate import fit_record

    d = tmp_path_factory.mktemp("fig9")
    model = load_estimator()
    fit = fit_record(str(d / "fit.csv"), int(model.info["seed"]), float(model.info["hold_s"]))
    held = heldout_record(str(d / "held.csv"), seed=1002)
    return model, fit, held


def test_shipped_estimator_beats_every_static_baseline_on_heldout_mae(heldout_comparison):
    model, fit, held = heldout_comparison
    ha = metrics(predict(model, held.u), held.power)
    for D in (1, 2, 3, 4):
        st = metrics(fit_static(fit.u, fit.power, D)(held.u), held.power)
        assert ha["mae"] < st["mae"], (D, ha, st)
    assert ha["r2"] > 0.9
    # and the shipped record describes what ships
    rec = json.load(open(os.path.join(ROOT, "assets", "power_estimator.json")))
    assert rec["epochs"] == 150 and rec["batch_size"] == 512 and rec["split"] == "temporal 85/15"
    assert rec["best_epoch"] == model.info["best_epoch"]


def test_static_fit_and_beta_oracle():
    rng = np.random.default_rng(4)
    u = rng.uniform(0, 1, (500, 4))
    p = 2 + 10 * u.sum(1) + 20 * (u**2).sum(1)
    m = fit_static(u, p, 2)
    np.testing.assert_allclose(m.coeffs, [2, 10, 20], atol=1e-3)
    assert beta_oracle(m(u), 1.35 * p) == pytest.approx(1.35, rel=1e-3)


def test_power_proxy_k_reproducible_bit_for_bit():
    from warphop.power.proxy import compute_k

    a = compute_k()
    b = compute_k()
    assert a["k_w"] == b["k_w"] and a["k_hex"] == b["k_hex"]
    rec = json.load(open(os.path.join(ROOT, "assets", "power_estimator.json")))
    assert a["k_w"] == pytest.approx(rec["power_proxy"]["k_w"], rel=1e-6)
    assert 10.0 < a["k_w"] < 40.0
    c = compute_k(n=512, seed=1)
    assert c["k_w"] != a["k_w"]
