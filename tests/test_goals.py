"""Goal mode of the UAV grid: bearings, arrival, random goals, and what stays unchanged without a goal."""

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from stable_baselines3 import PPO
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from envs import FORWARD, LEFT, RIGHT, UavGridEnv, UavGridVecEnv
from envs.goals import reachable
from envs.maps import marked_goal, parse_grid
from envs.physics import HEADINGS

CORRIDOR = """
.........
.S.....G.
.........
"""

# The right-hand 3 x 3 pocket is walled off: no goal may be drawn inside it.
POCKET = """
...........#...
...........#...
...........#...
...........####
...............
...............
"""


@pytest.mark.parametrize(
    "kwargs",
    [
        {"goal": "random"},
        {"goal": "random", "randomize_map": True, "speed_control": True},
        {"goal": (0, 0), "observation": "reading"},
        {"grid": CORRIDOR},
    ],
)
def test_goal_envs_pass_both_checkers(kwargs):
    check_env(UavGridEnv(**kwargs), skip_render_check=True)
    sb3_check_env(UavGridEnv(**kwargs))


def test_goal_mode_is_off_by_default():
    env = UavGridEnv()
    obs, info = env.reset(seed=0)
    assert env.observation_space.shape == (4,)
    assert "is_success" not in info and "goal" not in info
    assert env.step(FORWARD)[1] == 1.0  # the collision task's forward reward is unchanged


def test_goal_adds_bearing_and_distance_after_the_event():
    env = UavGridEnv(grid=CORRIDOR, start_heading=2)
    obs, info = env.reset()
    assert info["goal"] == (1, 7) and env.observation_space.shape == (6,)
    reading = info["distance"]
    np.testing.assert_array_equal(obs, [reading, reading, reading, 1, 0, 6])


@settings(max_examples=60, deadline=None)
@given(
    start=st.tuples(st.integers(0, 8), st.integers(0, 8)),
    goal=st.tuples(st.integers(0, 8), st.integers(0, 8)),
    heading=st.integers(0, 7),
)
def test_turning_by_the_bearing_faces_the_goal(start, goal, heading):
    assume(start != goal)
    env = UavGridEnv(grid=np.zeros((9, 9), dtype=bool), start=start, goal=goal, start_heading=heading)
    obs, info = env.reset()
    bearing = int(obs[-2])
    assert -3 <= bearing <= 4
    for _ in range(abs(bearing)):
        obs, _, _, _, info = env.step(RIGHT if bearing > 0 else LEFT)
    assert obs[-2] == 0
    # Facing the goal: of the 8 headings, this one points within half a turn step (22.5 degrees) of the goal's
    # direction, and a forward move brings the UAV nearer.
    d_row, d_col = HEADINGS[info["heading"]]
    to_goal = np.subtract(goal, start)
    cosine = (d_row * to_goal[0] + d_col * to_goal[1]) / (np.hypot(d_row, d_col) * np.hypot(*to_goal))
    assert cosine >= np.cos(np.radians(22.5)) - 1e-9
    ahead = env.step(FORWARD)[0]
    assert ahead[-1] < obs[-1]


def test_a_fast_move_over_the_goal_stops_on_it_and_succeeds():
    env = UavGridEnv(grid=CORRIDOR, start_heading=2, start_speed=3, goal_reward=10.0, progress_reward=1.0)
    env.reset()
    obs, reward, terminated, truncated, info = env.step(FORWARD)  # (1, 1) -> (1, 4)
    assert (reward, terminated, info["is_success"], info["position"]) == (3.0, False, False, (1, 4))
    obs, reward, terminated, truncated, info = env.step(FORWARD)  # would go to (1, 7) and beyond: stops on it
    assert info["position"] == (1, 7) and info["is_success"] and terminated and not truncated
    assert reward == pytest.approx(3.0 + 10.0)
    assert obs[-1] == 0


def test_a_collision_in_goal_mode_is_no_success():
    env = UavGridEnv(grid=CORRIDOR, start_heading=6, start_speed=1)
    env.reset()
    _, reward, terminated, _, info = env.step(FORWARD)  # (1, 1) -> (1, 0)
    _, reward, terminated, _, info = env.step(FORWARD)  # the wall
    assert info["collision"] and terminated and not info["is_success"] and reward == -10.0


def test_random_goals_are_reachable_far_enough_and_seeded():
    grid, start = parse_grid(POCKET)[0], (4, 1)
    env = UavGridEnv(grid=POCKET, start=start, goal="random", goal_min_distance=5)
    pocket = {(r, c) for r in range(3) for c in range(12, 15)}
    goals = [env.reset(seed=seed)[1]["goal"] for seed in range(200)]
    assert not pocket & set(goals)
    assert all(np.hypot(r - start[0], c - start[1]) >= 5 for r, c in goals)
    assert goals == [env.reset(seed=seed)[1]["goal"] for seed in range(200)]
    assert len(set(goals)) > 20
    mask = reachable(grid, start)
    assert not mask[0, 12] and mask[5, 14]


def test_reachable_matches_flights_at_speed_one():
    """Every cell the mask calls reachable is reached by flying there; every other free cell is not."""
    grid, start = parse_grid(POCKET)[0], (4, 1)
    mask = reachable(grid, start)
    env = UavGridEnv(grid=POCKET, start=start)
    visited = {start}
    frontier = [start]
    while frontier:
        cell = frontier.pop()
        for heading in range(8):
            env.reset(options={"start": cell, "heading": heading})
            info = env.step(FORWARD)[4]
            if not info["collision"] and info["position"] not in visited:
                visited.add(info["position"])
                frontier.append(info["position"])
    assert visited == {tuple(int(v) for v in c) for c in np.argwhere(mask)}


def test_ascii_goal_marker_and_reset_option():
    assert marked_goal(CORRIDOR) == (1, 7)
    env = UavGridEnv(grid=CORRIDOR)
    assert env.reset(options={"goal": (0, 0)})[1]["goal"] == (0, 0)
    assert env.reset()[1]["goal"] == (1, 7)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"grid": CORRIDOR.replace("G", "#"), "goal": (1, 7)}, "goal must be a free cell"),
        ({"goal": (30, 1)}, "goal must be inside the 25 x 25 grid"),
        ({"goal": "anywhere"}, "goal must be a \\(row, col\\) cell, 'random' or None"),
        ({"grid": CORRIDOR + "G........"}, "at most one goal"),
    ],
)
def test_bad_goals_are_named(kwargs, message):
    with pytest.raises(ValueError, match=message):
        UavGridEnv(**kwargs).reset()


def test_goal_option_needs_goal_mode_and_the_batched_env_refuses_goals():
    with pytest.raises(ValueError, match="goal needs an env in goal mode"):
        UavGridEnv().reset(options={"goal": (0, 0)})
    with pytest.raises(ValueError, match="goal must be None for UavGridVecEnv"):
        UavGridVecEnv(2, goal="random")
    with pytest.raises(ValueError, match="goal_min_distance"):
        UavGridEnv(grid=CORRIDOR, goal="random", goal_min_distance=50).reset()


def test_sb3_counts_arrivals_as_success():
    env = UavGridEnv(grid="....\n.SG.\n....", start_heading=2)  # one forward move from the goal
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=32, seed=0)
    model.learn(64)
    assert len(model.ep_success_buffer) > 0 and any(model.ep_success_buffer)
