"""Sweep backends: map a run function over run specs on this machine or on a Ray cluster.

``local`` runs the specs in a process pool (``workers`` processes, spawn start method so
each run starts from a clean interpreter); ``workers=1`` runs them in this process. ``ray``
submits each spec as one Ray task (``num_cpus=1``) to the cluster at ``address``
(``ray start --head`` on one machine, ``ray start --address=HEAD:6379`` on the others), or to
a local Ray instance when no address is given. Results come back in spec order, so both
backends write the same tables for the same specs. On a multi-machine cluster every node needs
evsafe installed and the results folder (``--out``) on a filesystem all nodes share, since each
task writes its run folder there.
"""

from __future__ import annotations

import multiprocessing as mp
import sys
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any, TypeVar

from tqdm import tqdm

S = TypeVar("S")
BACKENDS: tuple[str, ...] = ("local", "ray")


#: Ray's retries of a task whose worker process died (Ray's ``max_retries``; application errors are
#: not retried by Ray: the sweep's own retry handles those).
RAY_TASK_RETRIES: int = 2


def map_runs(fn: Callable[[S], dict[str, Any]], specs: Sequence[S], backend: str = "local", workers: int = 1,
             address: str | None = None, progress: bool = False) -> list[dict[str, Any]]:
    """``[fn(spec) for spec in specs]`` on the chosen backend, in spec order.

    ``progress=True`` shows a bar of finished runs on stderr (local backend; it advances in
    spec order, so a run that finishes early is counted when the runs before it are done)."""
    if backend not in BACKENDS:
        raise ValueError(f"backend: unknown sweep backend {backend!r}; choose one of {', '.join(BACKENDS)}")
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if backend == "ray":
        return _map_ray(fn, specs, address, workers)

    def bar(results):
        return tqdm(results, total=len(specs), desc="sweep runs", unit="run", disable=not progress,
                    file=sys.stderr, dynamic_ncols=True)

    if workers == 1 or len(specs) <= 1:
        return [fn(spec) for spec in bar(specs)]

    with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
        return list(bar(pool.map(fn, specs)))


def _map_ray(fn: Callable[[S], dict[str, Any]], specs: Sequence[S], address: str | None,
             workers: int) -> list[dict[str, Any]]:
    try:
        import ray  # optional extra (evsafe[ray])
    except ImportError:
        raise ValueError("backend ray needs the ray extra: pip install 'evsafe[ray]'") from None
    started_here = not ray.is_initialized()
    if started_here:
        if address is None:
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
        else:
            ray.init(address=address, log_to_driver=False)
    try:
        # a worker that dies (killed, out of memory) is re-run by Ray itself; the tasks resume their
        # run folders (evsafe.reproduce), so a retry continues from the run's last checkpoint
        task = ray.remote(num_cpus=1, max_retries=RAY_TASK_RETRIES)(fn)
        return ray.get([task.remote(spec) for spec in specs])
    finally:
        if started_here:
            ray.shutdown()
