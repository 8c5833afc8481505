"""Independent runs (planned episodes, seeds) spread over a Ray cluster.

One planned episode already fills the cores it is given through the batched engine; what
outgrows a machine is the number of episodes (the paper planned dozens of trajectories per
task). So the unit of distribution is a whole run: each is a Ray task that owns a few CPUs and
checkpoints to its own file. A task whose worker or node dies is retried by Ray and resumes from
its checkpoint, so nothing computed is lost as long as the output folder is on storage that all
nodes see (on one machine it always is).

Ray is an optional dependency (``pip install dexterity[cluster]``); it is imported only here.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from tqdm.auto import tqdm

LOCAL = "local"
"""``address`` meaning: start a Ray instance on this machine for the duration of the call."""

RETRIES = 3
"""Re-executions Ray grants a run whose worker process or node died (runs resume from checkpoints)."""


def _ray():
    try:
        import ray
    except ImportError:
        raise ValueError("running on Ray needs the cluster extra: pip install 'dexterity[cluster]'") from None
    return ray


def map_runs(
    function: Callable[..., Any],
    jobs: Sequence[dict[str, Any]],
    cpus_per_run: int,
    address: str | None = LOCAL,
    describe: Callable[[Any], str] = str,
    desc: str = "runs",
    progress: bool = True,
) -> list[Any]:
    """``[function(**job) for job in jobs]``, each call a Ray task holding ``cpus_per_run`` CPUs.

    ``address`` None runs the jobs one after another in this process (no Ray needed), printing
    the same line per finished run, so every caller has one way to run many runs.

    Results come back in the order of ``jobs``; a line per finished run (``describe(result)``) is
    printed above a progress bar as runs finish. ``address`` is ``"local"`` (a Ray instance on this
    machine, shut down afterwards), ``"auto"`` (the cluster this machine belongs to) or a
    ``ray://host:port`` client address. Exceptions raised by a run are raised here.
    """
    if address is None:
        results = []
        for job in jobs:
            results.append(function(**job))
            print(describe(results[-1]))
        return results
    if cpus_per_run < 1:
        raise ValueError(f"each run needs at least one CPU on Ray, got {cpus_per_run}")
    ray = _ray()
    started_here = not ray.is_initialized()
    if started_here:
        try:
            ray.init(address=None if address == LOCAL else address, include_dashboard=False, log_to_driver=True)
        except ConnectionError as error:
            raise ValueError(f"no Ray cluster at {address!r}: {error}") from None
    try:
        available = int(ray.cluster_resources().get("CPU", 0))
        if available < cpus_per_run:
            raise ValueError(f"each run asks for {cpus_per_run} CPUs but the Ray cluster has {available}")
        remote = ray.remote(num_cpus=cpus_per_run, max_retries=RETRIES)(function)
        pending = {remote.remote(**job): index for index, job in enumerate(jobs)}
        results: list[Any] = [None] * len(jobs)
        with tqdm(total=len(jobs), desc=desc, unit="run", disable=not progress, dynamic_ncols=True) as bar:
            waiting = list(pending)
            while waiting:
                done, waiting = ray.wait(waiting, num_returns=1)
                index = pending[done[0]]
                results[index] = ray.get(done[0])
                bar.write(describe(results[index]))
                bar.update(1)
        return results
    finally:
        if started_here:
            ray.shutdown()
