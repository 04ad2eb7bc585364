"""side_tie.py's held-out maps and its smoke run."""

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

SCRIPT = Path(__file__).parent.parent / "benchmarks" / "side_tie.py"
sys.path.insert(0, str(SCRIPT.parent))

from common import path_ratios  # noqa: E402
from side_tie import HELD_OUT_MAPS  # noqa: E402

import envs  # noqa: E402
from envs.goals import shortest_path_length  # noqa: E402
from envs.maps import parse_grid  # noqa: E402


@pytest.mark.parametrize("name", sorted(HELD_OUT_MAPS))
def test_each_held_out_map_is_a_new_concave_map_with_its_goal_reachable(name):
    grid, start = parse_grid(HELD_OUT_MAPS[name])
    assert grid.shape == (25, 25) and start is not None
    assert all(not np.array_equal(grid, parse_grid(envs.GOAL_MAPS[m])[0]) for m in envs.GOAL_MAPS)
    env = envs.UavGridEnv(grid=HELD_OUT_MAPS[name])
    goal = tuple(env.reset(seed=0)[1]["goal"])
    assert np.isfinite(shortest_path_length(env.unwrapped.grid, start, goal))


def test_the_rooms_door_and_the_us_opening_moved_where_the_docstring_says():
    room = parse_grid(HELD_OUT_MAPS["room_door_left"])[0]
    assert not room[21, 5:8].any() and room[21, 8:21].all() and room[21, 4]
    side = parse_grid(HELD_OUT_MAPS["room_door_side"])[0]
    assert room[21, 11:14].all() and not side[12:15, 21].any() and side[21, 4:21].all()
    east = parse_grid(HELD_OUT_MAPS["u_east"])[0]
    assert not east[9:16, 7:20].any() and east[7:18, 5].all() and not east[9:16, 19].any()


def test_a_failure_is_infinitely_long():
    rows = [{"success": 1, "path_ratio": 1.25}, {"success": 0, "path_ratio": float("nan")}]
    assert path_ratios(rows).tolist() == [1.25, np.inf]


@pytest.mark.slow
def test_the_smoke_run_flies_both_ties_on_every_set(tmp_path, assert_claimed, tensorboard_tags):
    out = tmp_path / "tie"
    run = [sys.executable, str(SCRIPT), "--quick", "--beams", "7", "--out", str(out)]
    result = subprocess.run(run, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert_claimed(out, SCRIPT)
    with open(out / "episodes.csv", newline="") as file:
        rows = list(csv.DictReader(file))
    sets = ["random", *envs.CONCAVE_GOAL_MAPS, *HELD_OUT_MAPS]
    assert [(r["side_tie"], r["set"]) for r in rows] == [
        (t, s) for t in ("longer", "shorter") for s in sets for _ in range(3)
    ]
    summary = (out / "summary.md").read_text()
    assert "| 7 | room_door_left | held_out | 3 | shorter |" in summary and "Measured on" in summary
    tags = {
        f"eval/7_beams/{s}/{t}/{k}"
        for s in sets
        for t in ("longer", "shorter")
        for k in ("median_path_ratio", "success_rate")
    }
    assert tensorboard_tags(out) == tags
    again = subprocess.run(run, capture_output=True, text=True)
    assert again.returncode != 0 and "--overwrite" in again.stderr  # a result that exists is kept
