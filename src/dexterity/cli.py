"""The ``dexterity`` command: plan, replay, render, evaluate, convert and benchmark.

Each subcommand is a thin layer over the library; ``dexterity SUBCOMMAND --help`` tells its
options. Errors the user can fix (unknown id, bad file, impossible setting) print one line and
exit with status 2 instead of a traceback.
"""

from __future__ import annotations

import argparse
import ast
import json
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

from dexterity.data.demonstration import expand_paths

DEMO_ENV = "EggHandOver-v0"


def _parse_overrides(pairs: Sequence[str]) -> dict[str, object]:
    overrides = {}
    for pair in pairs:
        key, sep, raw = pair.partition("=")
        if not sep:
            raise ValueError(f"--set takes KEY=VALUE, got {pair!r}")
        try:
            value = ast.literal_eval(raw)
        except (ValueError, SyntaxError):
            value = raw  # a plain string, such as schedule=constant
        overrides[key.strip().replace("-", "_")] = value
    return overrides


# ---------------------------------------------------------------------------- subcommands
def cmd_envs(args: argparse.Namespace) -> None:
    import gymnasium as gym

    from dexterity.envs.registry import TASKS

    print(f"{'id':38s} {'family':20s} {'object':6s} {'reward':6s} {'obs':>4s} {'act':>4s} {'goal':>4s} {'steps':>5s}")
    for env_id, spec in TASKS.items():
        env = gym.make(env_id)
        space = env.observation_space
        obs = space["observation"].shape[0] if spec.definition.has_goal else space.shape[0]
        goal = space["desired_goal"].shape[0] if spec.definition.has_goal else 0
        print(
            f"{env_id:38s} {spec.family:20s} {spec.object:6s} {spec.reward_type:6s} {obs:4d} "
            f"{env.action_space.shape[0]:4d} {goal:4d} {env.spec.max_episode_steps:5d}"
        )
        env.close()


def _plan_runs(
    env_id: str, config, seeds: Sequence[int], out: Path, episode_steps, threads, progress, ray=None
) -> list:
    """Plan one episode per seed into ``out``, one after another or as Ray tasks (``ray`` address)."""
    from dexterity.evaluation import format_table, summarise
    from dexterity.planning.runner import paper_episode_steps, plan_episode

    config.check_episode(episode_steps or paper_episode_steps(env_id))  # before any run starts anywhere

    def path(seed: int) -> Path:
        return out / f"{env_id}_{config.name}_seed{seed}.npz"

    def describe(demo) -> str:
        verdict = "solved" if demo.solved else "not solved"
        return f"seed {demo.seed}: {verdict}, return {sum(demo.rewards):.2f} -> {path(demo.seed)}"

    if ray is not None:
        threads = max(threads, 1)  # a Ray task owns its CPUs: "all cores" would oversubscribe the node
    jobs = [
        {
            "env_id": env_id,
            "config": config,
            "seed": seed,
            "episode_steps": episode_steps,
            "checkpoint": path(seed),
            "nthread": threads,
        }
        for seed in seeds
    ]
    if ray is None:
        demos = []
        for job in jobs:
            demos.append(plan_episode(**job, progress=progress))
            print(describe(demos[-1]))
    else:
        from dexterity.cluster import map_runs

        demos = map_runs(
            plan_episode,
            [{**job, "progress": False} for job in jobs],
            threads,
            ray,
            describe,
            desc=f"{env_id} episodes",
            progress=progress,
        )
    print()
    print(format_table(summarise(demos)))
    return demos


def cmd_plan(args: argparse.Namespace) -> None:
    from dexterity.envs.registry import PLANNING_ENV_IDS, task_spec
    from dexterity.planning.config import preset

    if args.env_id not in PLANNING_ENV_IDS:
        task_spec(args.env_id)  # names the problem
    config = preset(args.preset, **_parse_overrides(args.set))
    _plan_runs(
        args.env_id,
        config,
        range(args.seed, args.seed + args.episodes),
        Path(args.out),
        args.episode_steps,
        args.threads,
        not args.no_progress,
        args.ray,
    )


def cmd_replay(args: argparse.Namespace) -> None:
    from dexterity.data.demonstration import load_demonstration
    from dexterity.data.replay import replay

    failures = 0
    for path in expand_paths(args.demos):
        report = replay(load_demonstration(path))
        worst = float(report.divergence.max()) if len(report.divergence) else 0.0
        first_off = next((t for t, d in enumerate(report.divergence) if d > args.tolerance), None)
        reproduced = report.final_success_reproduced
        failures += not reproduced
        print(
            f"{path}: {len(report.divergence)} steps, max divergence {worst:.2e}"
            f"{'' if first_off is None else f' (above {args.tolerance:g} from step {first_off})'}, "
            f"recorded success {int(report.recorded_success[-1]) if len(report.success) else '-'}, "
            f"replayed {int(report.success[-1]) if len(report.success) else '-'}: "
            f"{'reproduced' if reproduced else 'NOT reproduced'}"
        )
        if args.verbose:
            for t, (d, s) in enumerate(zip(report.divergence, report.success)):
                print(f"  step {t:3d}  divergence {d:.3e}  success {int(s)}")
    if failures:
        raise SystemExit(1)


def cmd_render(args: argparse.Namespace) -> None:
    from dexterity.data.demonstration import load_demonstration
    from dexterity.video import demonstration_frames, side_by_side, write_video

    clips = [demonstration_frames(load_demonstration(p), args.width, args.height) for p in expand_paths(args.demos)]
    path = write_video(side_by_side(clips), args.output, fps=args.fps)
    print(f"{len(clips)} demonstration(s), {max(len(c) for c in clips)} frames at {args.fps} fps -> {path}")


def cmd_evaluate(args: argparse.Namespace) -> None:
    from dexterity.data.demonstration import load_demonstration
    from dexterity.evaluation import format_table, plot_summary, summarise

    demos = [load_demonstration(p) for p in expand_paths(args.demos)]
    rows = summarise(demos)
    print(format_table(rows))
    short = [d for d in demos if d.steps < d.config.get("episode_steps", d.steps)]
    if short:
        print(
            f"note: {len(short)} of {len(demos)} stop before their planned episode length: unfinished"
            " checkpoints of running or interrupted runs, or episodes that ended early (a fallen Humanoid)"
        )
    if args.plot:
        print(f"plot -> {plot_summary(rows, args.plot)}")
    if args.json:
        Path(args.json).write_text(json.dumps([r.__dict__ for r in rows], indent=2) + "\n")


def cmd_bench(args: argparse.Namespace) -> None:
    folder = Path(__file__).resolve().parents[2] / "benchmarks"
    if not folder.is_dir():
        raise ValueError("the benchmarks ship with the source tree; run `dexterity bench` from a git checkout")
    scripts = sorted(folder.glob("bench_*.py")) if not args.only else [folder / f"bench_{n}.py" for n in args.only]
    for script in scripts:
        print(f"== {script.name}", flush=True)
        subprocess.run([sys.executable, script.name, *(["--quick"] if args.quick else [])], cwd=folder, check=True)


def cmd_import_scdm(args: argparse.Namespace) -> None:
    from dexterity.data.convert import import_scdm

    written = import_scdm([Path(p) for p in args.paths], Path(args.out), env_id=args.env_id)
    print(f"converted {len(written)} file(s) into {args.out}")


def cmd_export_minari(args: argparse.Namespace) -> None:
    from dexterity.data.minari_export import export_minari

    dataset = export_minari(expand_paths(args.demos), args.dataset_id, Path(args.data_path) if args.data_path else None)
    print(f"dataset {args.dataset_id}: {dataset.total_episodes} episodes, {dataset.total_steps} steps")


def cmd_train(args: argparse.Namespace) -> None:
    from dexterity.rl import preset as td3_preset
    from dexterity.rl import train

    config = td3_preset(args.preset, **_parse_overrides(args.set))
    result = train(args.env_id, config, args.demos, args.seed, args.out, args.steps, torch_threads=args.threads)
    last = result.curve[-1] if result.curve else None
    print(f"{result.steps} steps -> {result.out_dir} (checkpoint, policy, curve.csv, curve.png)")
    if last is not None:
        print(
            f"last evaluation at step {last.step}: return {last.eval_return:.1f}, spinning {last.spin_steps:.0f} steps"
        )


def cmd_rollout_policy(args: argparse.Namespace) -> None:
    from dexterity.rl import rollout_policy

    episode = rollout_policy(args.checkpoint, args.steps, args.video, seed=args.seed)
    print(f"{args.steps} steps: return {episode.total_return:.1f}, longest spin {episode.spin_steps} steps")
    if args.video:
        print(f"video -> {args.video}")


def cmd_demo(args: argparse.Namespace) -> None:
    """The README's main job: plan an easy task with the quick preset, then film it."""
    from dexterity.planning.config import preset
    from dexterity.video import demonstration_frames, write_video

    out = Path(args.out)
    config = preset("quick")
    demos = _plan_runs(args.env_id, config, [args.seed], out, None, 0, not args.no_progress)
    video = write_video(demonstration_frames(demos[0]), out / f"{args.env_id}_quick_seed{args.seed}.mp4")
    print(f"\nvideo -> {video}")


# ---------------------------------------------------------------------------- parser
def build_parser() -> argparse.ArgumentParser:
    from dexterity.planning.config import PRESETS

    parser = argparse.ArgumentParser(prog="dexterity", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def add(name: str, handler, help_text: str) -> argparse.ArgumentParser:
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.set_defaults(handler=handler)
        return p

    add("envs", cmd_envs, "list every registered environment with its dimensions")

    p = add("plan", cmd_plan, "plan episodes with TOPDM/MPPI; resumes unfinished episodes in --out")
    p.add_argument("env_id")
    p.add_argument("--preset", default="quick", choices=sorted(PRESETS), help="planner preset (default: quick)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a planner setting")
    p.add_argument("--seed", type=int, default=0, help="first seed (default 0)")
    p.add_argument("--episodes", type=int, default=1, help="episodes, seeds seed..seed+episodes-1")
    p.add_argument("--episode-steps", type=int, default=None, help="default: the paper's (50 two-hand, 75, 250)")
    p.add_argument("--out", default="runs/plan", help="folder of demonstrations and checkpoints")
    p.add_argument(
        "--threads", type=int, default=0, help="simulation threads per episode (0: all cores; 1 or more with --ray)"
    )
    p.add_argument(
        "--ray",
        nargs="?",
        const="local",
        metavar="ADDRESS",
        help="run the episodes as Ray tasks of --threads CPUs each (at least 1): on this machine, or on the"
        " cluster at ADDRESS ('auto', ray://host:port); --out must be storage every node sees",
    )
    p.add_argument("--no-progress", action="store_true")

    p = add("replay", cmd_replay, "re-simulate demonstrations open loop and report divergence")
    p.add_argument("demos", nargs="+", help="demonstration files or folders")
    p.add_argument("--tolerance", type=float, default=1e-6, help="divergence worth reporting (default 1e-6)")
    p.add_argument("-v", "--verbose", action="store_true", help="print every step")

    p = add("render", cmd_render, "render demonstrations to a video (.mp4 or .gif), side by side")
    p.add_argument("demos", nargs="+")
    p.add_argument("-o", "--output", required=True)
    p.add_argument("--fps", type=int, default=25, help="frame rate (default 25, the environment's)")
    p.add_argument("--width", type=int, default=640)
    p.add_argument("--height", type=int, default=480)

    p = add("evaluate", cmd_evaluate, "success rate and return per environment and method, with a plot")
    p.add_argument("demos", nargs="+")
    p.add_argument("--plot", help="write a PNG bar chart here")
    p.add_argument("--json", help="write the table as JSON here")

    p = add("bench", cmd_bench, "run the benchmarks and write their results files")
    p.add_argument("--quick", action="store_true", help="fewer repeats")
    p.add_argument("--only", nargs="+", metavar="NAME", help="e.g. env_step engine")

    p = add("import-scdm", cmd_import_scdm, "convert the authors' published trajectories (never unpickled)")
    p.add_argument("paths", nargs="+", help=".pkl or converted .npz files, or folders of them")
    p.add_argument("--out", required=True)
    p.add_argument("--env-id", help="default: inferred from the folder name")

    p = add("export-minari", cmd_export_minari, "build a Minari dataset from demonstrations")
    p.add_argument("demos", nargs="+")
    p.add_argument("--dataset-id", required=True)
    p.add_argument("--data-path", help="where Minari keeps datasets (default: its own)")

    p = add("train", cmd_train, "TD3 with demonstration restarts and action coupling (needs the rl extra)")
    p.add_argument("env_id")
    p.add_argument("--demos", nargs="*", default=[], help="demonstration files or folders (ours or the authors')")
    p.add_argument("--preset", default="paper", help="paper, paper-no-coupling, td3-only, paper-text, tiny")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a TD3 setting")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--steps", type=int, default=None, help="environment steps (default: the preset's, 10M)")
    p.add_argument("--out", default="runs/td3", help="run folder; an unfinished run there is resumed")
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")

    p = add("rollout-policy", cmd_rollout_policy, "run a trained policy, past the 250-step limit, optionally filmed")
    p.add_argument("checkpoint", help="run folder, policy.pt or checkpoint.pt")
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--video", help=".mp4 or .gif")
    p.add_argument("--seed", type=int, default=0)

    p = add("demo", cmd_demo, "the main job: plan an easy task with the quick preset and film it")
    p.add_argument("--env-id", default=DEMO_ENV)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="runs/demo")
    p.add_argument("--no-progress", action="store_true")
    return parser


def main(argv: Sequence[str] | None = None) -> None:
    import dexterity  # noqa: F401 - sets the GL backend and registers the ids first

    args = build_parser().parse_args(argv)
    try:
        args.handler(args)
    except (ValueError, FileNotFoundError) as error:
        print(f"dexterity {args.command}: error: {error}", file=sys.stderr)
        raise SystemExit(2) from None
    except BrokenPipeError:  # output piped into head and the like
        sys.stderr.close()


if __name__ == "__main__":
    main()
