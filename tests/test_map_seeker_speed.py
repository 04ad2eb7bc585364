"""map_seeker_speed.py's mazes, its planning timer and its smoke run."""

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

SCRIPT = Path(__file__).parent.parent / "benchmarks" / "map_seeker_speed.py"
sys.path.insert(0, str(SCRIPT.parent))

from map_seeker_speed import AGENTS, PlanningTimer, maze  # noqa: E402

from envs.goals import reachable  # noqa: E402
from sb3_adverse.occupancy import Frame  # noqa: E402


@pytest.mark.parametrize("size", [5, 15, 41])
def test_a_maze_is_perfect_one_way_between_any_two_cells(size):
    grid = maze(size, np.random.default_rng(size))
    free = ~grid
    assert grid[0].all() and grid[-1].all() and grid[:, 0].all() and grid[:, -1].all()  # walled round
    assert free[1::2, 1::2].all()  # every cell of odd row and column is a cell of the maze
    assert reachable(grid, (1, 1))[free].all()  # one piece
    # A tree: one opened wall fewer than cells, so there is exactly one way between any two of them.
    cells = free[1::2, 1::2].sum()
    opened = free[1::2, 2:-1:2].sum() + free[2:-1:2, 1::2].sum()
    assert opened == cells - 1 and free.sum() == cells + opened
    assert not free[2::2, 2::2].any()  # no diagonal gaps: corridors are one cell wide


def test_a_maze_is_the_same_for_the_same_seed_and_an_even_side_is_refused():
    assert (maze(21, np.random.default_rng(3)) == maze(21, np.random.default_rng(3))).all()
    assert (maze(21, np.random.default_rng(3)) != maze(21, np.random.default_rng(4))).any()
    with pytest.raises(ValueError, match="size must be odd"):
        maze(20, np.random.default_rng(0))


def test_the_planning_timer_counts_the_calls_and_puts_the_planner_back():
    frame = Frame(0, 4)
    frame.goals = np.array([[0, 4]])
    plan = Frame.distances
    with PlanningTimer() as timer:
        field = frame.distances(0, None).field
        frame.distances(0, None)
    assert Frame.distances is plan and timer.calls == 2 and timer.seconds > 0
    assert np.array_equal(field, frame.distances(0, None).field)  # timed, the plan is the same


@pytest.mark.slow
def test_the_smoke_run_flies_both_agents(tmp_path, assert_claimed, tensorboard_tags):
    out = tmp_path / "mss"
    run = [sys.executable, str(SCRIPT), "--quick", "--out", str(out)]
    result = subprocess.run(run, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert_claimed(out, SCRIPT)
    with open(out / "flights.csv", newline="") as file:
        rows = list(csv.DictReader(file))
    assert [(r["size"], r["agent"]) for r in rows] == [("15", agent) for agent in AGENTS]
    assert int(rows[0]["planning_calls"]) > 0 and rows[1]["planning_calls"] == "0"  # BugSeeker plans nothing
    assert "| 15 | 97 | map_seeker |" in (out / "summary.md").read_text()
    keys = ("ms_per_step", "planning_share", "steps", "path_ratio")
    assert tensorboard_tags(out) == {f"eval/{agent}/{key}" for agent in AGENTS for key in keys}
    again = subprocess.run(run, capture_output=True, text=True)
    assert again.returncode != 0 and "--overwrite" in again.stderr  # a result that exists is kept
