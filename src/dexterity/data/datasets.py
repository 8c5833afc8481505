"""Minari datasets of the SCDM authors' published trajectories and of our own demonstrations, by one command.

:func:`build_datasets` (``dexterity datasets build SOURCE... --out DIR``) takes sources of two kinds:

- a checkout of the authors' repository (``github:henrycharlesworth/SCDM``): only its two data
  folders, ``SCDM/TOPDM/prerun_trajectories/<EnvId>/`` and ``SCDM/TD3_plus_demos/demonstrations/``,
  are searched, so that nothing else a checkout holds is ever read;
- any other folder (or file): everything below it is searched. It may hold the authors' files
  (raw ``.pkl`` or their converted ``.npz``, as ``shared/data/scdm`` has them) or this project's
  demonstrations (``.npz`` from ``dexterity plan``), in any mix.

Every ``*.pkl`` and ``*.npz`` is found with the project's one folder expander
(:func:`~dexterity.data.demonstration.expand_paths`), read without unpickling
(:mod:`dexterity.data.scdm`), converted and checked against our environment
(:mod:`dexterity.data.convert`). A file that cannot be used (damaged, foreign, an unfinished run's
checkpoint, the same trajectory as one already taken) is reported with its reason and skipped.

The rest are grouped by environment and origin, and each group becomes one Minari dataset,
``dexterity/<task>/<origin>-v0`` (``<task>`` the environment id lowercased without its version):
origin ``authors`` for the authors' trajectories, and the planner method (``topdm``, ``mppi``)
for ours. Episodes are in the order of the files' names, numbers compared as numbers.
Observations are recomputed from the stored states with the environment's own read-outs and
``infos["is_success"]`` is the environment's success at every step (see
:mod:`dexterity.data.minari_export`). The dataset's ``recover_environment()`` makes our registered
environment (entry point ``dexterity.envs.hand_env:HandEnv``, no extra wrapper).

For every file the one-step divergence is measured: from each stored state, the stored action is
stepped once on our model and the next state's hand and object joints are compared with the stored
ones (goal markers left out, as in :mod:`dexterity.data.replay`). It is recorded, per file and
for the dataset, not used to drop anything: the authors' states are MuJoCo 2.0's.

The dataset's metadata (``dataset.storage.metadata["dexterity"]``) holds the sources with their
git commit where a source lies in a git work tree, the summary (episodes, steps, episodes that end
in success, success rate, mean and spread of the reward sum, the divergence), each episode's file,
checksum, outcome and divergence, and the family's observation layout
(:mod:`dexterity.envs.layout`).

The build is resumable: ``DIR/dexterity-datasets.json`` (the manifest) records every dataset it
built with a fingerprint of its inputs (the files' names and SHA-256, this builder's format, the
dexterity, MuJoCo and Minari versions). A dataset whose fingerprint is unchanged is skipped; one
whose inputs changed, or whose build was interrupted, is rebuilt in place. A dataset folder in
``DIR`` that the manifest does not list is never touched: the build stops and says so.
"""

from __future__ import annotations

import functools
import hashlib
import json
import re
import shutil
import subprocess
import tempfile
import warnings
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from tqdm.auto import tqdm

from dexterity.data.convert import convert_scdm
from dexterity.data.demonstration import Demonstration, DemonstrationError, expand_paths, load_demonstration
from dexterity.data.replay import compared_qpos
from dexterity.data.scdm import SUFFIXES
from dexterity.envs.registry import TASKS, make_planning_env
from dexterity.envs.task import N_SUBSTEPS
from dexterity.files import atomic_write_json
from dexterity.sim.state import Snapshot, read_state, state_slices, write_state

__all__ = [
    "AUTHORS",
    "BuildReport",
    "DatasetBuildError",
    "DatasetResult",
    "Skipped",
    "build_datasets",
    "dataset_id",
    "describe_source",
    "find_trajectories",
    "format_report",
    "one_step_divergence",
    "restore_observation",
    "trajectory_roots",
]

AUTHORS = "authors"
NAMESPACE = "dexterity"
DATASET_VERSION = 0
MANIFEST_NAME = "dexterity-datasets.json"
BUILD_FORMAT = 1  # bump when what a dataset holds changes: every dataset is then rebuilt
# the data folders of the authors' repository, below its SCDM/ folder
SCDM_DATA_FOLDERS = ("TOPDM/prerun_trajectories", "TD3_plus_demos/demonstrations")
_AUTHORS_CREDIT = {"Henry Charlesworth", "Giovanni Montana"}
# Minari asks for these three; the provenance of a build is in its own metadata instead
_UNSET_WARNINGS = r"`(code_permalink|author|author_email)` is set to None"


class DatasetBuildError(ValueError):
    """A build that cannot go on: nothing usable found, or a folder in the way that it did not make."""


# ---------------------------------------------------------------------------------- finding files


def trajectory_roots(source: Path) -> list[Path]:
    """The folders to search in ``source``: an SCDM checkout's data folders, or ``source`` itself.

    ``source`` is a checkout when ``SCDM/TOPDM/prerun_trajectories`` or
    ``SCDM/TD3_plus_demos/demonstrations`` is below it (or below it without ``SCDM/``: the
    checkout's SCDM folder itself).
    """
    for base in (source / "SCDM", source):
        roots = [base / folder for folder in SCDM_DATA_FOLDERS if (base / folder).is_dir()]
        if roots:
            return roots
    return [source]


def find_trajectories(source: str | Path) -> list[Path]:
    """Every ``*.pkl`` and ``*.npz`` of ``source`` (see the module docstring), sorted; an error if none."""
    return expand_paths(trajectory_roots(Path(source)), SUFFIXES, what="trajectory")


def _natural(text: str) -> list:
    """``success_2`` before ``success_10``."""
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", text)]


# ---------------------------------------------------------------------------------- reading files


@dataclass(frozen=True)
class Trajectory:
    """One usable file: its demonstration, where it came from, and what makes it the same as another."""

    path: Path
    source: Path
    demo: Demonstration
    origin: str  # AUTHORS, or our planner's method
    identity: str  # a checksum of what the episode is (start, goal, actions): a pickle and its .npz agree
    sha256: str  # of the file
    converted: bool  # converted here from the authors' format (not yet a demonstration file)

    @property
    def name(self) -> str:
        """The path below its source, as it is recorded."""
        if self.path == self.source:
            return self.path.name
        return self.path.relative_to(self.source).as_posix()


@dataclass(frozen=True)
class Skipped:
    path: Path
    reason: str


def _is_demonstration(path: Path) -> bool:
    """A dexterity demonstration (``format`` in the archive), as opposed to an authors' record."""
    try:
        with zipfile.ZipFile(path) as archive:
            return "format.npy" in archive.namelist()
    except (zipfile.BadZipFile, OSError):
        return False  # a pickle, or a damaged archive that the authors' reader will name


def _identity(demo: Demonstration) -> str:
    """The same for two files of one episode, whatever their format: a pickle and its ``.npz``, two copies."""
    content = hashlib.sha256(demo.env_id.encode())
    for array in (demo.initial_state, demo.goal, np.asarray(demo.actions)):
        content.update(np.ascontiguousarray(array, dtype=np.float64).tobytes())
    return content.hexdigest()


def _read(path: Path, source: Path) -> Trajectory:
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    if not _is_demonstration(path):
        demo = convert_scdm(path)
        return Trajectory(path, source, demo, AUTHORS, _identity(demo), digest, converted=True)
    demo = load_demonstration(path)
    if demo.env_id not in TASKS:
        raise DemonstrationError(f"{path}: {demo.env_id} is not one of the suite's tasks, which datasets hold")
    planned = demo.config.get("episode_steps")
    if planned is not None and demo.steps < int(planned):
        raise DemonstrationError(f"{path}: unfinished run, {demo.steps} of {planned} steps (a checkpoint)")
    if demo.steps == 0:
        raise DemonstrationError(f"{path}: no steps")
    if demo.config.get("source") == "scdm":  # the authors' trajectory, converted earlier
        origin = AUTHORS
    else:
        origin = re.sub(r"[^a-z0-9_]+", "-", str(demo.config.get("method", "topdm")).lower())
    return Trajectory(path, source, demo, origin, _identity(demo), digest, converted=False)


def _reason(error: Exception, path: Path) -> str:
    """The error's message without the path it starts with (the report shows the path)."""
    return " ".join(str(error).removeprefix(f"{path}: ").split())


# ---------------------------------------------------------------------------------- checks


@functools.cache
def _checker(env_id: str) -> tuple[Any, np.ndarray, slice]:
    """One environment per id for the divergence check, with the compared qpos entries and the state's qpos slice."""
    env = make_planning_env(env_id)
    return env, compared_qpos(env), state_slices(env.model)["qpos"]


def one_step_divergence(demo: Demonstration) -> np.ndarray:
    """Per step: max |qpos - stored next qpos| over hand and object joints after one step from the stored state."""
    env, joints, qpos = _checker(demo.env_id)
    model, data, task = env.model, env.data, env.task
    states = np.array([demo.initial_state, *demo.states], dtype=np.float64)
    out = np.empty(demo.steps)
    for t, action in enumerate(demo.actions):
        write_state(model, data, states[t])
        data.ctrl[:] = task.controls(np.asarray(action, dtype=np.float64))
        mujoco.mj_step(model, data, nstep=N_SUBSTEPS)
        out[t] = np.max(np.abs(data.qpos[joints] - states[t + 1, qpos][joints]))
    return out


def _statistics(errors: np.ndarray) -> dict[str, float]:
    if errors.size == 0:
        return {"median": 0.0, "p95": 0.0, "max": 0.0}
    return {
        "median": float(np.median(errors)),
        "p95": float(np.percentile(errors, 95)),
        "max": float(errors.max()),
    }


def restore_observation(env, observation: Any) -> None:
    """Put ``env`` (for example a dataset's ``recover_environment()``) in the state an observation shows.

    Every joint the observation holds (hands, bases, objects) is written from it, velocities
    too, and the goal from ``desired_goal``; what it does not hold (the goal markers' joints, the
    time, the solver's warm start) is left at the model's reset values, which do not change the
    next steps of the hands and objects. Then ``env.step`` continues from there.
    """
    from dexterity.envs.layout import observation_layout

    base = env.unwrapped
    model, data = base.model, base.data
    layout = observation_layout(base.task.spec.family)
    flat = observation["observation"] if layout.goal else observation
    flat = np.asarray(flat, dtype=np.float64)
    if flat.shape != (layout.observation_size,):
        raise ValueError(f"observation has shape {flat.shape}, {layout.family} has ({layout.observation_size},)")
    mujoco.mj_resetData(model, data)
    for segment in layout.observation:
        getattr(data, segment.source)[list(segment.addresses)] = flat[segment.start : segment.stop]
    data.ctrl[:] = base.task.controls(np.zeros(model.nu))
    mujoco.mj_forward(model, data)
    goal = np.asarray(observation["desired_goal"], dtype=np.float64) if layout.goal else np.zeros(0)
    base.set_state(Snapshot(read_state(model, data), goal, 0))


# ---------------------------------------------------------------------------------- provenance


def _git(source: Path, *args: str) -> str | None:
    folder = source if source.is_dir() else source.parent
    try:
        done = subprocess.run(["git", "-C", str(folder), *args], capture_output=True, text=True, timeout=60)
    except (OSError, subprocess.SubprocessError):  # no git, or it hangs
        return None
    return done.stdout.strip() if done.returncode == 0 else None


def describe_source(source: Path) -> dict[str, Any]:
    """The source's path, and where it lies in a git work tree: its root, commit and whether it has changes."""
    described: dict[str, Any] = {"path": str(source.resolve())}
    commit = _git(source, "rev-parse", "HEAD")
    if commit:
        described["git_commit"] = commit
        described["git_root"] = _git(source, "rev-parse", "--show-toplevel")
        described["git_dirty"] = bool(_git(source, "status", "--porcelain", "--", "."))
        remote = _git(source, "config", "--get", "remote.origin.url")
        if remote:
            described["git_remote"] = remote
    return described


# ---------------------------------------------------------------------------------- naming


def dataset_id(env_id: str, origin: str) -> str:
    """``dexterity/egghandover/authors-v0``: the task's id lowercased without its version, then the origin."""
    task = re.sub(r"-v\d+$", "", env_id).lower()
    return f"{NAMESPACE}/{task}/{origin}-v{DATASET_VERSION}"


def _dataset_folder(out: Path, identifier: str) -> Path:
    return out.joinpath(*identifier.split("/"))


# ---------------------------------------------------------------------------------- the manifest


def _manifest_path(out: Path) -> Path:
    return out / MANIFEST_NAME


def _load_manifest(out: Path) -> dict[str, Any]:
    path = _manifest_path(out)
    if not path.exists():
        return {"format": BUILD_FORMAT, "datasets": {}}
    try:
        manifest = json.loads(path.read_text())
        if not isinstance(manifest.get("datasets"), dict):
            raise ValueError("no datasets table")
    except (ValueError, AttributeError) as error:
        raise DatasetBuildError(
            f"{path}: not a readable build manifest ({error}); remove it and the datasets beside it to rebuild"
        ) from None
    return manifest


def _stored_fingerprint(folder: Path) -> str | None:
    """The fingerprint in a dataset's own metadata (Minari keeps it in ``data/metadata.json``)."""
    try:
        stored = json.loads((folder / "data" / "metadata.json").read_text())
        return stored["dexterity"]["fingerprint"]
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _fingerprint(group: list[Trajectory]) -> str:
    inputs = {
        "format": BUILD_FORMAT,
        "versions": {name: _version(name) for name in ("dexterity", "mujoco", "minari")},
        "files": [[t.name, t.sha256] for t in group],
    }
    return hashlib.sha256(json.dumps(inputs, sort_keys=True).encode()).hexdigest()


def _version(package: str) -> str | None:
    try:
        return metadata.version(package)
    except metadata.PackageNotFoundError:
        return None


# ---------------------------------------------------------------------------------- building


@dataclass(frozen=True)
class DatasetResult:
    dataset_id: str
    env_id: str
    origin: str
    status: str  # "built", "rebuilt" (inputs changed or an interrupted build) or "up to date"
    summary: dict[str, Any]
    path: Path


@dataclass
class BuildReport:
    out: Path
    datasets: list[DatasetResult] = field(default_factory=list)
    skipped: list[Skipped] = field(default_factory=list)
    files: int = 0


def _summary(group: list[Trajectory], divergences: list[np.ndarray]) -> dict[str, Any]:
    has_goal = TASKS[group[0].demo.env_id].definition.has_goal
    sums = np.array([sum(t.demo.rewards) for t in group])
    solved = sum(t.demo.solved for t in group) if has_goal else None
    return {
        "episodes": len(group),
        "steps": int(sum(t.demo.steps for t in group)),
        "solved": solved,  # episodes whose last step is a success (the paper's criterion); None: no success test
        "success_rate": None if solved is None else solved / len(group),
        "mean_reward_sum": float(sums.mean()),
        "std_reward_sum": float(sums.std()),
        "one_step_divergence": _statistics(np.concatenate(divergences)),
    }


def _episode_record(k: int, t: Trajectory, errors: np.ndarray, sources: list[Path]) -> dict[str, Any]:
    demo = t.demo
    record = {
        "episode": k,
        "source": sources.index(t.source),
        "file": t.name,
        "sha256": t.sha256,
        "steps": demo.steps,
        "solved": demo.solved,
        "reward_sum": float(sum(demo.rewards)),
        "one_step_divergence": _statistics(errors),
    }
    if t.origin == AUTHORS:
        record["original_path"] = demo.config.get("original_path")
    else:
        record["seed"] = demo.seed
        record["preset"] = demo.config.get("name")
    if demo.success_per_object:
        record["final_success_per_object"] = [float(x) for x in demo.success_per_object[-1]]
    return record


def _description(env_id: str, origin: str, group: list[Trajectory]) -> str:
    n = len(group)
    if origin == AUTHORS:
        return (
            f"{n} trajectories of {env_id} published by the SCDM authors (Charlesworth & Montana, ICML 2021; "
            "TOPDM planner trajectories or the PenSpin demonstrations, MuJoCo 2.0), read without unpickling, "
            "with the states rebuilt on dexterity's model and observations computed from them. "
            "infos['is_success'] is the environment's success after each step (and at the initial state)."
        )
    presets = sorted({str(t.demo.config.get("name", "custom")) for t in group})
    return (
        f"{n} episodes of {env_id} planned with dexterity's {origin.upper()} (presets {', '.join(presets)}). "
        "infos['is_success'] is the environment's success after each step (and at the initial state)."
    )


def _build_group(
    group: list[Trajectory],
    identifier: str,
    out: Path,
    manifest: dict[str, Any],
    sources: list[Path],
    progress: bool,
    attribution: dict[str, Any],
) -> DatasetResult:
    from dexterity.data.minari_export import export_minari
    from dexterity.envs.layout import observation_layout

    env_id, origin = group[0].demo.env_id, group[0].origin
    folder = _dataset_folder(out, identifier)
    fingerprint = _fingerprint(group)
    entry = manifest["datasets"].get(identifier)
    if entry is not None and entry.get("state") == "complete" and entry.get("fingerprint") == fingerprint:
        if _stored_fingerprint(folder) == fingerprint:
            return DatasetResult(identifier, env_id, origin, "up to date", entry["summary"], folder)
    if folder.exists():
        if entry is None:
            raise DatasetBuildError(
                f"{folder} exists but this build did not make it ({_manifest_path(out)} does not list it); "
                "remove it or choose another --out"
            )
        shutil.rmtree(folder)
    manifest["datasets"][identifier] = {"state": "building", "fingerprint": fingerprint}
    atomic_write_json(_manifest_path(out), manifest)

    bar = tqdm(group, desc=f"checking {identifier}", unit="file", disable=not progress, leave=False)
    divergences = [one_step_divergence(t.demo) for t in bar]
    summary = _summary(group, divergences)
    used = sorted({t.source for t in group}, key=sources.index)
    provenance = {
        "build_format": BUILD_FORMAT,
        "fingerprint": fingerprint,
        "env_id": env_id,
        "origin": origin,
        "sources": [{"index": sources.index(s), **describe_source(s)} for s in used],
        "summary": summary,
        "episodes": [_episode_record(k, t, d, sources) for k, (t, d) in enumerate(zip(group, divergences))],
        "infos": {"is_success": "the environment's success test after each step; the first entry: the initial state"},
        "observation_layout": observation_layout(env_id).as_dict(),
    }
    attribution = dict(attribution)
    if origin == AUTHORS and attribution.get("author") is None:
        attribution["author"] = _AUTHORS_CREDIT
    with tempfile.TemporaryDirectory(prefix="dexterity-datasets-") as scratch:
        paths = [t.demo.save(Path(scratch) / f"{k:05d}.npz") if t.converted else t.path for k, t in enumerate(group)]
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=_UNSET_WARNINGS)
            dataset = export_minari(
                paths,
                identifier,
                out,
                description=_description(env_id, origin, group),
                algorithm_name="TOPDM (SCDM authors)" if origin == AUTHORS else None,
                **attribution,
            )
    dataset.storage.update_metadata({"dexterity": provenance})
    status = "built" if entry is None else "rebuilt"
    manifest["datasets"][identifier] = {
        "state": "complete",
        "fingerprint": fingerprint,
        "env_id": env_id,
        "origin": origin,
        "files": [[t.name, t.sha256] for t in group],
        "sources": [str(s.resolve()) for s in used],
        "summary": summary,
    }
    atomic_write_json(_manifest_path(out), manifest)
    return DatasetResult(identifier, env_id, origin, status, summary, folder)


def build_datasets(
    sources: Sequence[str | Path],
    out: str | Path,
    progress: bool = True,
    author: str | None = None,
    author_email: str | None = None,
    code_permalink: str | None = None,
) -> BuildReport:
    """Build (or bring up to date) one Minari dataset per task and origin under ``out`` (see the module docstring).

    ``out`` is the datasets root: load with ``MINARI_DATASETS_PATH=out`` or pass it to
    :func:`minari.load_dataset`'s environment. ``author``, ``author_email`` and ``code_permalink``
    go into Minari's own fields (for the authors' trajectories the author defaults to them).
    """
    sources = [Path(s) for s in sources]
    if not sources:
        raise DatasetBuildError("no source given")
    out = Path(out)
    files = [(path, source) for source in sources for path in find_trajectories(source)]
    report = BuildReport(out=out, files=len(files))
    taken: dict[str, Trajectory] = {}
    groups: dict[tuple[str, str], list[Trajectory]] = {}
    for path, source in tqdm(files, desc="reading", unit="file", disable=not progress):
        try:
            trajectory = _read(path, source)
        except (ValueError, OSError, EOFError, zipfile.BadZipFile) as error:
            report.skipped.append(Skipped(path, _reason(error, path)))
            continue
        first = taken.setdefault(trajectory.identity, trajectory)
        if first is not trajectory:
            report.skipped.append(Skipped(path, f"the same trajectory as {first.path}, which is kept"))
            continue
        groups.setdefault((trajectory.demo.env_id, trajectory.origin), []).append(trajectory)
    if not groups:
        raise DatasetBuildError(
            f"none of the {len(files)} file(s) found is a usable trajectory: "
            + "; ".join(f"{s.path}: {s.reason}" for s in report.skipped[:5])
        )
    out.mkdir(parents=True, exist_ok=True)
    manifest = _load_manifest(out)
    attribution = {"author": author, "author_email": author_email, "code_permalink": code_permalink}
    for (env_id, origin), group in sorted(groups.items()):
        group.sort(key=lambda t: (sources.index(t.source), _natural(t.name)))
        identifier = dataset_id(env_id, origin)
        report.datasets.append(_build_group(group, identifier, out, manifest, sources, progress, attribution))
    return report


# ---------------------------------------------------------------------------------- the report


def format_report(report: BuildReport) -> str:
    """The table of what was kept, then every skipped file with its reason."""
    header = ("dataset", "environment", "episodes", "steps", "solved", "reward sum", "1-step div. med/max", "status")
    rows = []
    for d in report.datasets:
        s = d.summary
        solved = "-" if s["solved"] is None else f"{s['solved']}/{s['episodes']}"
        divergence = s["one_step_divergence"]
        rows.append(
            (
                d.dataset_id,
                d.env_id,
                str(s["episodes"]),
                str(s["steps"]),
                solved,
                f"{s['mean_reward_sum']:.2f} ± {s['std_reward_sum']:.2f}",
                f"{divergence['median']:.1e} / {divergence['max']:.1e}",
                d.status,
            )
        )
    widths = [max(len(row[i]) for row in (header, *rows)) for i in range(len(header))]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip() for row in (header, *rows)]
    lines.insert(1, "-" * len(lines[0]))
    kept = sum(d.summary["episodes"] for d in report.datasets)
    lines.append("")
    lines.append(f"{kept} of {report.files} file(s) kept in {len(report.datasets)} dataset(s) under {report.out}")
    if report.skipped:
        lines.append(f"skipped {len(report.skipped)} file(s):")
        lines += [f"  {s.path}: {s.reason}" for s in report.skipped]
    return "\n".join(lines)
