"""The authors' published TOPDM trajectories: the reference column of every planning figure.

Numbers from ``shared/spec/algorithms.md`` (the table of their trajectories): episodes solved of
those published, the mean sum of dense rewards per episode, and the simulated environment steps
per episode (sum of iterations x N_t x tau).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Published:
    solved: int
    episodes: int
    mean_return: float
    sim_steps: float

    @property
    def success_rate(self) -> float:
        return self.solved / self.episodes


AUTHORS: dict[str, Published] = {
    "BlockHandOver-v0": Published(50, 50, 22.1, 40.6e6),
    "EggHandOver-v0": Published(53, 54, 26.6, 42.1e6),
    "PenHandOver-v0": Published(43, 50, 21.1, 40.6e6),
    "EggCatchUnderarm-v0": Published(64, 66, 41.9, 47.8e6),
    "EggCatchOverarm-v0": Published(48, 50, 34.3, 40.6e6),
    "TwoEggCatchUnderArm-v0": Published(19, 30, 56.7, 162.8e6),
    "HandManipulateBlockFullPaper-v0": Published(98, 100, 49.2, 30.0e6),
    "HandManipulatePenFullPaper-v0": Published(89, 107, 44.3, 60.4e6),
}
