"""The command line end to end on tiny budgets: plan -> replay -> render -> evaluate."""

from __future__ import annotations

import subprocess
import sys

import imageio.v3 as iio
import numpy as np
import pytest

TINY = ["--set", "horizon=2", "--set", "iterations=2", "--set", "population=20", "--set", "elite_frac=0.1"]
TINY_RUN = "EggHandOver-v0_quick+elite_frac=0.1+horizon=2+iterations=2+population=20"  # overrides name the files


def dexterity(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    result = subprocess.run([sys.executable, "-m", "dexterity.cli", *args], capture_output=True, text=True, timeout=300)
    if check and result.returncode != 0:
        raise AssertionError(f"dexterity {' '.join(args)} failed:\n{result.stdout}\n{result.stderr}")
    return result


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    out = tmp_path_factory.mktemp("plan")
    result = dexterity(
        "plan", "EggHandOver-v0", *TINY, "--episodes", "2", "--episode-steps", "3", "--out", str(out), "--no-progress"
    )
    return out, result.stdout


def test_plan_writes_one_demonstration_per_episode_and_a_summary(planned):
    out, stdout = planned
    files = sorted(out.glob("*.npz"))
    assert [f.name for f in files] == [f"{TINY_RUN}_seed0.npz", f"{TINY_RUN}_seed1.npz"]
    assert "EggHandOver-v0" in stdout and "/2" in stdout and "sim steps" in stdout


def test_plan_again_resumes_finished_episodes_without_replanning(planned):
    out, _ = planned
    before = {f: f.stat().st_mtime_ns for f in out.glob("*.npz")}
    dexterity(
        "plan", "EggHandOver-v0", *TINY, "--episodes", "2", "--episode-steps", "3", "--out", str(out), "--no-progress"
    )
    assert {f: f.stat().st_mtime_ns for f in out.glob("*.npz")} == before


def test_a_horizon_longer_than_the_episode_is_refused_before_any_run_starts(tmp_path):
    result = dexterity("plan", "EggHandOver-v0", "--set", "horizon=60", "--out", str(tmp_path), "--ray", check=False)
    assert result.returncode == 2 and result.stderr.strip().endswith("horizon 60 is longer than the episode (50 steps)")
    assert "Ray" not in result.stderr and not list(tmp_path.iterdir())


def test_plan_on_ray_makes_the_same_demonstrations(planned, tmp_path):
    pytest.importorskip("ray")
    from dexterity.data.demonstration import load_demonstration

    out, _ = planned
    result = dexterity(
        "plan", "EggHandOver-v0", *TINY, "--episodes", "2", "--episode-steps", "3", "--out", str(tmp_path),
        "--ray", "--threads", "1", "--no-progress",
    )  # fmt: skip
    assert result.stdout.count("seed ") == 2
    for seed in (0, 1):
        a = load_demonstration(out / f"{TINY_RUN}_seed{seed}.npz")
        b = load_demonstration(tmp_path / f"{TINY_RUN}_seed{seed}.npz")
        np.testing.assert_array_equal(np.array(a.states), np.array(b.states))
        assert a.rewards == b.rewards


def test_replay_reproduces(planned):
    out, _ = planned
    result = dexterity("replay", str(out))
    assert result.stdout.count("reproduced") == 2 and "NOT" not in result.stdout
    assert "max divergence 0.00e+00" in result.stdout


@pytest.mark.render
@pytest.mark.parametrize("suffix", [".mp4", ".gif"])
def test_render_writes_a_moving_video(planned, tmp_path, suffix):
    out, _ = planned
    video = tmp_path / f"demo{suffix}"
    dexterity(
        "render",
        str(out / f"{TINY_RUN}_seed0.npz"),
        str(out / f"{TINY_RUN}_seed1.npz"),
        "-o",
        str(video),
        "--width",
        "320",
        "--height",
        "240",
    )
    frames = iio.imread(video) if suffix == ".mp4" else np.stack(list(iio.imiter(video)))
    assert frames.shape[0] >= 2 and frames.shape[2] == 640  # two clips side by side, 4 frames each
    assert np.abs(frames[0].astype(int) - frames[-1].astype(int)).max() > 0


def test_evaluate_prints_a_table_and_writes_a_plot(planned, tmp_path):
    out, _ = planned
    plot = tmp_path / "summary.png"
    result = dexterity("evaluate", str(out), "--plot", str(plot))
    assert "TOPDM (quick+elite_frac=0.1+" in result.stdout and "EggHandOver-v0" in result.stdout
    image = iio.imread(plot)
    assert image.ndim == 3 and image.shape[0] > 100
    assert "note:" not in result.stdout  # every episode ran to its end


def test_evaluate_points_out_episodes_that_stopped_short(planned, tmp_path):
    from dexterity.data.demonstration import load_demonstration

    out, _ = planned
    demo = load_demonstration(out / f"{TINY_RUN}_seed0.npz")
    for name in ("actions", "states", "rewards", "success", "plan_best_scores", "plan_seconds", "plan_sim_steps"):
        getattr(demo, name).pop()  # as a checkpoint one step before the end
    demo.save(tmp_path / "unfinished.npz")
    result = dexterity("evaluate", str(tmp_path), str(out / f"{TINY_RUN}_seed1.npz"))
    assert "note: 1 of 2 stop before their planned episode length" in result.stdout


def test_user_errors_exit_2_with_one_line(tmp_path):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip file")
    cases = [
        (["plan", "EggHandover-v0"], "unknown environment id 'EggHandover-v0'"),
        (["plan", "EggHandOver-v0", "--set", "horizn=3"], "unknown planner setting(s) horizn"),
        (["plan", "EggHandOver-v0", "--set", "elite_frac=0.03", "--preset", "paper"], "does not divide"),
        (["replay", str(bad)], "truncated or corrupt"),
        (["render", str(bad), "-o", str(tmp_path / "x.avi")], "truncated or corrupt"),
    ]
    for args, message in cases:
        result = dexterity(*args, check=False)
        assert result.returncode == 2, (args, result.stderr)
        assert message in result.stderr and "Traceback" not in result.stderr


def test_every_subcommand_has_help():
    commands = (
        "envs",
        "plan",
        "replay",
        "render",
        "evaluate",
        "bench",
        "import-scdm",
        "export-minari",
        "train",
        "rollout-policy",
        "demo",
    )
    for command in commands:
        assert "usage: dexterity " + command in dexterity(command, "--help").stdout


def test_envs_lists_every_id():
    stdout = dexterity("envs").stdout
    assert "TwoPenCatchUnderArmSparse-v0" in stdout and "PenSpin-v0" in stdout
    assert len(stdout.strip().splitlines()) == 1 + 35


def test_import_scdm_raw_pickles_match_the_provided_conversions(scdm_data, tmp_path):
    from dexterity.data.demonstration import load_demonstration

    raw, npz = tmp_path / "raw", tmp_path / "npz"
    names = ["success_1", "success_2", "failure_1"]
    dexterity(
        "import-scdm", *[str(scdm_data / "raw" / "EggHandOver-v0" / f"{n}.pkl") for n in names], "--out", str(raw)
    )
    dexterity(
        "import-scdm", *[str(scdm_data / "prerun" / "EggHandOver-v0" / f"{n}.npz") for n in names], "--out", str(npz)
    )
    for name in names:
        a = load_demonstration(raw / "EggHandOver-v0" / f"{name}.npz")
        b = load_demonstration(npz / "EggHandOver-v0" / f"{name}.npz")
        np.testing.assert_array_equal(np.array(a.states), np.array(b.states))
        np.testing.assert_array_equal(np.array(a.actions), np.array(b.actions))
        assert a.rewards == b.rewards and a.success == b.success
    replayed = dexterity("replay", str(raw / "EggHandOver-v0" / "success_1.npz"))
    assert "reproduced" in replayed.stdout and "NOT" not in replayed.stdout


def test_import_scdm_refuses_a_malicious_pickle(tmp_path):
    import os
    import pickle

    marker = tmp_path / "hacked"

    class Exploit:
        def __reduce__(self):
            return (os.system, (f"touch {marker}",))

    bad = tmp_path / "EggHandOver-v0" / "success_9.pkl"
    bad.parent.mkdir()
    bad.write_bytes(pickle.dumps(Exploit()))
    result = dexterity("import-scdm", str(bad), "--out", str(tmp_path / "out"), check=False)
    assert result.returncode == 2 and "not on the allow-list" in result.stderr and "system" in result.stderr
    assert not marker.exists()


def test_export_minari_loads_back(planned, tmp_path, monkeypatch):
    import minari

    out, _ = planned
    datasets = tmp_path / "datasets"
    dexterity("export-minari", str(out), "--dataset-id", "dexterity/egg-test-v0", "--data-path", str(datasets))
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(datasets))
    dataset = minari.load_dataset("dexterity/egg-test-v0")
    assert dataset.total_episodes == 2
    assert [len(episode.actions) for episode in dataset.iterate_episodes()] == [3, 3]


@pytest.mark.render
def test_train_then_watch_the_policy_past_250_steps(tmp_path, scdm_data):
    pytest.importorskip("stable_baselines3")
    run = tmp_path / "td3"
    result = dexterity(
        "train",
        "PenSpin-v0",
        "--demos",
        str(scdm_data / "penspin_demos"),
        "--preset",
        "tiny",
        "--steps",
        "300",
        "--out",
        str(run),
    )
    assert (run / "policy.pt").is_file() and (run / "curve.csv").is_file()
    assert "300 steps" in result.stdout
    video = tmp_path / "spin.gif"
    watched = dexterity("rollout-policy", str(run), "--steps", "260", "--video", str(video))
    assert "260 steps: return" in watched.stdout
    assert len(list(iio.imiter(video))) > 1


@pytest.mark.parametrize("sig", ["SIGINT", "SIGKILL"])
def test_killed_plan_resumes_to_the_uninterrupted_demonstration(tmp_path, sig):
    import signal
    import time

    from dexterity.data.demonstration import DemonstrationError, load_demonstration

    budget = [*TINY, "--set", "population=60", "--set", "elite_frac=0.05", "--episode-steps", "8", "--no-progress"]
    straight, interrupted = tmp_path / "straight", tmp_path / "interrupted"
    dexterity("plan", "BlockHandOver-v0", *budget, "--out", str(straight))
    command = [sys.executable, "-m", "dexterity.cli", "plan", "BlockHandOver-v0", *budget, "--out", str(interrupted)]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    run = "BlockHandOver-v0_quick+elite_frac=0.05+horizon=2+iterations=2+population=60"
    checkpoint = interrupted / f"{run}_seed0.npz"
    deadline = time.monotonic() + 120
    steps = 0
    while time.monotonic() < deadline and process.poll() is None:
        try:
            steps = load_demonstration(checkpoint).steps if checkpoint.exists() else 0
        except DemonstrationError:
            pass  # a checkpoint is never seen half-written, but it may vanish between exists() and load
        if steps >= 2:
            break
        time.sleep(0.05)
    process.send_signal(getattr(signal, sig))
    process.communicate(timeout=60)
    left = load_demonstration(checkpoint).steps  # valid after the interruption
    assert 1 <= left <= 8
    dexterity("plan", "BlockHandOver-v0", *budget, "--out", str(interrupted))
    a = load_demonstration(straight / f"{run}_seed0.npz")
    b = load_demonstration(checkpoint)
    np.testing.assert_array_equal(np.array(a.actions), np.array(b.actions))
    np.testing.assert_array_equal(np.array(a.states), np.array(b.states))
    assert a.rewards == b.rewards
