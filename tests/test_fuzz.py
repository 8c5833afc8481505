"""Every file the project reads survives hostile input: mutated files load valid, or are refused by name.

The fuzzer (tests/fuzzing.py) damages demonstrations, the planner checkpoint they carry, TD3
checkpoints and the SCDM authors' pickles in the ways a user's file is damaged; each mutant must
either load, and then pass an independent check of what loaded, or be refused with the project's
own error (DemonstrationError, ScdmFormatError, CheckpointError). A mutant whose unpickling would
run ``os.system`` must never run it. The default suite tries a few hundred files; ``make
test-slow`` runs the same fuzzer on ten times as many, with other seeds. Run with ``-s`` for the
figures: files tried and outcomes by mutation.
"""

from __future__ import annotations

import io
import json
import random
import shutil
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

import dexterity  # noqa: F401
from dexterity.data.demonstration import CHECKPOINT_KEYS, Demonstration, DemonstrationError, load_demonstration
from dexterity.data.scdm import ScdmFormatError, check_record, decode_pickle, read_scdm_record
from dexterity.planning.config import preset
from dexterity.planning.runner import plan_episode, resume_run, start_run
from fuzzing import (
    NPZ_MUTATIONS,
    PICKLE_MUTATIONS,
    TREE_MUTATIONS,
    byte_mutation,
    mutate_npz,
    mutate_pickle,
    mutate_tree,
    plain_from_array,
    plain_to_array,
    run_fuzz,
)

COMMITTED = Path(__file__).resolve().parents[1] / "results" / "topdm-quick-egg" / "EggHandOver-v0_quick_seed0.npz"
# every option that adds planner state: kept elites (arrays) and the iteration bank (a number)
LEAN = preset("spline", horizon=3, knots=3, population=40, iterations=2, patience=1, budget_bank=True)
ENV_ID, SEED, STEPS = "EggHandOver-v0", 0, 3
SCALES = [1, pytest.param(10, marks=pytest.mark.slow)]
SCALE_IDS = ["default", "long"]


@pytest.fixture(scope="module")
def run_file(tmp_path_factory) -> Path:
    """A tiny planned run: a demonstration whose planner checkpoint has elites and a bank."""
    path = tmp_path_factory.mktemp("run") / "run.npz"
    plan_episode(ENV_ID, LEAN, SEED, STEPS, path, nthread=1, progress=False)
    return path


@pytest.fixture(scope="module")
def committed(tmp_path_factory) -> Path:
    """A demonstration of results/ (copied: the tests never touch results/)."""
    return Path(shutil.copy(COMMITTED, tmp_path_factory.mktemp("committed") / COMMITTED.name))


def arrays_of(path: Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as archive:
        return {key: archive[key] for key in archive.files}


def report(result, marker: Path) -> None:
    print()
    print(result.table())
    assert not marker.exists(), "a mutant's os.system call ran"
    assert result.crashes == [], "\n".join(result.crashes[:20])
    assert {outcome for _, outcome in result.counts} <= {"loaded", "refused"}


# ---------------------------------------------------------------------------------- demonstrations
def valid_demonstration(demo: Demonstration) -> None:
    """What a loaded demonstration promises, checked independently of the loader."""
    nq, nv, nu, nstate = (int(x) for x in demo.layout)
    assert min(nq, nv, nu, nstate) > 0
    actions, states = np.array(demo.actions).reshape(-1, nu), np.array(demo.states).reshape(-1, nstate)
    assert len(actions) == len(states) == len(demo.rewards) == len(demo.success) == len(demo.plan_seconds)
    assert demo.initial_state.shape == (nstate,) and demo.goal.ndim == 1
    for name, values in (("initial_state", demo.initial_state), ("goal", demo.goal), ("actions", actions),
                         ("states", states), ("rewards", demo.rewards)):  # fmt: skip
        assert np.isfinite(values).all(), name
    assert np.abs(actions).max(initial=0) <= 1 and set(demo.success) <= {0.0, 1.0}
    assert len(demo.plan_best_scores) == len(actions) and all(np.isfinite(b).all() for b in demo.plan_best_scores)
    assert all(s >= 0 for s in demo.plan_sim_steps) and not any(s < 0 for s in demo.plan_seconds)
    assert isinstance(demo.config, dict) and isinstance(demo.versions, dict)
    for key, value in demo.checkpoint.items():
        assert key in CHECKPOINT_KEYS and (value.dtype.kind == "U" or np.isfinite(value).all())


@pytest.mark.parametrize("scale", SCALES, ids=SCALE_IDS)
def test_mutated_demonstrations_load_valid_or_are_refused(run_file, committed, tmp_path, scale):
    marker = tmp_path / "code-ran"
    sources = [(path, path.read_bytes(), arrays_of(path)) for path in (run_file, committed)]

    def make(rng, mutation):
        _, data, arrays = sources[int(rng.integers(len(sources)))]
        return mutate_npz(data, arrays, rng, mutation, marker)

    result = run_fuzz(
        "demonstrations", 300 * scale, 1000 + scale, make, NPZ_MUTATIONS, load_demonstration,
        valid_demonstration, (DemonstrationError,), tmp_path, ".npz",
    )  # fmt: skip
    report(result, marker)
    assert result.counts[("flip", "refused")] > 0 and result.counts[("nan", "refused")] > 0


# ---------------------------------------------------------------------------------- planner checkpoints
JUNK = (None, "x", [], {}, -1, 2**70, float("nan"), float("inf"), True, 1.5, {"bit_generator": "MT19937"})


def damage_planner_meta(meta: dict, rng: np.random.Generator) -> None:
    """One field of checkpoint_planner's JSON (the rng's inner state included) made junk or dropped."""
    nu = len(meta["previous_action"])
    choices = [*JUNK, [0.0] * (nu - 1), [float("nan")] * nu, [2.0] * nu, [True] * nu]
    target, key = (meta["rng"]["state"], "state") if rng.random() < 0.2 else (meta, str(rng.choice(list(meta))))
    if rng.random() < 0.2:
        del target[key]
    else:
        target[key] = choices[int(rng.integers(len(choices)))]


@pytest.mark.parametrize("scale", SCALES, ids=SCALE_IDS)
def test_mutated_planner_checkpoints_resume_valid_or_are_refused(run_file, tmp_path, scale):
    """Through the runner's own resume: the file is read and the planner takes its state, or it is refused."""
    marker = tmp_path / "code-ran"
    data, arrays = run_file.read_bytes(), arrays_of(run_file)
    _, fresh, engine, planner = start_run(ENV_ID, LEAN, SEED, STEPS, nthread=1)
    keys = [k for k in arrays if k in CHECKPOINT_KEYS]

    def make(rng, mutation):
        return mutate_npz(data, arrays, rng, mutation, marker, keys=keys, json_fields=damage_planner_meta)

    def resume(path):
        return resume_run(path, fresh, planner)

    def valid_planner(stored):
        state = planner.state_dict()
        assert state["previous_action"].shape == (planner.nu,) and np.isfinite(state["previous_action"]).all()
        for plans in (state["previous_best"], state["previous_elites"]):
            assert plans is None or (plans.shape[-2:] == (planner.knots, planner.nu) and np.isfinite(plans).all())
        assert isinstance(state["bank"], int) and state["bank"] >= 0
        planner.rng.random()  # the generator took a usable state
        valid_demonstration(stored)

    try:
        result = run_fuzz(
            "planner checkpoints", 200 * scale, 2000 + scale, make, NPZ_MUTATIONS, resume, valid_planner,
            (DemonstrationError,), tmp_path, ".npz",
        )  # fmt: skip
    finally:
        engine.close()
    report(result, marker)
    assert result.counts[("json", "refused")] > 0


# ---------------------------------------------------------------------------------- TD3 checkpoints
@contextmanager
def kept_random_state():
    """Restoring a checkpoint sets the process-wide generators: put them back afterwards."""
    import torch

    states = random.getstate(), np.random.get_state(), torch.get_rng_state()
    try:
        yield
    finally:
        random.setstate(states[0])
        np.random.set_state(states[1])
        torch.set_rng_state(states[2])


@pytest.fixture(scope="module")
def td3_run(tiny_td3, tiny_td3_run):
    """A TD3 checkpoint of a few steps, and a model of the same configuration to restore into."""
    from dexterity.rl.agent import make_agent, make_training_env

    with kept_random_state():
        model = make_agent(make_training_env("PenSpin-v0", tiny_td3, []), tiny_td3)
    yield tiny_td3_run / "checkpoint.pt", model
    model.get_env().close()


@pytest.mark.parametrize("scale", SCALES, ids=SCALE_IDS)
def test_mutated_td3_checkpoints_restore_valid_or_are_refused(td3_run, tmp_path, scale):
    import torch

    from dexterity.rl.checkpoint import CHECKPOINT_FORMAT, CheckpointError, check_meta, read_file, restore_checkpoint

    path, model = td3_run
    marker = tmp_path / "code-ran"
    data = path.read_bytes()
    payload = torch.load(path, weights_only=True)

    def to_array(leaf):
        return leaf.numpy() if isinstance(leaf, torch.Tensor) else plain_to_array(leaf)

    def from_array(array, like):
        return (
            torch.from_numpy(np.ascontiguousarray(array))
            if isinstance(like, torch.Tensor)
            else (plain_from_array(array, like))
        )

    def make(rng, mutation):
        damaged = byte_mutation(data, rng, mutation)
        if damaged is not None:
            return damaged
        buffer = io.BytesIO()
        torch.save(mutate_tree(payload, rng, mutation, marker, to_array, from_array), buffer)
        return buffer.getvalue()

    def restore(mutant):
        loaded = read_file(mutant, (CHECKPOINT_FORMAT,))
        check_meta(mutant, loaded)
        restore_checkpoint(model, loaded, mutant)
        return model

    def valid_model(restored):
        for key, value in restored.policy.state_dict().items():
            assert bool(torch.isfinite(value).all()), key
        buffer = restored.replay_buffer
        assert 0 <= buffer.pos <= buffer.buffer_size and restored.num_timesteps >= 0

    with kept_random_state():
        result = run_fuzz(
            "TD3 checkpoints", 120 * scale, 3000 + scale, make, TREE_MUTATIONS, restore, valid_model,
            (CheckpointError,), tmp_path, ".pt",
        )  # fmt: skip
    report(result, marker)
    assert result.counts[("object", "refused")] > 0


# ---------------------------------------------------------------------------------- SCDM pickles
@pytest.mark.parametrize("scale", SCALES, ids=SCALE_IDS)
def test_mutated_scdm_pickles_load_valid_or_are_refused_and_never_run_code(scdm_data, tmp_path, scale):
    marker = tmp_path / "code-ran"
    names = ("EggHandOver-v0/success_1.pkl", "penspin_demos/example_2.pkl")
    sources = [(p.read_bytes(), decode_pickle(p)) for p in (scdm_data / "raw" / n for n in names)]

    def make(rng, mutation):
        data, tree = sources[int(rng.integers(len(sources)))]
        return mutate_pickle(data, tree, rng, mutation, marker)

    def valid_record(record):
        check_record("mutant", record)
        for key in ("time", "qpos", "qvel", "actions"):
            assert np.isfinite(record[key]).all(), key

    result = run_fuzz(
        "SCDM pickles", 120 * scale, 4000 + scale, make, PICKLE_MUTATIONS, read_scdm_record, valid_record,
        (ScdmFormatError,), tmp_path, ".pkl",
    )  # fmt: skip
    report(result, marker)
    assert result.counts[("splice", "loaded")] == 0 and result.counts[("splice", "refused")] > 0


def test_the_fuzzer_damages_what_it_says(run_file, tmp_path):
    """The mutations are real: a NaN mutant holds a NaN, a short one is short, and an object mutant's code
    does run when unpickled (so that its marker's absence in the fuzz means the loaders ran nothing)."""
    arrays, data, marker = arrays_of(run_file), run_file.read_bytes(), tmp_path / "code-ran"
    seen, ran = set(), 0
    for index in range(60):
        rng = np.random.default_rng([0, index])
        mutation = ("nan", "object", "short", "drop")[index % 4]
        mutant = tmp_path / "m.npz"
        mutant.write_bytes(mutate_npz(data, arrays, rng, mutation, marker))
        with np.load(mutant, allow_pickle=True) as archive:
            changed = {k: archive[k] for k in archive.files}
        if mutation == "drop":
            assert len(set(arrays) - set(changed)) == 1
        elif mutation == "object":
            assert any(v.dtype == object for v in changed.values())
            ran += marker.exists()  # allow_pickle=True unpickled the object: its os.system call ran
            marker.unlink(missing_ok=True)
        else:
            diff = [k for k in arrays if arrays[k].shape != changed[k].shape or not np.array_equal(
                arrays[k], changed[k], equal_nan=False) or arrays[k].dtype != changed[k].dtype]  # fmt: skip
            assert len(diff) == 1, (mutation, diff)
            if mutation == "nan" and changed[diff[0]].size:
                assert not np.isfinite(changed[diff[0]]).all()
        seen.add(mutation)
    assert seen == {"nan", "object", "short", "drop"} and ran == 15
    assert json.loads(str(arrays["checkpoint_planner"]))["has_elites"] is True  # the run file has every part
