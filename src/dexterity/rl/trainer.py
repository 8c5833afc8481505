"""Training runs: TD3 + demonstration restarts with evaluations, learning curves and exact resume.

A run lives in one folder:

=============== ==============================================================================
checkpoint.pt   everything to continue the run (:mod:`dexterity.rl.checkpoint`)
policy.pt       the policy alone, for :func:`dexterity.rl.policy_rollout.rollout_policy`
curve.csv       one row per evaluation (:class:`dexterity.rl.curves.EvalRecord`)
curve.png       the curve, as the paper's Figure 5
summary.json    configuration, versions, machine, throughput, and the time the paper's protocol
                (10M steps, its warm-up and evaluations) would take at this run's rates
=============== ==============================================================================

Calling :func:`train` again on the same folder resumes from the checkpoint (the configuration,
environment, seed and restart points must match) and continues exactly as an uninterrupted run
would: steps are collected by SB3's ``learn`` in stretches that end at evaluation and checkpoint
steps, and neither evaluations nor checkpoints touch any state the training depends on. Rows
written after the checkpoint of an interrupted run are dropped on resume, so the curve always
matches the checkpoint; policy.pt and summary.json are rewritten from it too, in case the run was
killed between writing the checkpoint and them.

A finished run kept without its checkpoint (results are committed without their checkpoints,
12 MB each at 10,000 steps, mostly replay buffer) is not trained again: when ``summary.json``
and ``curve.csv`` record the same run (environment, seed, restart points, settings) to at least
the steps asked for, they are its result. Asked for more steps, such a run must start again.

While it runs, a run holds a :class:`~dexterity.files.RunLock` on its checkpoint
(``checkpoint.pt.lock``): a second ``train`` into the same folder refuses to start, naming the
first. A checkpoint that cannot be used is refused with one line that says the run must start
again (a run keeps one checkpoint, written atomically, so only damage from outside breaks it).
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import torch

from dexterity.files import DamagedFileError, RunLock, atomic_write_json, read_json_object
from dexterity.provenance import library_versions, machine
from dexterity.rl.agent import find_wrapper, make_agent, make_training_env, training_env
from dexterity.rl.checkpoint import (
    CHECKPOINT_FORMAT,
    CheckpointError,
    check_meta,
    read_file,
    restore_checkpoint,
    save_checkpoint,
    save_policy,
)
from dexterity.rl.config import PRESETS, TD3DemoConfig
from dexterity.rl.curves import EvalRecord, plot_curves, read_curves, write_curves
from dexterity.rl.policy_evaluation import evaluate
from dexterity.rl.restart_points import RestartPoint, load_restart_points, points_digest
from dexterity.rl.restart_segments import SegmentRestarts
from dexterity.rl.sb3_state import gradient_updates
from dexterity.rl.seeding import run_seeds, seed_model, seed_process
from dexterity.rl.throughput import Throughput

log = logging.getLogger(__name__)

CHECKPOINT = "checkpoint.pt"
POLICY = "policy.pt"
CURVE_CSV = "curve.csv"
CURVE_PNG = "curve.png"
SUMMARY = "summary.json"
RUN_FILES = (CHECKPOINT, POLICY, CURVE_CSV, CURVE_PNG, SUMMARY)
# what a damaged checkpoint means: a run keeps only its latest, so nothing earlier to resume from
CANNOT_RESUME = (
    "the run cannot resume ({checkpoint} is the only checkpoint a run keeps): train into another out_dir,"
    " or delete {out} to start the run again"
)
SUMMARY_HINT = (
    "the run does not need it to resume (it continues from checkpoint.pt), and rewrites it at each checkpoint"
)
PAPER_TOTAL_STEPS = 10_000_000
# settings a resumed run may change: none of them alters what the next training step does
RESUMABLE_CHANGES = ("name", "total_steps", "checkpoint_every")


@dataclass
class TrainResult:
    out_dir: Path
    steps: int
    curve: list[EvalRecord]
    throughput: Throughput

    @property
    def checkpoint(self) -> Path:
        return self.out_dir / CHECKPOINT

    @property
    def policy(self) -> Path:
        return self.out_dir / POLICY


def train(
    env_id: str,
    config: TD3DemoConfig,
    demos: Sequence[str | os.PathLike] = (),
    seed: int = 0,
    out_dir: str | os.PathLike = "runs/td3",
    total_steps: int | None = None,
    *,
    resume: bool = True,
    torch_threads: int | None = 1,
) -> TrainResult:
    """Train (or resume) one run; ``demos``: demonstration files or folders of them.

    ``total_steps`` defaults to ``config.total_steps``; a resumed run may be given more than it
    was started with. ``torch_threads`` sets torch's intra-op threads for the run (None leaves
    them); one thread keeps runs reproducible and leaves the other cores to other runs.
    """
    total = config.total_steps if total_steps is None else int(total_steps)
    if total < 1:
        raise ValueError(f"total_steps must be at least 1, got {total}")
    points = load_restart_points(demos, env_id) if demos else []
    if config.uses_demonstrations and not points:
        why = (
            "none of the given demonstrations' states has the object on the palm, as a reset needs"
            if demos
            else "none were given; pass demos, or use the td3-only preset"
        )
        raise ValueError(f"config {config.name!r} restarts from demonstrations (p_demo {config.p_demo}) but {why}")
    out = Path(out_dir)
    if (out / CHECKPOINT).exists() and not resume:
        raise ValueError(f"{out} already holds a run; pass resume=True to continue it, or another out_dir")
    previous_threads = torch.get_num_threads()
    if torch_threads is not None:
        torch.set_num_threads(torch_threads)
    try:
        with RunLock(out / CHECKPOINT, owned=[out / name for name in RUN_FILES]):
            finished = _finished_without_checkpoint(out, env_id, config, seed, points, total)
            if finished is not None:
                log.info("%s: finished at step %d (kept without its checkpoint), not trained again", out, total)
                return finished
            run = _Run(env_id, config, points, seed, out)
            try:
                run.advance(total)
            finally:
                run.model.get_env().close()
        return TrainResult(out, run.model.num_timesteps, list(run.curve), run.throughput)
    finally:
        torch.set_num_threads(previous_threads)


class _Run:
    """One run's model, curve and throughput, started fresh or from its checkpoint."""

    def __init__(self, env_id: str, config: TD3DemoConfig, points: list[RestartPoint], seed: int, out: Path) -> None:
        self.env_id, self.config, self.seed, self.out = env_id, config, seed, out
        self.seeds = run_seeds(seed)
        self.episode_steps = gym.spec(env_id).max_episode_steps
        self.restart_points = _restart_record(points)
        env = make_training_env(env_id, config, points)
        if (out / CHECKPOINT).exists():
            try:
                payload = read_file(out / CHECKPOINT, (CHECKPOINT_FORMAT,))
                self._check_same_run(check_meta(out / CHECKPOINT, payload))
                self.model = make_agent(env, config)
                restore_checkpoint(self.model, payload, out / CHECKPOINT)
            except CheckpointError as error:
                raise CheckpointError(f"{error}; {CANNOT_RESUME.format(checkpoint=CHECKPOINT, out=out)}") from None
            self.curve = [EvalRecord(**row) for row in payload["meta"]["curve"]]
            self.throughput = Throughput.from_dict(payload["meta"]["throughput"])
            # rows that an interrupted run wrote after its checkpoint are dropped, and the files
            # written after the checkpoint are written again (the run may have died before them)
            write_curves(out / CURVE_CSV, {config.name: [self.curve]})
            self._write_policy_and_summary(payload["meta"])
            log.info("%s: resuming at step %d", out, self.model.num_timesteps)
        else:
            seed_process(self.seeds)
            self.model = make_agent(env, config)
            seed_model(self.model, self.seeds)
            self.curve, self.throughput = [], Throughput()
            self._evaluate()

    def advance(self, total: int) -> None:
        config, model = self.config, self.model
        while model.num_timesteps < total:
            now = model.num_timesteps
            stop = min(total, _next_multiple(now, config.eval_every), _next_multiple(now, config.checkpoint_every))
            if now < config.learning_starts:
                stop = min(stop, config.learning_starts)
            started, updates = time.perf_counter(), gradient_updates(model)
            model.learn(stop - now, reset_num_timesteps=False, log_interval=None)
            self.throughput.add_training(stop - now, gradient_updates(model) - updates, time.perf_counter() - started)
            if stop % config.eval_every == 0 or stop == total:
                self._evaluate()
            if stop % config.checkpoint_every == 0 or stop == total:
                self._checkpoint(total)

    def _evaluate(self) -> None:
        started = time.perf_counter()
        result = evaluate(
            self.model.policy, self.env_id, self.config.beta, self.config.eval_episodes, self.seeds.evaluation
        )
        self.throughput.add_evaluation(self.config.eval_episodes * self.episode_steps, time.perf_counter() - started)
        p_demo, p_reset = find_wrapper(training_env(self.model), SegmentRestarts).probabilities()
        row = EvalRecord(
            step=self.model.num_timesteps,
            seed=self.seed,
            eval_return=result.mean_return,
            eval_return_min=min(result.returns),
            eval_return_max=max(result.returns),
            spin_steps=result.mean_spin_steps,
            spin_steps_max=max(result.spin_steps),
            p_demo=p_demo,
            p_reset=p_reset,
            wall_seconds=self.throughput.total_seconds,
        )
        self.curve.append(row)
        groups = {self.config.name: [self.curve]}
        write_curves(self.out / CURVE_CSV, groups)
        plot_curves(groups, self.out / CURVE_PNG, f"{self.env_id}, seed {self.seed}")
        log.info(
            "%s step %d: return %.1f, spin steps %.1f (max %d), p_demo %.3f",
            self.out,
            row.step,
            row.eval_return,
            row.spin_steps,
            row.spin_steps_max,
            p_demo,
        )

    def _meta(self, total: int) -> dict[str, Any]:
        return {
            "env_id": self.env_id,
            "seed": self.seed,
            "config": self.config.to_dict(),
            "restart_points": self.restart_points,
            "step": self.model.num_timesteps,
            "total_steps": total,
            "curve": [asdict(row) for row in self.curve],
            "throughput": self.throughput.to_dict(),
        }

    def _checkpoint(self, total: int) -> None:
        meta = self._meta(total)
        save_checkpoint(self.out / CHECKPOINT, self.model, meta)
        self._write_policy_and_summary(meta)

    def _write_policy_and_summary(self, meta: dict[str, Any]) -> None:
        save_policy(self.out / POLICY, self.model, {k: meta[k] for k in ("env_id", "seed", "config", "step")})
        projected = self.throughput.projected_seconds(PRESETS["paper"], PAPER_TOTAL_STEPS, self.episode_steps)
        atomic_write_json(
            self.out / SUMMARY,
            {
                **{k: meta[k] for k in ("env_id", "seed", "config", "restart_points", "step", "total_steps")},
                "versions": library_versions(),
                "machine": machine(),
                "torch_threads": torch.get_num_threads(),
                "throughput": {**self.throughput.to_dict(), **self.throughput.rates()},
                "projected_hours_for_10M_steps": None if projected is None else projected / 3600,
                "last_eval": meta["curve"][-1] if self.curve else None,
                "best_eval_return": max((r.eval_return for r in self.curve), default=None),
            },
        )

    def _check_same_run(self, meta: dict[str, Any]) -> None:
        differences = run_differences(meta, self.env_id, self.config, self.seed, self.restart_points)
        if differences:
            raise ValueError(
                f"{self.out} holds a run with a different {', '.join(differences)}; resume it with the same"
                " settings, or train into another out_dir"
            )


def _restart_record(points: list[RestartPoint]) -> dict[str, Any]:
    """How a run records its restart points: enough to tell another set from the same."""
    return {"count": len(points), "digest": points_digest(points)}


def run_differences(
    recorded: dict[str, Any], env_id: str, config: TD3DemoConfig, seed: int, restart_points: dict[str, Any]
) -> list[str]:
    """What makes the run a checkpoint's meta or a summary records another run than this one: the
    environment, seed, restart points, or a setting other than those a resume may change."""
    saved = TD3DemoConfig.from_dict(recorded["config"]).to_dict()
    differences = [
        name
        for name, mine, theirs in (
            ("env_id", env_id, recorded["env_id"]),
            ("seed", seed, recorded["seed"]),
            ("restart points", restart_points, recorded.get("restart_points")),
        )
        if mine != theirs
    ]
    return differences + [k for k, v in config.to_dict().items() if k not in RESUMABLE_CHANGES and saved[k] != v]


def _finished_without_checkpoint(
    out: Path, env_id: str, config: TD3DemoConfig, seed: int, points: list[RestartPoint], total: int
) -> TrainResult | None:
    """The recorded result of this very run when it finished ``total`` steps and only its checkpoint
    is gone; None when there is a checkpoint to resume from, or no such record."""
    if (out / CHECKPOINT).exists() or not (out / SUMMARY).is_file() or not (out / CURVE_CSV).is_file():
        return None
    summary = read_summary(out / SUMMARY)
    if run_differences(summary, env_id, config, seed, _restart_record(points)) or summary["step"] < total:
        return None
    groups = read_curves(out / CURVE_CSV)
    curves = [curve for runs in groups.values() for curve in runs]
    if len(curves) != 1 or not curves[0] or curves[0][-1].step != summary["step"]:
        return None
    return TrainResult(out, summary["step"], curves[0], Throughput.from_dict(summary["throughput"]))


def read_summary(path: str | os.PathLike) -> dict[str, Any]:
    """A run's ``summary.json``, checked to hold what its readers use; else :class:`DamagedFileError`."""
    keys = ("env_id", "seed", "config", "step", "total_steps", "throughput", "projected_hours_for_10M_steps")
    summary = read_json_object(path, keys, SUMMARY_HINT)
    try:
        if not isinstance(summary["step"], int) or isinstance(summary["step"], bool) or summary["step"] < 0:
            raise ValueError(f"step {summary['step']!r} is not a whole number >= 0")
        Throughput.from_dict(summary["throughput"])
        TD3DemoConfig.from_dict(summary["config"])
        projected = summary["projected_hours_for_10M_steps"]
        if projected is not None and (not isinstance(projected, int | float) or isinstance(projected, bool)):
            raise ValueError(f"projected_hours_for_10M_steps {projected!r} is not a number")
    except (KeyError, TypeError, ValueError, AttributeError) as error:
        raise DamagedFileError(f"{path}: {error}; {SUMMARY_HINT}") from None
    return summary


def _next_multiple(step: int, every: int) -> int:
    return (step // every + 1) * every
