"""Dependencies point one way: core -> feature packages -> CLI and experiments (docs/architecture.md,
"Layout").

The core is the simulator and what every feature shares (CORE below); the feature packages build
on it. Checked here: importing every core module in a fresh interpreter loads no feature package,
and no core module imports one anywhere in its source, not even inside a function (a lazy import
would load the feature on first use). The controller registry's ``"module:function"`` strings
(``warphop.controllers.CONTROLLER_FACTORIES``) are data, looked up when a spec names them.
"""

from __future__ import annotations

import ast
import importlib.util
import json
import os
import subprocess
import sys

from conftest import ROOT

CORE = (
    "warphop",
    "warphop._warp_setup",
    "warphop.asset",
    "warphop.actuation",
    "warphop.sim",
    "warphop.observation",
    "warphop.trajectory",
    "warphop.metrics",
    "warphop.controllers",
    "warphop.rollout",
    "warphop.diff",
    "warphop.optim",
    "warphop.newton_backend",
    "warphop.bench",
    "warphop.task",
    "warphop.progress",
    "warphop.kernels",
    "warphop.kernels.dynamics",
    "warphop.kernels.record",
    "warphop.kernels.observation",
    "warphop.kernels.env",
    "warphop.kernels.plant",
    "warphop.kernels.pid",
    "warphop.kernels.pid_adjoint",
    "warphop.kernels.pid_loss",
    "warphop.kernels.diff_loss",
    "warphop.kernels.newton_coupling",
)
FEATURES = (
    "warphop.power",
    "warphop.estimation",
    "warphop.rl",
    "warphop.pid",
    "warphop.tuning",
    "warphop.viewer",
    "warphop.env",
    "warphop.compare",
    "warphop.demo",
    "warphop.report",
    "warphop.cli",
    "warphop._cli_common",
)
"""Feature packages and the modules that compose them (the env, compare, demo, report, the CLI)."""


def _is_feature(name: str) -> bool:
    return any(name == f or name.startswith(f + ".") for f in FEATURES)


def test_importing_the_core_loads_no_feature_package():
    script = (
        "import importlib, json, sys\n"
        f"features = {FEATURES!r}\n"
        "pulled = {}\n"
        f"for mod in {CORE!r}:\n"
        "    importlib.import_module(mod)\n"
        "    got = sorted(m for m in sys.modules if any(m == f or m.startswith(f + '.') for f in features))\n"
        "    new = [m for m in got if not any(m in v for v in pulled.values())]\n"
        "    if new:\n"
        "        pulled[mod] = new\n"
        "print(json.dumps(pulled))\n"
    )
    r = subprocess.run(
        [sys.executable, "-c", script],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=300,
        env=os.environ | {"OMP_NUM_THREADS": "1"},
    )
    assert r.returncode == 0, r.stderr[-3000:]
    pulled = json.loads(r.stdout.strip().splitlines()[-1])
    assert pulled == {}, f"core modules that load feature packages: {pulled}"


def test_no_core_module_imports_a_feature_package_anywhere():
    offenders = []
    for mod in CORE:
        origin = importlib.util.find_spec(mod).origin
        tree = ast.parse(open(origin, encoding="utf-8").read(), origin)
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            else:
                continue
            offenders += [f"{mod}:{node.lineno} imports {n}" for n in names if _is_feature(n)]
    assert offenders == [], "\n".join(offenders)
