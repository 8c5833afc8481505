"""TD3 + demonstration restarts on PenSpin-v0: environment steps and gradient updates per second.

A short run with the paper's networks, batch and update rule (preset ``paper``) on one torch
thread, then the wall time the paper's protocol (10M steps, 25k warm-up, 10 evaluation
episodes every 5k steps) would take at the measured rates on this machine.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import dexterity  # noqa: F401
from common import write_results
from dexterity.rl import td3_preset, train

DEMOS = Path(__file__).resolve().parents[2] / "shared" / "data" / "scdm" / "penspin_demos"
PAPER_STEPS = 10_000_000


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="a shorter run")
    parser.add_argument("--demos", type=Path, default=DEMOS)
    args = parser.parse_args()
    warmup, learning = (500, 1000) if args.quick else (2000, 4000)
    config = td3_preset("paper", learning_starts=warmup, eval_every=warmup + learning, eval_episodes=1)
    with tempfile.TemporaryDirectory() as out:
        result = train("PenSpin-v0", config, [args.demos], seed=0, out_dir=out, total_steps=warmup + learning)
    rates = result.throughput.rates()
    projected = result.throughput.projected_seconds(td3_preset("paper"), PAPER_STEPS, 250)
    for name, value in rates.items():
        print(f"{name:32s} {value:10.1f}" if value else f"{name:32s} -")
    print(f"paper's 10M steps on this machine, one run: {projected / 3600:.1f} h")
    path = write_results(
        "td3",
        {
            "method": __doc__.strip(),
            "steps": warmup + learning,
            "rates": rates,
            "projected_hours_10M_steps": projected / 3600,
        },
    )
    print(f"written {path}")


if __name__ == "__main__":
    main()
