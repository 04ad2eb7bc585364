"""band_causes.py: the mover that hits in the band and what the beams saw of it, checked against stepped envs."""

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from envs import UavGridEnv
from envs.config import FORWARD

SCRIPT = Path(__file__).parent.parent / "benchmarks" / "band_causes.py"
sys.path.insert(0, str(SCRIPT.parent))
from band_causes import entering, first_seen  # noqa: E402

# The UAV starts at S heading east (2) at speed 1, so its landing cell is the next one east.
HEAD_ON = """
.......
.......
.......
.S.<...
.......
"""  # the mover, two cells ahead heading west, is what the forward beam reads: a band state, hit head-on
FROM_THE_SIDE = """
.......
.......
..v....
.S.#...
.......
"""  # the forward beam reads the obstacle two cells ahead; the mover steps south into the landing cell


@pytest.mark.parametrize(("grid", "seen_by"), [(HEAD_ON, {0}), (FROM_THE_SIDE, {-1})])
def test_the_entering_mover_is_the_one_that_hits_and_the_beams_that_saw_it_are_named(grid, seen_by):
    env = UavGridEnv(grid=grid, beams=3, speed_control=True)
    obs, info = env.reset(seed=0, options={"heading": 2, "speed": 1})
    assert obs[env.config.window - 1] == 2  # the band: the latest reading is the speed + 1
    row, col = info["position"]
    movers = env.movers
    _, _, _, _, stepped = env.step(FORWARD)
    assert stepped["collision"] and stepped["collision_cause"] == "mover"
    assert entering(movers, (row, col + 1)) == [0]
    assert entering(movers, (row, col + 2)) == []
    seen = first_seen(env.grid, movers, row, col, 2, [0, -1, 1], env.config.max_range)
    assert {offset for offset, k in seen.items() if k == 0} == seen_by


def test_a_mover_behind_another_is_not_seen_and_a_wall_hides_nothing_it_does_not_reach():
    grid = np.zeros((5, 9), dtype=bool)
    movers = [(2, 6, 6), (2, 4, 6)]  # both on the forward ray from (2, 1) heading east; mover 1 is nearer
    assert first_seen(grid, movers, 2, 1, 2, [0, -1, 1], 20) == {0: 1, -1: None, 1: None}
    grid[2, 3] = True  # a wall in front of both
    assert first_seen(grid, movers, 2, 1, 2, [0], 20) == {0: None}


@pytest.mark.slow
def test_quick_run(tmp_path, assert_claimed):
    command = [sys.executable, str(SCRIPT), "--quick", "--out", str(tmp_path)]
    subprocess.run(command, check=True, capture_output=True)
    assert_claimed(tmp_path, SCRIPT)
    with open(tmp_path / "collisions.csv") as file:
        rows = list(csv.DictReader(file))
    assert rows and {row["cause"] for row in rows} == {"mover"}
    for row in rows:  # what one beam sees now, the window and three beams can only add to
        assert int(row["ahead"]) <= int(row["forward_beam_in_window"]) <= int(row["any_beam_in_window"])
        assert int(row["ahead"]) <= int(row["any_beam_now"]) <= int(row["any_beam_in_window"])
    assert "| uniform | 1 |" in (tmp_path / "summary.md").read_text()
    assert any((tmp_path / "tensorboard").iterdir())
    again = subprocess.run(command, capture_output=True, text=True)
    assert again.returncode != 0 and "holds an earlier run" in again.stderr
    # Without movers nothing collides in the band: the table is its header alone.
    still = tmp_path / "still"
    subprocess.run([*command[:-1], str(still), "--movers", "0"], check=True, capture_output=True)
    with open(still / "collisions.csv") as file:
        assert next(csv.reader(file))[:2] == ["behaviour", "seed"] and not list(file)
