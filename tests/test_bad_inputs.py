"""The bad-input scorecard (docs/bad_inputs.md): each bad input to the command line is refused with
exit code 2 and a message that names the input, and leaves no output file behind."""

from __future__ import annotations

import json

import pytest

from warphop.cli import main


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad")
    (d / "garbage.pt").write_bytes(b"garbage")
    from conftest import ROOT

    clone = open(f"{ROOT}/assets/policy/pid_clone.pt", "rb").read()
    (d / "truncated.pt").write_bytes(clone[:5000])
    (d / "negative_gain.json").write_text(json.dumps({"format": "warphop-pid-gains", "version": 1, "gains": {"pulse_u": -0.5}}))
    (d / "unknown_gain.json").write_text(json.dumps({"format": "warphop-pid-gains", "version": 1, "gains": {"warp_factor": 1}}))
    (d / "not.onnx").write_text("not onnx")
    (d / "unknown_term.json").write_text(json.dumps({"w_E": 12.0, "w_warp": 1.0}))
    (d / "nan_weight.json").write_text('{"w_E": NaN}')
    (d / "bad.usda").write_text('#usda 1.0\ndef Xform "nothing" {}\n')
    return d


def _cases(d, out):
    """(argv, fragment the message must contain, path that must not exist afterwards)."""
    return [
        (["play", "--target", "0", "0", "0.1", "--out", f"{out}/t.npz"], "--target", f"{out}/t.npz"),
        (["play", "--target", "0", "0", "5", "--out", f"{out}/t.npz"], "--target", f"{out}/t.npz"),
        (["play", "--init-pos", "0", "0", "0.1", "--out", f"{out}/t.npz"], "--init-pos", f"{out}/t.npz"),
        (["play", "--init-pos", "0", "0", "nan"], "--init-pos", None),
        (["simulate", "--controller", f"ppo:{d}/garbage.pt", "--out", f"{out}/s.npz"], "garbage.pt", f"{out}/s.npz"),
        (["simulate", "--controller", f"ppo:{d}/truncated.pt", "--out", f"{out}/s.npz"], "truncated.pt", f"{out}/s.npz"),
        (["simulate", "--controller", f"pid:{d}/negative_gain.json"], "pulse_u", None),
        (["simulate", "--controller", f"pid:{d}/unknown_gain.json"], "warp_factor", None),
        (["simulate", "--controller", f"onnx:{d}/not.onnx"], "not.onnx", None),
        (["simulate", "--controller", "constant:1.5"], "outside [0, 1]", None),
        (["simulate", "--duration", "nan"], "--duration", None),
        (["train", "--resume", f"{d}/garbage.pt", "--run-dir", f"{out}/r1", "--quiet"], "garbage.pt", f"{out}/r1"),
        (["train", "--action-noise", "colored", "--noise-beta", "3", "--run-dir", f"{out}/r2"], "noise_beta", f"{out}/r2"),
        (["train", "--reward-weights", f"{d}/unknown_term.json", "--run-dir", f"{out}/r3"], "w_warp", f"{out}/r3"),
        (["train", "--reward-weights", f"{d}/nan_weight.json", "--run-dir", f"{out}/r4"], "nan_weight.json", f"{out}/r4"),
        (["train", "--curriculum-max", "1.5", "--run-dir", f"{out}/r5"], "curriculum_max", f"{out}/r5"),
        (["train", "--preset", "gpu-cluster"], "--preset", None),
        (["evaluate", "--heights", "0.1"], "heights", None),
        (["evaluate", "--per-height", "0"], "--per-height", None),
        (["compare", "--heights", "-1"], "--heights", None),
        (["export-onnx", f"{d}/garbage.pt", "--out", f"{out}/p.onnx"], "garbage.pt", f"{out}/p.onnx"),
        (["min-energy-hop", "--height", "0.2", "--out-dir", f"{out}/m"], "--height", f"{out}/m"),
        (["pid-tune", "--init", f"{d}/negative_gain.json", "--iters", "1", "--out-dir", f"{out}/pt"], "pulse_u", f"{out}/pt"),
        (["simulate", "--asset", f"{d}/bad.usda", "--out", f"{out}/a.npz"], "bad.usda", f"{out}/a.npz"),
        (["train", "--eff-force-range", "1.2", "1.0", "--run-dir", f"{out}/r6"], "eff_force_range", f"{out}/r6"),
        (["ship", "--run-dir", str(d), "--out-dir", f"{out}/sp"], "training_record.json", f"{out}/sp"),
        (["evaluate", "--effectiveness", "0", "--out", f"{out}/e.npz"], "effectiveness", f"{out}/e.npz"),
        (["simulate", "--controller", "adapt:adapt:ppo", "--out", f"{out}/ad.npz"], "adapt:adapt:ppo", f"{out}/ad.npz"),
    ]


N_CASES = 28


@pytest.mark.parametrize("k", range(N_CASES))
def test_bad_input_is_refused_naming_it_and_leaves_nothing(k, files, tmp_path, capsys):
    cases = _cases(files, tmp_path)
    assert len(cases) == N_CASES
    argv, fragment, leftover = cases[k]
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse's own refusals
        rc = exc.code
    err = capsys.readouterr().err
    assert rc == 2, (argv, err[-500:])
    assert fragment in err, (argv, err[-500:])
    if leftover is not None:
        import pathlib

        assert not pathlib.Path(leftover).exists(), f"{argv}: left {leftover} behind"


def test_the_env_refuses_a_nan_action_naming_the_environment():
    import torch

    from warphop.env import EnvConfig, HopperEnv

    env = HopperEnv(EnvConfig(num_envs=3))
    a = torch.zeros(3, 4)
    a[1, 2] = float("nan")
    before = env.state.numpy()["body_p"].copy()
    with pytest.raises(ValueError, match=r"\[1\]"):
        env.step(a)
    assert (env.state.numpy()["body_p"] == before).all()  # nothing was stepped
