"""The command line end to end on tiny budgets: plan -> replay -> render -> evaluate."""

from __future__ import annotations

import os
import subprocess
import sys

import imageio.v3 as iio
import numpy as np
import pytest

TINY = ["--set", "horizon=2", "--set", "iterations=2", "--set", "population=20", "--set", "elite_frac=0.1"]
TINY_RUN = "EggHandOver-v0_quick+elite_frac=0.1+horizon=2+iterations=2+population=20"  # overrides name the files
EGG_PLAN = ["plan", "EggHandOver-v0", *TINY, "--episodes", "2", "--episode-steps", "3", "--no-progress"]


def dexterity(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    result = subprocess.run([sys.executable, "-m", "dexterity.cli", *args], capture_output=True, text=True, timeout=300)
    if check and result.returncode != 0:
        raise AssertionError(f"dexterity {' '.join(args)} failed:\n{result.stdout}\n{result.stderr}")
    return result


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    out = tmp_path_factory.mktemp("plan")
    result = dexterity(*EGG_PLAN, "--out", str(out))
    return out, result.stdout


def test_plan_writes_one_demonstration_per_episode_and_a_summary(planned):
    out, stdout = planned
    files = sorted(out.glob("*.npz"))
    assert [f.name for f in files] == [f"{TINY_RUN}_seed0.npz", f"{TINY_RUN}_seed1.npz"]
    assert "EggHandOver-v0" in stdout and "/2" in stdout and "sim steps" in stdout


def test_plan_again_resumes_finished_episodes_without_replanning(planned, monkeypatch, capsys):
    from dexterity.cli import main
    from dexterity.data.demonstration import load_demonstration
    from dexterity.planning.planner import Planner

    out, _ = planned
    recorded = {f.name: load_demonstration(f).plan_seconds for f in out.glob("*.npz")}

    def must_not_plan(*args, **kwargs):
        raise AssertionError("a finished episode was planned again")

    monkeypatch.setattr(Planner, "plan", must_not_plan)
    main([*EGG_PLAN, "--out", str(out)])
    assert capsys.readouterr().out.count(" seed ") == 2
    assert {f.name: load_demonstration(f).plan_seconds for f in out.glob("*.npz")} == recorded  # as they were


def test_a_horizon_longer_than_the_episode_is_refused_before_any_run_starts(tmp_path):
    result = dexterity("plan", "EggHandOver-v0", "--set", "horizon=60", "--out", str(tmp_path), "--ray", check=False)
    assert result.returncode == 2 and result.stderr.strip().endswith("horizon 60 is longer than the episode (50 steps)")
    assert "Ray" not in result.stderr and not list(tmp_path.iterdir())


def test_plan_scales_the_population_to_the_steps_asked_for_and_names_the_file_as_the_frontier_does(tmp_path, capsys):
    from dexterity.cli import main
    from dexterity.data.demonstration import load_demonstration
    from dexterity.experiments.frontier import frontier_runs

    plan = ["plan", "EggHandOver-v0", "--set", "horizon=2", "--episode-steps", "4", "--no-progress"]
    dexterity(*plan, "--sim-steps", "1e4", "--out", str(tmp_path))
    [(run, _, _)] = frontier_runs(["EggHandOver-v0"], ["quick+horizon=2"], [1e4], [0], episode_steps=4)
    [file] = tmp_path.glob("*.npz")
    assert file.name == run.path(tmp_path).name == "EggHandOver-v0_quick+horizon=2@0.01M_seed0.npz"
    demo = load_demonstration(file)
    # quick never stops a plan early, so the episode simulates its nominal budget: 1e4 to within a population step
    assert demo.config["population"] != 200 and abs(sum(demo.plan_sim_steps) - 1e4) < 0.05 * 1e4
    for bad in ("0", "-1e5", "nan", "many"):
        with pytest.raises(SystemExit) as exit_:
            main([*plan, f"--sim-steps={bad}", "--out", str(tmp_path / bad)])
        assert exit_.value.code == 2 and f"expected a positive number, got '{bad}'" in capsys.readouterr().err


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


@pytest.mark.render
def test_render_lays_labelled_tiles_out_in_a_grid(planned, tmp_path):
    out, _ = planned
    demos = [str(out / f"{TINY_RUN}_seed{seed}.npz") for seed in (0, 1)]
    size = ["--width", "64", "--height", "48"]
    column = tmp_path / "column.gif"
    result = dexterity("render", *demos, "-o", str(column), *size, "--grid", "1")
    frames = np.stack(list(iio.imiter(column)))
    assert frames.shape[1:3] == (96, 64) and "2 demonstration(s), 4 frames" in result.stdout
    row = tmp_path / "row.gif"
    dexterity("render", *demos, "-o", str(row), *size, "--grid", "auto", "--label", "A", "--label", "B")
    labelled = np.stack(list(iio.imiter(row)))
    assert labelled.shape[1:3] == (48, 128)
    plain = tmp_path / "plain.gif"
    dexterity("render", *demos, "-o", str(plain), *size)  # no grid: the clips as they always were
    difference = np.abs(np.stack(list(iio.imiter(plain))).astype(int) - labelled).mean(axis=(0, 2, 3))
    assert difference[26:33].max() < 3 < difference[:8].min()  # the same pictures, labelled at the top
    result = dexterity("render", *demos, "-o", str(row), *size, "--label", "A", check=False)
    assert result.returncode == 2 and result.stderr.strip().endswith("1 labels for 2 demonstrations")
    result = dexterity("render", *demos, "-o", str(row), "--grid", "0", check=False)
    assert result.returncode == 2 and "COLS is a positive number or 'auto', got '0'" in result.stderr


def test_report_writes_a_page_of_the_folder(planned, tmp_path):
    out, _ = planned
    page = tmp_path / "page.html"  # not into the folder the other tests read
    result = dexterity("report", str(out), "-o", str(page))
    assert result.stdout.strip() == f"report -> {page}"
    assert f"{TINY_RUN}_seed0.npz" in page.read_text() and "<table" in page.read_text()
    missing = tmp_path / "nothing"
    result = dexterity("report", str(missing), check=False)
    assert result.returncode == 2 and result.stderr.strip().endswith(f"no results folder at {missing}")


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
        (["plan", "EggHandOver-v0", "--set", "log_reward_weight=nan"], "log_reward_weight must be a finite number"),
        (["plan", "EggHandOver-v0", "--sim-steps", "0.5"], "0.5 simulated steps per episode is below the least quick"),
        (["plan", "EggHandOver-v0", "--episode-steps", "0"], "expected a positive whole number, got '0'"),
        (["plan", "EggHandOver-v0", "--episodes", "0"], "expected a positive whole number, got '0'"),
        (["plan", "EggHandOver-v0", "--threads", "-1"], "expected a whole number, 0 or more, got '-1'"),
        (["plan", "EggHandOver-v0", "--seed", "-3"], "expected a whole number, 0 or more, got '-3'"),
        (["replay", str(bad)], "truncated or corrupt"),
        (["render", str(bad), "-o", str(tmp_path / "x.avi")], "truncated or corrupt"),
        (
            ["render", str(bad), "-o", str(tmp_path / "x.gif"), "--width", "0"],
            "expected a positive whole number, got '0'",
        ),
    ]
    for args, message in cases:
        result = dexterity(*args, check=False)
        assert result.returncode == 2, (args, result.stderr)
        assert message in result.stderr and "Traceback" not in result.stderr


# `dexterity` as a user without one optional module would run it: importing it fails as it does
# where it is not installed (ModuleNotFoundError naming the package, also for `import it.sub`)
WITHOUT_MODULE = """
import sys
absent = sys.argv[1]
class Absent:
    def find_spec(self, name, path=None, target=None):
        if name == absent:
            raise ModuleNotFoundError(f"No module named {absent!r}", name=absent)
sys.meta_path.insert(0, Absent())
from dexterity.cli import main
main(sys.argv[2:])
"""


def one_line_error(result_or_stderr, *needles: str) -> None:
    stderr = result_or_stderr if isinstance(result_or_stderr, str) else result_or_stderr.stderr
    assert len(stderr.strip().splitlines()) == 1 and "Traceback" not in stderr, stderr
    for needle in needles:
        assert needle in stderr, (needle, stderr)


@pytest.mark.parametrize(
    ("module", "extra", "command"),
    [
        ("torch", "rl", ["train", "PenSpin-v0", "--steps", "10", "--out", "{tmp}/td3"]),
        ("stable_baselines3", "rl", ["train", "PenSpin-v0", "--steps", "10", "--out", "{tmp}/td3"]),
        ("matplotlib", "plot", ["evaluate", "{planned}", "--plot", "{tmp}/summary.png"]),
        ("minari", "datasets", ["export-minari", "{planned}", "--dataset-id", "x/y-v0", "--data-path", "{tmp}"]),
        ("ray", "cluster", ["plan", "EggHandOver-v0", *TINY, "--episode-steps", "3", "--ray", "--out", "{tmp}/runs"]),
        pytest.param(
            "imageio",
            "video",
            ["render", f"{{planned}}/{TINY_RUN}_seed0.npz", "-o", "{tmp}/x.gif", "--width", "64", "--height", "48"],
            marks=pytest.mark.render,  # the frames are rendered before the video is written
        ),
    ],
)
def test_a_missing_optional_extra_is_one_line_naming_what_to_install(planned, tmp_path, module, extra, command):
    out, _ = planned
    args = [arg.format(tmp=tmp_path, planned=out) for arg in command]
    result = subprocess.run(
        [sys.executable, "-c", WITHOUT_MODULE, module, *args], capture_output=True, text=True, timeout=300
    )
    assert result.returncode == 2, result.stderr
    one_line_error(result, f"dexterity {args[0]}: error: ", f"pip install 'dexterity[{extra}]'")
    if extra != "cluster":  # Ray's own message names the extra only
        one_line_error(result, f"{module} is not installed")


def test_no_opengl_for_rendering_is_one_line(planned, tmp_path, monkeypatch, capfd):
    import mujoco

    from dexterity.cli import main

    def no_gl(*args, **kwargs):
        raise RuntimeError("Attempt to call an undefined function OSMesaCreateContextExt")  # libOSMesa missing

    monkeypatch.setattr(mujoco, "Renderer", no_gl)
    out, _ = planned
    with pytest.raises(SystemExit) as exit_info:
        main(["render", str(out / f"{TINY_RUN}_seed0.npz"), "-o", str(tmp_path / "x.mp4")])
    assert exit_info.value.code == 2
    one_line_error(capfd.readouterr().err, "dexterity render: error: no OpenGL context", "install-system-deps.sh")
    assert not (tmp_path / "x.mp4").exists()


@pytest.mark.render
@pytest.mark.parametrize("suffix", [".mp4", ".gif"])
@pytest.mark.parametrize("where", ["under a regular file", "a read-only folder", "a folder"])
def test_an_unwritable_video_path_is_one_line_naming_it(planned, tmp_path, capfd, where, suffix):
    import os

    from dexterity.cli import main

    blocker = tmp_path / "blocker"
    if where == "under a regular file":
        blocker.write_text("a file, not a folder")
        video, named = blocker / "videos" / f"demo{suffix}", blocker
    elif where == "a read-only folder":
        if os.geteuid() == 0:
            pytest.skip("root writes into read-only folders")
        blocker.mkdir(mode=0o555)
        video = named = blocker / f"demo{suffix}"
    else:
        video = named = tmp_path / f"demo{suffix}"
        video.mkdir()  # a folder where the file should go
    out, _ = planned
    with pytest.raises(SystemExit) as exit_info:
        main(["render", str(out / f"{TINY_RUN}_seed0.npz"), "-o", str(video), "--width", "64", "--height", "48"])
    assert exit_info.value.code == 2
    one_line_error(capfd.readouterr().err, "dexterity render: error: cannot write the video", f": {named}")


def test_every_subcommand_has_help(capsys):
    from dexterity.cli import main

    commands = (
        "envs",
        "plan",
        "replay",
        "render",
        "report",
        "evaluate",
        "bench",
        "import-scdm",
        "export-minari",
        "train",
        "rollout-policy",
        "demo",
    )
    for command in commands:
        with pytest.raises(SystemExit) as exit_:
            main([command, "--help"])
        assert exit_.value.code == 0 and "usage: dexterity " + command in capsys.readouterr().out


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


def test_import_scdm_looks_inside_the_data_root_and_takes_two_object_files(scdm_data, tmp_path):
    result = dexterity(
        "import-scdm", str(scdm_data / "prerun"), str(scdm_data / "two-object-raw"), "--out", str(tmp_path)
    )
    # the data README: 54 EggHandOver and 107 pen files in prerun/, one TwoEggCatchUnderArm file
    assert "converted 162 file(s)" in result.stdout
    counts = {folder.name: len(list(folder.glob("*.npz"))) for folder in tmp_path.iterdir()}
    assert counts == {"EggHandOver-v0": 54, "HandManipulatePenFullPaper-v0": 107, "TwoEggCatchUnderArm-v0": 1}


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
    watched = dexterity("rollout-policy", str(run), "--steps", "260")
    assert "260 steps: return" in watched.stdout
    # filmed apart and short: a software-rendered frame costs as much as a hundred unfilmed steps
    video = tmp_path / "spin.gif"
    filmed = dexterity(
        "rollout-policy", str(run), "--steps", "3", "--video", str(video), "--width", "96", "--height", "72"
    )
    assert "3 steps: return" in filmed.stdout and f"video -> {video}" in filmed.stdout
    frames = list(iio.imiter(video))
    assert len(frames) == 4 and frames[0].shape[:2] == (72, 96)  # the reset, then one frame a step


BLOCK_BUDGET = [*TINY, "--set", "population=60", "--set", "elite_frac=0.05", "--episode-steps", "8", "--no-progress"]
BLOCK_RUN = "BlockHandOver-v0_quick+elite_frac=0.05+horizon=2+iterations=2+population=60_seed0.npz"
INTERRUPTED = "dexterity {command}: interrupted; the finished work is in {out}, and the same command resumes it"
# `dexterity plan` with the planner held before step 4 until a signal ends the process: the run
# cannot finish before the signal arrives, however fast or loaded the machine
HELD_AT_STEP_4 = """
import sys, time
from dexterity.planning.planner import Planner
plan = Planner.plan
def held_at_step_4(self, snapshot, t):
    while t == 4:
        time.sleep(0.05)
    return plan(self, snapshot, t)
Planner.plan = held_at_step_4
from dexterity.cli import main
main(sys.argv[1:])
"""


@pytest.fixture(scope="module")
def uninterrupted_block(tmp_path_factory):
    from dexterity.data.demonstration import load_demonstration

    out = tmp_path_factory.mktemp("straight")
    dexterity("plan", "BlockHandOver-v0", *BLOCK_BUDGET, "--out", str(out))
    return load_demonstration(out / BLOCK_RUN)


def same_steps(a, b) -> None:
    np.testing.assert_array_equal(np.array(a.actions), np.array(b.actions))
    np.testing.assert_array_equal(np.array(a.states), np.array(b.states))
    assert a.rewards == b.rewards and a.steps == b.steps


def test_ctrl_c_in_plan_leaves_a_checkpoint_that_resumes_to_the_uninterrupted_demonstration(
    uninterrupted_block, tmp_path, ctrl_c_at_step, capsys
):
    from dexterity.cli import main
    from dexterity.data.demonstration import load_demonstration

    with ctrl_c_at_step(3, escapes=SystemExit) as caught:
        main(["plan", "BlockHandOver-v0", *BLOCK_BUDGET, "--out", str(tmp_path)])
    assert caught.value.code == 130  # 128 + SIGINT, as a shell reports a Ctrl-C'd command
    said = capsys.readouterr().err.strip().splitlines()[-1]
    assert said == INTERRUPTED.format(command="plan", out=tmp_path)  # one line, no traceback, where to resume
    assert load_demonstration(tmp_path / BLOCK_RUN).steps == 3  # steps 0, 1 and 2
    main(["plan", "BlockHandOver-v0", *BLOCK_BUDGET, "--out", str(tmp_path)])
    same_steps(load_demonstration(tmp_path / BLOCK_RUN), uninterrupted_block)


@pytest.mark.parametrize("sig", ["SIGINT", "SIGKILL"])
def test_a_signalled_plan_resumes_to_the_uninterrupted_demonstration(uninterrupted_block, tmp_path, sig):
    """A real signal, sent once the checkpoint of steps 0..3 is on disk and the run is held at step 4."""
    import signal
    import time

    from dexterity.data.demonstration import DemonstrationError, load_demonstration

    checkpoint = tmp_path / BLOCK_RUN
    command = [sys.executable, "-c", HELD_AT_STEP_4, "plan", "BlockHandOver-v0", *BLOCK_BUDGET, "--out", str(tmp_path)]

    # SIGINT as a terminal's Ctrl-C delivers it: a test suite started in the background (nohup, `&`)
    # has SIGINT ignored, the child would inherit that, and Python would then never raise
    # KeyboardInterrupt (the cause of this test's hangs beside planning runs, not starvation)
    def default_sigint() -> None:
        signal.signal(signal.SIGINT, signal.SIG_DFL)

    process = subprocess.Popen(
        command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=default_sigint
    )
    try:
        patience = 300  # a hang detector, not a timing test: the run takes some 20 s
        deadline = time.monotonic() + patience
        steps = 0
        while steps < 4:
            if process.poll() is not None:
                raise AssertionError(f"the run ended before step 4:\n{process.communicate()[1]}")
            if time.monotonic() > deadline:
                raise AssertionError(f"no checkpoint of 4 steps after {patience} s (last seen: {steps} steps)")
            time.sleep(0.05)
            try:
                steps = load_demonstration(checkpoint).steps if checkpoint.exists() else 0
            except DemonstrationError:
                pass  # written atomically, so never half-written; retried all the same
        process.send_signal(getattr(signal, sig))
        _, stderr = process.communicate(timeout=patience)  # as generous as the deadline: a starved run still exits
    finally:
        if process.poll() is None:
            process.kill()
            process.communicate()
    if sig == "SIGINT":  # caught: the user is told in one line where the finished steps wait
        assert process.returncode == 130 and "Traceback" not in stderr, stderr
        assert stderr.strip().splitlines()[-1] == INTERRUPTED.format(command="plan", out=tmp_path)
    else:  # nothing can catch a SIGKILL: the checkpoint on disk is all there is
        assert process.returncode == -signal.SIGKILL
    assert load_demonstration(checkpoint).steps == 4 < uninterrupted_block.steps == 8
    dexterity("plan", "BlockHandOver-v0", *BLOCK_BUDGET, "--out", str(tmp_path))
    same_steps(load_demonstration(checkpoint), uninterrupted_block)


@pytest.mark.parametrize(
    ("argv", "handler", "folder"),
    [
        (["train", "PenSpin-v0", "--out", "runs/mine"], "cmd_train", "runs/mine"),
        (["experiment", "ablation"], "cmd_experiment", "runs/experiments/ablation"),
        (["experiment", "penspin", "--out", "o", "--runs", "r"], "cmd_experiment", "o and r"),  # episodes elsewhere
        (["datasets", "build", "src", "--out", "d"], "cmd_datasets_build", "d"),
        (["demo"], "cmd_demo", "runs/demo"),
        (["render", "a.npz", "-o", "a.mp4"], "cmd_render", None),  # saves nothing to resume from
    ],
)
def test_ctrl_c_in_any_command_is_one_line_naming_where_it_resumes_from_and_exit_130(
    argv, handler, folder, monkeypatch, capsys
):
    from dexterity import cli

    def ctrl_c(args) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, handler, ctrl_c)
    with pytest.raises(SystemExit) as caught:
        cli.main(argv)
    said = f"dexterity {argv[0]}: interrupted" if folder is None else INTERRUPTED.format(command=argv[0], out=folder)
    assert caught.value.code == 130 and capsys.readouterr().err == said + "\n"


def test_damaged_files_and_a_run_in_use_are_one_line_and_exit_2(planned, tmp_path, capsys):
    """Whatever is wrong with a file (or whoever holds a run), the user gets one line naming it, and status 2."""
    import os

    from dexterity.cli import main
    from dexterity.files import RunLock

    out, _ = planned
    good = out / f"{TINY_RUN}_seed0.npz"
    with np.load(good, allow_pickle=False) as archive:
        arrays = {key: archive[key] for key in archive.files}
    nan_goal, objects = tmp_path / "nan_goal.npz", tmp_path / "objects.npz"
    np.savez(nan_goal, **{**arrays, "goal": np.full(arrays["goal"].shape, np.nan)})
    np.savez(objects, **{**arrays, "rewards": np.array([None, 1], dtype=object)})
    runs = tmp_path / "runs"
    runs.mkdir()
    (runs / f"{TINY_RUN}_seed0.npz").write_bytes(good.read_bytes()[:3000])
    busy = tmp_path / "busy"
    pickle_file = tmp_path / "EggHandOver-v0" / "success_1.pkl"
    pickle_file.parent.mkdir()
    pickle_file.write_bytes(b"\x80\x04\x95\x10\x00\x00")
    policy = tmp_path / "policy.pt"
    policy.write_bytes(b"PK\x03\x04 half a policy")
    plan = ["plan", "EggHandOver-v0", *TINY, "--episode-steps", "3", "--no-progress"]
    cases = [
        (["replay", str(nan_goal)], [f"{nan_goal}: goal holds NaN or inf"]),
        (["evaluate", str(objects)], [str(objects), "Object arrays cannot be loaded when allow_pickle=False"]),
        ([*plan, "--out", str(runs)], [TINY_RUN, "truncated or corrupt", "the run cannot resume from it"]),
        ([*plan, "--out", str(busy)], [f"is in use by process {os.getpid()}", f"{TINY_RUN}_seed0.npz.lock"]),
        (["import-scdm", str(pickle_file), "--out", str(tmp_path / "c")], [str(pickle_file), "truncated or corrupt"]),
        (["rollout-policy", str(policy)], [f"{policy}: not a readable checkpoint (truncated or corrupt?)"]),
    ]
    with RunLock(busy / f"{TINY_RUN}_seed0.npz"):
        for args, needles in cases:
            with pytest.raises(SystemExit) as exit_:
                main(args)
            assert exit_.value.code == 2, args
            one_line_error(capsys.readouterr().err, f"dexterity {args[0]}: error: ", *needles)


def test_train_on_a_damaged_checkpoint_is_one_line_saying_the_run_must_start_again(tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    from dexterity.cli import main

    run = tmp_path / "td3"
    run.mkdir()
    (run / "checkpoint.pt").write_bytes(b"\x00" * 100)
    with pytest.raises(SystemExit) as exit_:
        main(["train", "PenSpin-v0", "--preset", "td3-only", "--steps", "10", "--out", str(run)])
    assert exit_.value.code == 2
    one_line_error(
        capsys.readouterr().err,
        f"dexterity train: error: {run}/checkpoint.pt: not a readable checkpoint",
        "the run cannot resume (checkpoint.pt is the only checkpoint a run keeps)",
    )


def test_a_second_plan_process_on_a_run_in_use_refuses_naming_the_first(tmp_path):
    """A real second process: this one holds the run's lock, `dexterity plan` pointed at the same file refuses."""
    import os

    from dexterity.files import RunLock

    run = tmp_path / f"{TINY_RUN}_seed0.npz"
    with RunLock(run):
        result = dexterity("plan", "EggHandOver-v0", *TINY, "--episode-steps", "3", "--out", str(tmp_path), check=False)
    assert result.returncode == 2
    one_line_error(result, f"{run} is in use by process {os.getpid()}", "wait for it to finish")
    assert not run.exists() and not list(tmp_path.iterdir())


@pytest.mark.render
def test_demo_plans_films_and_names_the_video_after_its_run(tmp_path, monkeypatch, capsys):
    from dexterity import cli
    from dexterity.planning.config import PRESETS, preset

    tiny = preset("paper", horizon=2, iterations=1, population=20, elite_frac=0.1, name="demo-test")
    monkeypatch.setitem(PRESETS, "demo-test", tiny)
    monkeypatch.setattr(cli, "DEMO_PRESET", "demo-test")
    cli.main(["demo", "--out", str(tmp_path), "--no-progress", "--width", "96", "--height", "72"])
    video = tmp_path / "EggHandOver-v0_demo-test_seed0.mp4"
    assert (tmp_path / "EggHandOver-v0_demo-test_seed0.npz").is_file()
    frames = list(iio.imiter(video))
    assert len(frames) == 51 and frames[0].shape[:2] == (72, 96)  # the reset and the 50 steps, at the size asked
    assert f"video -> {video}" in capsys.readouterr().out


def test_an_unknown_gl_backend_is_named_with_the_values_that_work():
    environment = {**os.environ, "MUJOCO_GL": "openg1"}
    result = subprocess.run(
        [sys.executable, "-m", "dexterity.cli", "envs"], capture_output=True, text=True, timeout=300, env=environment
    )
    assert result.returncode != 0
    last = result.stderr.strip().splitlines()[-1]
    assert "MUJOCO_GL='openg1' is not an OpenGL backend" in last
    assert "egl, osmesa" in last and "unset it" in last
