"""How turned the object arrives in the goal's hand: groups of episodes (ours, the authors') side by side.

    .venv/bin/python scripts/arrival_experiment.py --results results/arrival \\
        --group "authors (TOPDM, ~40 M)" ../shared/data/scdm/prerun/EggHandOver-v0 \\
        --group "icem 0.5 M" "results/frontier/EggHandOver-v0_icem@0.5M_seed?.npz" \\
        --group "icem 0.5 M" "results/frontier/PenHandOver-v0_icem@0.5M_seed?.npz"

Each ``--group LABEL PATHS`` is one task's episodes: files, quoted globs or folders, comma-separated,
our demonstrations or the authors' published files alike. Writes ``arrival.png`` (distance and
rotation from the goal per step, median and quartiles, a row per task) and ``summary.json`` (the
table) into ``--results`` and prints the table. Plans nothing.
"""

from __future__ import annotations

import argparse
import glob
import sys

from dexterity.data.convert import read_any_demonstration
from dexterity.data.demonstration import DemonstrationError, expand_paths
from dexterity.experiments.arrival import format_groups, group, plot_groups, write_summary


def _paths(spec: str) -> list[str]:
    found = []
    for part in spec.split(","):
        matches = sorted(glob.glob(part)) if any(c in part for c in "*?[") else [part]
        if not matches:
            raise DemonstrationError(f"{part!r} matches no file")
        found += [str(p) for p in expand_paths(matches, (".npz", ".pkl"), what="episode")]
    return found


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--results", required=True)
    parser.add_argument("--group", action="append", nargs=2, required=True, metavar=("LABEL", "PATHS"))
    args = parser.parse_args(argv)
    groups = []
    try:
        for label, paths in args.group:
            groups.append(group(label, [read_any_demonstration(p) for p in _paths(paths)]))
    except (ValueError, DemonstrationError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(format_groups(groups))
    print(f"figure -> {plot_groups(groups, f'{args.results}/arrival.png')}")
    print(f"table -> {write_summary(groups, f'{args.results}/summary.json')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
