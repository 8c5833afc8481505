"""Where a run's wall time goes, and what the paper's 10M steps would cost on the same machine.

Three phases run at very different rates: the random warm-up (environment steps only), learning
(one environment step and one gradient update per step) and evaluation (policy inference and
environment steps, no updates). A projection uses each phase's measured rate.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from dexterity.rl.config import TD3DemoConfig


def _rate(count: float, seconds: float) -> float | None:
    return count / seconds if seconds > 0 and count > 0 else None


@dataclass
class Throughput:
    warmup_steps: int = 0
    warmup_seconds: float = 0.0
    learning_steps: int = 0
    learning_updates: int = 0
    learning_seconds: float = 0.0
    eval_steps: int = 0
    eval_seconds: float = 0.0

    def add_training(self, steps: int, updates: int, seconds: float) -> None:
        """A stretch of training: warm-up if it made no gradient update, learning otherwise."""
        if updates:
            self.learning_steps += steps
            self.learning_updates += updates
            self.learning_seconds += seconds
        else:
            self.warmup_steps += steps
            self.warmup_seconds += seconds

    def add_evaluation(self, steps: int, seconds: float) -> None:
        self.eval_steps += steps
        self.eval_seconds += seconds

    @property
    def total_seconds(self) -> float:
        return self.warmup_seconds + self.learning_seconds + self.eval_seconds

    def rates(self) -> dict[str, float | None]:
        return {
            "warmup_env_steps_per_second": _rate(self.warmup_steps, self.warmup_seconds),
            "learning_env_steps_per_second": _rate(self.learning_steps, self.learning_seconds),
            "gradient_updates_per_second": _rate(self.learning_updates, self.learning_seconds),
            "eval_env_steps_per_second": _rate(self.eval_steps, self.eval_seconds),
        }

    def projected_seconds(self, schedule: TD3DemoConfig, total_steps: int, episode_steps: int) -> float | None:
        """Wall time of ``total_steps`` at the measured rates, with ``schedule``'s warm-up and evaluations.

        None before any learning step was measured. Pass the paper's preset as ``schedule`` for
        the paper's protocol (25k warm-up steps, 10 evaluation episodes every 5k steps).
        """
        rates = self.rates()
        learning = rates["learning_env_steps_per_second"]
        if learning is None:
            return None
        warmup_steps = min(schedule.learning_starts, total_steps)
        warmup = rates["warmup_env_steps_per_second"] or learning
        evaluation = rates["eval_env_steps_per_second"] or learning
        eval_steps = (total_steps // schedule.eval_every + 1) * schedule.eval_episodes * episode_steps
        return warmup_steps / warmup + (total_steps - warmup_steps) / learning + eval_steps / evaluation

    def __add__(self, other: Throughput) -> Throughput:
        return Throughput(**{f.name: getattr(self, f.name) + getattr(other, f.name) for f in dataclasses.fields(self)})

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> Throughput:
        """From :meth:`to_dict`'s keys; other keys (such as the rates of a summary) are ignored.

        Each must be a finite number >= 0 (a whole one for the counts), else ValueError names it.
        """
        for f in dataclasses.fields(cls):
            value = values[f.name]
            whole = f.type == "int"
            if (
                not isinstance(value, int | float)
                or isinstance(value, bool)
                or not math.isfinite(value)
                or value < 0
                or (whole and value % 1)
            ):
                raise ValueError(
                    f"throughput's {f.name} must be a {'whole' if whole else 'finite'} number >= 0, not {value!r}"
                )
        return cls(**{f.name: values[f.name] for f in dataclasses.fields(cls)})
