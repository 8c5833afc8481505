"""Planner configuration: validated dataclasses and the presets named after the paper's settings."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

SCHEDULES = ("linear", "constant")
METHODS = ("topdm", "mppi")


@dataclass(frozen=True)
class PlannerConfig:
    """Every knob of TOPDM and MPPI (Charlesworth & Montana 2021, Algorithm 1 and Appendix A)."""

    method: str = "topdm"
    """"topdm" (elites duplicated, sparse noise) or "mppi" (exponentially weighted mean)."""
    horizon: int = 20
    """tau: environment steps planned ahead."""
    iterations: int = 20
    """N_i: optimisation iterations per control step (the schedule's mean)."""
    population: int = 1000
    """N_t: action sequences rolled out per iteration."""
    elite_frac: float = 0.05
    """f_b: fraction of each population kept as elites (TOPDM)."""
    beta: float = 0.7
    """Action coupling: a_s = beta mu_s + (1 - beta) a_{s-1}; 1.0 turns it off."""
    sigma_init: float = 0.9
    """sigma_i: scale of the fresh Gaussian means."""
    sigma_noise: float = 0.3
    """sigma_n: scale of the perturbation noise."""
    noise_frac: float = 0.3
    """f_n: probability that an entry is perturbed (1.0 = dense noise, modification 3 off)."""
    carry_over: bool = True
    """Modification 2: warm-start rows from the previous plan's best sequence, shifted by one."""
    carry_frac: float = 1.0
    """Fraction of rows warm-started when carry_over is on (init_frac_prev_best)."""
    forget_frac: float = 0.0
    """Probability that a row's previous action is zeroed (it then starts uncoupled)."""
    success_bonus: bool = True
    """Add sum_j success_j s_{tau-1-j} to the score (public code)."""
    tau_scaler: float = 1.0
    """s_j = tau_scaler^(j+1) weights step j of the score."""
    schedule: str = "linear"
    """"linear": about 2.5 N_i at t=0 falling to N_i/2 at T/2 (public code); "constant": N_i."""
    kappa: float = 1.0
    """MPPI temperature of the weights exp(kappa R)."""
    mask_after_termination: bool = False
    """Ignore rewards after a rollout terminates (Humanoid)."""
    name: str = field(default="custom", compare=False)

    def __post_init__(self) -> None:
        problems = []
        if self.method not in METHODS:
            problems.append(f"method must be one of {', '.join(METHODS)}, got {self.method!r}")
        if self.schedule not in SCHEDULES:
            problems.append(f"schedule must be one of {', '.join(SCHEDULES)}, got {self.schedule!r}")
        for name in ("horizon", "iterations", "population"):
            if getattr(self, name) < 1:
                problems.append(f"{name} must be at least 1, got {getattr(self, name)}")
        for name in ("elite_frac", "beta", "noise_frac", "carry_frac", "forget_frac"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                problems.append(f"{name} must lie in [0, 1], got {value}")
        if self.beta == 0.0:
            problems.append("beta 0 would ignore every planned action; use (0, 1]")
        for name in ("sigma_init", "sigma_noise", "tau_scaler", "kappa"):
            if getattr(self, name) <= 0:
                problems.append(f"{name} must be positive, got {getattr(self, name)}")
        if self.method == "topdm" and not problems:
            if self.carry_over:
                populations = [
                    round(self.carry_frac * self.population),
                    self.population - round(self.carry_frac * self.population),
                ]
            else:
                populations = [self.population]
            for size in filter(None, populations):
                elites = round(self.elite_frac * size)
                if elites < 1:
                    problems.append(f"elite_frac {self.elite_frac} of a population of {size} keeps no elite")
                elif size % elites:
                    problems.append(
                        f"the elite count {elites} (elite_frac {self.elite_frac} of {size}) does not divide the"
                        f" population {size}: elites cannot be duplicated uniformly"
                    )
        if problems:
            raise ValueError("invalid planner configuration: " + "; ".join(problems))

    def with_overrides(self, **overrides: object) -> PlannerConfig:
        """A copy with some fields changed; a misspelt field name is an error, not ignored."""
        known = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise ValueError(f"unknown planner setting(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
        return dataclasses.replace(self, **overrides)

    def check_episode(self, episode_steps: int) -> None:
        if self.horizon > episode_steps:
            raise ValueError(f"horizon {self.horizon} is longer than the episode ({episode_steps} steps)")

    def iterations_at(self, t: int, episode_steps: int) -> int:
        """N_i(t): the public code's linear schedule, or the constant N_i."""
        if self.schedule == "constant":
            return self.iterations
        half = max(episode_steps // 2, 1)
        min_it = self.iterations // 2
        y0 = int(2 * (self.iterations * episode_steps - min_it * episode_steps) / half)
        return max(int(max(min_it + y0 - (y0 / half) * t, 1)), min_it, 1)


PAPER = PlannerConfig(name="paper")
PRESETS: dict[str, PlannerConfig] = {
    "paper": PAPER,
    "paper-era": PAPER.with_overrides(iterations=40, forget_frac=0.3, name="paper-era"),
    "two-egg": PAPER.with_overrides(iterations=80, population=2000, name="two-egg"),
    "pen-spin": PAPER.with_overrides(iterations=80, population=4000, name="pen-spin"),
    "humanoid": PAPER.with_overrides(
        horizon=40,
        iterations=40,
        population=1020,
        elite_frac=1 / 51,
        schedule="constant",
        tau_scaler=1.02,
        mask_after_termination=True,
        name="humanoid",
    ),
    # a 2-core laptop: 1/25 of the paper's rollouts (about 0.8M environment steps per 50-step episode)
    "quick": PAPER.with_overrides(horizon=10, iterations=8, population=200, name="quick"),
    # ablations of section 5.3: modification 1 only; 1 + 2; all three (= paper)
    "ablation-mod1": PAPER.with_overrides(carry_over=False, noise_frac=1.0, name="ablation-mod1"),
    "ablation-mod12": PAPER.with_overrides(noise_frac=1.0, name="ablation-mod12"),
    "ablation-full": PAPER.with_overrides(name="ablation-full"),
    # baselines
    "mppi": PAPER.with_overrides(method="mppi", kappa=1.0, carry_over=False, noise_frac=1.0, name="mppi"),
    "mppi-kappa20": PAPER.with_overrides(
        method="mppi", kappa=20.0, carry_over=False, noise_frac=1.0, name="mppi-kappa20"
    ),
    "random-shooting": PAPER.with_overrides(
        iterations=1, schedule="constant", carry_over=False, name="random-shooting"
    ),
}


def preset(name: str, /, **overrides: object) -> PlannerConfig:
    """A named preset; with overrides, named after them too (``quick+horizon=5``) unless they name
    it, so runs with other settings never share a file name with the preset's own runs."""
    try:
        base = PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown planner preset {name!r}; known: {', '.join(PRESETS)}") from None
    if not overrides:
        return base
    label = "+".join(f"{key}={value}" for key, value in sorted(overrides.items()))
    return base.with_overrides(**{"name": f"{name}+{label}", **overrides})
