"""The command line: simulate writes the trajectory format; bad input exits non-zero, naming it; the
generated commands take their help from the settings dataclasses' field docstrings and their defaults
from the fields, keep the earlier flag spellings, and print their help without torch or Warp."""

import ast
import dataclasses
import inspect
import json
import os
import re
import subprocess
import sys
import textwrap
import typing

import numpy as np
import pytest

from conftest import ROOT
from warphop.trajectory import REQUIRED_KEYS, TrajectoryError, load_trajectory


def _run(*args):
    return subprocess.run([sys.executable, "-m", "warphop.cli", *args], capture_output=True, text=True, cwd=ROOT)


def test_simulate_passive_drop_touchdown_speed(tmp_path):
    """A drop from 1.2 m touches down at the free-fall speed, 4.21 m/s +- 0.5 %, read at the first contact
    substep."""
    out = tmp_path / "drop.npz"
    r = _run("simulate", "--controller", "off", "--init-pos", "0", "0", "1.2", "--duration", "2", "--out", str(out), "--json")
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    td = summary["envs"][0]["touchdown_speeds"][0]
    assert td == pytest.approx(4.21, rel=0.005)
    arrays, meta = load_trajectory(out)
    assert set(REQUIRED_KEYS) <= set(arrays)
    T = len(arrays["t"])
    assert T == 201 and arrays["p"].shape == (T, 1, 3) and arrays["q"].shape == (T, 1, 4)
    np.testing.assert_allclose(np.linalg.norm(arrays["q"][:, 0], axis=1), 1.0, atol=1e-5)
    assert arrays["q"][0, 0] == pytest.approx([1, 0, 0, 0])  # (w, x, y, z)
    assert meta["controller"] == "off" and meta["backend"] == "fused" and meta["substeps"] == 8
    assert np.all(arrays["thrust"] == 0)  # rotors off entirely


def test_simulate_constant_per_motor(tmp_path):
    out = tmp_path / "c.npz"
    r = _run(
        "simulate",
        "--controller",
        "constant:0.7,0.6,0.7,0.6",
        "--init-pos",
        "0",
        "0",
        "1.0",
        "--duration",
        "0.5",
        "--num-envs",
        "3",
        "--out",
        str(out),
    )
    assert r.returncode == 0, r.stderr
    a, _ = load_trajectory(out)
    assert a["u_target"].shape == (51, 3, 4)
    np.testing.assert_allclose(a["u_target"][1, 0], [0.7, 0.6, 0.7, 0.6], atol=1e-6)
    # M1, M3 faster than M2, M4: tau_z = -K (u1^2 + u3^2 - u2^2 - u4^2) < 0, yaw rate negative
    assert a["w"][-1, 0, 2] < 0


@pytest.mark.parametrize(
    "args, fragment",
    [
        (["--controller", "constant:1.5"], "outside [0, 1]"),
        (["--controller", "constant:0.1,0.2"], "1 or 4"),
        (["--controller", "warp-drive"], "unknown controller"),
        (["--controller", "scripted:9"], "outside (0.3, 3.0)"),
        (["--duration", "nan"], "--duration"),
        (["--num-envs", "0"], "--num-envs"),
        (["--init-pos", "0", "0"], "--init-pos"),
    ],
)
def test_simulate_bad_flags(args, fragment):
    r = _run("simulate", *args)
    assert r.returncode == 2
    assert fragment in r.stderr


def test_trajectory_loader_rejects_bad_files(tmp_path):
    bad = tmp_path / "bad.npz"
    np.savez(bad, t=np.arange(3.0))
    with pytest.raises(TrajectoryError, match="meta"):
        load_trajectory(bad)
    txt = tmp_path / "x.npz"
    txt.write_text("not numpy")
    with pytest.raises(TrajectoryError, match="not a trajectory"):
        load_trajectory(txt)


def test_rollouts_record_plant_and_estimated_power(tmp_path):
    """Every rollout records the plant's power, battery voltage, soc and the estimator's P_hat."""
    out = tmp_path / "hover.npz"
    r = _run("simulate", "--controller", "constant:0.669", "--duration", "1.5", "--out", str(out))
    assert r.returncode == 0, r.stderr
    a, _ = load_trajectory(out)
    for k in ("power_plant", "power_est", "battery_voltage", "soc"):
        assert a[k].shape == (151, 1), k
    # the plant is calibrated to about 50 W for four motors at hover (docs/power.md); the estimator agrees at steady state
    assert a["power_plant"][-1, 0] == pytest.approx(50, rel=0.1)
    assert a["power_est"][-1, 0] == pytest.approx(a["power_plant"][-1, 0], rel=0.05)
    assert np.all(np.diff(a["soc"][:, 0]) <= 0) and a["soc"][-1, 0] < 1.0


def test_scripted_hopper_keeps_hopping_near_its_apex():
    """``scripted:1.3`` hops repeatedly; every apex after the first lies within 0.25 m of 1.3 m."""
    r = _run("simulate", "--controller", "scripted:1.3", "--duration", "10", "--num-envs", "2", "--json", "--no-progress")
    assert r.returncode == 0, r.stderr
    envs = json.loads(r.stdout)["envs"]
    ap = envs[0]["apex_heights"]
    assert len(ap) >= 6
    assert all(abs(h - 1.3) < 0.25 for h in ap[1:]), ap
    assert envs[1]["apex_heights"] == ap  # vectorised: identical starts give identical hops


# --------------------------------------------------------------------------------------------
# the generated command line (tyro over the settings dataclasses, docs/cli.md)


def _help(*args) -> str:
    """``warphop ARGS --help`` as one line of words (tyro draws boxes and wraps the text)."""
    r = _run(*args, "--help")
    assert r.returncode == 0, r.stderr
    return " ".join(re.sub("[\u2500-\u257f]", " ", r.stdout).split())


def _field_docstrings(cls) -> dict[str, str]:
    """{field: its docstring (the string literal after it), whitespace collapsed} of a dataclass."""
    out = {}
    for klass in reversed(cls.__mro__[:-1]):
        body = ast.parse(textwrap.dedent(inspect.getsource(klass))).body[0].body
        for a, b in zip(body, body[1:]):
            if isinstance(a, ast.AnnAssign) and isinstance(b, ast.Expr) and isinstance(b.value, ast.Constant):
                out[a.target.id] = " ".join(b.value.value.replace("``", "").split())
    return out


def _generated_commands():
    """(name, settings dataclasses, flag table) of each command tyro generates."""
    from warphop import cli
    from warphop.pid import cli as pid_cli
    from warphop.rl import cli as rl_cli
    from warphop.rl.config import APGConfig, TrainConfig
    from warphop.tuning import cli as tuning_cli
    from warphop.tuning import min_energy_cli
    from warphop.viewer import cli as viewer_cli

    return [
        ("simulate", [cli.SimulateConfig], {}),
        ("bench", [cli.BenchConfig], {}),
        ("demo", [cli.DemoConfig], {}),
        ("train", [TrainConfig, rl_cli.TrainRun, rl_cli.PPOTrain], rl_cli.TRAIN_FLAGS),
        ("train --algo apg", [APGConfig, rl_cli.TrainRun], rl_cli.TRAIN_FLAGS),
        ("play", [rl_cli.PlayConfig], {}),
        ("evaluate", [rl_cli.EvaluateConfig], {}),
        ("compare", [rl_cli.CompareConfig], {}),
        ("pid-tune", [pid_cli.TuneConfig, pid_cli.PidTuneRun], pid_cli.PID_TUNE_FLAGS),
        ("reward-tune", [tuning_cli.RewardTuneConfig, tuning_cli.RewardTuneRun], tuning_cli.REWARD_TUNE_FLAGS),
        ("view", [viewer_cli.ViewerConfig, viewer_cli.ViewRun], viewer_cli.VIEW_FLAGS),
        ("min-energy-hop", [min_energy_cli.MinEnergyConfig, min_energy_cli.MinEnergyRun], min_energy_cli.MIN_ENERGY_FLAGS),
    ]


def test_help_text_is_the_dataclass_field_docstring():
    from warphop.pid.config import TuneConfig
    from warphop.rl.config import APGConfig, TrainConfig

    for args, cls, field, flag in (
        (["train"], TrainConfig, "noise_beta", "--noise-beta"),
        (["train", "--algo", "apg"], APGConfig, "anchor_weight", "--anchor-weight"),
        (["pid-tune"], TuneConfig, "select_every", "--select-every"),
    ):
        doc = _field_docstrings(cls)[field]
        text = _help(*args)
        assert f"{flag} " in text and doc in text, (args, doc)


def test_every_generated_option_has_help_and_every_seed_a_number():
    for name, classes, flags in _generated_commands():
        for cls in classes:
            docs = _field_docstrings(cls)
            hints = typing.get_type_hints(cls)
            for f in dataclasses.fields(cls):
                hidden = getattr(flags.get(cls, {}).get(f.name), "hidden", False)
                if not hidden and not dataclasses.is_dataclass(hints[f.name]):
                    assert docs.get(f.name), f"warphop {name}: {cls.__name__}.{f.name} has no docstring (no help)"
                if f.name == "seed":  # one documented default per command, never None
                    assert isinstance(f.default, int), f"warphop {name}: seed defaults to {f.default!r}"


def test_a_default_is_written_once_in_the_dataclass():
    """The help shows the dataclass's value: TuneConfig.iters for pid-tune --iterations, the preset's
    max_iterations for train (cpu by default, paper with --preset paper)."""
    from warphop.pid.config import TuneConfig
    from warphop.rl.cli import DEFAULT_PRESET
    from warphop.rl.config import PRESETS, TrainConfig

    def default_of(text, flag):
        m = re.search(re.escape(flag) + r" INT (?:[^(]|\([^d])*\(default: (\S+?)\)", text)
        assert m, (flag, text[:2000])
        return m.group(1)

    assert default_of(_help("pid-tune"), "--iterations") == str(TuneConfig().iters)
    assert default_of(_help("train"), "--iterations") == str(PRESETS[DEFAULT_PRESET]["max_iterations"])
    assert default_of(_help("train", "--preset", "paper"), "--iterations") == str(TrainConfig().max_iterations)


def test_earlier_flag_spellings_parse_to_the_same_config():
    from warphop.pid.cli import pid_tune_args
    from warphop.rl.cli import train_args
    from warphop.tuning.cli import reward_tune_args
    from warphop.tuning.min_energy_cli import min_energy_hop_args
    from warphop.viewer.cli import view_args

    pairs = [
        (
            train_args,
            "--iters 7 --steps 5 --threads 1 --noise-std 0.1 --critic-warmup 3",
            "--iterations 7 --num-steps-per-env 5 --torch-threads 1 --init-noise-std 0.1 --critic-warmup-iterations 3",
        ),
        (
            train_args,
            "--algo apg --iters 7 --threads 1 --noise-std 0.1 --critic-warmup 3 --no-bootstrap",
            "--algo apg --max-iterations 7 --torch-threads 1 --action-noise-std 0.1 --critic-warmup-iterations 3",
        ),
        (pid_tune_args, "--iters 3 --fixed-batch --no-eval", "--iterations 3 --no-resample --no-evaluate"),
        (
            reward_tune_args,
            "--iters 2 --burn-in 0.5 --spread 0.2 --horizon 0.1 --no-carry --threads 1",
            "--iterations 2 --burn-in-s 0.5 --burn-in-spread-s 0.2 --horizon-s 0.1 --no-carry-policy --torch-threads 1",
        ),
        (view_args, "--paused --port 8090", "--start-paused --port 8090"),
        (min_energy_hop_args, "--iters 5 --margin 0.2", "--iterations 5 --margin-s 0.2"),
    ]
    for parse, old, new in pairs:
        a, b = parse(old.split()), parse(new.split())
        assert a == b, (old, a, b)
    cfg = train_args("--iters 7 --steps 5".split()).training
    assert (cfg.max_iterations, cfg.num_steps_per_env) == (7, 5)
    assert pid_tune_args(["--fixed-batch"]).tuning.resample is False


EARLIER_COMMAND_LINES = {
    # every flag these commands took before they were generated from their dataclasses
    "simulate": "--controller off --asset a.usda --init-pos 0 0 1 --target 0 0 1.2 --duration 1 --num-envs 2 "
    "--backend newton --substeps 4 --estimated --seed 1 --device cpu --out o.npz --json --no-progress",
    "bench": "--num-envs 8 16 --steps 3 --newton-steps 2 --substeps 8 --no-newton --device cpu --train --apg "
    "--preset paper --iterations 2 --threads 1 --json",
    "train": "--algo ppo --preset cpu --seed 1 --iterations 2 --num-envs 8 --steps 4 --variant no_energy "
    "--curriculum-max 0.5 --action-noise colored --noise-beta 1 --noise-std 0.1 --privileged-critic "
    "--no-privileged-critic --init-actor x.pt --device cpu --threads 1 --run-dir r --resume c.pt "
    "--reward-weights w.json --evaluate --quiet --json",
    "train --algo apg": "--horizon 8 --actor-step adam --action-step 0.01 --gradient-modes all --attitude-gradient 0.5 "
    "--bootstrap --no-bootstrap --anchor-weight 1 --critic-warmup 2 --save-interval 3 --seed 1 "
    "--iterations 2 --num-envs 8 --device cpu --threads 1 --noise-std 0.1 --init-actor none "
    "--run-dir r --resume c.pt --evaluate --quiet --json",
    "play": "--controller pid --seed 1 --duration 2 --out o.npz --plot p.png --json --no-progress --target 0 0 1.2 "
    "--init-pos 0 0 1",
    "evaluate": "--controller pid --seed 1 --duration 2 --out o.npz --plot p.png --json --no-progress --heights 1.0 1.2 "
    "--per-height 2 --randomize",
    "compare": "--controllers pid ppo --heights 1.0 1.2 --per-height 2 --seed 1 --duration 2 --randomize --out-dir o "
    "--json --no-progress",
    "view": "--host 0.0.0.0 --port 8090 --controllers pid off --asset a.usda --init-pos 0 0 1 --target 0 0 1.2 "
    "--trajectory t.npz --speed 2 --paused --seed 1 --device cpu --verbose --screenshot s.png --warmup 2",
    "pid-tune": "--iters 2 --num-envs 8 --horizon 1 --lr 0.01 --seed 1 --seeds 0 1 --w-energy 1 --w-apex 2 "
    "--w-landing 3 --w-failure 4 --init g.json --fixed-batch --out-dir o --gains-out g.json --eval-envs 4 "
    "--eval-duration 2 --select-every 0 --val-envs 4 --no-eval --bench --bench-repeats 2 --device cpu "
    "--json --no-progress",
    "reward-tune": "--policy p.pt --iters 2 --num-envs 4 --horizon 0.1 --burn-in 0.1 --spread 0.1 --inner-step 0.01 "
    "--meta-lr 0.1 --max-ratio 2 --params w_E w_A --tune-sigmas --init w.json --no-carry "
    "--no-validation --select last --seed 1 --out-dir o --weights-out w.json --compare "
    "--eval-weights e.json --eval-seeds 42 43 --eval-iterations 2 --eval-per-height 1 "
    "--eval-duration 2 --eval-checkpoints --threads 1 --device cpu --json --no-progress",
    "min-energy-hop": "--height 1.0 --heights 1.0 1.2 --hops 1 --lead-in 0 --iters 3 --starts 2 --lr 0.1 "
    "--lr-final 0.5 --rho 100 --al-every 0 --apex-tol 0.02 --periodic-tol 0.03 --margin 0.2 "
    "--ref-trigger-z 0.33 --ref-u 0.8 --log-every 1 --seed 1 --asset a.usda --device cpu "
    "--out-dir o --json --no-progress",
    "demo": "--out-dir o",
}


@pytest.mark.parametrize("command", sorted(EARLIER_COMMAND_LINES))
def test_every_earlier_flag_still_parses(command):
    from warphop import cli
    from warphop._cli_common import parse
    from warphop.pid.cli import pid_tune_args
    from warphop.rl import cli as rl_cli
    from warphop.tuning.cli import reward_tune_args
    from warphop.tuning.min_energy_cli import min_energy_hop_args
    from warphop.viewer.cli import view_args

    parsers = {
        "simulate": cli.SimulateConfig,
        "bench": cli.BenchConfig,
        "demo": cli.DemoConfig,
        "play": rl_cli.PlayConfig,
        "evaluate": rl_cli.EvaluateConfig,
        "compare": rl_cli.CompareConfig,
    }
    argv = EARLIER_COMMAND_LINES[command].split()
    if command in parsers:
        parsed = parse(parsers[command], argv, prog=f"warphop {command}")
    else:
        fn = {
            "train": rl_cli.train_args,
            "train --algo apg": lambda a: rl_cli.train_args(["--algo", "apg", *a]),
            "view": view_args,
            "pid-tune": pid_tune_args,
            "reward-tune": reward_tune_args,
            "min-energy-hop": min_energy_hop_args,
        }[command]
        parsed = fn(argv)
    assert dataclasses.is_dataclass(parsed)


def test_preset_values_are_the_defaults_and_explicit_flags_override_them():
    from warphop.rl.cli import DEFAULT_PRESET, train_args
    from warphop.rl.config import preset

    cmd = train_args(["--preset", "finetune", "--iterations", "7", "--seed", "3"])
    assert cmd.training == preset("finetune", max_iterations=7, seed=3)
    assert train_args([]).training == preset(DEFAULT_PRESET)
    assert train_args(["--preset=paper", "--no-select-best"]).training == preset("paper", select_best=False)
    r = _run("train", "--preset", "gpu-cluster")
    assert r.returncode == 2 and "--preset" in r.stderr


def test_help_imports_neither_torch_nor_warp():
    code = textwrap.dedent("""
        import sys
        from warphop.cli import COMMANDS, main
        for argv in [["--help"], ["train", "--algo", "apg", "--help"]] + [[name, "--help"] for name in COMMANDS]:
            try:
                main(argv)
            except SystemExit as exc:
                assert exc.code in (0, None), (argv, exc.code)
        print(sorted(m for m in ("torch", "warp", "viser", "numpy") if m in sys.modules))
    """)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().splitlines()[-1] == "[]"


def test_apg_refuses_ppo_only_flags_and_lists_its_own():
    r = _run("train", "--algo", "apg", "--steps", "5")
    assert r.returncode != 0 and "--steps is a PPO option" in r.stderr
    text = _help("train", "--algo", "apg")
    assert "--horizon INT" in text and "--num-steps-per-env" not in text and "--preset" not in text


def test_unknown_command_and_no_command_exit_2():
    assert _run("warp-drive").returncode == 2 and "unknown command 'warp-drive'" in _run("warp-drive").stderr
    r = _run()
    assert r.returncode == 2 and "COMMAND" in r.stderr


def test_import_warphop_defers_warp_and_configures_it_when_imported(tmp_path):
    code = textwrap.dedent("""
        import importlib.util, sys
        import warphop
        assert "warp" not in sys.modules
        assert importlib.util.find_spec("warp") is not None  # a lookup alone imports and configures nothing
        import warp as wp
        print(wp.config.kernel_cache_dir, wp.config.log_level == wp.LOG_WARNING, warphop.Simulator.__module__)
    """)
    env = {**os.environ, "WARPHOP_KERNEL_CACHE": str(tmp_path / "cache")}
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, env=env)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == [str(tmp_path / "cache"), "True", "warphop.sim"]
