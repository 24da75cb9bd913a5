"""Progress display and log output for the command line.

Every long loop (a rollout's steps, an evaluation, training and tuning iterations, the
experiments' sweeps) reports through :class:`Progress`, or through :func:`progress_line`, the ``cb(k,
n)`` callback the rollouts and sweeps take. It draws one line on stderr: with tqdm where tqdm is
installed, otherwise a ``\\r``-redrawn line of its own (label, k/n, percent, elapsed, eta).

Whether a line is drawn is the caller's choice (the commands' ``--progress`` / ``--no-progress``,
off with ``--json``), not the log level: ``train --quiet`` keeps its one progress line.

Diagnostics go through :mod:`logging` (module loggers under ``warphop``); the library configures
no handler, the command line does (:func:`configure_logging`: plain messages on stderr, INFO by
default, WARNING with ``--quiet``, DEBUG with ``--verbose``). Results a command prints (tables,
``--json``) stay on stdout and are not logging.
"""

from __future__ import annotations

import logging
import sys
import time

__all__ = ["Progress", "progress_line", "configure_logging"]

_ROOT = logging.getLogger("warphop")

_MIN_REDRAW_S = 0.2  # the own line redraws when the percentage changes or this long after the last
# draw, so a 10 000-step rollout redraws about a hundred times, not ten thousand

_active: "Progress | None" = None  # the line being drawn, cleared before a log message is written


def _tqdm():
    """tqdm's class, or None where tqdm is not installed (imported on first use: ``--help`` stays fast)."""
    try:
        from tqdm import tqdm
    except ImportError:
        return None
    return tqdm


class Progress:
    """``k`` of ``total`` done, on one stderr line.

    ``update(k, info)`` sets the count and a short note shown after it (a loss, a metric);
    ``advance(info)`` adds one; the line ends (newline) when ``k`` reaches ``total`` or on
    :meth:`close`. ``enabled=False`` makes every call a no-op; ``use_tqdm=False`` draws the own
    line even where tqdm is installed. Use as a context manager to end the line on an exception too.
    """

    def __init__(self, label: str, total: int, unit: str = "it", enabled: bool = True, use_tqdm: bool | None = None):
        self.label, self.total, self.unit = label, max(int(total), 0), unit
        self.enabled = bool(enabled)
        self.k = 0
        self.closed = not self.enabled
        self._t0 = time.perf_counter()
        self._drawn_at = -1.0
        self._drawn_pct = -1
        self._width = 0
        self._info = ""
        self._bar = None
        tqdm = _tqdm() if use_tqdm is not False else None
        if self.enabled and tqdm is not None:
            self._bar = tqdm(
                total=self.total,
                desc=label,
                unit=f" {unit}",
                file=sys.stderr,
                leave=True,
                dynamic_ncols=True,
                mininterval=_MIN_REDRAW_S,
            )

    def __enter__(self) -> "Progress":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def update(self, k: int, info: str = "") -> None:
        """``k`` of ``total`` done; ``info`` replaces the note after the count."""
        global _active
        if self.closed:
            return
        self.k = min(max(int(k), 0), self.total)
        if info:
            self._info = info
        done = self.k >= self.total
        if self._bar is not None:
            if info:
                self._bar.set_postfix_str(info, refresh=False)
            self._bar.update(self.k - self._bar.n)
        else:
            _active = self
            pct = int(100 * self.k / max(self.total, 1))
            now = time.perf_counter()
            if done or pct != self._drawn_pct or now - self._drawn_at >= _MIN_REDRAW_S:
                self._draw(now, pct)
        if done:
            self.close()

    def advance(self, info: str = "") -> None:
        """One more done."""
        self.update(self.k + 1, info)

    def close(self) -> None:
        """End the line (idempotent)."""
        global _active
        if self.closed:
            return
        self.closed = True
        if self._bar is not None:
            self._bar.close()
            return
        if self._drawn_pct < 0 or self._drawn_at < 0:
            self._draw(time.perf_counter(), int(100 * self.k / max(self.total, 1)))
        sys.stderr.write("\n")
        sys.stderr.flush()
        if _active is self:
            _active = None

    def line(self, now: float | None = None) -> str:
        """The text of the own line: ``label: k/n unit (p%, elapsed, eta) info``."""
        el = (time.perf_counter() if now is None else now) - self._t0
        pct = int(100 * self.k / max(self.total, 1))
        eta = el / max(self.k, 1) * (self.total - self.k)
        text = f"{self.label}: {self.k}/{self.total} {self.unit} ({pct}%, {el:.0f} s, eta {eta:.0f} s)"
        return f"{text}  {self._info}" if self._info else text

    def _draw(self, now: float, pct: int) -> None:
        text = self.line(now)
        pad = max(self._width - len(text), 0)  # blank the tail of a longer earlier line
        sys.stderr.write("\r" + text + " " * pad)
        sys.stderr.flush()
        self._width, self._drawn_at, self._drawn_pct = len(text), now, pct

    def _clear(self) -> None:
        """Blank the own line (a log message is about to be written); the next update redraws it."""
        sys.stderr.write("\r" + " " * self._width + "\r")
        self._width, self._drawn_at, self._drawn_pct = 0, -1.0, -1


def progress_line(enabled: bool, label: str, unit: str = "steps"):
    """A ``cb(k, n, info="")`` callback drawing a :class:`Progress` line (a new one whenever the
    previous ended or ``n`` changes), or None when not ``enabled``: what rollouts, evaluations,
    tuning loops and sweeps take."""
    if not enabled:
        return None
    state: dict = {}

    def cb(k: int, n: int, info: str = "") -> None:
        p = state.get("p")
        if p is None or p.closed or p.total != n:
            p = state["p"] = Progress(label, n, unit)
        p.update(k, info)

    return cb


class _Handler(logging.Handler):
    """Writes to the current ``sys.stderr`` (looked up per message, so a replaced stream, e.g. a
    test's capture, gets the messages), around a progress line being drawn."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            msg = self.format(record)
            bar = _active
            tqdm = _tqdm()
            if tqdm is not None and getattr(tqdm, "_instances", None):
                tqdm.write(msg, file=sys.stderr)
                return
            if bar is not None and not bar.closed and bar._width:
                bar._clear()
            sys.stderr.write(msg + "\n")
            sys.stderr.flush()
        except Exception:  # logging must never take the command down
            self.handleError(record)


class _Format(logging.Formatter):
    """Plain messages; warnings and errors prefixed with their level."""

    def format(self, record: logging.LogRecord) -> str:
        msg = super().format(record)
        return msg if record.levelno < logging.WARNING else f"{record.levelname.lower()}: {msg}"


def configure_logging(quiet: bool = False, verbose: bool = False) -> None:
    """The command line's logging: one handler on the ``warphop`` logger writing plain messages to
    stderr, level INFO (``quiet``: WARNING; ``verbose``: DEBUG).
    Calling it again only changes the level."""
    level = logging.WARNING if quiet else logging.DEBUG if verbose else logging.INFO
    _ROOT.setLevel(level)
    if not any(isinstance(h, _Handler) for h in _ROOT.handlers):
        h = _Handler()
        h.setFormatter(_Format("%(message)s"))
        _ROOT.addHandler(h)
