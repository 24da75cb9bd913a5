"""Rules of the test suite itself (tests/conftest.py): in CI a skip is a failure."""

from __future__ import annotations


def test_a_skip_fails_in_ci_and_stays_a_skip_elsewhere(pytester, monkeypatch):
    import pathlib

    pytester.makeconftest(pathlib.Path(__file__).with_name("conftest.py").read_text())
    pytester.makepyfile(
        "import pytest\n\ndef test_needs_widget():\n    pytest.skip('no widget installed')\n\n"
        "@pytest.mark.skipif(True, reason='file not shipped')\ndef test_needs_file():\n    pass\n"
    )
    monkeypatch.setenv("CI", "true")
    r = pytester.runpytest_inprocess("-p", "no:cacheprovider")
    r.assert_outcomes(failed=1, errors=1)  # a skip in setup (skipif) fails as an error
    assert "no widget installed" in r.stdout.str() and "file not shipped" in r.stdout.str()
    monkeypatch.setenv("CI", "")
    pytester.runpytest_inprocess("-p", "no:cacheprovider").assert_outcomes(skipped=2)
