"""The batched rollout engine against the physics limit and against the obvious alternative.

(a) engine environment steps per second with all cores, as a ratio to single-thread raw
    ``mj_step`` (20 substeps per environment step) times the number of cores; target >= 0.85.
(b) one planning iteration (N rows x tau steps from one snapshot) on the engine versus
    Gymnasium's ``AsyncVectorEnv`` of our environments with ``set_state``; target >= 3x. Also the
    most any engine could reach on this machine: cores x single-thread raw physics over the
    AsyncVectorEnv's speed, since no engine runs the same physics faster than every core does.
(The planner's own overhead, once (c) here, is measured per preset by ``bench_planner.py``.)
Each ratio is the median over repeats of the two sides measured back to back, so that load
changes on a shared machine hit both sides alike.
"""

from __future__ import annotations

import argparse
import os
import time

import gymnasium as gym
import mujoco
import numpy as np

import dexterity  # noqa: F401
from common import FAMILIES, write_results
from dexterity.envs.task import N_SUBSTEPS
from dexterity.sim.rollout import RolloutEngine

CORES = os.cpu_count() or 1


def start(env_id: str):
    env = gym.make(env_id).unwrapped
    env.reset(seed=0)
    return env, env.get_state()


def timed(work) -> float:
    begin = time.perf_counter()
    work()
    return time.perf_counter() - begin


def raw_steps(env, snapshot, actions):
    """Single-thread ``mj_step`` of every row from the snapshot, no Python beyond the loops."""
    data = mujoco.MjData(env.model)
    controls = env.task.controls(actions)

    def raw() -> None:
        for row in controls:
            mujoco.mj_setState(env.model, data, snapshot.state, mujoco.mjtState.mjSTATE_INTEGRATION)
            for ctrl in row:
                data.ctrl[:] = ctrl
                mujoco.mj_step(env.model, data, nstep=N_SUBSTEPS)

    return raw


def engine_vs_raw(env_id: str, rows: int, horizon: int, repeats: int) -> dict:
    env, snapshot = start(env_id)
    actions = np.random.default_rng(0).uniform(-1, 1, (rows, horizon, env.model.nu))
    raw = raw_steps(env, snapshot, actions)  # the same rows: per-row cost depends on the contacts made
    ratios, engine_sps, raw_sps = [], [], []
    with RolloutEngine(env.task, chunk=rows, nthread=0) as engine:
        engine.rollout(snapshot, actions[:, :1])  # warm the pool
        for _ in range(repeats):
            e = rows * horizon / timed(lambda: engine.rollout(snapshot, actions))
            r = rows * horizon / timed(raw)
            engine_sps.append(e)
            raw_sps.append(r)
            ratios.append(e / (r * CORES))
    return {
        "env_id": env_id,
        "rows": rows,
        "horizon": horizon,
        "engine_steps_per_second": float(np.median(engine_sps)),
        "raw_single_thread_steps_per_second": float(np.median(raw_sps)),
        "ratio_to_cores_x_raw": float(np.median(ratios)),
    }


def engine_vs_async(env_id: str, rows: int, horizon: int, repeats: int) -> dict:
    env, snapshot = start(env_id)
    actions = np.random.default_rng(1).uniform(-1, 1, (rows, horizon, env.model.nu))
    vector = gym.vector.AsyncVectorEnv([lambda: gym.make(env_id)] * CORES)
    vector.reset(seed=0)

    def async_iteration() -> None:
        for first in range(0, rows, CORES):
            vector.call("set_state", snapshot)
            for s in range(horizon):
                block = actions[first : first + CORES, s]
                if len(block) < CORES:
                    block = np.concatenate([block, np.zeros((CORES - len(block), env.model.nu))])
                vector.step(block)

    raw = raw_steps(env, snapshot, actions)
    ratios, bounds = [], []
    with RolloutEngine(env.task, chunk=rows, nthread=0) as engine:
        for _ in range(repeats):
            engine_s = timed(lambda: engine.rollout(snapshot, actions))
            async_s = timed(async_iteration)
            ratios.append(async_s / engine_s)
            bounds.append(async_s / timed(raw) * CORES)
    vector.close()
    return {
        "env_id": env_id,
        "rows": rows,
        "horizon": horizon,
        "workers": CORES,
        "speedup_over_async": float(np.median(ratios)),
        "attainable_speedup_on_this_machine": float(np.median(bounds)),
    }


def pipe_overhead(env_id: str, rows: int, horizon: int, repeats: int) -> dict:
    """What one ``AsyncVectorEnv`` worker adds per step over the same ``env.step`` loop in-process."""
    env, snapshot = start(env_id)
    actions = np.random.default_rng(2).uniform(-1, 1, (rows, horizon, env.model.nu))
    vector = gym.vector.AsyncVectorEnv([lambda: gym.make(env_id)])
    vector.reset(seed=0)

    def in_process() -> None:
        for row in actions:
            env.set_state(snapshot)
            for action in row:
                env.step(action)

    def one_worker() -> None:
        for row in actions:
            vector.call("set_state", snapshot)
            for action in row:
                vector.step(action[None])

    extra = [(timed(one_worker) - timed(in_process)) / (rows * horizon) for _ in range(repeats)]
    vector.close()
    return {"env_id": env_id, "rows": rows, "horizon": horizon, "extra_ms_per_step": 1e3 * float(np.median(extra))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="fewer rows and repeats")
    args = parser.parse_args()
    rows, horizon, repeats = (64, 4, 3) if args.quick else (256, 5, 5)
    physics = {}
    for family, env_id in FAMILIES.items():
        physics[family] = engine_vs_raw(env_id, rows, horizon, repeats)
        print(
            f"(a) {family:20s} engine {physics[family]['engine_steps_per_second']:8.0f} steps/s, "
            f"ratio to {CORES} x raw {physics[family]['ratio_to_cores_x_raw']:.2f}",
            flush=True,
        )
    async_result = engine_vs_async("EggHandOver-v0", rows // 2, horizon, repeats)
    print(
        f"(b) engine {async_result['speedup_over_async']:.1f}x faster than AsyncVectorEnv ({CORES} workers);"
        f" {async_result['attainable_speedup_on_this_machine']:.1f}x is the most {CORES} cores allow"
    )
    pipe = pipe_overhead("EggHandOver-v0", rows // 4, horizon, repeats)
    print(f"    one AsyncVectorEnv worker adds {pipe['extra_ms_per_step']:.2f} ms per step to env.step")
    path = write_results(
        "engine",
        {
            "method": __doc__.strip(),
            "cores": CORES,
            "physics": physics,
            "async_vector_env": async_result,
            "async_vector_env_pipe": pipe,
        },
    )
    print(f"written {path}")


if __name__ == "__main__":
    main()
