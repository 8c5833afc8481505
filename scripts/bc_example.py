"""Behaviour cloning on the authors' EggHandOver-v0 dataset: build, load, replay, train, evaluate.

1. ``dexterity datasets build`` on the authors' 54 EggHandOver-v0 trajectories (the converted
   ``.npz`` files of ``shared/data/scdm/prerun/EggHandOver-v0``), into ``--out``;
2. ``minari.load_dataset`` and ``recover_environment()``; replay every held-out episode open loop
   from its first observation (``restore_observation``), to show the data reproduces;
3. behaviour cloning: a plain torch MLP, ``[observation, desired_goal] -> action``, mean squared
   error, inputs standardised, ``tanh`` output (actions are in [-1, 1]), on one thread;
4. the learned policy's success, at the last of the episodes' 50 steps (the paper's criterion):
   from the first observations of the held-out episodes, of the training episodes, and from fresh
   ``env.reset`` states.

Why a plain MLP: d3rlpy 2.8.1 needs gymnasium 1.0.0 (and gym 0.26) and imitation 1.0.1 needs
gymnasium 0.29 and stable-baselines3 2.2, so either would downgrade the gymnasium 1.x and
stable-baselines3 2.9 this project pins; torch 2.13.0 (the ``rl`` extra) is already here.

    .venv/bin/python scripts/bc_example.py --results results/bc-egghandover
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

import dexterity  # noqa: F401
from dexterity.data.datasets import build_datasets, format_report, restore_observation
from dexterity.files import atomic_write_json
from dexterity.provenance import library_versions, machine

REPO = Path(__file__).resolve().parents[1]
DATASET = "dexterity/egghandover/authors-v0"


@dataclass(frozen=True)
class Args:
    data: str = str(REPO.parent / "shared" / "data" / "scdm" / "prerun" / "EggHandOver-v0")
    """the authors' EggHandOver-v0 files (converted .npz or raw .pkl)"""
    out: str = "runs/datasets"
    """the datasets root (MINARI_DATASETS_PATH)"""
    results: str | None = None
    """write summary.json here"""
    seed: int = 0
    """the split, the network's initialisation, the batches and the fresh resets"""
    held_out: int = 10
    """episodes kept out of training, evaluated from their first observation"""
    hidden: int = 256
    """units in each of the two hidden layers"""
    epochs: int = 400
    """passes over the training steps"""
    batch: int = 256
    """steps per gradient step"""
    lr: float = 1e-3
    """Adam's learning rate"""
    weight_decay: float = 1e-4
    """Adam's L2 penalty"""
    train_seconds: float = 180.0
    """stop training after this long even if epochs remain"""
    resets: int = 20
    """fresh env.reset episodes to evaluate"""
    steps: int = 50
    """steps per evaluation episode (the published episodes' length)"""


def _parse() -> Args:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    for name, default in asdict(Args()).items():
        kind = type(default) if default is not None else str
        parser.add_argument(f"--{name.replace('_', '-')}", type=kind, default=default)
    return Args(**vars(parser.parse_args()))


def _inputs(observations: dict) -> np.ndarray:
    return np.concatenate([observations["observation"], observations["desired_goal"]], axis=-1)


def _first(episode) -> dict:
    return {key: value[0] for key, value in episode.observations.items()}


def _rollout(env, start: dict | None, act, steps: int, seed: int) -> tuple[bool, bool, float]:
    """(success at the last step, success at any step, reward sum) of ``act`` from ``start`` or a fresh reset."""
    observation, _ = env.reset(seed=seed)
    if start is not None:
        restore_observation(env, start)
        observation = start
    any_success, total = False, 0.0
    for _ in range(steps):
        observation, reward, _, _, info = env.step(act(observation))
        any_success |= bool(info["is_success"])
        total += reward
    return bool(info["is_success"]), any_success, total


def main() -> None:
    args = _parse()
    try:
        import torch
    except ImportError:
        sys.exit("this example needs torch: pip install 'dexterity[rl]'")
    import minari

    torch.set_num_threads(1)
    os.environ["MINARI_DATASETS_PATH"] = str(Path(args.out).resolve())
    started = time.perf_counter()
    report = build_datasets([args.data], args.out, progress=False)
    print(format_report(report))
    build_seconds = time.perf_counter() - started

    dataset = minari.load_dataset(DATASET)
    env = dataset.recover_environment()
    episodes = list(dataset.iterate_episodes())
    rng = np.random.default_rng(args.seed)
    order = rng.permutation(len(episodes))
    held_out, training = sorted(order[: args.held_out]), sorted(order[args.held_out :])
    named = dataset.storage.metadata["dexterity"]["episodes"]

    # the data itself: open-loop replay of the stored actions from each held-out first observation
    replay = []
    for k in held_out:
        episode = episodes[k]
        actions = iter(episode.actions)
        final, _, _ = _rollout(env, _first(episode), lambda _obs, a=actions: next(a), len(episode), 0)
        replay.append(final == bool(episode.infos["is_success"][-1]))
    print(f"open-loop replay of {len(held_out)} held-out episodes: {sum(replay)} reproduce their recorded outcome")

    x = np.concatenate([_inputs({k: v[:-1] for k, v in episodes[i].observations.items()}) for i in training])
    y = np.concatenate([episodes[i].actions for i in training])
    x_val = np.concatenate([_inputs({k: v[:-1] for k, v in episodes[i].observations.items()}) for i in held_out])
    y_val = np.concatenate([episodes[i].actions for i in held_out])
    mean, std = x.mean(0), x.std(0) + 1e-6
    torch.manual_seed(args.seed)
    policy = torch.nn.Sequential(
        torch.nn.Linear(x.shape[1], args.hidden),
        torch.nn.ReLU(),
        torch.nn.Linear(args.hidden, args.hidden),
        torch.nn.ReLU(),
        torch.nn.Linear(args.hidden, y.shape[1]),
        torch.nn.Tanh(),
    ).double()
    optimiser = torch.optim.Adam(policy.parameters(), lr=args.lr, weight_decay=args.weight_decay)
    tx, ty = torch.from_numpy((x - mean) / std), torch.from_numpy(y)
    vx, vy = torch.from_numpy((x_val - mean) / std), torch.from_numpy(y_val)
    generator = torch.Generator().manual_seed(args.seed)
    train_started, epochs = time.perf_counter(), 0
    while epochs < args.epochs and time.perf_counter() - train_started < args.train_seconds:
        epochs += 1
        for batch in torch.randperm(len(tx), generator=generator).split(args.batch):
            loss = torch.nn.functional.mse_loss(policy(tx[batch]), ty[batch])
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
    train_seconds = time.perf_counter() - train_started
    with torch.no_grad():
        train_mse = float(torch.nn.functional.mse_loss(policy(tx), ty))
        val_mse = float(torch.nn.functional.mse_loss(policy(vx), vy))
    print(f"{epochs} epochs in {train_seconds:.0f} s on one thread: action MSE {train_mse:.4f}, held out {val_mse:.4f}")

    def act(observation: dict) -> np.ndarray:
        with torch.no_grad():
            return policy(torch.from_numpy((_inputs(observation) - mean) / std)).numpy()

    def zero(_observation: dict) -> np.ndarray:
        return np.zeros(env.action_space.shape)

    def evaluate(policy, starts: list[dict | None], seeds: list[int]) -> dict:
        outcomes = [_rollout(env, start, policy, args.steps, seed) for start, seed in zip(starts, seeds)]
        return {
            "episodes": len(outcomes),
            "success_last_step": sum(o[0] for o in outcomes),
            "success_any_step": sum(o[1] for o in outcomes),
            "mean_reward_sum": float(np.mean([o[2] for o in outcomes])),
        }

    held_out_starts = [_first(episodes[k]) for k in held_out]
    results = {
        "held_out_starts": evaluate(act, held_out_starts, [0] * len(held_out)),
        "training_starts": evaluate(act, [_first(episodes[k]) for k in training], [0] * len(training)),
        "fresh_resets": evaluate(act, [None] * args.resets, [1000 + args.seed * 100 + i for i in range(args.resets)]),
        "zero_action_held_out_starts": evaluate(zero, held_out_starts, [0] * len(held_out)),
    }
    for name, outcome in results.items():
        who = "zero action" if name.startswith("zero") else "BC policy"
        print(
            f"{who}, {name.removeprefix('zero_action_').replace('_', ' ')}: success at step {args.steps} in "
            f"{outcome['success_last_step']}/{outcome['episodes']}, at any step in {outcome['success_any_step']}"
            f"/{outcome['episodes']}, reward sum {outcome['mean_reward_sum']:.2f}"
        )
    summary = {
        "args": asdict(args),
        "dataset": DATASET,
        "dataset_summary": report.datasets[0].summary,
        "held_out_files": [named[k]["file"] for k in held_out],
        "replay_reproduces_recorded_outcome": f"{sum(replay)}/{len(replay)}",
        "held_out_mean_reward_sum_of_the_data": float(
            np.mean([episodes[k].rewards[: args.steps].sum() for k in held_out])
        ),
        "epochs": epochs,
        "train_seconds": train_seconds,
        "build_seconds": build_seconds,
        "action_mse": {"train": train_mse, "held_out": val_mse},
        "policy": results,
        "versions": library_versions(),
        "machine": machine(),
    }
    if args.results:
        print(f"-> {atomic_write_json(Path(args.results) / 'summary.json', summary)}")


if __name__ == "__main__":
    main()
