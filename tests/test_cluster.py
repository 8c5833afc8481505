"""Episodes as Ray tasks: the same demonstrations as a sequential run, and a dead worker loses nothing."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pytest

ray = pytest.importorskip("ray")

from dexterity.cluster import map_runs  # noqa: E402
from dexterity.data.demonstration import load_demonstration  # noqa: E402
from dexterity.planning.config import preset  # noqa: E402
from dexterity.planning.runner import plan_episode  # noqa: E402

TINY = preset("paper", horizon=2, iterations=2, population=20, elite_frac=0.1, schedule="constant")
STEPS = 5


@pytest.fixture(scope="module")
def local_ray():
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])  # workers cannot import the tests folder
    ray.init(num_cpus=2, include_dashboard=False)
    yield
    ray.shutdown()


def job(seed: int, checkpoint: Path) -> dict:
    return {
        "env_id": "EggHandOver-v0",
        "config": TINY,
        "seed": seed,
        "episode_steps": STEPS,
        "checkpoint": checkpoint,
        "nthread": 1,
        "progress": False,
    }


def same_demonstration(a, b) -> None:
    for field in ("actions", "states", "rewards", "success", "plan_best_scores"):
        np.testing.assert_array_equal(np.array(getattr(a, field)), np.array(getattr(b, field)), err_msg=field)


def plan_dying_once(marker: str, **episode):
    """``plan_episode``, except that the worker process dies the first time it reaches step 2."""
    from dexterity.planning import planner as planner_module

    original = planner_module.Planner.plan
    first_call = []

    def plan(self, snapshot, t):
        if not first_call and os.path.exists(marker):
            Path(f"{marker}.resumed_at").write_text(str(t))  # the step the retried attempt starts planning at
        first_call.append(t)
        if t == 2 and not os.path.exists(marker):
            Path(marker).touch()
            os._exit(1)  # as a node or worker failure: no exception, no cleanup
        return original(self, snapshot, t)

    planner_module.Planner.plan = plan
    return plan_episode(**episode)


def test_ray_runs_equal_sequential_runs(local_ray, tmp_path):
    jobs = [job(seed, tmp_path / f"seed{seed}.npz") for seed in (0, 1)]
    on_ray = map_runs(plan_episode, jobs, cpus_per_run=1, progress=False)
    for episode, demo in zip(jobs, on_ray):
        sequential = plan_episode(**{**episode, "checkpoint": None})
        same_demonstration(demo, sequential)
        same_demonstration(load_demonstration(episode["checkpoint"]), sequential)
    assert [demo.seed for demo in on_ray] == [0, 1]


def test_a_dead_worker_is_retried_and_resumes_from_its_checkpoint(local_ray, tmp_path):
    marker = tmp_path / "died"
    episode = job(4, tmp_path / "seed4.npz")
    (demo,) = map_runs(plan_dying_once, [{**episode, "marker": str(marker)}], cpus_per_run=1, progress=False)
    assert marker.exists()  # the first attempt did die at step 2
    assert Path(f"{marker}.resumed_at").read_text() == "2"  # the retry planned only what was missing
    same_demonstration(demo, plan_episode(**{**episode, "checkpoint": None}))


def test_errors_of_a_run_reach_the_caller(local_ray, tmp_path):
    with pytest.raises(ValueError, match="horizon 2 is longer than the episode"):
        map_runs(plan_episode, [{**job(0, tmp_path / "x.npz"), "episode_steps": 1}], cpus_per_run=1, progress=False)


def test_a_run_larger_than_the_cluster_is_refused(local_ray):
    with pytest.raises(ValueError, match="asks for 64 CPUs but the Ray cluster has 2"):
        map_runs(plan_episode, [], cpus_per_run=64, progress=False)
