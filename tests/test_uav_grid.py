import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import envs
from envs import UavGridEnv, UavGridVecEnv, parse_grid
from envs.config import has_speed_actions
from envs.maps import marked_goal

CORRIDOR = "S....#"  # facing east (heading 2) the wall is 5 cells ahead


@pytest.mark.parametrize(
    "kwargs", [{}, {"speed_control": True}, {"observation": "reading"}, {"randomize_map": True}, {"grid": CORRIDOR}]
)
def test_passes_both_env_checkers(kwargs):
    sb3_check_env(UavGridEnv(**kwargs))
    gym_check_env(UavGridEnv(**kwargs))


def test_registered_and_made_through_gymnasium():
    env = gym.make("UavGrid-v0", render_mode="rgb_array", speed_control=True)
    obs, info = env.reset(seed=0)
    assert env.observation_space.shape == (4,) and env.action_space.n == 5
    assert obs in env.observation_space
    image = env.render()
    assert image.shape == (25 * 16, 25 * 16, 3) and image.dtype == np.uint8


def test_speed_actions_are_those_of_speed_control():
    assert has_speed_actions(UavGridEnv(speed_control=True).action_space)
    assert not has_speed_actions(UavGridEnv().action_space)
    assert not has_speed_actions(gym.spaces.Box(0.0, 1.0, (5,)))


def test_spaces_and_first_observation():
    env = UavGridEnv(grid=CORRIDOR, start_heading=2)
    obs, info = env.reset()
    assert obs.tolist() == [5.0, 5.0, 5.0, 1.0] and obs.dtype == np.float32
    assert info == {"collision": False, "distance": 5, "position": (0, 0), "heading": 2, "speed": 1, "movements": 0}
    assert env.observation_space.low.tolist() == [1, 1, 1, 1]
    assert env.observation_space.high.tolist() == [20, 20, 20, 3]
    reading_env = UavGridEnv(grid=CORRIDOR, start_heading=2, observation="reading")
    assert reading_env.reset()[0].tolist() == [5.0, 1.0]


def test_a_flight_down_the_corridor():
    env = UavGridEnv(grid=CORRIDOR, start_heading=2, collision_penalty=7.0, forward_reward=0.5)
    env.reset(options={"speed": 2})
    obs, reward, terminated, truncated, info = env.step(envs.FORWARD)
    assert (obs.tolist(), reward, terminated, info["position"]) == ([5, 5, 3, 2], 0.5, False, (0, 2))
    obs, reward, terminated, truncated, info = env.step(envs.FORWARD)  # 3 ahead, speed 2: lands next to it
    assert (obs.tolist(), reward, terminated, info["position"]) == ([5, 3, 1, 2], 0.5, False, (0, 4))
    obs, reward, terminated, truncated, info = env.step(envs.FORWARD)
    assert (reward, terminated, truncated, info["collision"], info["position"]) == (-7.0, True, False, True, (0, 4))
    assert info["movements"] == 3


def test_rotations_and_speed_changes_never_collide():
    env = UavGridEnv(grid="S#\n#.", speed_control=True, max_speed=2)
    env.reset()
    for action, heading, speed in [(2, 1, 1), (2, 2, 1), (1, 1, 1), (3, 1, 2), (3, 1, 2), (4, 1, 1), (4, 1, 1)]:
        _, reward, terminated, _, info = env.step(action)
        assert (reward, terminated, info["heading"], info["speed"]) == (0.0, False, heading, speed)
    # Heading 1 (north-east) leaves the grid at once.
    assert env.step(0)[2] is True


def test_truncation():
    env = UavGridEnv(grid=CORRIDOR, max_episode_steps=3)
    env.reset()
    results = [env.step(1)[2:4] for _ in range(3)]
    assert results == [(False, False), (False, False), (False, True)]


def test_map_is_kept_across_resets_unless_randomized():
    env = UavGridEnv()
    env.reset(seed=3)
    first = env.grid.copy()
    env.reset()
    assert np.array_equal(env.grid, first)
    env.reset(seed=4)
    assert np.array_equal(env.grid, first)
    randomized = UavGridEnv(randomize_map=True)
    randomized.reset(seed=3)
    assert np.array_equal(randomized.grid, first)
    randomized.reset()
    assert not np.array_equal(randomized.grid, first)


def test_same_seed_same_map_and_trajectory():
    def flight(seed):
        env = UavGridEnv(speed_control=True)
        obs, _ = env.reset(seed=seed)
        observations = [obs.tolist()]
        for action in np.random.default_rng(seed).integers(0, 5, 300):
            obs, _, terminated, truncated, _ = env.step(int(action))
            observations.append(obs.tolist())
            if terminated or truncated:  # stepping on would raise: the episode has ended
                observations.append(env.reset()[0].tolist())
        return env.grid.copy(), observations

    assert flight(1)[0].tolist() == flight(1)[0].tolist()
    assert flight(1)[1] == flight(1)[1]
    assert not np.array_equal(flight(1)[0], flight(2)[0])


@pytest.mark.parametrize("kwargs", [{"goal": "random"}, {"movers": 3, "sensor_noise": 0.3, "speed_control": True}])
def test_the_same_seed_repeats_the_episode_on_the_same_env_that_keeps_its_drawn_map(kwargs):
    """The first reset draws the map from the env's RNG and the later ones keep it; a reseeded one draws it again
    (and drops it), so that the goal, the movers and the noise come from the same point of the RNG."""

    def episode(env, seed):
        obs, info = env.reset(seed=seed)
        steps = [obs.tolist(), info.get("goal")]
        for action in np.random.default_rng(0).integers(0, env.action_space.n, 30):
            obs, _, terminated, truncated, _ = env.step(int(action))
            steps.append(obs.tolist())
            if terminated or truncated:
                break
        return steps, env.grid.copy()

    env = UavGridEnv(**kwargs)
    first, grid = episode(env, 7)
    assert episode(env, 3)[1].tolist() == grid.tolist()  # another seed keeps the map
    again, same_grid = episode(env, 7)
    assert again == first and same_grid.tolist() == grid.tolist()
    assert episode(UavGridEnv(**kwargs), 7)[0] == first  # as a new env with that seed
    # A map given as a reset option was not drawn: a reseed keeps the RNG as it is.
    given = UavGridEnv(**kwargs)
    given.reset(seed=7, options={"grid": "\n".join(["S" + "." * 9] + ["." * 10] * 9)})
    assert episode(given, 7)[0] == episode(given, 7)[0]


def test_map_seed_fixes_the_map_at_construction():
    a, b = UavGridEnv(map_seed=5), UavGridEnv(map_seed=5)
    assert np.array_equal(a.grid, b.grid)
    a.reset(seed=99)
    assert np.array_equal(a.grid, b.grid)


def test_grid_through_reset_options():
    env = UavGridEnv()
    env.reset(seed=0, options={"grid": ".S.\n..."})
    assert env.grid.shape == (2, 3) and env.start == (0, 1)
    env.reset()
    assert env.grid.shape == (2, 3)


def test_ansi_render_shows_the_uav_heading():
    env = UavGridEnv(grid="S.#", start_heading=2, render_mode="ansi")
    env.reset()
    env.step(0)
    assert env.render() == "o→#\n"


@pytest.mark.parametrize(
    "kwargs,message",
    [
        ({"observation": "pixels"}, "observation must be one of"),
        ({"start_speed": 4}, "start_speed must be an integer in 1..3"),
        ({"start_heading": 8}, "start_heading must be an integer in 0..7"),
        ({"grid": "S#", "start": (0, 1)}, "start must be a free cell"),
        ({"grid": "S.", "start": (3, 0)}, "start must be inside"),
        ({"map_seed": 1, "randomize_map": True}, "pass only one"),
        ({"max_range": 0}, "max_range"),
        ({"max_range": 3}, r"max_range must be greater than max_speed .* got max_range=3, max_speed=3"),
        ({"grid": "S.\n\n..", "start": (0, 0)}, "no blank line between its rows; line 2 is blank"),
        ({"render_mode": "human"}, "render_mode must be one of"),
    ],
)
def test_bad_constructor_arguments(kwargs, message):
    with pytest.raises(ValueError, match=message):
        UavGridEnv(**kwargs)


def test_a_start_beside_a_wall_on_a_one_row_map_is_valid():
    env = UavGridEnv(grid="#S")
    obs, _ = env.reset()
    # Facing north out of the one-row map: the edge is one cell ahead, read by every step of the window.
    assert (env._row, env._col, env._heading) == (0, 1, 0) and obs.tolist() == [1, 1, 1, 1]


@pytest.mark.parametrize(
    "options,message",
    [
        ({"speed": 0}, "speed must be an integer in 1..3"),
        ({"speed": 1.5}, "speed must be an integer"),
        ({"heading": -1}, "heading must be an integer in 0..7"),
        ({"start": (0, 5)}, "start must be a free cell"),
        ({"start": "corner"}, "start must be a \\(row, col\\) pair"),
        ({"wind": 3}, "unknown reset option"),
        ({"grid": "S\n.."}, "rectangular"),
    ],
)
def test_bad_reset_options(options, message):
    env = UavGridEnv(grid=CORRIDOR)
    with pytest.raises(ValueError, match=message):
        env.reset(options=options)


@pytest.mark.parametrize("action", [3, 4, -1, 7, 0.5, "left"])
def test_unknown_actions_are_refused_without_changing_state(action):
    env = UavGridEnv(grid=CORRIDOR)
    env.reset()
    with pytest.raises(ValueError, match="action must be one of 0 forward, 1 left, 2 right"):
        env.step(action)
    assert env.step(0)[4]["movements"] == 1


def test_numpy_actions_are_accepted():
    env = UavGridEnv(grid=CORRIDOR, start_heading=2)
    env.reset()
    assert env.step(np.int64(0))[4]["position"] == (0, 1)
    assert env.step(np.array(0))[4]["position"] == (0, 2)


def steps_until_truncated(env, limit: int = 5_000) -> int:
    env.reset(seed=0)
    for step in range(1, limit + 1):
        _, _, terminated, truncated, _ = env.step(envs.LEFT)  # rotating in place never collides
        assert not terminated
        if truncated:
            return step
    return -1


@pytest.mark.parametrize("max_episode_steps,expected", [(None, 1000), (50, 50), (1500, 1500), (-1, -1)])
def test_gym_make_truncates_at_max_episode_steps(max_episode_steps, expected):
    kwargs = {} if max_episode_steps is None else {"max_episode_steps": max_episode_steps}
    env = gym.make("UavGrid-v0", speed_control=True, **kwargs)
    assert steps_until_truncated(env) == expected
    # One limit, gym.make's TimeLimit: the env itself does not count as well.
    assert env.unwrapped.config.max_episode_steps is None
    assert steps_until_truncated(env) == expected  # and again after a reset
    assert UavGridEnv().config.max_episode_steps == 1000 == steps_until_truncated(UavGridEnv())
    sb3_check_env(gym.make("UavGrid-v0", **kwargs))
    gym_check_env(gym.make("UavGrid-v0", **kwargs).unwrapped)


def test_a_clear_path_at_the_top_speed_is_no_collision_at_the_shortest_range_allowed():
    env = UavGridEnv(grid="S........", start_heading=2, start_speed=3, max_range=4)  # 8 free cells ahead
    obs, _ = env.reset()
    assert obs.tolist() == [4, 4, 4, 3]  # nothing within range
    _, reward, terminated, _, info = env.step(0)
    assert not info["collision"] and not terminated and reward == 1.0 and info["position"] == (0, 3)


def test_an_indented_map_with_trailing_blank_lines_parses():
    grid, start = parse_grid("\n    S.#\n    ...\n\n   \n")
    assert grid.tolist() == [[False, False, True], [False, False, False]] and start == (0, 0)


def test_a_reset_map_carries_its_goal_in_goal_mode_and_is_refused_where_it_does_not_fit():
    env = UavGridEnv(grid="S...\n...G", speed_control=True)
    env.reset()
    _, info = env.reset(options={"grid": "S.\n.G"})
    assert info["goal"] == (1, 1) and info["position"] == (0, 0)
    _, info = env.reset(options={"grid": "SG\n..", "goal": (1, 0)})  # the goal option wins over the G
    assert info["goal"] == (1, 0)
    # A map of the size the env was built for fits its bound exactly (in the space's float32), one larger does not.
    square = UavGridEnv(grid=envs.GOAL_MAPS["u_shape"], speed_control=True)
    _, info = square.reset(options={"grid": envs.GOAL_MAPS["room_one_door"]})
    assert info["goal"] == marked_goal(envs.GOAL_MAPS["room_one_door"])
    with pytest.raises(ValueError, match="reset option grid is 26 x 25, larger than the goal env was built for"):
        square.reset(options={"grid": envs.GOAL_MAPS["u_shape"] + "." * 25 + "\n"})
    with pytest.raises(ValueError, match="reset option grid is 2 x 9, larger than the goal env was built for"):
        env.reset(options={"grid": "S........\n........."})
    with pytest.raises(ValueError, match="reset option grid has a goal G, but the env is not in goal mode"):
        UavGridEnv(grid="S...").reset(options={"grid": "S.G"})


def test_cells_given_as_numpy_arrays_are_cells():
    for kwargs in ({"start": np.array([3, 3])}, {"goal": np.array([3, 3])}):
        as_array, as_tuple = UavGridEnv(**kwargs), UavGridEnv(**{k: (3, 3) for k in kwargs})
        assert as_array.reset(seed=0)[1] == as_tuple.reset(seed=0)[1]
    vec = UavGridVecEnv(2, start=np.array([3, 3]))
    vec.reset()
    assert vec.get_attr("start") == [(3, 3), (3, 3)]
    env = UavGridEnv(goal=(3, 3))
    assert env.reset(seed=0, options={"goal": np.array([5, 5])})[1]["goal"] == (5, 5)
    with pytest.raises(ValueError, match=r"goal must be a \(row, col\) pair of integers, got \(3.5, 3.0\)"):
        UavGridEnv(goal=np.array([3.5, 3]))
