"""Sweeps of independent jobs (training seeds and reward variants): Ray where it is installed, a plain
loop where it is not.

    results = run_jobs(fn, [dict(...), dict(...)], backend="auto", address=None, cpus_per_job=1)

* ``backend="auto"`` (default): Ray if ``import ray`` works, otherwise sequential in this process;
  ``"ray"`` insists on Ray (an error naming the install command if it is missing);
  ``"sequential"`` never uses Ray.
* Ray, locally (default): ``ray.init()`` joins the cluster ``ray start`` runs on this machine, if
  any, or starts a throwaway one with every core, and runs up to (CPUs / cpus_per_job) jobs at once.
  A caller that has started Ray already (``ray.init(num_cpus=2, runtime_env=runtime_env())``) keeps
  it: run_jobs uses it and leaves it running.
* Ray, on a cluster: ``address="ray://head:10001"`` (Ray Client) or ``"auto"`` (on a cluster node)
  connects to it. Every node needs the same Python and Ray release and warphop installed from the
  same commit (``pip install -e .[learn,sweep]``); the experiments folder travels as the job's
  ``working_dir``, so the job function and ``_common`` import on the workers. Jobs return their
  results by value (the driver writes every table and figure); the arguments travel as they are,
  so paths in them (the ablation's absolute run folders) must be valid on every node.

Install Ray with ``pip install -e .[sweep]`` (pyproject's optional extra ``sweep``, Ray pinned).
Results come back in job order either way; ``progress(done, total)`` is called as jobs finish.
docs/experiments.md says how to set a cluster up.
"""

from __future__ import annotations

import pathlib

__all__ = ["ray_available", "run_jobs", "runtime_env"]

EXPERIMENTS_DIR = pathlib.Path(__file__).resolve().parent


def runtime_env() -> dict:
    """The Ray job's runtime environment: the experiments folder (this module, _common and the job
    function's module) as the workers' working directory, so they import the job function the
    driver pickled by name. A caller that starts Ray itself (``ray.init(num_cpus=2,
    runtime_env=runtime_env())``) before ``run_jobs`` gets the same."""
    return {"working_dir": str(EXPERIMENTS_DIR), "excludes": ["__pycache__"]}


def ray_available() -> bool:
    try:
        import ray  # noqa: F401
    except ImportError:
        return False
    return True


def run_jobs(
    fn, jobs: list[dict], backend: str = "auto", address: str | None = None, cpus_per_job: float = 1.0, progress=None
) -> tuple[list, str]:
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
        raise RuntimeError(
            "Ray is not installed: pip install -e .[sweep] (or run without --address / " "with --backend sequential)"
        ) from None
    started = False
    if not ray.is_initialized():
        if address:
            ray.init(address=address, runtime_env=runtime_env())
        else:
            ray.init(runtime_env=runtime_env())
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
