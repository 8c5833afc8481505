"""A fraction of the paper's budget, for every method of every experiment.

``--budget F`` scales what each method spends: a planner's simulated environment steps per
episode (by its population, keeping the horizon and the iteration schedule the paper chose, and
by the schedule's N_i once the population is at its smallest), an RL method's environment steps
of training, with TD3's schedule compressed to its shorter run. At ``F = 1`` every method gets exactly the paper's
settings (Appendix A; tested).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

from dexterity.planning.config import PlannerConfig, preset, scaled_to_budget
from dexterity.planning.runner import paper_episode_steps
from dexterity.planning.runs import Run

if TYPE_CHECKING:  # dexterity.rl needs the rl extra (torch); planning experiments do not
    from dexterity.rl.config import TD3DemoConfig

PAPER_RL_STEPS = 10_000_000
"""TD3 on PenSpin (Appendix A) and the Humanoid RL baselines ("evaluated after 10 million steps").
The HER figure's step axis is not in the paper's text; the same 10M are taken as its budget."""

# the paper's planner settings per task (Appendix A): TOPDM's, which MPPI and the ablations share
_PAPER_PRESET = {"TwoEggCatchUnderArm-v0": "two-egg", "PenSpin-v0": "pen-spin", "Humanoid-v5": "humanoid"}

PLANNERS = {
    "TOPDM": "paper",
    "MPPI": "mppi",
    "MPPI kappa 20": "mppi-kappa20",
    "mod. 1": "ablation-mod1",
    "mod. 1+2": "ablation-mod12",
}
"""Planning methods of the paper's figures and the preset whose search each runs."""


def paper_planner(env_id: str) -> PlannerConfig:
    """TOPDM with the paper's settings for this task (two-egg, pen-spin and humanoid differ)."""
    return preset(_PAPER_PRESET.get(env_id, "paper"))


def _budget_fields(config: PlannerConfig) -> dict[str, object]:
    return {"horizon": config.horizon, "iterations": config.iterations, "population": config.population}


def method_config(
    method: str,
    env_id: str,
    fraction: float,
    topdm_preset: str | None = None,
    overrides: dict[str, object] | None = None,
    episode_steps: int | None = None,
) -> PlannerConfig:
    """The planner a figure's ``method`` runs on ``env_id`` at ``fraction`` of the paper's budget.

    Every method's search is that of its preset, at the paper's horizon, iterations and rollouts
    for the task (the paper gives MPPI and the ablations TOPDM's budget, "to give the fairest
    comparison"); its population is then scaled to ``fraction`` of the paper's simulated steps.
    ``topdm_preset`` replaces the TOPDM column's planner by any named preset (a sample-efficient
    one, say), scaled to the same number of simulated steps. ``overrides`` change every method
    (and the paper's reference budget) before scaling; ``episode_steps`` shortens the episode the
    budget is counted over.
    """
    overrides = overrides or {}
    if method not in PLANNERS:
        raise ValueError(f"unknown planning method {method!r}; known: {', '.join(PLANNERS)}")
    if not 0 < fraction <= 1:
        raise ValueError(f"--budget is a fraction of the paper's budget in (0, 1], got {fraction}")
    paper = paper_planner(env_id)
    steps = episode_steps or paper_episode_steps(env_id)
    if method == "TOPDM" and topdm_preset is not None:
        base = preset(topdm_preset, **overrides)
    elif method == "TOPDM":
        base = preset(paper.name, **overrides)
    else:
        base = preset(PLANNERS[method], **overrides).with_overrides(**{**_budget_fields(paper), **overrides})
    paper = paper.with_overrides(**overrides)
    if fraction == 1 and base.nominal_sim_steps(steps) == paper.nominal_sim_steps(steps):
        return base
    return scaled_to_budget(base, fraction * paper.nominal_sim_steps(steps), steps)


def planner_runs(
    tasks: Sequence[str],
    methods: Sequence[str],
    fraction: float,
    seeds: int,
    topdm_preset: str | None = None,
    overrides: dict[str, object] | None = None,
    episode_steps: int | None = None,
) -> list[tuple[str, Run]]:
    """``(method, run)`` for every task, method and seed ``0..seeds-1`` of a figure, at the budget."""
    return [
        (
            method,
            Run(
                env_id,
                method_config(method, env_id, fraction, topdm_preset, overrides, episode_steps),
                seed,
                episode_steps,
            ),
        )
        for env_id in tasks
        for method in methods
        for seed in range(seeds)
    ]


def rl_steps(fraction: float, paper_steps: int = PAPER_RL_STEPS) -> int:
    """Environment steps of training at ``fraction`` of the paper's."""
    if not 0 < fraction <= 1:
        raise ValueError(f"--budget is a fraction of the paper's budget in (0, 1], got {fraction}")
    return max(int(round(fraction * paper_steps)), 1)


MIN_EVALUATIONS = 10
"""A shortened TD3 run is evaluated at least this often, so its curve has a shape."""


def td3_config(preset_name: str, fraction: float, overrides: dict[str, object] | None = None) -> TD3DemoConfig:
    """TD3 preset ``preset_name`` (with ``overrides``) for a run of ``fraction`` of the paper's 10M steps.

    Cutting only the step count would not run the paper's method shorter: at 10,000 steps its
    25,000 warm-up steps leave no gradient update at all, and its restart decay (0.999996 per
    segment, to about a tenth of p_demo over 10M steps) would hardly start. So the warm-up
    shrinks with the run (to at least one batch), the decay per segment is raised to the power
    1/F (the restart probabilities end where the paper's do), and evaluations are spaced so the
    curve has at least :data:`MIN_EVALUATIONS` points. At ``F = 1`` it is the preset itself.
    """
    from dexterity.rl import td3_preset

    config = td3_preset(preset_name, **(overrides or {}))
    steps = rl_steps(fraction)
    if steps == config.total_steps:
        return config
    shrink = steps / config.total_steps  # F, unless the overrides changed the run's length
    return config.with_overrides(
        total_steps=steps,
        learning_starts=max(config.batch_size, round(shrink * config.learning_starts)),
        decay=config.decay ** (1.0 / shrink),
        eval_every=min(config.eval_every, max(steps // MIN_EVALUATIONS, 1)),
    )
