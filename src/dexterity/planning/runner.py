"""Closed-loop planning of whole episodes, with checkpoints after every control step.

A run plans in the real environment: at each step the planner optimises from the current
snapshot, the chosen action is executed with ``env.step``, and everything is recorded into a
:class:`Demonstration`. After every step the demonstration so far and the planner's state
(warm start, previous action, random generator) are written atomically to the checkpoint, so
a killed or interrupted run resumes to exactly the demonstration an uninterrupted one makes.
While it runs, the run holds a :class:`~dexterity.files.RunLock` on its file: a second run pointed
at the same file refuses to start, naming the first.
"""

from __future__ import annotations

import json
import os
from contextlib import nullcontext
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from dexterity.data.demonstration import Demonstration, DemonstrationError, load_demonstration
from dexterity.envs.registry import OTHER_PLANNING_ENVS, make_planning_env, task_spec
from dexterity.files import RunLock
from dexterity.planning.branch import branch_record, start_branch
from dexterity.planning.config import PlannerConfig
from dexterity.planning.experience import Experience, experience_path, load_experience
from dexterity.planning.planner import Planner
from dexterity.provenance import library_versions
from dexterity.sim.rollout import RolloutEngine
from dexterity.sim.state import Snapshot, read_state, state_size

# episode lengths the paper plans and evaluates over
PAPER_EPISODE_STEPS = {"manipulate": 75, "pen_spin": 250}
TWO_HAND_EPISODE_STEPS = 50


def paper_episode_steps(env_id: str) -> int:
    if env_id in OTHER_PLANNING_ENVS:
        return OTHER_PLANNING_ENVS[env_id]
    return PAPER_EPISODE_STEPS.get(task_spec(env_id).family, TWO_HAND_EPISODE_STEPS)


def _planner_rng(seed: int, attempt: int = 0, restart_step: int = 0) -> np.random.Generator:
    """A stream of its own, independent of the environment's reset stream; each later attempt at the
    same episode (same reset) draws from another, so attempt 0 is the episode as it always was, and
    a branch from step s another again."""
    key = (1, attempt, restart_step) if restart_step else (1, attempt) if attempt else (1,)
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=key))


def plan_episode(
    env_id: str,
    config: PlannerConfig,
    seed: int = 0,
    episode_steps: int | None = None,
    checkpoint: str | os.PathLike | None = None,
    nthread: int = 0,
    progress: bool = True,
    attempt: int = 0,
    branch_of: Demonstration | None = None,
    restart_step: int = 0,
    experience: Experience | None = None,
) -> Demonstration:
    """Plan and execute one episode; with ``checkpoint``, resume from it if it exists.

    The finished demonstration is also left at ``checkpoint`` (a complete demonstration file),
    which is locked while the run goes on (:class:`~dexterity.files.RunLock`). ``attempt`` picks
    the planner's random stream: attempt k > 0 plans the same reset again with another one (random
    restarts, :mod:`dexterity.planning.runs`), and its demonstration records which. With
    ``restart_step`` s > 0 the attempt is a branch of ``branch_of``, the episode's first attempt: it
    takes that attempt's first s steps and plans the rest (:mod:`dexterity.planning.branch`).
    ``experience`` is what ``config.experience`` names, loaded (:func:`run_experience`); None reads it here.
    """
    steps = episode_steps or paper_episode_steps(env_id)
    config.check_episode(steps)
    if attempt < 0:
        raise ValueError(f"attempt must be non-negative, got {attempt}")
    if restart_step and (attempt == 0 or branch_of is None):
        raise ValueError(f"a branch from step {restart_step} needs a later attempt and the first attempt to branch off")
    with RunLock(checkpoint) if checkpoint is not None else nullcontext():
        return _plan_episode(
            env_id, config, seed, steps, checkpoint, nthread, progress, attempt, branch_of, restart_step, experience
        )


def _plan_episode(
    env_id, config, seed, steps, checkpoint, nthread, progress, attempt, branch_of, restart_step, experience
) -> Demonstration:
    env, demo, engine, planner = start_run(env_id, config, seed, steps, nthread, attempt, restart_step, experience)
    try:
        resuming = checkpoint is not None and Path(checkpoint).exists()
        if resuming or restart_step:
            fresh = demo
            if resuming:
                demo = resume_run(Path(checkpoint), fresh, planner)
                if demo.steps:
                    env.set_state(Snapshot(demo.states[-1], demo.goal, demo.steps))
            else:  # a branch's first step: the first attempt's steps before it, planned by its libraries
                demo = branch_record(fresh, branch_of, restart_step)
                start_branch(env, planner, branch_of, restart_step)
            changed = {name: v for name, v in fresh.versions.items() if demo.versions.get(name) != v}
            if changed and demo.steps < steps:  # the rest is planned by other libraries: the file says so
                demo.versions = {**demo.versions, f"from step {demo.steps}": changed}
        _plan_steps(env, planner, demo, steps, checkpoint, progress)
    finally:
        engine.close()
    return demo


def run_experience(env_id: str, name: str) -> Experience | None:
    """The experience set ``name`` (``PlannerConfig.experience``) for ``env_id``, read from the working
    directory, or None for no name."""
    return load_experience(experience_path(name, env_id), env_id) if name else None


def start_run(
    env_id: str,
    config: PlannerConfig,
    seed: int,
    steps: int,
    nthread: int = 0,
    attempt: int = 0,
    restart_step: int = 0,
    experience: Experience | None = None,
):
    """A run's environment reset to ``seed``, its empty demonstration, its engine and planner.

    The caller closes the engine. A later attempt's configuration record says which it is, and a
    branch's from which step (so a checkpoint of one attempt never resumes another); attempt 0's
    records what it always has.
    """
    env = make_planning_env(env_id)
    env.reset(seed=seed)
    model = env.model
    if experience is None:
        experience = run_experience(env_id, config.experience)
    elif not config.experience:
        raise ValueError(
            f"experience of {experience.env_id} given to a run whose configuration ({config.name}) names none"
        )
    if experience is not None and (experience.env_id != env_id or experience.actions.shape[2] != model.nu):
        raise ValueError(
            f"experience of {experience.env_id} ({experience.actions.shape[2]} actions) given to a run of {env_id}"
            f" ({model.nu} actions)"
        )
    demo = Demonstration(
        env_id=env_id,
        seed=seed,
        initial_state=read_state(model, env.data),
        goal=env.goal,
        layout=np.array([model.nq, model.nv, model.nu, state_size(model)]),
        config={
            **config.record(),
            "episode_steps": steps,
            **({"attempt": attempt} if attempt else {}),
            **({"restart_step": restart_step} if restart_step else {}),
            **({"experience_digest": experience.digest} if experience else {}),
        },
        versions=library_versions(),
    )
    engine = RolloutEngine(env.task, chunk=min(config.population, 1024), nthread=nthread)
    return env, demo, engine, Planner(config, engine, steps, _planner_rng(seed, attempt, restart_step), experience)


def _plan_steps(env, planner: Planner, demo: Demonstration, steps: int, checkpoint, progress: bool) -> None:
    bar = tqdm(total=steps, initial=demo.steps, desc=demo.env_id, unit="step", disable=not progress, dynamic_ncols=True)
    try:
        for t in range(demo.steps, steps):
            if _terminal(env):
                break  # the episode ended (Humanoid fell); the demonstration is shorter
            action, stats = planner.plan(env.get_state(), t)
            _, reward, _, _, info = env.step(action)
            demo.record(
                action,
                read_state(env.model, env.data),
                reward,
                info["is_success"],
                stats.best_scores,
                stats.seconds,
                stats.simulated_steps,
            )
            if checkpoint is not None:
                _save_checkpoint(Path(checkpoint), demo, planner)
            bar.update(1)
            if stats.iterations:  # a step executed from an earlier plan (replan_every) has nothing new to show
                bar.set_postfix(
                    best=f"{stats.best_scores[-1]:.2f}",
                    success=int(info["is_success"]),
                    solved_steps=int(sum(demo.success)),
                    sim_sps=f"{stats.simulated_steps / stats.seconds:.0f}",
                )
    finally:
        bar.close()


def _terminal(env) -> bool:
    """Whether the current state ends the episode (the suite's tasks never end early)."""
    is_terminal = getattr(env, "is_terminal", None)
    return bool(is_terminal()) if is_terminal is not None else False


def _save_checkpoint(path: Path, demo: Demonstration, planner: Planner) -> None:
    """The demonstration so far with the planner's state in its ``checkpoint_*`` keys, in one write."""
    state = planner.state_dict()
    meta = {
        "previous_action": state["previous_action"].tolist(),
        "has_best": state["previous_best"] is not None,
        "has_elites": state["previous_elites"] is not None,
        "bank": state["bank"],
        "previous_score": state["previous_score"],
        "rng": state["rng"],
    }
    if len(state["pending"]) or state["offset"] != 1:  # between two plans (replan_every): what is left, since when
        meta.update(pending=state["pending"].tolist(), offset=state["offset"])
    demo.checkpoint = {
        "checkpoint_planner": np.array(json.dumps(meta)),
        "checkpoint_previous_best": np.zeros((0,)) if state["previous_best"] is None else state["previous_best"],
    }
    if state["previous_elites"] is not None:
        demo.checkpoint["checkpoint_previous_elites"] = state["previous_elites"]
    demo.save(path)


# a run's file is its only checkpoint: one that cannot be read leaves nothing earlier to resume from
MUST_RESTART = (
    "the run cannot resume from it (a run keeps only its latest checkpoint): delete it to plan the episode again"
)


def resume_run(path: Path, fresh: Demonstration, planner: Planner) -> Demonstration:
    """The stored run at ``path``, read once and checked to be ``fresh``'s; the planner takes its saved state.

    Anything wrong with the file raises :class:`DemonstrationError` naming it and saying the run must restart.
    """
    try:
        stored = load_demonstration(path)
    except DemonstrationError as error:
        raise DemonstrationError(f"{error}; {MUST_RESTART}") from None
    for name in ("env_id", "seed"):
        if getattr(stored, name) != getattr(fresh, name):
            raise DemonstrationError(
                f"{path}: checkpoint is for {name} {getattr(stored, name)!r}, not {getattr(fresh, name)!r}"
            )
    if stored.config != fresh.config:
        raise DemonstrationError(f"{path}: checkpoint was made with another planner configuration")
    if not stored.starts_like(fresh):
        raise DemonstrationError(f"{path}: checkpoint starts from another state than this seed's reset")
    if stored.steps and stored.checkpoint:
        meta = json.loads(str(stored.checkpoint["checkpoint_planner"]))
        best = stored.checkpoint["checkpoint_previous_best"] if meta["has_best"] else None
        elites = stored.checkpoint.get("checkpoint_previous_elites")
        for key, plans in (("checkpoint_previous_best", best), ("checkpoint_previous_elites", elites)):
            if plans is not None and plans.shape[-2] not in planner.knot_counts:
                counts = " or ".join(map(str, planner.knot_counts))
                raise DemonstrationError(
                    f"{path}: {key} holds plans of {plans.shape[-2]} knots, this planner's have {counts};"
                    f" {MUST_RESTART}"
                )
        planner.load_state_dict(
            {
                "previous_action": meta["previous_action"],
                "has_previous_action": True,  # a checkpoint is written after an executed action
                "previous_best": best,
                "previous_elites": elites,
                "bank": meta.get("bank", 0),
                "previous_score": meta.get("previous_score"),
                "pending": meta.get("pending", np.zeros((0, planner.nu))),
                "offset": meta.get("offset", 1),
                "rng": meta["rng"],
            }
        )
    elif stored.steps:
        raise DemonstrationError(f"{path}: a finished demonstration without planner state cannot be resumed")
    return stored
