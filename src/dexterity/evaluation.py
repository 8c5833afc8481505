"""Success rates and returns of demonstrations, per environment and method, and their plot."""

from __future__ import annotations

import json
import os
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dexterity.data.demonstration import Demonstration
from dexterity.planning.branch import BRANCH_KEYS
from dexterity.planning.runs import Attempts


def method_of(demo: Demonstration) -> str:
    """The planner preset that made it (``scdm`` for the authors' imported trajectories)."""
    config = demo.config
    if config.get("source") == "scdm":
        return "TOPDM (authors)"
    return f"{config.get('method', 'unknown').upper()} ({config.get('name', 'custom')})"


@dataclass(frozen=True)
class Summary:
    env_id: str
    method: str
    episodes: int
    solved: int
    mean_return: float
    std_return: float
    mean_sim_steps: float
    mean_seconds: float
    attempts: int = 0
    """Attempts planned at these episodes (random restarts), where more than one episode each; else 0."""

    @property
    def success_rate(self) -> float:
        return self.solved / self.episodes


def episodes_of(demos: Sequence[Demonstration]) -> list[Attempts]:
    """The demonstrations as episodes: a restart's later attempt joins the first attempt of its
    task, seed and configuration (a branch too), so a folder planned with ``--attempts`` counts each episode once,
    solved if an attempt solved it, at the cost of all its attempts. Every other demonstration is
    an episode of its own (a later attempt whose first is not among them, too)."""

    def key(demo: Demonstration) -> tuple[str, int, str]:
        config = {name: value for name, value in demo.config.items() if name not in BRANCH_KEYS}
        return demo.env_id, demo.seed, json.dumps(config, sort_keys=True)

    episodes: list[list[Demonstration]] = []
    first: dict[tuple[str, int, str], int] = {}
    for demo in demos:
        if not demo.config.get("attempt", 0):
            first.setdefault(key(demo), len(episodes))
            episodes.append([demo])
    for demo in sorted((d for d in demos if d.config.get("attempt", 0)), key=lambda d: d.config["attempt"]):
        index = first.get(key(demo))
        if index is None:
            episodes.append([demo])
        else:
            episodes[index].append(demo)
    return [Attempts(tuple(group), len(group)) for group in episodes]


def summarise(demos: Sequence[Demonstration]) -> list[Summary]:
    """One row per environment and method over its episodes (:func:`episodes_of`)."""
    groups: dict[tuple[str, str], list[Attempts]] = defaultdict(list)
    for episode in episodes_of(demos):
        groups[(episode.chosen.env_id, method_of(episode.chosen))].append(episode)
    rows = []
    for (env_id, method), group in sorted(groups.items()):
        returns = np.array([sum(e.chosen.rewards) for e in group])
        attempts = sum(len(e.demos) for e in group)
        rows.append(
            Summary(
                env_id=env_id,
                method=method,
                episodes=len(group),
                solved=sum(e.solved for e in group),
                mean_return=float(returns.mean()),
                std_return=float(returns.std()),
                mean_sim_steps=float(np.mean([e.sim_steps for e in group])),
                mean_seconds=float(np.mean([e.seconds for e in group])),
                attempts=attempts if attempts > len(group) else 0,
            )
        )
    return rows


def columns(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A plain-text table: each column as wide as its longest entry, the first left-aligned and
    the rest right-aligned, a rule under the header."""
    widths = [max(len(str(cell)) for cell in column) for column in zip(header, *rows)]

    def line(cells: Sequence[str]) -> str:
        return " ".join(
            f"{c:<{w}s}" if i == 0 else f"{c:>{w}s}" for i, (c, w) in enumerate(zip(map(str, cells), widths))
        )

    top = line(header)
    return "\n".join([top, "-" * len(top), *(line(row) for row in rows)])


def format_table(rows: list[Summary]) -> str:
    """Columns as wide as their longest entry (a run named after its overrides is long)."""
    env_w = max([len("environment"), *(len(r.env_id) for r in rows)])
    method_w = max([len("method"), *(len(r.method) for r in rows)])
    restarts = any(r.attempts for r in rows)  # a column only where some episode was planned again
    header = f"{'environment':{env_w}s} {'method':{method_w}s} {'solved':>9s} {'return':>15s}"
    header += f" {'sim steps':>11s} {'time/ep':>9s}" + (f" {'attempts':>8s}" if restarts else "")
    lines = [header, "-" * len(header)]
    for r in rows:
        # imported trajectories do not record their cost: shown as "-"
        steps = f"{r.mean_sim_steps:11.3g}" if r.mean_sim_steps > 0 else f"{'-':>11s}"
        seconds = f"{r.mean_seconds:8.1f}s" if np.isfinite(r.mean_seconds) else f"{'-':>9s}"
        attempts = f" {r.attempts or r.episodes:8d}" if restarts else ""
        lines.append(
            f"{r.env_id:{env_w}s} {r.method:{method_w}s} {r.solved:>4d}/{r.episodes:<4d} "
            f"{r.mean_return:8.2f} ± {r.std_return:5.2f} {steps} {seconds}{attempts}"
        )
    return "\n".join(lines)


def plot_summary(
    rows: list[Summary],
    path: str | os.PathLike,
    success: bool = True,
    references: dict[str, float] | None = None,
    title: str | None = None,
) -> Path:
    """:func:`summary_figure` written to ``path`` (PNG), under ``title`` if given."""
    import matplotlib.pyplot as plt

    fig = summary_figure(rows, success, references)
    if title:
        fig.suptitle(title, fontsize=9, y=1.02)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130, bbox_inches="tight")
    plt.close(fig)
    return path


def summary_figure(rows: list[Summary], success: bool = True, references: dict[str, float] | None = None):
    """Grouped bars per environment and method, as the paper's Figures 2-4: success rate at the
    last step (with the counts) beside the sum of rewards (mean, and the spread over episodes).

    ``success=False`` leaves out the success panel for a task that has no success test (Humanoid);
    ``references`` are published levels of the sum of rewards, drawn as labelled dashed lines
    (Appendix C quotes its numbers in the text, not as runs).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    envs = sorted({r.env_id for r in rows})
    methods = list(dict.fromkeys(r.method for r in rows))  # in the order given
    width = 0.8 / len(methods)
    panel_width = max(3.2, len(envs) * (0.3 * len(methods) + 0.6) + 0.8)  # room for every bar's count
    if success and panel_width > 8:  # many tasks (Figure 3's six): one panel above the other
        fig, (success_ax, return_ax) = plt.subplots(2, 1, figsize=(panel_width, 7.2))
    elif success:
        fig, (success_ax, return_ax) = plt.subplots(1, 2, figsize=(2 * panel_width, 3.6))
    else:
        fig, return_ax = plt.subplots(1, 1, figsize=(panel_width + 1.5, 3.6))
    for k, method in enumerate(methods):
        row = {r.env_id: r for r in rows if r.method == method}
        x = np.arange(len(envs)) + (k - (len(methods) - 1) / 2) * width
        if success:
            rates = [row[e].success_rate if e in row else np.nan for e in envs]
            bars = success_ax.bar(x, rates, width, color=f"C{k}")
            counts = [f"{row[e].solved}/{row[e].episodes}" if e in row else "" for e in envs]
            success_ax.bar_label(bars, labels=counts, fontsize=6, padding=2, rotation=90)
        returns = [row[e].mean_return if e in row else np.nan for e in envs]
        spread = [row[e].std_return if e in row else 0.0 for e in envs]
        return_ax.bar(
            x, returns, width, yerr=spread, capsize=2, color=f"C{k}", error_kw={"elinewidth": 0.8}, label=method
        )
    for k, (label, level) in enumerate((references or {}).items()):
        return_ax.axhline(level, color="0.35", linestyle=("--", ":", "-.")[k % 3], linewidth=1.0, label=label)
    axes = (success_ax, return_ax) if success else (return_ax,)
    for ax in axes:
        ax.set_xticks(np.arange(len(envs)), [e.removesuffix("-v0") for e in envs], rotation=20, ha="right")
        ax.spines[["top", "right"]].set_visible(False)
    if success:
        success_ax.set_ylim(0, 1.2)
        success_ax.set_ylabel("success rate (last step)")
    return_ax.set_ylabel("sum of rewards (mean ± std)")
    return_ax.legend(fontsize=8, frameon=False, loc="center left", bbox_to_anchor=(1.0, 0.5))
    fig.tight_layout()
    return fig
