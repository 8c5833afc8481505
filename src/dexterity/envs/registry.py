"""Every environment id, generated from the family table, and its Gymnasium registration."""

from __future__ import annotations

import gymnasium as gym

from dexterity.envs.families import FAMILIES
from dexterity.envs.task import TaskSpec

ENTRY_POINT = "dexterity.envs.hand_env:HandEnv"

# id patterns of the original suite ({O}: Egg, Block, Pen; {S}: "" or "Sparse")
_ID_PATTERNS = {
    "hand_over": "{O}HandOver{S}-v0",
    "catch_underarm": "{O}CatchUnderarm{S}-v0",
    "catch_underarm_hard": "{O}CatchUnderarmHard{S}-v0",
    "two_object_catch": "Two{O}CatchUnderArm{S}-v0",
    "catch_overarm": "{O}CatchOverarm{S}-v0",
    "manipulate": "HandManipulate{O}FullPaper{S}-v0",
}


def _build_registry() -> dict[str, TaskSpec]:
    table: dict[str, TaskSpec] = {}
    for family, pattern in _ID_PATTERNS.items():
        for obj in FAMILIES[family].objects:
            for reward_type, suffix in (("dense", ""), ("sparse", "Sparse")):
                table[pattern.format(O=obj.capitalize(), S=suffix)] = TaskSpec(family, obj, reward_type)
    table["PenSpin-v0"] = TaskSpec("pen_spin", "pen")
    return table


TASKS: dict[str, TaskSpec] = _build_registry()


# environments the planner runs on besides the suite: id -> episode length of the paper
OTHER_PLANNING_ENVS = {"Humanoid-v5": 1000}
PLANNING_ENV_IDS = (*TASKS, *OTHER_PLANNING_ENVS)


def make_planning_env(env_id: str, **kwargs):
    """The unwrapped environment with the state API (``get_state``/``set_state``, ``task``)."""
    if env_id in OTHER_PLANNING_ENVS:
        from dexterity.envs.humanoid import HumanoidPlanningEnv

        return HumanoidPlanningEnv(**kwargs)
    task_spec(env_id)
    return gym.make(env_id, **kwargs).unwrapped


def task_spec(env_id: str) -> TaskSpec:
    try:
        return TASKS[env_id]
    except KeyError:
        raise ValueError(f"unknown environment id {env_id!r}; run `dexterity envs` to list them") from None


def register_all() -> None:
    for env_id, spec in TASKS.items():
        if env_id in gym.registry:
            continue
        gym.register(
            env_id,
            entry_point=ENTRY_POINT,
            max_episode_steps=spec.definition.max_episode_steps,
            kwargs={"family": spec.family, "object": spec.object, "reward_type": spec.reward_type},
        )
