"""Two planners compared on the seeds both have run: the evidence a screen's verdict rests on.

Seeds are the unit of comparison. Two points of the frontier rarely hold the same seeds (a
confirmation cut short, a screen of two seeds), and their rates over different seeds are not
comparable, so a pairing keeps only the seeds both ran. Whether one planner solves more of them
than the other is then a question about the discordant seeds (solved by one and not the other):
McNemar's exact test, the two-sided binomial test of those seeds against a fair coin. Whether
one returns more is a question about the per-seed differences of return: a sign-flip
(permutation) test, which assumes nothing of their distribution but its symmetry under no effect.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from dexterity.evaluation import columns
from dexterity.experiments.frontier import Point
from dexterity.planning.config import budget_label


@dataclass(frozen=True)
class Pairing:
    """``method`` against ``against`` on one task, over the seeds both ran, in ascending order (the tail
    experiment pairs episodes, its ``seeds`` their files, grouped per task and ``"all"``)."""

    env_id: str
    method: str
    against: str
    seeds: list[int] | list[str]
    solved: list[bool]
    against_solved: list[bool]
    returns: list[float]
    against_returns: list[float]

    @property
    def wins(self) -> int:
        """Seeds ``method`` solves and ``against`` does not."""
        return sum(a and not b for a, b in zip(self.solved, self.against_solved))

    @property
    def losses(self) -> int:
        return sum(b and not a for a, b in zip(self.solved, self.against_solved))

    @property
    def return_differences(self) -> list[float]:
        """Per seed, ``method``'s return less ``against``'s."""
        return [a - b for a, b in zip(self.returns, self.against_returns)]


def label(point: Point) -> str:
    return f"{point.method}@{budget_label(point.budget)}"


def mcnemar_p(wins: int, losses: int) -> float:
    """Two-sided exact p-value of ``wins`` against ``losses`` discordant seeds under a fair coin:
    how often chance alone splits them at least this unevenly."""
    n = wins + losses
    tail = sum(math.comb(n, k) for k in range(min(wins, losses) + 1)) / 2**n
    return min(1.0, 2 * tail)


EXACT_SIGN_FLIPS = 16
"""Up to this many seeds the sign-flip test enumerates every pattern; beyond, it draws them."""


def sign_flip_p(differences: Sequence[float], draws: int = 2**16) -> float:
    """Two-sided p-value of the mean of paired ``differences`` under no effect, where each difference
    is as likely negative as positive: the share of sign patterns whose sum is at least as far
    from 0 as the observed one. Exact up to :data:`EXACT_SIGN_FLIPS` differences; beyond, from
    ``draws`` patterns of a fixed random stream (so the same differences give the same p), counted
    as ``(hits + 1) / (draws + 1)``, which never claims more than the draws can show."""
    d = np.asarray(differences, dtype=np.float64)
    if d.ndim != 1 or not np.isfinite(d).all():
        raise ValueError(f"differences must be a finite 1-D sequence, got {d!r}")
    n = len(d)
    if n == 0:
        return 1.0
    observed = abs(d.sum())
    tolerance = 1e-9 * max(1.0, np.abs(d).sum())  # equal sums that differ only by rounding count as equal
    if n <= EXACT_SIGN_FLIPS:
        signs = 1 - 2 * ((np.arange(2**n)[:, None] >> np.arange(n)) & 1)
        return float(np.mean(np.abs(signs @ d) >= observed - tolerance))
    signs = np.random.default_rng(0).choice((-1.0, 1.0), size=(draws, n))
    hits = int(np.count_nonzero(np.abs(signs @ d) >= observed - tolerance))
    return (hits + 1) / (draws + 1)


def _point(points: Sequence[Point], env_id: str, name: str) -> Point | None:
    """The point of ``env_id`` that ``name`` names: ``method@budget``, or ``method`` where the task
    has it at one budget only (the per-50-step budgets of longer tasks carry other labels)."""
    matches = [p for p in points if p.env_id == env_id and (label(p) == name or p.method == name)]
    if len(matches) > 1:
        budgets = ", ".join(label(p) for p in matches)
        raise ValueError(f"{name!r} names several points of {env_id} ({budgets}): add the budget")
    return matches[0] if matches else None


def _indices(point: Point, seeds: Sequence[int]) -> list[int]:
    position = {seed: i for i, seed in enumerate(point.seeds)}
    return [position[seed] for seed in seeds]


def paired(
    points: Sequence[Point],
    method: str,
    against: str,
    against_points: Sequence[Point] | None = None,
    against_where: str = "",
) -> list[Pairing]:
    """``method`` against ``against`` on every task that has both and a seed in common.

    ``against_points`` (named ``against_where`` in the labels) takes ``against`` from another results
    folder: the same preset planned again on another CPU or under another MuJoCo is a perturbed
    draw of it on the same resets, and the seeds it flips measure how much of a difference is noise."""
    theirs_from = points if against_points is None else against_points
    suffix = f" in {against_where}" if against_where else ""
    pairings = []
    for env_id in dict.fromkeys(p.env_id for p in points):
        mine, theirs = _point(points, env_id, method), _point(theirs_from, env_id, against)
        if mine is None or theirs is None:
            continue
        common = sorted(set(mine.seeds) & set(theirs.seeds))
        if not common:
            continue
        mine_at, theirs_at = _indices(mine, common), _indices(theirs, common)
        pairings.append(
            Pairing(
                env_id,
                label(mine),
                label(theirs) + suffix,
                common,
                [mine.solved[i] for i in mine_at],
                [theirs.solved[i] for i in theirs_at],
                [mine.returns[i] for i in mine_at],
                [theirs.returns[i] for i in theirs_at],
            )
        )
    if not pairings:
        raise ValueError(f"no task has both {method!r} and {against + suffix!r} on a seed in common")
    return pairings


def _per_seed(solved: Sequence[bool], returns: Sequence[float]) -> str:
    return ", ".join(f"{r:.1f}{'✓' if s else ''}" for s, r in zip(solved, returns))


def format_pairings(pairings: Sequence[Pairing]) -> str:
    """One row a task and one for all of them together (its test pools every task's seeds)."""
    rows = []
    for p in pairings:
        rows.append(
            [
                p.env_id,
                ",".join(map(str, p.seeds)),
                f"{sum(p.solved)}/{len(p.seeds)}",
                f"{sum(p.against_solved)}/{len(p.seeds)}",
                f"{np.mean(p.returns):.1f}",
                f"{np.mean(p.against_returns):.1f}",
                f"{p.wins}-{p.losses}",
                f"{mcnemar_p(p.wins, p.losses):.2f}",
                f"{np.mean(p.return_differences):+.1f}",
                f"{sign_flip_p(p.return_differences):.2f}",
                _per_seed(p.solved, p.returns),
                _per_seed(p.against_solved, p.against_returns),
            ]
        )
    wins, losses = sum(p.wins for p in pairings), sum(p.losses for p in pairings)
    n = sum(len(p.seeds) for p in pairings)
    differences = [d for p in pairings for d in p.return_differences]
    rows.append(
        ["all", str(n), f"{sum(sum(p.solved) for p in pairings)}/{n}",
         f"{sum(sum(p.against_solved) for p in pairings)}/{n}", "", "", f"{wins}-{losses}",
         f"{mcnemar_p(wins, losses):.2f}", f"{np.mean(differences):+.1f}", f"{sign_flip_p(differences):.2f}", "", ""]
    )  # fmt: skip
    method, against = pairings[0].method, pairings[0].against
    header = ["task", "seeds", "solved", "against", "return", "against", "won-lost", "p", "Δreturn", "p"]
    header += [method, against]
    return (
        f"{method} against {against}, on the seeds both ran (p: McNemar's exact test of the solved seeds;"
        " Δreturn: the mean of the per-seed differences, its p a sign-flip test)\n" + columns(header, rows)
    )
