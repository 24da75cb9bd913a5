import fnmatch
import os

import numpy as np
import pytest

pytest_plugins = ["pytester"]  # tests/test_suite_rules.py runs this conftest's CI rule on a scratch suite

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

import warphop  # noqa: E402  (configures Warp's kernel cache inside the checkout once Warp is imported)


@pytest.fixture(scope="session")
def asset():
    return warphop.load_asset()


def make_sim(num_envs=1, substeps=8, requires_grad=False, asset=None):
    return warphop.Simulator(
        num_envs=num_envs, asset=asset, config=warphop.SimConfig(substeps=substeps, requires_grad=requires_grad)
    )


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


# The two tiers: `make test` (what CI runs) runs every test; `make test-fast` runs
# `pytest -m "not slow"`. The slow tests are marked here, in this one list, by node-id pattern
# (fnmatch, relative to the repository root): a file marks every test in it, a test name marks
# every parametrisation of it. Every test marked `newton` (the Newton backend) is slow as well.
# tests/test_slow_marks.py checks that each pattern still names a test file and function that exist.
SLOW_TESTS = (
    # experiments' --test runs, the report, training sweeps
    "tests/test_experiments.py",
    # the Newton backend (and every test marked newton, below)
    "tests/test_newton.py",
    # headless-Chromium viewer sessions
    "tests/test_viewer.py::test_viewer_in_headless_chromium",
    "tests/test_viewer.py::test_playback_in_the_viewer",
    # PPO training runs (the module fixture tiny_run trains), behaviour cloning, ONNX export
    "tests/test_train.py::test_same_seed_gives_identical_parameters",
    "tests/test_train.py::test_run_folder_has_config_record_and_checkpoints",
    "tests/test_train.py::test_resume_restores_optimizer_iteration_normaliser_and_rng",
    "tests/test_train.py::test_critic_warm_up_freezes_the_actor_and_a_resume_does_not_repeat_it",
    "tests/test_train.py::test_ppo_storage_holds_the_observation_each_action_was_sampled_from",
    "tests/test_train.py::test_ship_writes_the_four_files_with_segments_lineage_and_totals",
    "tests/test_train.py::test_a_tiny_training_run_raises_the_reward",
    "tests/test_train.py::test_onnx_export_matches_torch_and_drives_the_same_rollout",
    "tests/test_train.py::test_behaviour_cloning_imitates_the_teacher_and_freezes_the_normaliser",
    "tests/test_exploration.py::test_noise_state_advances_in_rollouts_only_not_in_ppo_updates",
    "tests/test_exploration.py::test_privileged_critic_sees_the_group_and_the_actor_and_onnx_do_not",
    "tests/test_exploration.py::test_a_mode_noise_run_resumes_and_its_checkpoint_loads_as_a_plain_deterministic_actor",
    "tests/test_exploration.py::test_the_collective_preset_learns_to_spend_less_thrust_and_the_fixed_set_reward_rises",
    # analytic-policy-gradient training runs
    "tests/test_apg.py::test_apg_steps_lower_the_loss_on_a_fixed_batch",
    "tests/test_apg.py::test_apg_same_seed_gives_identical_parameters",
    "tests/test_apg.py::test_apg_run_writes_ppo_compatible_checkpoints_and_resumes",
    "tests/test_apg.py::test_apg_non_finite_gradient_stops_the_run_naming_iteration_and_window",
    # tuners: pid-tune, reward-tune, min-energy-hop, power-estimator training
    "tests/test_pid_tune.py::test_a_tiny_tuning_run_lowers_the_loss",
    "tests/test_pid_tune.py::test_cli_writes_curve_and_gains_that_load",
    "tests/test_pid_tune.py::test_several_seeds_keep_the_run_with_the_least_validation_energy",
    "tests/test_pid_tune.py::test_bench_reports_gradient_over_forward",
    "tests/test_reward_tune.py::test_meta_gradient_matches_a_finite_difference_of_the_lookahead_objective",
    "tests/test_reward_tune.py::test_cli_tiny_run_writes_history_plot_and_loadable_weights",
    "tests/test_reward_tune.py::test_compare_ppo_trains_both_arms_from_one_warm_start_with_the_given_weights",
    "tests/test_min_energy.py::test_optimisation_lowers_the_objective",
    "tests/test_min_energy.py::test_verified_result_meets_the_apex_and_beats_the_reference_pulse",
    "tests/test_min_energy.py::test_cli_writes_json_and_png_and_is_seeded",
    "tests/test_power_estimator.py::test_training_picks_lowest_validation_checkpoint_and_is_seeded",
    "tests/test_power_estimator.py::test_shipped_estimator_beats_every_static_baseline_on_heldout_mae",
    "tests/test_power_cli.py::test_validate_json_table",
    "tests/test_power_cli.py::test_train_tiny_and_bad_data",
    # long closed-loop rollouts and finite-difference checks through them
    "tests/test_pid.py::test_paper_gains_sustain_hopping_at_1p2m",
    "tests/test_pid.py::test_gradients_match_finite_differences_*",
    "tests/test_compare.py::test_controllers_see_identical_starts_and_the_outputs_are_written",
    "tests/test_compare.py::test_the_sustained_fraction_counts_every_start",
    "tests/test_estimation.py::test_eskf_tracks_truth_in_nominal_hopping",
    "tests/test_estimation.py::test_delayed_replay_equals_on_time_filter",
    "tests/test_estimation.py::test_spring_geometry_matches_the_simulator",
    "tests/test_estimation.py::test_pid_estimator_tracks_truth",
    "tests/test_estimation.py::test_scripted_hopping_sustained_on_estimated_state",
    "tests/test_estimation.py::test_shipped_onnx_policy_hops_on_estimated_state",
    "tests/test_estimation.py::test_experiment_smoke",
    "tests/test_estimation.py::test_pid_hops_on_its_own_estimator",
)


def _is_slow(nodeid: str) -> bool:
    return any(
        fnmatch.fnmatchcase(nodeid, pat) or fnmatch.fnmatchcase(nodeid, pat + "[[]*") or fnmatch.fnmatchcase(nodeid, pat + "::*")
        for pat in SLOW_TESTS
    )


def pytest_collection_modifyitems(config, items):
    for item in items:
        if _is_slow(item.nodeid) or item.get_closest_marker("newton") is not None:
            item.add_marker(pytest.mark.slow)
