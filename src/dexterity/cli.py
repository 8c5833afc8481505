"""The ``dexterity`` command: plan, replay, render, report, evaluate, convert and benchmark.

Each subcommand is a thin layer over the library; ``dexterity SUBCOMMAND --help`` tells its
options. Errors the user can fix (unknown id, bad file, impossible setting) print one line and
exit with status 2 instead of a traceback.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import subprocess
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from dexterity.data.demonstration import expand_paths
from dexterity.overrides import parse_overrides

DEMO_ENV = "EggHandOver-v0"
DEMO_PRESET = "quick"
EXPERIMENT_NAMES = ("gym-tasks", "two-hand-tasks", "ablation", "penspin", "action-coupling", "humanoid")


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


def _plan_and_summarise(runs, out: Path, threads: int, progress: bool, ray=None) -> list:
    from dexterity.evaluation import format_table, summarise
    from dexterity.planning.runs import plan_episodes

    episodes = plan_episodes(runs, out, threads, progress, ray)
    print()
    print(format_table(summarise([demo for episode in episodes for demo in episode.demos])))
    return [episode.chosen for episode in episodes]


def cmd_plan(args: argparse.Namespace) -> None:
    from dexterity.envs.registry import PLANNING_ENV_IDS, task_spec
    from dexterity.planning.config import preset, scaled_to_budget

    if args.env_id not in PLANNING_ENV_IDS:
        task_spec(args.env_id)  # names the problem
    from dexterity.planning.runs import Run

    config = preset(args.preset, **parse_overrides(args.set))
    shape = Run(args.env_id, config, 0, args.episode_steps, attempts=args.attempts, restart_tail=args.restart_tail)
    if args.sim_steps is not None:  # the frontier's scaling, so its runs and these share their files
        config = scaled_to_budget(config, args.sim_steps / shape.shares, shape.steps, strict=True)
    seeds = range(args.seed, args.seed + args.episodes)
    runs = [dataclasses.replace(shape, config=config, seed=seed) for seed in seeds]
    _plan_and_summarise(runs, Path(args.out), args.threads, not args.no_progress, args.ray)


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
    from dexterity.video import comparison_frames, demonstration_frames, side_by_side, write_video

    demos = [load_demonstration(p) for p in expand_paths(args.demos)]
    if args.grid is None and args.label is None:  # plain clips in a row, as always
        frames = side_by_side([demonstration_frames(d, args.width, args.height, args.camera) for d in demos])
    else:
        columns = None if args.grid in (None, "auto") else args.grid
        frames = comparison_frames(demos, args.width, args.height, columns, args.label, args.camera)
    path = write_video(frames, args.output, fps=args.fps)
    print(f"{len(demos)} demonstration(s), {len(frames)} frames at {args.fps} fps -> {path}")


def cmd_report(args: argparse.Namespace) -> None:
    from dexterity.report import write_report

    print(f"report -> {write_report(args.results_dir, args.output)}")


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


def cmd_datasets_build(args: argparse.Namespace) -> None:
    from dexterity.data.datasets import build_datasets, format_report

    report = build_datasets(
        args.sources, args.out, not args.no_progress, args.author, args.author_email, args.code_permalink
    )
    print(format_report(report))
    print(f"\nload with MINARI_DATASETS_PATH={args.out}: minari.load_dataset('{report.datasets[0].dataset_id}')")


def cmd_datasets_layout(args: argparse.Namespace) -> None:
    from dexterity.envs.families import FAMILIES
    from dexterity.envs.layout import format_layout, layout_markdown, observation_layout

    families = args.families or list(FAMILIES)
    if args.markdown:
        print(layout_markdown(families), end="")
        return
    print("\n\n".join(format_layout(observation_layout(f), indices=args.indices) for f in families))


def cmd_train(args: argparse.Namespace) -> None:
    from dexterity.rl import td3_preset, train

    config = td3_preset(args.preset, **parse_overrides(args.set))
    result = train(args.env_id, config, args.demos, args.seed, args.out, args.steps, torch_threads=args.threads)
    last = result.curve[-1] if result.curve else None
    print(f"{result.steps} steps -> {result.out_dir} (checkpoint, policy, curve.csv, curve.png)")
    if last is not None:
        print(
            f"last evaluation at step {last.step}: return {last.eval_return:.1f}, spinning {last.spin_steps:.0f} steps"
        )


def cmd_rollout_policy(args: argparse.Namespace) -> None:
    from dexterity.rl import rollout_policy

    episode = rollout_policy(
        args.checkpoint, args.steps, args.video, seed=args.seed, width=args.width, height=args.height
    )
    print(f"{args.steps} steps: return {episode.total_return:.1f}, longest spin {episode.spin_steps} steps")
    if args.video:
        print(f"video -> {args.video}")


def cmd_demo(args: argparse.Namespace) -> None:
    """The README's main job: plan an easy task with the quick preset, then film it."""
    from dexterity.planning.config import preset
    from dexterity.planning.runs import Run
    from dexterity.video import demonstration_frames, write_video

    out = Path(args.out)
    run = Run(args.env_id, preset(DEMO_PRESET), args.seed)
    demos = _plan_and_summarise([run], out, 0, not args.no_progress)
    frames = demonstration_frames(demos[0], args.width, args.height)
    video = write_video(frames, run.path(out).with_suffix(".mp4"))
    print(f"\nvideo -> {video}")


def _experiment_folder(args: argparse.Namespace) -> Path:
    return Path(args.out or f"runs/experiments/{args.name}")


def _experiment_saved_in(args: argparse.Namespace) -> str:
    folder = _experiment_folder(args)
    return str(folder) if args.runs is None else f"{folder} and {args.runs}"


def _out_folder(args: argparse.Namespace) -> str:
    return args.out


def cmd_experiment(args: argparse.Namespace) -> None:
    out = _experiment_folder(args)
    overrides = parse_overrides(args.set)
    if args.estimate:
        _print_experiment_cost(args, overrides)
        return
    if args.name in ("penspin", "action-coupling"):
        from dexterity.experiments import penspin

        demos = expand_paths(args.demos) if args.demos else None
        if args.name == "penspin":
            summary = penspin.run_penspin(
                out, args.budget, args.seeds, demos, args.preset, args.ray, args.threads, args.episode_steps,
                overrides, parse_overrides(args.td3_set), not args.no_progress, args.rl_budget,
            )  # fmt: skip
            for method, returns in summary["planner_returns"].items():
                print(f"{method:24s} planned returns {', '.join(f'{r:.1f}' for r in returns)}")
        else:
            rl_budget = args.budget if args.rl_budget is None else args.rl_budget
            summary = penspin.run_action_coupling(
                out, rl_budget, args.seeds, demos or [], args.ray, args.threads, parse_overrides(args.td3_set)
            )
        for label, runs in summary["learners"].items():
            finals = ", ".join(f"{r['final_eval_return']:.1f}" for r in runs)
            print(f"{label:24s} final evaluation returns {finals} after {summary['train_steps_per_run']:,} steps")
        print(f"\n-> {out / 'summary.json'}")
        return
    from dexterity.experiments.figures import experiment, format_results, run_experiment

    results = run_experiment(
        args.name, out, args.budget, args.seeds, args.preset, args.ray, args.threads, args.episode_steps,
        overrides, args.eval_episodes, not args.no_progress, args.runs, args.rl_budget,
    )  # fmt: skip
    print()
    print(format_results(results, experiment(args.name).has_success))
    print(f"\n-> {out / 'summary.json'}, {out / (args.name + '.png')}")


def _print_experiment_cost(args: argparse.Namespace, overrides: dict) -> None:
    import os

    from dexterity.experiments.cost import experiment_costs, format_costs, simulation_rate, training_rate

    costs = experiment_costs(
        args.name, args.budget, args.seeds, args.rl_budget, args.preset, overrides, args.episode_steps
    )
    planned = dict.fromkeys(c.env_id for c in costs if c.kind == "plan")  # each task measured once
    rates = {env_id: simulation_rate(env_id) for env_id in planned}
    print(format_costs(costs, args.cores or os.cpu_count() or 1, rates, training_rate()))


# ---------------------------------------------------------------------------- parser
def _whole_number(least: int, wording: str) -> Callable[[str], int]:
    """An argparse type: a whole number of at least ``least``, else an error saying ``wording``."""

    def parse(text: str) -> int:
        if not text.isdigit() or int(text) < least:
            raise argparse.ArgumentTypeError(f"expected {wording}, got {text!r}")
        return int(text)

    return parse


_positive_int = _whole_number(1, "a positive whole number")
_non_negative_int = _whole_number(0, "a whole number, 0 or more")


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = 0.0
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return value


def _grid_columns(text: str) -> int | str:
    if text == "auto":
        return text
    if not text.isdigit() or int(text) < 1:
        raise argparse.ArgumentTypeError(f"COLS is a positive number or 'auto', got {text!r}")
    return int(text)


def _add_ray_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--ray",
        nargs="?",
        const="local",
        metavar="ADDRESS",
        help="run as Ray tasks of --threads CPUs each (at least 1): on this machine, or on the"
        " cluster at ADDRESS ('auto', ray://host:port); --out must be storage every node sees",
    )


def _add_picture_size(p: argparse.ArgumentParser, what: str) -> None:
    """The size options of every command that films, named, defaulted and validated alike."""
    p.add_argument("--width", type=_positive_int, default=640, help=f"width of {what} in pixels (default 640)")
    p.add_argument("--height", type=_positive_int, default=480, help="height in pixels (default 480)")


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
    p.add_argument(
        "--sim-steps",
        type=_positive_float,
        default=None,
        metavar="N",
        help="simulated environment steps per episode, all its attempts together: the population is scaled to"
        " them (as the frontier does)",
    )
    p.add_argument(
        "--attempts",
        type=_positive_int,
        default=1,
        metavar="N",
        help="random restarts: an episode left unsolved is planned again from its reset with another random"
        " stream, up to N attempts in all; the first that solves it is kept (default 1)",
    )
    p.add_argument(
        "--restart-tail",
        type=_non_negative_int,
        default=0,
        metavar="K",
        help="with --attempts: each later attempt takes the first attempt's steps but the last K and plans"
        " only those again (branch restarts; default 0, the whole episode from its reset)",
    )
    p.add_argument("--seed", type=_non_negative_int, default=0, help="first seed (default 0)")
    p.add_argument("--episodes", type=_positive_int, default=1, help="episodes, seeds seed..seed+episodes-1")
    p.add_argument(
        "--episode-steps", type=_positive_int, default=None, help="default: the paper's (50 two-hand, 75, 250)"
    )
    p.add_argument("--out", default="runs/plan", help="folder of demonstrations and checkpoints")
    p.set_defaults(saved_in=_out_folder)
    p.add_argument(
        "--threads",
        type=_non_negative_int,
        default=0,
        help="simulation threads per episode (0: all cores; 1 or more with --ray)",
    )
    _add_ray_option(p)
    p.add_argument("--no-progress", action="store_true")

    p = add("experiment", cmd_experiment, "rerun one of the paper's experiments at a fraction of its budget")
    p.add_argument("name", choices=sorted(EXPERIMENT_NAMES), help="which figure")
    p.add_argument("--budget", type=float, default=0.01, help="fraction of the paper's budget (default 0.01)")
    p.add_argument(
        "--rl-budget", type=float, default=None, metavar="F",
        help="fraction of the paper's 10M training steps for HER and TD3 (default: --budget)",
    )  # fmt: skip
    p.add_argument("--seeds", type=_positive_int, default=3, help="seeds 0..N-1 per method and task (default 3)")
    p.add_argument("--out", default=None, help="results folder (default runs/experiments/NAME)")
    p.set_defaults(saved_in=_experiment_saved_in)
    p.add_argument(
        "--runs", default=None, metavar="DIR",
        help="planned episodes (default OUT/episodes); figures given one folder plan a shared episode once",
    )  # fmt: skip
    p.add_argument("--preset", default=None, choices=sorted(PRESETS), help="TOPDM columns' planner (default: paper)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override every planner's setting")
    p.add_argument("--episode-steps", type=_positive_int, default=None, help="shorter episodes (default: the paper's)")
    p.add_argument(
        "--eval-episodes", type=_positive_int, default=10, help="evaluation episodes per HER agent (default 10)"
    )
    p.add_argument("--demos", nargs="+", help="PenSpin restart demonstrations (default: the experiment's TOPDM runs)")
    p.add_argument("--td3-set", action="append", default=[], metavar="KEY=VALUE", help="override a TD3 setting")
    p.add_argument("--estimate", action="store_true", help="print every run's steps and the hours here; run nothing")
    p.add_argument(
        "--cores", type=_positive_int, metavar="N", help="--estimate the wall time on N cores (default: this machine's)"
    )
    p.add_argument("--threads", type=_positive_int, default=1, help="CPUs per run (default 1)")
    _add_ray_option(p)
    p.add_argument("--no-progress", action="store_true")

    p = add("replay", cmd_replay, "re-simulate demonstrations open loop and report divergence")
    p.add_argument("demos", nargs="+", help="demonstration files or folders")
    p.add_argument("--tolerance", type=float, default=1e-6, help="divergence worth reporting (default 1e-6)")
    p.add_argument("-v", "--verbose", action="store_true", help="print every step")

    p = add("render", cmd_render, "render demonstrations to a video (.mp4 or .gif), side by side or in a grid")
    p.add_argument("demos", nargs="+")
    p.add_argument("-o", "--output", required=True)
    p.add_argument("--fps", type=_positive_int, default=25, help="frame rate (default 25, the environment's)")
    _add_picture_size(p, "one demonstration's picture")
    p.add_argument(
        "--grid",
        type=_grid_columns,
        metavar="COLS",
        help="tiles COLS to a row ('auto': one row up to 3, else square), each labelled with its method,"
        " step, reward and success",
    )
    p.add_argument("--label", action="append", help="a tile's label instead of its method, once per demonstration")
    p.add_argument("--camera", help="a camera of the scene, or 'free' (default: the family's view)")

    p = add("report", cmd_report, "a static HTML page of a results folder (opens without a server)")
    p.add_argument("results_dir", metavar="RESULTS_DIR")
    p.add_argument("-o", "--output", help="default: RESULTS_DIR/index.html")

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

    p = sub.add_parser("datasets", help="Minari datasets: build them, or show the observation layout")
    datasets = p.add_subparsers(dest="datasets_command", required=True, metavar="SUBCOMMAND")
    help_text = "one Minari dataset per task and origin from the authors' SCDM checkout or our demonstrations"
    p = datasets.add_parser("build", help=help_text, description=help_text + "; skips what is up to date")
    p.set_defaults(handler=cmd_datasets_build)
    p.add_argument("sources", nargs="+", metavar="SOURCE", help="an SCDM checkout, or folders/files of trajectories")
    p.add_argument("--out", required=True, help="the datasets root (MINARI_DATASETS_PATH to load them)")
    p.set_defaults(saved_in=_out_folder)
    p.add_argument("--author", help="Minari's author field (default for the authors' data: them)")
    p.add_argument("--author-email")
    p.add_argument("--code-permalink")
    p.add_argument("--no-progress", action="store_true")
    help_text = "observation, goal and action layout of each family, index by index"
    p = datasets.add_parser("layout", help=help_text, description=help_text)
    p.set_defaults(handler=cmd_datasets_layout)
    p.add_argument("families", nargs="*", metavar="FAMILY", help="family names or environment ids (default: all)")
    p.add_argument("--indices", action="store_true", help="one line per index")
    p.add_argument("--markdown", action="store_true", help="docs/observations.md")

    p = add("train", cmd_train, "TD3 with demonstration restarts and action coupling (needs the rl extra)")
    p.add_argument("env_id")
    p.add_argument("--demos", nargs="*", default=[], help="demonstration files or folders (ours or the authors')")
    p.add_argument("--preset", default="paper", help="paper, paper-no-coupling, td3-only, paper-text, tiny")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a TD3 setting")
    p.add_argument("--seed", type=_non_negative_int, default=0)
    p.add_argument("--steps", type=_positive_int, default=None, help="environment steps (default: the preset's, 10M)")
    p.add_argument("--out", default="runs/td3", help="run folder; an unfinished run there is resumed")
    p.set_defaults(saved_in=_out_folder)
    p.add_argument("--threads", type=_positive_int, default=1, help="torch threads (default 1)")

    p = add("rollout-policy", cmd_rollout_policy, "run a trained policy, past the 250-step limit, optionally filmed")
    p.add_argument("checkpoint", help="run folder, policy.pt or checkpoint.pt")
    p.add_argument("--steps", type=_positive_int, default=1000)
    p.add_argument("--video", help=".mp4 or .gif")
    _add_picture_size(p, "the video")
    p.add_argument("--seed", type=_non_negative_int, default=0)

    p = add("demo", cmd_demo, "the main job: plan an easy task with the quick preset and film it")
    p.add_argument("--env-id", default=DEMO_ENV)
    p.add_argument("--seed", type=_non_negative_int, default=0)
    p.add_argument("--out", default="runs/demo")
    p.set_defaults(saved_in=_out_folder)
    _add_picture_size(p, "the video")
    p.add_argument("--no-progress", action="store_true")
    return parser


# ---------------------------------------------------------------------------- errors
# the optional extras of pyproject.toml, by the modules whose absence means the extra is missing
OPTIONAL_MODULES = {
    "torch": "rl",
    "stable_baselines3": "rl",
    "matplotlib": "plot",
    "imageio": "video",
    "imageio_ffmpeg": "video",
    "minari": "datasets",
    "h5py": "datasets",
    "ray": "cluster",
}


def _missing_extra(error: ImportError) -> str | None:
    """``torch is not installed: ...`` where an optional module is absent (also behind a re-raise)."""
    seen: BaseException | None = error
    while seen is not None:
        if isinstance(seen, ModuleNotFoundError) and seen.name in OPTIONAL_MODULES:
            extra = OPTIONAL_MODULES[seen.name]
            return f"{seen.name} is not installed (it comes with the {extra} extra): pip install 'dexterity[{extra}]'"
        seen = seen.__cause__ or seen.__context__
    return None


def user_error(error: BaseException) -> str | None:
    """The one line for an error the user can fix, or None for a bug, which keeps its traceback.

    Fixable: a bad value, id, setting or file (ValueError, which DemonstrationError, ScdmFormatError,
    the TD3 CheckpointError and every DamagedFileError are), a path that cannot be read or written
    (OSError, a full disk included), a run's file that another process holds (RunInUseError), a
    missing optional extra, no OpenGL for rendering.
    """
    from dexterity.envs.hand_env import OpenGLUnavailableError
    from dexterity.files import RunInUseError

    if isinstance(error, ImportError):
        message = _missing_extra(error)
    elif isinstance(error, OSError) and error.errno is not None and error.filename:
        message = f"{error.strerror}: {error.filename}"  # without the [Errno N] and the quotes
    elif isinstance(error, ValueError | OSError | OpenGLUnavailableError | RunInUseError):
        message = str(error)
    else:
        return None
    return None if message is None else " ".join(message.split())


def main(argv: Sequence[str] | None = None) -> None:
    import dexterity  # noqa: F401 - sets the GL backend and registers the ids first
    from dexterity.interrupts import exit_on_ctrl_c

    args = build_parser().parse_args(argv)
    saved_in = getattr(args, "saved_in", None)  # the default of every command that checkpoints
    try:
        with exit_on_ctrl_c(f"dexterity {args.command}", None if saved_in is None else saved_in(args)):
            args.handler(args)
    except BrokenPipeError:  # output piped into head and the like
        sys.stderr.close()
    except Exception as error:
        message = user_error(error)
        if message is None:
            raise
        print(f"dexterity {args.command}: error: {message}", file=sys.stderr)
        raise SystemExit(2) from None


if __name__ == "__main__":
    main()
