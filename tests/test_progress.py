"""warphop.progress: the one progress line of the long loops and the command line's logging."""

import logging
import pathlib

import pytest

from conftest import ROOT
from warphop import progress as P


@pytest.fixture
def clean_logger():
    """The ``warphop`` logger as the test found it (configure_logging changes its level and handlers)."""
    lg = logging.getLogger("warphop")
    level, handlers = lg.level, list(lg.handlers)
    yield lg
    lg.setLevel(level)
    lg.handlers[:] = handlers


def test_own_line_redraws_with_carriage_returns_and_ends_with_a_newline(capsys):
    with P.Progress("sweep", 4, unit="jobs", use_tqdm=False) as p:
        for k in range(1, 5):
            p.update(k, info=f"job {k}")
    err = capsys.readouterr().err
    assert err.startswith("\rsweep: 1/4 jobs (25%") and err.endswith("\n") and err.count("\n") == 1
    assert "sweep: 4/4 jobs (100%" in err and "job 4" in err
    assert p.closed


def test_disabled_progress_writes_nothing(capsys):
    assert P.progress_line(False, "x") is None
    p = P.Progress("x", 3, enabled=False)
    p.update(2)
    p.close()
    assert capsys.readouterr().err == ""


def test_callback_starts_a_new_line_per_run(capsys, monkeypatch):
    monkeypatch.setattr(P, "_tqdm", lambda: None)  # the own writer, whether or not tqdm is installed
    cb = P.progress_line(True, "rollout")
    for n in (2, 3):
        for k in range(1, n + 1):
            cb(k, n)
    err = capsys.readouterr().err
    assert err.count("\n") == 2 and "rollout: 2/2 steps" in err and "rollout: 3/3 steps" in err


def test_tqdm_draws_the_line_where_installed(capsys):
    pytest.importorskip("tqdm")
    cb = P.progress_line(True, "evaluate")
    for k in range(1, 6):
        cb(k, 5, "apex 1.30 m")
    err = capsys.readouterr().err
    assert "evaluate" in err and "5/5" in err and "apex 1.30 m" in err


def test_cli_logging_writes_plain_info_to_the_current_stderr(capsys, clean_logger):
    P.configure_logging()
    P.configure_logging()  # idempotent: one handler
    assert sum(isinstance(h, P._Handler) for h in clean_logger.handlers) == 1
    log = logging.getLogger("warphop.some.module")
    log.info("selection: policy.pt sustained 100%")
    log.debug("hidden at INFO")
    log.warning("a warning")
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err == "selection: policy.pt sustained 100%\nwarning: a warning\n"


def test_quiet_keeps_warnings_and_verbose_adds_debug(capsys, clean_logger):
    log = logging.getLogger("warphop.x")
    P.configure_logging(quiet=True)
    log.info("info")
    log.warning("warn")
    assert capsys.readouterr().err == "warning: warn\n"
    P.configure_logging(verbose=True)
    log.debug("dbg")
    assert capsys.readouterr().err == "dbg\n"


def test_a_log_message_clears_the_own_line_first(capsys, clean_logger, monkeypatch):
    monkeypatch.setattr(P, "_tqdm", lambda: None)
    P.configure_logging()
    p = P.Progress("train", 10, use_tqdm=False)
    p.update(3)
    logging.getLogger("warphop.y").info("checkpoint written")
    p.update(10)
    err = capsys.readouterr().err
    assert "\r" + " " * len("train: 3/10 it (30%, 0 s, eta 0 s)") + "\rcheckpoint written\n" in err


def test_library_code_draws_no_progress_lines_of_its_own():
    """Carriage-return lines and flushed stderr prints live in warphop/progress.py only."""
    offenders = []
    for path in sorted((pathlib.Path(ROOT) / "warphop").rglob("*.py")):
        if path.name == "progress.py":
            continue
        text = path.read_text()
        for needle in ('"\\r', "sys.stderr, flush=True"):
            if needle in text:
                offenders.append(f"{path.relative_to(ROOT)}: {needle}")
    assert offenders == [], offenders
