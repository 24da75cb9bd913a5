"""The power bench: the paper's PWM protocol on the plant, the CSV log schema, loading and resampling.

Protocol (paper Sec. II-G; choices marked): the PWM nodes {0, 100, 200, 400, 600, 800} counts form
a complete directed graph with self-loops, i.e. 36 ordered transitions. The bench walks one
Eulerian circuit of it (choice: every ordered transition exactly once, 37 holds, the circuit's
edge order drawn from the seed) holding each node ~1.5 s. Within a hold the command is perturbed
by a common offset U[-30, 30] counts for all motors plus a per-motor offset U[-20, 20], redrawn
every 0.3 s (choice: five perturbation segments per hold). The plant runs at 2 ms; a logger
samples the latest reading at ~50 Hz with jitter (interval 20 ms x (1 + N(0, 0.1)), clipped to
12-30 ms, choice) and INA260-like resolution (1.25 mV, 1.25 mA) and noise (2 mV, 10 mA rms, choice).
One seed fixes the circuit, the perturbations, the jitter and the noise.

CSV log schema (a real bench writes the same; extra columns are ignored, ``#`` lines are comments):

=========  ======  =================================================================
column     unit    meaning
=========  ======  =================================================================
time       s       sample time, strictly increasing
pwm1-pwm4  counts  PWM command of motors M1-M4 in [0, 1000] (u = pwm / 1000)
voltage    V       battery terminal voltage, (0, 5.5]
current    A       battery current, [-1, 100]
=========  ======  =================================================================
"""

from __future__ import annotations

import csv
import dataclasses
import io
import os

import numpy as np

__all__ = [
    "BenchLogError",
    "Record",
    "COLUMNS",
    "bench_schedule",
    "log_plant",
    "write_log",
    "load_log",
    "resample",
    "run_bench",
    "load_record",
    "NODES",
]

COLUMNS = ("time", "pwm1", "pwm2", "pwm3", "pwm4", "voltage", "current")
NODES = (0, 100, 200, 400, 600, 800)
PLANT_DT = 0.002
"""Plant step of bench records [s] (2 substeps of 1 ms)."""
RESAMPLE_DT = 0.02
"""Resampling period of the estimator's data [s] (paper: 20 ms)."""

_RANGES = {"pwm": (0.0, 1000.0), "voltage": (0.0, 5.5), "current": (-1.0, 100.0)}


class BenchLogError(ValueError):
    """A bench log that does not follow the schema; names file, row and column."""

    def __init__(self, path, problem, row=None, column=None):
        where = str(path)
        if row is not None:
            where += f", row {row}"
        if column is not None:
            where += f", column '{column}'"
        super().__init__(f"{where}: {problem}")


@dataclasses.dataclass
class Record:
    """A uniformly sampled power record: ``t`` (T,) [s], ``u`` (T, 4) in [0, 1] (pwm / 1000),
    ``voltage`` [V], ``current`` [A], ``power`` = voltage * current [W] (all (T,))."""

    t: np.ndarray
    u: np.ndarray
    voltage: np.ndarray
    current: np.ndarray
    power: np.ndarray
    source: str = ""

    def __len__(self):
        return len(self.t)

    def slice(self, a, b) -> "Record":
        return Record(self.t[a:b], self.u[a:b], self.voltage[a:b], self.current[a:b], self.power[a:b], self.source)


# --------------------------------------------------------------------------------------------
# protocol


def eulerian_circuit(nodes, rng) -> list:
    """All len(nodes)^2 ordered transitions (self-loops included) once each, as a node sequence."""
    n = len(nodes)
    out = {i: list(rng.permutation(n)) for i in range(n)}
    stack, path = [int(rng.integers(n))], []
    while stack:  # Hierholzer
        v = stack[-1]
        if out[v]:
            stack.append(int(out[v].pop()))
        else:
            path.append(stack.pop())
    path = path[::-1]
    assert len(path) == n * n + 1
    return [nodes[i] for i in path]


def bench_schedule(
    seed: int,
    nodes=NODES,
    hold_s: float = 1.5,
    common: float = 30.0,
    per_motor: float = 20.0,
    segment_s: float = 0.3,
    dt: float = PLANT_DT,
):
    """PWM counts (T, 4) at the plant step ``dt`` for the bench protocol, and the node sequence."""
    rng = np.random.default_rng(seed)
    seq = eulerian_circuit(list(nodes), rng)
    seg = int(round(segment_s / dt))
    nseg = int(round(hold_s / segment_s))
    blocks = []
    for node in seq:
        for _ in range(nseg):
            c = rng.uniform(-common, common)
            m = rng.uniform(-per_motor, per_motor, size=4)
            blocks.append(np.repeat(np.clip(node + c + m, 0, 1000)[None], seg, axis=0))
    return np.concatenate(blocks).astype(np.float64), seq


def log_plant(
    pwm: np.ndarray,
    plant: dict,
    dt: float,
    rng,
    log_dt: float = RESAMPLE_DT,
    jitter: float = 0.1,
    v_noise: float = 0.002,
    i_noise: float = 0.010,
) -> dict:
    """Sample a plant run like the bench logger: latest command/reading at jittered ~50 Hz times.

    ``pwm`` (T, 4) counts held during step k; ``plant`` the :func:`run_pwm_series` output (values at
    the end of step k, time (k+1) dt).
    """
    T = len(pwm)
    t_end = T * dt
    times = []
    t = log_dt * rng.uniform(0, 1)
    while t < t_end - 1e-9:
        times.append(t)
        t += log_dt * float(np.clip(1.0 + jitter * rng.standard_normal(), 0.6, 1.5))
    times = np.asarray(times)
    k_read = np.floor(times / dt + 1e-9).astype(int) - 1  # last completed step
    k_cmd = np.minimum(np.floor(times / dt + 1e-9).astype(int), T - 1)  # command being applied
    v = np.where(k_read >= 0, plant["voltage"][np.maximum(k_read, 0)], plant["voltage"][0])
    i = np.where(k_read >= 0, plant["current"][np.maximum(k_read, 0)], plant["current"][0])
    v = np.round((v + v_noise * rng.standard_normal(len(v))) / 0.00125) * 0.00125
    i = np.round((i + i_noise * rng.standard_normal(len(i))) / 0.00125) * 0.00125
    return {"time": times, "pwm": np.round(pwm[k_cmd]).astype(int), "voltage": v, "current": i}


def write_log(path: str, log: dict, comment: str | None = None) -> None:
    os.makedirs(os.path.dirname(os.path.abspath(path)) or ".", exist_ok=True)
    with open(path, "w", newline="") as f:
        if comment:
            for line in comment.splitlines():
                f.write(f"# {line}\n")
        w = csv.writer(f)
        w.writerow(COLUMNS)
        for k in range(len(log["time"])):
            p = log["pwm"][k]
            w.writerow(
                [
                    f"{log['time'][k]:.4f}",
                    int(p[0]),
                    int(p[1]),
                    int(p[2]),
                    int(p[3]),
                    f"{log['voltage'][k]:.5f}",
                    f"{log['current'][k]:.5f}",
                ]
            )


def load_log(path: str) -> dict:
    """Read and validate a bench CSV log (the schema in this module's docstring).

    Raises:
        BenchLogError: missing file or column, a non-number, NaN/inf, non-monotonic time, or a value
            outside its unit's range (e.g. millivolts or milliamps, PWM as a fraction).
    """
    if not os.path.isfile(path):
        raise BenchLogError(path, "file not found")
    with open(path, newline="") as f:
        lines = [ln for ln in f if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise BenchLogError(path, "empty log (no header)")
    reader = csv.reader(io.StringIO("".join(lines)))
    header = [h.strip().lower() for h in next(reader)]
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        raise BenchLogError(path, f"missing column(s) {missing}; the schema is {list(COLUMNS)}", row=1, column=missing[0])
    idx = {c: header.index(c) for c in COLUMNS}
    rows = list(reader)
    if len(rows) < 2:
        raise BenchLogError(path, "needs at least 2 samples")
    data = np.empty((len(rows), len(COLUMNS)))
    for r, row in enumerate(rows):
        for j, c in enumerate(COLUMNS):
            try:
                data[r, j] = float(row[idx[c]])
            except (ValueError, IndexError):
                raise BenchLogError(
                    path, f"not a number: {row[idx[c]] if idx[c] < len(row) else '<missing>'!r}", row=r + 2, column=c
                ) from None
            if not np.isfinite(data[r, j]):
                raise BenchLogError(path, f"{row[idx[c]]!r} is not finite (NaN/inf)", row=r + 2, column=c)
    t = data[:, 0]
    bad = np.nonzero(np.diff(t) <= 0)[0]
    if len(bad):
        raise BenchLogError(path, f"time must increase strictly: {t[bad[0]]} then {t[bad[0] + 1]}", row=bad[0] + 3, column="time")
    for j, c in enumerate(COLUMNS[1:], start=1):
        lo, hi = _RANGES["pwm" if c.startswith("pwm") else c]
        col = data[:, j]
        out = np.nonzero((col < lo) | (col > hi))[0]
        if len(out):
            unit = {"voltage": "V", "current": "A"}.get(c, "counts")
            raise BenchLogError(path, f"value {col[out[0]]} outside [{lo}, {hi}] {unit} (wrong units?)", row=out[0] + 2, column=c)
    return {"time": t, "pwm": data[:, 1:5], "voltage": data[:, 5], "current": data[:, 6]}


def resample(log: dict, period: float = RESAMPLE_DT, source: str = "") -> Record:
    """Resample a log on a uniform grid: PWM zero-order hold (a command is held until the next one),
    voltage and current linear interpolation, power = V * I."""
    t = np.asarray(log["time"], np.float64)
    grid = t[0] + period * np.arange(int(np.floor((t[-1] - t[0]) / period + 1e-9)) + 1)
    k = np.clip(np.searchsorted(t, grid, side="right") - 1, 0, len(t) - 1)
    u = np.asarray(log["pwm"], np.float64)[k] / 1000.0
    v = np.interp(grid, t, log["voltage"])
    i = np.interp(grid, t, log["current"])
    return Record(grid - grid[0], u, v, i, v * i, source)


def load_record(path: str, period: float = RESAMPLE_DT) -> Record:
    """A bench CSV log (simulated or real) as a resampled :class:`Record`."""
    return resample(load_log(path), period, source=os.path.basename(path))


def simulate_log(pwm: np.ndarray, dt: float, seed: int, soc0: float = 1.0, asset=None) -> dict:
    """Run the plant on a PWM (counts) series at step ``dt`` and log it like the bench."""
    from warphop.power.plant import run_pwm_series

    plant = run_pwm_series(pwm / 1000.0, dt, asset, soc0=soc0, substeps=max(1, int(round(dt / 0.001))))
    rng = np.random.default_rng([int(seed), 1])
    return log_plant(pwm, plant, dt, rng), plant


def run_bench(out: str, seed: int = 0, asset=None, hold_s: float = 1.5) -> dict:
    """The bench protocol on the plant; writes the CSV log ``out`` and returns a summary."""
    pwm, seq = bench_schedule(seed, hold_s=hold_s)
    log, plant = simulate_log(pwm, PLANT_DT, seed, asset=asset)
    write_log(
        out,
        log,
        comment=(
            f"warphop power bench (simulated plant), seed {seed}\n"
            f"node circuit: {' '.join(str(s) for s in seq)}\nschema: {','.join(COLUMNS)}"
        ),
    )
    dtl = np.diff(log["time"])
    p = log["voltage"] * log["current"]
    return {
        "out": out,
        "seed": seed,
        "samples": len(log["time"]),
        "duration_s": float(log["time"][-1]),
        "transitions": len(seq) - 1,
        "holds": len(seq),
        "log_interval_ms": {
            "mean": float(1e3 * dtl.mean()),
            "std": float(1e3 * dtl.std()),
            "min": float(1e3 * dtl.min()),
            "max": float(1e3 * dtl.max()),
        },
        "power_w": {"mean": float(p.mean()), "max": float(p.max()), "min": float(p.min())},
        "soc_end": float(plant["soc"][-1]),
        "voltage_min": float(log["voltage"].min()),
    }
