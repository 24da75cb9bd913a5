"""Sweeps of independent jobs (training seeds and reward variants): Ray where it is installed, a plain
loop where it is not.

    results = run_jobs(fn, [dict(...), dict(...)], backend="auto", address=None, cpus_per_job=1)

* ``backend="auto"`` (default): Ray if ``import ray`` works, otherwise sequential in this process;
  ``"ray"`` insists on Ray (an error naming the install command if it is missing);
  ``"sequential"`` never uses Ray.
* Ray, locally (default): ``ray.init()`` starts a local cluster on this machine and runs up to
  (cores / cpus_per_job) jobs at once.
* Ray, on a cluster: ``address="ray://head:10001"`` (or ``"auto"`` on a cluster node) connects to
  it. Every node needs warphop installed (``pip install -e .[learn]`` from the same checkout);
  the experiments folder travels as the job's ``working_dir``, so the job function and
  ``_common`` import on the workers. Jobs return their results by value (the driver writes every
  table and figure), so run folders on the workers need no shared file system.

Install Ray with ``pip install -e .[sweep]`` (pyproject's optional extra ``sweep = ["ray[default]"]``).
Results come back in job order either way; ``progress(done, total)`` is called as jobs finish.
"""

from __future__ import annotations

import pathlib

__all__ = ["ray_available", "run_jobs"]

EXPERIMENTS_DIR = pathlib.Path(__file__).resolve().parent


def ray_available() -> bool:
    try:
        import ray  # noqa: F401
    except ImportError:
        return False
    return True


def run_jobs(fn, jobs: list[dict], backend: str = "auto", address: str | None = None, cpus_per_job: float = 1.0,
             progress=None) -> tuple[list, str]:
    """Run ``fn(**job)`` for every job; returns (results in job order, the backend used)."""
    if backend not in ("auto", "ray", "sequential"):
        raise ValueError(f"backend must be auto, ray or sequential, got {backend!r}")
    use_ray = backend == "ray" or (backend == "auto" and (ray_available() or address is not None))
    if address is not None and backend == "sequential":
        raise ValueError("--address needs Ray (the sequential backend runs in this process)")
    if not use_ray:
        out = []
        for i, job in enumerate(jobs):
            out.append(fn(**job))
            if progress:
                progress(i + 1, len(jobs))
        return out, "sequential"
    try:
        import ray
    except ImportError:
        raise RuntimeError("Ray is not installed: pip install -e .[sweep] (or run without --address / "
                           "with --backend sequential)") from None
    started = False
    if not ray.is_initialized():
        # the experiments folder (this module, _common and the job function's module) as the
        # job's working directory, so workers import the job function the driver pickled by name
        runtime_env = {"working_dir": str(EXPERIMENTS_DIR), "excludes": ["__pycache__"]}
        if address:
            ray.init(address=address, runtime_env=runtime_env)
        else:
            ray.init(runtime_env=runtime_env)
        started = True
    try:
        remote = ray.remote(num_cpus=cpus_per_job)(fn)
        refs = [remote.remote(**job) for job in jobs]
        index = {ref: i for i, ref in enumerate(refs)}
        results = [None] * len(jobs)
        pending = list(refs)
        done_n = 0
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                results[index[ref]] = ray.get(ref)
                done_n += 1
                if progress:
                    progress(done_n, len(jobs))
        return results, "ray" + (f" ({address})" if address else " (local)")
    finally:
        if started:
            ray.shutdown()
