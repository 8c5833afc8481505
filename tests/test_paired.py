"""Pairing two planners on their common seeds, McNemar's exact test and the sign-flip test of returns,
against hand counts."""

from __future__ import annotations

import itertools
import math

import pytest

from dexterity.experiments.frontier import Point
from dexterity.experiments.paired import EXACT_SIGN_FLIPS, format_pairings, mcnemar_p, paired, sign_flip_p


def point(env_id: str, method: str, budget: float, solved_by_seed: dict[int, bool]) -> Point:
    seeds = sorted(solved_by_seed)
    returns = [10.0 * seed + (5.0 if solved_by_seed[seed] else 0.0) for seed in seeds]
    n = len(seeds)
    return Point(env_id, method, budget, seeds, [solved_by_seed[s] for s in seeds], returns, [1] * n, [1.0] * n)


@pytest.mark.parametrize(
    ("wins", "losses", "expected"),
    [
        (0, 0, 1.0),  # nothing discordant: no evidence either way
        (3, 3, 1.0),
        (6, 0, 2 / 2**6),  # the most uneven split of 6: 2 of the 64 equally likely outcomes
        (5, 2, 2 * (1 + 7 + 21) / 2**7),  # 0.453: 5 against 2 is what a fair coin does often
        (2, 5, 2 * (1 + 7 + 21) / 2**7),
        (10, 1, 2 * (1 + 11) / 2**11),
    ],
)
def test_mcnemar_p_is_the_two_sided_binomial_tail_of_the_discordant_seeds(wins, losses, expected):
    assert mcnemar_p(wins, losses) == pytest.approx(expected)


@pytest.mark.parametrize(
    ("differences", "expected"),
    [
        ([], 1.0),
        ([1.0, -1.0], 1.0),  # every pattern's sum is as far from 0 as the observed 0
        ([2.0, 1.0], 2 / 4),  # sums 3, 1, -1, -3: two as far as 3
        ([1.0, 2.0, 3.0], 2 / 8),  # only all-plus and all-minus reach |6|
        ([0.1, 0.2, 0.3], 2 / 8),  # 0.1 + 0.2 rounds above 0.3: equal sums still count as equal
        ([3.0, 1.0, 1.0, -1.0], 8 / 16),  # |sum| >= 4: +3 with two or three of the 1s plus (4), and the mirror
    ],
)
def test_the_sign_flip_p_counts_the_sign_patterns_by_hand(differences, expected):
    assert sign_flip_p(differences) == pytest.approx(expected)


def test_the_sign_flip_p_beyond_the_exact_limit_draws_patterns_close_to_the_exact_count():
    differences = [float(x) for x in (4, -1, 3, 2, -2, 5, 1, 0.5, 3, -4, 2, 1, 6, -1, 2, 3, 1)]
    assert len(differences) == EXACT_SIGN_FLIPS + 1
    observed = abs(sum(differences))
    patterns = itertools.product((-1, 1), repeat=len(differences))
    exact = sum(abs(sum(s * d for s, d in zip(signs, differences))) >= observed - 1e-9 for signs in patterns)
    exact /= 2 ** len(differences)
    drawn = sign_flip_p(differences)
    assert drawn == sign_flip_p(differences)  # a fixed stream: the same differences, the same p
    assert abs(drawn - exact) < 0.01  # 2**16 draws: a standard error under 0.002
    assert sign_flip_p([5.0] * 20) == 1 / (2**16 + 1)  # no draw is as extreme: the smallest p it can show


def test_the_sign_flip_p_rejects_what_is_not_a_finite_sequence():
    with pytest.raises(ValueError, match="finite 1-D"):
        sign_flip_p([1.0, float("nan")])


def test_a_pairing_keeps_only_the_common_seeds_in_order_and_counts_wins_and_losses():
    points = [
        point("EggHandOver-v0", "new", 0.5e6, {0: True, 1: True, 2: False, 4: True, 7: True}),
        point("EggHandOver-v0", "old", 0.5e6, {1: False, 0: True, 2: True, 3: True, 4: False}),
        point("PenHandOver-v0", "new", 0.5e6, {0: True}),
        point("PenHandOver-v0", "old", 0.5e6, {5: False}),  # no seed in common: left out
        point("EggCatchUnderarm-v0", "new", 0.5e6, {0: False}),  # no "old" point: left out
    ]
    [egg] = paired(points, "new", "old")
    assert egg.env_id == "EggHandOver-v0" and egg.seeds == [0, 1, 2, 4]
    assert egg.solved == [True, True, False, True] and egg.against_solved == [True, False, True, False]
    assert egg.returns == [5.0, 15.0, 20.0, 45.0] and egg.against_returns == [5.0, 10.0, 25.0, 40.0]
    assert (egg.wins, egg.losses) == (2, 1)
    assert egg.return_differences == [0.0, 5.0, -5.0, 5.0]
    table = format_pairings([egg])
    assert "new@0.5M against old@0.5M" in table
    assert f"{mcnemar_p(2, 1):.2f}" in table.splitlines()[-1] and "3/4" in table and "2/4" in table
    # the returns: a mean difference of +1.25, and every sign pattern of (5, -5, 5) is as far from 0
    assert table.splitlines()[3].split()[8:10] == ["+1.2", "1.00"]


def test_a_method_named_without_its_budget_must_be_unambiguous():
    points = [
        point("EggHandOver-v0", "icem", 0.5e6, {0: True}),
        point("EggHandOver-v0", "icem", 1e6, {0: False}),
        point("EggHandOver-v0", "quick", 1e6, {0: False}),
    ]
    with pytest.raises(ValueError, match=r"several points of EggHandOver-v0 \(icem@0.5M, icem@1M\)"):
        paired(points, "icem", "quick")
    [one] = paired(points, "icem@1M", "quick")
    assert one.method == "icem@1M" and (one.wins, one.losses) == (0, 0)
    with pytest.raises(ValueError, match="no task has both 'icem@2M' and 'quick'"):
        paired(points, "icem@2M", "quick")


def test_the_pooled_row_tests_every_tasks_discordant_seeds_together():
    points = [
        point(env_id, method, 0.5e6, dict(enumerate(solved)))
        for env_id, new, old in [("A-v0", [1, 1, 1], [0, 0, 1]), ("B-v0", [1, 0], [0, 0])]
        for method, solved in (("new", map(bool, new)), ("old", map(bool, old)))
    ]
    pooled = format_pairings(paired(points, "new", "old")).splitlines()[-1].split()
    assert pooled[:5] == ["all", "5", "4/5", "1/5", "3-0"]
    assert float(pooled[5]) == pytest.approx(round(2 / 2**3, 2))
    assert math.isclose(mcnemar_p(3, 0), 0.25)


def test_the_script_pairs_two_points_of_a_summary_and_names_a_missing_one(tmp_path, capsys, load_script):
    from dexterity.experiments.frontier import write_summary

    write_summary(
        tmp_path, [point("EggHandOver-v0", "new", 0.5e6, {0: True}), point("EggHandOver-v0", "old", 0.5e6, {0: False})]
    )
    script = load_script("frontier_experiment")
    assert script.main(["--results", str(tmp_path), "--paired", "new", "old@0.5M"]) == 0
    assert "new@0.5M against old@0.5M" in capsys.readouterr().out
    assert script.main(["--results", str(tmp_path), "--paired", "new", "paper"]) == 2
    assert "no task has both 'new' and 'paper'" in capsys.readouterr().err


def test_against_can_come_from_another_folder_with_the_same_method_name(tmp_path, capsys, load_script):
    from dexterity.experiments.frontier import write_summary

    again, first = tmp_path / "again", tmp_path / "first"
    write_summary(again, [point("EggHandOver-v0", "icem", 0.5e6, {0: True, 1: True, 2: False})])
    write_summary(first, [point("EggHandOver-v0", "icem", 0.5e6, {0: False, 1: True, 2: True, 3: True})])
    script = load_script("frontier_experiment")
    assert script.main(["--results", str(again), "--paired", "icem", "icem", "--against-results", str(first)]) == 0
    out = capsys.readouterr().out
    assert f"icem@0.5M against icem@0.5M in {first}" in out
    egg = out.splitlines()[3].split()
    assert egg[:4] == ["EggHandOver-v0", "0,1,2", "2/3", "2/3"] and egg[6] == "1-1"
    assert script.main(["--results", str(again), "--paired", "icem", "icem"]) == 0  # itself: nothing discordant
    assert capsys.readouterr().out.splitlines()[3].split()[6] == "0-0"
    assert script.main(["--results", str(again), "--paired", "icem", "icem", "--against-results", str(tmp_path)]) == 2
    assert f"no task has both 'icem' and 'icem in {tmp_path}'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        script.main(["--results", str(again), "--against-results", str(first)])
    assert "--against-results needs --paired" in capsys.readouterr().err
