"""seen_mover_bound.py's evaluation tools (a world of some movers, the veto of what was seen) and its smoke run."""

import copy
import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

SCRIPT = Path(__file__).parent.parent / "benchmarks" / "seen_mover_bound.py"
sys.path.insert(0, str(SCRIPT.parent))

from seen_mover_bound import SeenVeto, modes, world_seeing  # noqa: E402

import envs  # noqa: E402
from envs import FORWARD, LEFT, SLOWER  # noqa: E402

# The UAV at (6, 4) heading north with one beam: mover 0 straight ahead (heading south, the beam reads 5), mover 1
# down and to the left (heading north), on no beam.
AHEAD_AND_ASIDE = """
.........
....v....
.........
.........
.........
.........
....S....
.........
.^.......
"""


class Always:
    """An agent that always asks for ``action``."""

    def __init__(self, action: int) -> None:
        self.action = action

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return np.array([self.action]), state


def cornered():
    # mover_foresight_bound's test state: on the top row facing out of the map among 8 movers, after waiting 7
    # steps a mover is about to enter the UAV's cell whatever it does.
    env = envs.UavGridEnv(grid=envs.DEFAULT_MAP, start=(0, 12), movers=8, speed_control=True)
    env.reset(seed=5)
    for _ in range(7):
        env.step(SLOWER)
    return env


def test_a_world_of_every_mover_steps_as_the_env_and_one_of_none_holds_only_the_map():
    env = cornered()
    movers = env.unwrapped.movers
    assert envs.action_outcomes(env).all()
    every, none = world_seeing(env, range(len(movers))), world_seeing(env, [])
    assert every.movers == movers and none.movers == []
    assert envs.action_outcomes(every).all()
    assert envs.action_outcomes(none).tolist() == [True, False, False, False, False]  # only the map's edge ahead
    for action in (FORWARD, LEFT, SLOWER):
        mine, theirs = copy.deepcopy(every).step(action), copy.deepcopy(env).step(action)
        assert np.array_equal(mine[0], theirs[0]) and mine[1:4] == theirs[1:4]
        assert mine[4]["collision_cause"] == theirs[4]["collision_cause"]
    assert env.unwrapped.movers == movers  # the copies left the env as it was


def test_a_world_of_some_movers_keeps_them_where_they_are_in_their_order():
    env = cornered()
    movers = env.unwrapped.movers
    assert world_seeing(env, [5, 1]).movers == [movers[1], movers[5]]


def test_the_veto_knows_a_mover_once_a_beam_showed_it_and_every_one_when_told_all():
    env = envs.UavGridEnv(grid=AHEAD_AND_ASIDE, beams=1)
    obs, _ = env.reset(seed=0)
    ever, window, every = (SeenVeto(Always(LEFT), env, 1, seeing) for seeing in ("ever", 3, "all"))
    for veto in (ever, window, every):
        action, _ = veto.predict(obs[None], None, np.ones(1, dtype=bool))
        assert action.tolist() == [LEFT] and veto.vetoes == 0  # nothing can hit a rotation yet
    assert ever.last_seen == window.last_seen == {0: 0}
    assert every._known() == [0, 1]
    env.step(LEFT)  # facing north-west: the beam no longer shows mover 0
    assert ever._known() == [0]
    ever.step = window.step = 3  # three observations later
    assert ever._known() == [0] and window._known() == []


@pytest.mark.slow
def test_the_smoke_run_writes_a_row_per_mode(tmp_path, assert_claimed, tensorboard_tags):
    out = tmp_path / "smb"
    result = subprocess.run(
        [sys.executable, str(SCRIPT), "--quick", "--within", "3", "5", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr
    assert_claimed(out, SCRIPT)
    with open(out / "runs.csv", newline="") as file:
        rows = list(csv.DictReader(file))
    assert (
        [r["mode"] for r in rows]
        == modes([3, 5])
        == ["seeker", "veto_all", "veto_seen_ever", "veto_seen_3", "veto_seen_5"]
    )
    assert all(int(r["episodes"]) == 3 for r in rows)
    assert rows[0]["vetoes"] == "0"  # the seeker flies without a veto
    keys = ("success_rate", "crashes_per_episode")
    assert tensorboard_tags(out) == {f"eval/{r['mode']}/{key}" for r in rows for key in keys}
    assert "Measured on" in (out / "summary.md").read_text()
    again = subprocess.run([sys.executable, str(SCRIPT), "--quick", "--out", str(out)], capture_output=True, text=True)
    assert again.returncode != 0 and "--overwrite" in again.stderr  # a result that exists is kept
