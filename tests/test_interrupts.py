"""Ctrl-C in an experiment script: one line naming the folder the same command resumes from, exit 130."""

from __future__ import annotations

import pytest


def ctrl_c(*args, **kwargs) -> None:
    raise KeyboardInterrupt


@pytest.mark.parametrize(
    ("name", "planner", "needs", "argv"),
    [
        ("frontier_experiment", "run_frontier", None, ["--methods", "icem", "--budgets", "5e5", "--seeds", "1"]),
        ("ablation_experiment", "plan_runs", "ray", ["--seeds", "1", "--episode-steps", "3"]),
        ("tail_experiment", "map_runs", None, ["--episodes", "{results}/E_seed0.npz", "--arms", "horizon=2"]),
        ("penspin_experiment", "run", "torch", ["--total-steps", "360", "--seeds", "1"]),
    ],
)
def test_ctrl_c_in_a_script_is_one_line_naming_where_it_resumes_from_and_exit_130(
    name, planner, needs, argv, tmp_path, monkeypatch, load_script, capsys
):
    if needs:
        pytest.importorskip(needs)
    script = load_script(name)
    (tmp_path / "E_seed0.npz").touch()  # an episode for the tail script to find; it is never read
    monkeypatch.setattr(script, planner, ctrl_c)
    with pytest.raises(SystemExit) as caught:
        script.main(["--results", str(tmp_path), *(arg.format(results=tmp_path) for arg in argv)])
    said = capsys.readouterr().err.splitlines()[-1]
    assert caught.value.code == 130
    assert said == f"{name}: interrupted; the finished work is in {tmp_path}, and the same command resumes it"
