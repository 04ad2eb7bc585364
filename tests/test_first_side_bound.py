"""first_side_bound.py's evaluation tools (BugSeeker with its first way out forced, the better of two sides) and
its smoke run."""

import csv
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

SCRIPT = Path(__file__).parent.parent / "benchmarks" / "first_side_bound.py"
sys.path.insert(0, str(SCRIPT.parent))

from first_side_bound import FLOWN, MODES, forced_first_side, ratios  # noqa: E402

from envs import FORWARD, LEFT, RIGHT  # noqa: E402
from sb3_adverse import BugSeeker  # noqa: E402
from sb3_adverse.agents import FOLLOW, GO  # noqa: E402

SINCE = 4  # BugSeeker's state: forward moves since leaving a boundary


def obs3(ahead, left, right, bearing=0, distance=10):
    """A goal-mode observation of beams=3 at speed 1: ahead's window, speed, left's window, right's window, goal."""
    return np.array([[*ahead, 1, *left, *right, bearing, distance]], dtype=np.float32)


ONLY_RIGHT_FREE = obs3((1, 1, 1), (1, 1, 1), (9, 9, 9))
HEAD_ON = obs3((1, 1, 1), (1, 1, 1), (1, 1, 1))


def test_the_first_way_out_is_forced_and_the_next_one_is_the_seekers(trained_learner):
    assert BugSeeker(trained_learner, speed_control=False).predict(ONLY_RIGHT_FREE)[0].tolist() == [RIGHT]
    seeker = forced_first_side(trained_learner, LEFT, speed_control=False)
    action, state = seeker.predict(ONLY_RIGHT_FREE, None, np.array([True]))
    assert action.tolist() == [LEFT] and state[0].tolist() == [FOLLOW]
    state[0][:], state[SINCE][:] = GO, 100  # back to the goal long since: the next collision moment is a new one
    assert seeker.predict(ONLY_RIGHT_FREE, state, np.array([False]))[0].tolist() == [RIGHT]
    # A new episode is forced again.
    assert seeker.predict(ONLY_RIGHT_FREE, state, np.array([True]))[0].tolist() == [LEFT]


def test_a_batch_forces_each_env_at_its_own_first_collision_moment(trained_learner):
    seeker = forced_first_side(trained_learner, RIGHT, speed_control=False)
    only_left_free = obs3((1, 1, 1), (9, 9, 9), (1, 1, 1))
    free_ahead = obs3((9, 9, 9), (9, 9, 9), (9, 9, 9))
    actions, state = seeker.predict(np.concatenate([only_left_free, free_ahead]), None, np.array([True, True]))
    assert actions.tolist() == [RIGHT, FORWARD]  # env 0 forced, env 1 flies on
    state[0][0], state[SINCE][0] = GO, 100
    actions, state = seeker.predict(np.concatenate([only_left_free, only_left_free]), state, np.array([False, False]))
    assert actions.tolist() == [LEFT, RIGHT]  # env 0's second collision moment is its own; env 1's first is forced


def test_without_a_rotation_it_is_bugseeker_itself_and_with_one_beam_it_does_not_look_both_ways(trained_learner):
    plain = forced_first_side(trained_learner, None, speed_control=False)
    assert type(plain) is BugSeeker and plain.predict(HEAD_ON)[0].tolist() == [RIGHT]
    one_beam = np.array([[1, 1, 1, 1, 0, 10]], dtype=np.float32)
    assert BugSeeker(trained_learner, speed_control=False).predict(one_beam)[0].tolist() == [RIGHT]  # the look
    forced = forced_first_side(trained_learner, LEFT, speed_control=False)
    action, state = forced.predict(one_beam, None, np.array([True]))
    assert action.tolist() == [LEFT] and state[0].tolist() == [FOLLOW] and not forced.look_both_ways


def test_the_best_of_two_is_the_shorter_side_per_start_and_a_failure_is_infinitely_long():
    rows = [
        {"mode": mode, "episode": i, "success": ok, "path_ratio": ratio}
        for mode, results in {
            "first_left": [(1, 1.2), (0, math.nan), (1, 2.0)],
            "first_right": [(1, 1.5), (1, 1.7), (0, math.nan)],
            "seeker": [(1, 1.5), (1, 1.7), (1, 2.0)],
        }.items()
        for i, (ok, ratio) in reversed(list(enumerate(results)))  # out of order: sorted by episode
    ]
    assert ratios(rows, "first_left").tolist() == [1.2, math.inf, 2.0]
    assert ratios(rows, "best_of_two").tolist() == [1.2, 1.7, 2.0]


@pytest.mark.slow
def test_the_smoke_run_flies_each_start_in_every_mode(tmp_path, assert_claimed, tensorboard_tags):
    out = tmp_path / "fsb"
    run = [sys.executable, str(SCRIPT), "--quick", "--beams", "3", "--maps", "room_one_door", "--out", str(out)]
    result = subprocess.run(run, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert_claimed(out, SCRIPT)
    with open(out / "episodes.csv", newline="") as file:
        rows = list(csv.DictReader(file))
    assert [r["mode"] for r in rows] == [mode for mode in FLOWN for _ in range(3)]
    starts = [(r["start"], r["heading"]) for r in rows]
    assert starts[:3] == starts[3:6] == starts[6:]  # the same three starts in each mode
    summary = (out / "summary.md").read_text()
    assert "| 3 | room_one_door | 3 |" in summary and "Measured on" in summary
    assert tensorboard_tags(out) == {f"eval/3_beams/room_one_door/{mode}/median_path_ratio" for mode in MODES}
    again = subprocess.run(run, capture_output=True, text=True)
    assert again.returncode != 0 and "--overwrite" in again.stderr  # a result that exists is kept
