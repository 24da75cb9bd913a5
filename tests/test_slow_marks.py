"""The slow-test list of tests/conftest.py (``make test-fast`` leaves those tests out): every pattern
names a test file and, where it names a test, a function that exists, so a renamed test cannot
slip into the fast tier unnoticed or leave a dead entry behind."""

from __future__ import annotations

import fnmatch
import os
import re

from conftest import ROOT, SLOW_TESTS, _is_slow


def test_every_slow_pattern_names_an_existing_test():
    for pat in SLOW_TESTS:
        path, _, name = pat.partition("::")
        file = os.path.join(ROOT, path)
        assert os.path.isfile(file), f"SLOW_TESTS entry {pat!r}: no file {path}"
        if name:
            defs = re.findall(r"^def (test_\w+)\(", open(file).read(), re.M)
            assert any(fnmatch.fnmatchcase(d, name) for d in defs), f"SLOW_TESTS entry {pat!r}: no such test in {path}"


def test_patterns_mark_files_tests_and_their_parametrisations():
    assert _is_slow("tests/test_newton.py::test_passive_drop_matches")
    assert _is_slow("tests/test_pid.py::test_gradients_match_finite_differences_in_stance")
    assert _is_slow("tests/test_train.py::test_a_tiny_training_run_raises_the_reward")
    assert not _is_slow("tests/test_train.py::test_a_tiny_training_run_raises_the_reward_twice")
    assert not _is_slow("tests/test_dynamics.py::test_stance_duration")
    assert not _is_slow("tests/test_newton_extra.py::test_x")
