"""TD3 + demonstration restarts configuration: one validated dataclass and the presets of the paper.

The defaults are the paper's Appendix A with the details its public code adds (spec, section
"TD3 + demonstration restarts"): the fresh-reset segment type (``p_reset``) and the decay applied
once per segment, not once per step as the paper's text says.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from dexterity.coupling import check_beta
from dexterity.validation import is_kind, kind_problems

DECAY_MODES = ("segment", "step")


@dataclass(frozen=True)
class TD3DemoConfig:
    """Every knob of TD3 with action coupling and demonstration restarts (Charlesworth & Montana 2021)."""

    hidden_sizes: tuple[int, ...] = (256, 256)
    """Hidden layer widths of the actor and of each critic (ReLU; the actor ends in tanh)."""
    learning_rate: float = 3e-4
    """Adam step size of actor and critics."""
    batch_size: int = 256
    """Transitions per gradient update."""
    gamma: float = 0.98
    """Discount factor."""
    tau: float = 0.005
    """Polyak rate of the target networks."""
    policy_delay: int = 2
    """Critic updates per actor (and target) update."""
    exploration_noise: float = 0.1
    """Std of the Gaussian noise added to the policy output mu while collecting data."""
    target_policy_noise: float = 0.2
    """Std of the noise added to the target actor's mu (target policy smoothing)."""
    target_noise_clip: float = 0.5
    """The target policy noise is clipped to +-this."""
    learning_starts: int = 25_000
    """Steps of uniformly random mu (still coupled) before the first update."""
    buffer_size: int = 1_000_000
    """Replay buffer capacity in transitions."""
    total_steps: int = 10_000_000
    """Environment steps of a run (``train(total_steps=...)`` overrides it)."""
    beta: float = 0.7
    """Action coupling: the executed action is beta mu + (1 - beta) a_prev; 1.0 turns it off."""
    segment_length: int = 15
    """Steps per data segment; a restart can happen only at a segment start."""
    p_demo: float = 0.7
    """Initial probability that a segment starts from a demonstration state."""
    p_reset: float = 0.2
    """Initial probability that a segment starts from a fresh reset (public code; 0 in the paper's text)."""
    decay: float = 0.999996
    """Both probabilities are multiplied by this once per segment (or per step, see ``decay_per``)."""
    decay_per: str = "segment"
    """"segment" (public code) or "step" (the paper's text; demo restarts vanish after about 1M steps)."""
    normaliser_eps: float = 0.01
    """Floor of the running standard deviation of the observation normaliser."""
    normaliser_clip: float = 5.0
    """Normalised observations are clipped to +-this."""
    eval_every: int = 5_000
    """Environment steps between evaluations."""
    eval_episodes: int = 10
    """Episodes per evaluation, deterministic policy, each the environment's full time limit."""
    checkpoint_every: int = 50_000
    """Environment steps between checkpoints (a run also checkpoints when it ends)."""
    name: str = dataclasses.field(default="custom", compare=False)

    def __post_init__(self) -> None:
        wrong_kinds = kind_problems(self)
        sizes = self.hidden_sizes
        if not isinstance(sizes, tuple | list) or not all(is_kind("int", h) for h in sizes):
            wrong_kinds.append(f"hidden_sizes must be a sequence of whole numbers, got {sizes!r}")
        if wrong_kinds:  # the range checks below would meet them as TypeErrors, or pass NaN
            raise ValueError("invalid TD3 configuration: " + "; ".join(wrong_kinds))
        object.__setattr__(self, "hidden_sizes", tuple(int(h) for h in sizes))
        problems = []
        if not self.hidden_sizes or min(self.hidden_sizes) < 1:
            problems.append(f"hidden_sizes must be one or more positive widths, got {self.hidden_sizes}")
        try:
            check_beta(self.beta)
        except ValueError as error:
            problems.append(str(error))
        for name in ("p_demo", "p_reset"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                problems.append(f"{name} must lie in [0, 1], got {getattr(self, name)}")
        if self.p_demo + self.p_reset > 1.0:
            problems.append(f"p_demo + p_reset must be at most 1, got {self.p_demo} + {self.p_reset}")
        if not 0.0 < self.decay <= 1.0:
            problems.append(f"decay must lie in (0, 1], got {self.decay}")
        if self.decay_per not in DECAY_MODES:
            problems.append(f"decay_per must be one of {', '.join(DECAY_MODES)}, got {self.decay_per!r}")
        for name in (
            "batch_size",
            "policy_delay",
            "buffer_size",
            "total_steps",
            "segment_length",
            "eval_every",
            "eval_episodes",
            "checkpoint_every",
        ):
            if getattr(self, name) < 1:
                problems.append(f"{name} must be at least 1, got {getattr(self, name)}")
        if self.learning_starts < 0:
            problems.append(f"learning_starts must be at least 0, got {self.learning_starts}")
        if self.batch_size > self.buffer_size:
            problems.append(f"batch_size {self.batch_size} is larger than the replay buffer ({self.buffer_size})")
        if not 0.0 <= self.gamma < 1.0:
            problems.append(f"gamma must lie in [0, 1), got {self.gamma}")
        if not 0.0 < self.tau <= 1.0:
            problems.append(f"tau must lie in (0, 1], got {self.tau}")
        for name in ("learning_rate", "normaliser_eps", "normaliser_clip"):
            if getattr(self, name) <= 0:
                problems.append(f"{name} must be positive, got {getattr(self, name)}")
        for name in ("exploration_noise", "target_policy_noise", "target_noise_clip"):
            if getattr(self, name) < 0:
                problems.append(f"{name} must be at least 0, got {getattr(self, name)}")
        if problems:
            raise ValueError("invalid TD3 configuration: " + "; ".join(problems))

    @property
    def uses_demonstrations(self) -> bool:
        return self.p_demo > 0.0

    def with_overrides(self, **overrides: Any) -> TD3DemoConfig:
        """A copy with some fields changed; a misspelt field name is an error, not ignored."""
        known = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise ValueError(f"unknown TD3 setting(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
        return dataclasses.replace(self, **overrides)

    def to_dict(self) -> dict[str, Any]:
        values = dataclasses.asdict(self)
        values["hidden_sizes"] = list(self.hidden_sizes)
        return values

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> TD3DemoConfig:
        return cls().with_overrides(**values)


PAPER = TD3DemoConfig(name="paper")
PRESETS: dict[str, TD3DemoConfig] = {
    "paper": PAPER,
    # Appendix B's ablation: demonstration restarts without action coupling
    "paper-no-coupling": PAPER.with_overrides(beta=1.0, name="paper-no-coupling"),
    # Figure 4's TD3 baseline: plain TD3, no coupling, every segment continues the ongoing episode
    "td3-only": PAPER.with_overrides(beta=1.0, p_demo=0.0, p_reset=0.0, name="td3-only"),
    # the paper's text read literally: no fresh-reset segments, decay once per step
    "paper-text": PAPER.with_overrides(p_reset=0.0, decay_per="step", name="paper-text"),
    # seconds on a laptop core, for tests and smoke runs; every mechanism is exercised
    "tiny": PAPER.with_overrides(
        hidden_sizes=(32, 32),
        batch_size=32,
        learning_starts=100,
        buffer_size=5_000,
        total_steps=600,
        decay=0.99,
        eval_every=300,
        eval_episodes=1,
        checkpoint_every=300,
        name="tiny",
    ),
}


def td3_preset(name: str, **overrides: Any) -> TD3DemoConfig:
    """A TD3 configuration of :data:`PRESETS`, optionally with some fields changed (the name stays unless overridden).

    Named ``td3_preset`` beside the planner's :func:`dexterity.planning.config.preset`.
    """
    try:
        base = PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown TD3 preset {name!r}; known: {', '.join(PRESETS)}") from None
    return base.with_overrides(**overrides) if overrides else base
