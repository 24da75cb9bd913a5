import os

import numpy as np
import pytest

pytest_plugins = ["pytester"]  # tests/test_suite_rules.py runs this conftest's CI rule on a scratch suite

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

import warphop  # noqa: E402  (configures Warp's kernel cache inside the checkout)


@pytest.fixture(scope="session")
def asset():
    return warphop.load_asset()


def make_sim(num_envs=1, substeps=8, requires_grad=False, asset=None):
    return warphop.Simulator(num_envs=num_envs, asset=asset,
                             config=warphop.SimConfig(substeps=substeps, requires_grad=requires_grad))


def rollout(sim, steps, controller=None, rotors_on=True, u=None, **reset):
    """Run ``steps`` control steps; returns dict of stacked numpy arrays (T+1, N, ...)."""
    s0, s1 = sim.state(), sim.state()
    sim.reset(s0, **reset)
    c = sim.control()
    c.rotors_on = rotors_on
    if u is not None:
        c.u_target.assign(np.broadcast_to(np.asarray(u, np.float32), (sim.num_envs, 4)).copy())
    frames = [s0.numpy()]
    for t in range(steps):
        if controller is not None:
            controller(t, s0, c)
        sim.step(s0, s1, c)
        s0, s1 = s1, s0
        frames.append(s0.numpy())
    return {k: np.stack([f[k] for f in frames]) for k in frames[0]}


# In CI (CI=true) every dependency the project declares is installed and every shipped file is
# present, so a skip there hides a missing part: report it as a failure that names the reason.
@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    if os.environ.get("CI", "").lower() == "true" and report.skipped and not hasattr(report, "wasxfail"):
        reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else str(report.longrepr)
        report.outcome = "failed"
        report.longrepr = f"skipped in CI (CI=true), where nothing may be missing: {reason}"
