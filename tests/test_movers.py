"""Movers, sensor noise, beams and the action oracle (the dynamic world of ``UavGridEnv``)."""

import copy

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from hypothesis import example, given, settings
from hypothesis import strategies as st
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from test_physics import walk_blocked

import envs
from envs import UavGridEnv, UavGridVecEnv, action_outcomes, marked_movers, parse_grid, to_ascii
from envs.movers import advance, flat_cells, flat_moves, padded, unflatten
from envs.physics import HEADINGS, beam_offsets

EAST, SOUTH, WEST = 2, 4, 6


def ray_walk(grid, movers, row, col, heading, max_range):
    """Independent of physics.py: the first blocked cell (wall, obstacle or mover) along a ray."""
    cells = {(r, c) for r, c, _ in movers}
    d_row, d_col = HEADINGS[heading]
    for k in range(1, max_range + 1):
        r, c = row + k * d_row, col + k * d_col
        if not (0 <= r < grid.shape[0] and 0 <= c < grid.shape[1]) or grid[r, c] or (r, c) in cells:
            return k
    return max_range


def test_ascii_movers_are_parsed_and_written_back():
    text = "S.>.\n.^..\n#..<\n..v."
    grid, start = parse_grid(text)
    assert not grid[0, 2] and start == (0, 0)
    assert marked_movers(text) == [(0, 2, EAST), (1, 1, 0), (2, 3, WEST), (3, 2, SOUTH)]
    assert to_ascii(grid, start, movers=marked_movers(text)) == text


def test_a_mover_flies_straight_and_reverses_at_an_obstacle():
    env = UavGridEnv(grid="S....\n.....\n.>..#", start_heading=0)
    env.reset()
    assert env.movers == [(2, 1, EAST)]
    seen = [env.step(envs.LEFT)[4] and env.movers[0] for _ in range(5)]
    assert seen == [(2, 2, EAST), (2, 3, EAST), (2, 3, WEST), (2, 2, WEST), (2, 1, WEST)]


def test_movers_move_in_order_and_reverse_at_each_other_and_at_walls():
    env = UavGridEnv(grid="S.....\n......\n.>.<..\n.....^")
    env.reset()
    env.step(envs.LEFT)
    # The first mover takes the free cell; the second finds it held and turns back; the third meets the wall.
    assert env.movers == [(2, 2, EAST), (2, 3, EAST), (2, 5, 0)]
    env.step(envs.LEFT)
    assert env.movers == [(2, 2, WEST), (2, 4, EAST), (1, 5, 0)]


def test_mover_speed_moves_several_cells_one_at_a_time():
    env = UavGridEnv(grid="S....\n.....\n>..#.", mover_speed=3)
    env.reset()
    env.step(envs.LEFT)
    assert env.movers == [(2, 2, WEST)]  # two cells east, then the obstacle: the third sub-step turns it back


@pytest.mark.parametrize("action", range(5))
def test_a_mover_entering_the_uav_collides_whatever_the_uav_did(action):
    env = UavGridEnv(grid="S<\n..", start_heading=EAST, speed_control=True)
    env.reset()
    _, reward, terminated, truncated, info = env.step(action)
    assert (reward, terminated, truncated) == (-10.0, True, False)
    assert info["collision"] and info["collision_cause"] == "mover"


def test_a_mover_running_into_a_uav_that_moved_collides():
    env = UavGridEnv(grid="S.<\n...", start_heading=EAST)
    env.reset()
    _, reward, terminated, _, info = env.step(envs.FORWARD)
    assert (reward, terminated, info["position"], info["collision_cause"]) == (-10.0, True, (0, 1), "mover")


def test_a_forward_move_through_a_mover_collides_and_the_beam_sees_it():
    env = UavGridEnv(grid="S.v.#\n.....\n.....", start_heading=EAST, start_speed=2)
    obs, info = env.reset()
    assert obs[2] == 2 and info["distance"] == 2  # the mover, not the obstacle 4 cells ahead
    _, reward, terminated, _, info = env.step(envs.FORWARD)
    assert terminated and reward == -10.0 and info["collision_cause"] == "mover" and info["position"] == (0, 0)
    obstacle = UavGridEnv(grid="S#", start_heading=EAST)
    obstacle.reset()
    assert obstacle.step(envs.FORWARD)[4]["collision_cause"] == "obstacle"
    assert "collision_cause" not in obstacle.reset()[1]


def test_random_movers_start_on_free_cells_away_from_the_start():
    env = UavGridEnv(movers=6, n_obstacles=30)
    for seed in range(20):
        env.reset(seed=seed)
        cells = [(r, c) for r, c, _ in env.movers]
        assert len(set(cells)) == 6 and all(not env.grid[cell] for cell in cells)
        assert all(max(abs(r - 12), abs(c - 12)) >= 3 for r, c in cells)
        assert all(0 <= h < 8 for _, _, h in env.movers)
    one, two = UavGridEnv(movers=3), UavGridEnv(movers=3)
    one.reset(seed=5)
    two.reset(seed=5)
    assert one.movers == two.movers
    map_and_random = UavGridEnv(grid="S.....\n......\n......\n.....<", movers=2)
    map_and_random.reset(seed=0)
    assert map_and_random.movers[0] == (3, 5, WEST) and len(map_and_random.movers) == 3


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31), st.sampled_from([1, 3, 5]), st.integers(0, 6), st.integers(1, 2))
def test_every_beam_reads_what_a_ray_walk_reads(seed, beams, n_movers, mover_speed):
    env = UavGridEnv(movers=n_movers, beams=beams, n_obstacles=20, max_range=8, mover_speed=mover_speed)
    obs, _ = env.reset(seed=seed)
    actions = np.random.default_rng(seed).integers(0, 3, 40)
    for action in actions:
        headings = (env._heading + beam_offsets(beams)) % 8
        walked = [ray_walk(env.grid, env.movers, env._row, env._col, h, 8) for h in headings]
        assert obs[2] == walked[0] and obs[6::3].tolist() == walked[1:]  # window 3: newest readings
        obs, _, terminated, truncated, _ = env.step(int(action))
        if terminated or truncated:
            obs, _ = env.reset()


def test_observation_layout_with_beams():
    env = UavGridEnv(grid="S....#\n......", start_heading=EAST, beams=3)
    obs, _ = env.reset()
    assert env.observation_space.shape == (10,) and obs.tolist() == [5, 5, 5, 1, 1, 1, 1, 2, 2, 2]
    reading = UavGridEnv(grid="S....#\n......", start_heading=EAST, beams=3, observation="reading")
    assert reading.observation_space.shape == (4,) and reading.reset()[0].tolist() == [5, 1, 1, 2]
    goal = UavGridEnv(grid="S....#\n....G.", start_heading=EAST, beams=3)
    assert goal.observation_space.shape == (12,) and goal.reset()[0][:4].tolist() == [5, 5, 5, 1]


def test_noise_is_off_by_one_with_probability_p_and_collisions_follow_the_truth():
    p, max_range = 0.3, 20
    env = UavGridEnv(sensor_noise=p, n_obstacles=20, max_range=max_range, beams=3, speed_control=True)
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(1)
    off = counted = collisions = 0
    for _ in range(4000):
        true = [ray_walk(env.grid, [], env._row, env._col, h, max_range) for h in (env._heading + beam_offsets(3)) % 8]
        seen = [obs[2], obs[6], obs[9]]
        assert all(1 <= s <= max_range and abs(s - t) <= 1 for s, t in zip(seen, true))
        inner = [(s, t) for s, t in zip(seen, true) if 1 < t < max_range]
        off += sum(s != t for s, t in inner)
        counted += len(inner)
        action = int(rng.integers(0, 5))
        # The true path, walked cell by cell from the true pose: the noisy readings play no part in a collision.
        blocked = walk_blocked(env.grid, env._row, env._col, env._heading, env._speed)
        obs, _, terminated, truncated, info = env.step(action)
        if action == envs.FORWARD:
            assert info["collision"] == blocked
            collisions += info["collision"]
        if terminated or truncated:
            obs, _ = env.reset()
    assert counted > 5000 and abs(off / counted - p) < 0.03 and collisions > 20


@pytest.mark.parametrize("kwargs", [{"speed_control": True}, {"grid": "S....>..\n..v.....\n.^....<.", "beams": 3}])
def test_without_random_movers_and_noise_nothing_is_drawn_after_reset(kwargs):
    env = UavGridEnv(**kwargs)
    env.reset(seed=3)
    state = copy.deepcopy(env.np_random.bit_generator.state)
    for action in np.random.default_rng(0).integers(0, 3, 200):
        if any(env.step(int(action))[2:4]):
            env.reset()
    assert env.np_random.bit_generator.state == state


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 2**31), st.sampled_from([{}, {"sensor_noise": 0.2}, {"beams": 3, "mover_speed": 2}]))
def test_action_outcomes_are_what_stepping_a_copy_does(seed, extra):
    env = UavGridEnv(movers=5, n_obstacles=25, speed_control=True, **extra)
    env.reset(seed=seed)
    twin = copy.deepcopy(env)
    rng = np.random.default_rng(seed)
    for _ in range(30):
        outcomes = action_outcomes(env)
        assert outcomes.shape == (5,) and outcomes.dtype == bool
        assert len(set(outcomes[1:].tolist())) == 1  # the UAV stays in its cell for all but forward
        for action in range(5):
            assert outcomes[action] == copy.deepcopy(env).step(action)[4]["collision"]
        action = int(rng.integers(0, 5))
        a, b = env.step(action), twin.step(action)  # the oracle left env as it was
        assert np.array_equal(a[0], b[0]) and a[1:] == b[1:]
        if a[2] or a[3]:
            env.reset()
            twin.reset()


def test_action_outcomes_of_the_batched_env_are_those_of_its_envs():
    kwargs = {"movers": 4, "beams": 3, "sensor_noise": 0.1, "speed_control": True}
    vec = UavGridVecEnv(8, **kwargs)
    vec.seed(4)
    vec.reset()
    singles = [UavGridEnv(**kwargs) for _ in range(8)]
    for i, env in enumerate(singles):
        env.reset(seed=4 + i)
    rng = np.random.default_rng(0)
    for _ in range(20):
        expected = np.array([action_outcomes(env) for env in singles])
        assert np.array_equal(action_outcomes(vec), expected)
        actions = rng.integers(0, 5, 8)
        vec.step(actions)
        for env, action in zip(singles, actions):
            if any(env.step(int(action))[2:4]):
                env.reset()
    with pytest.raises(ValueError, match="after reset"):
        action_outcomes(UavGridEnv())
    made = gym.make("UavGrid-v0", grid="S<\n..", start_heading=EAST)
    made.reset()
    assert action_outcomes(made).tolist() == [True, True, True]  # the mover comes whatever the UAV does


def test_a_deep_copy_continues_identically():
    env = UavGridEnv(movers=4, sensor_noise=0.2, beams=3, speed_control=True, randomize_map=True)
    env.reset(seed=7)
    actions = np.random.default_rng(7).integers(0, 5, 300)
    for action in actions[:50]:
        if any(env.step(int(action))[2:4]):
            env.reset()
    clone = copy.deepcopy(env)
    for action in actions[50:]:
        a, b = env.step(int(action)), clone.step(int(action))
        assert np.array_equal(a[0], b[0]) and a[1:] == b[1:]
        if a[2] or a[3]:
            assert np.array_equal(env.reset()[0], clone.reset()[0])
    vec = UavGridVecEnv(4, movers=4, sensor_noise=0.2, randomize_map=True)
    vec.seed(0)
    vec.reset()
    vec_clone = copy.deepcopy(vec)
    for action in actions[:100]:
        assert np.array_equal(vec.step(np.full(4, action % 3))[0], vec_clone.step(np.full(4, action % 3))[0])


MOVER_MAP = "S....>..\n..v.....\n....#...\n.^....<."


@pytest.mark.parametrize(
    "kwargs",
    [
        {"movers": 4},
        {"sensor_noise": 0.2},
        {"beams": 3},
        {"beams": 7, "observation": "reading"},
        {"movers": 3, "mover_speed": 2, "beams": 5, "sensor_noise": 0.1, "speed_control": True},
        {"grid": MOVER_MAP, "movers": 2},
        {"goal": "random", "movers": 3, "beams": 3},
    ],
)
def test_new_configurations_pass_both_env_checkers(kwargs):
    sb3_check_env(UavGridEnv(**kwargs))
    gym_check_env(UavGridEnv(**kwargs))


@pytest.mark.parametrize(
    "kwargs,message",
    [
        ({"movers": -1}, "movers must be an integer >= 0"),
        ({"movers": 1.5}, "movers must be an integer >= 0"),
        ({"movers": 601}, r"movers must be at most 600, the cells of an empty 25 x 25 map .* \(12, 12\)"),
        ({"grid": "S....\n.....\n.....\n....#", "movers": 11}, "movers must be at most the 10 free cells"),
        ({"mover_speed": 0}, "mover_speed must be an integer >= 1"),
        ({"sensor_noise": 1.5}, "sensor_noise must be a probability in \\[0, 1\\]"),
        ({"sensor_noise": -0.1}, "sensor_noise must be a probability"),
        ({"sensor_noise": float("nan")}, "sensor_noise must be a probability"),
        ({"beams": 2}, "beams must be one of \\(1, 3, 5, 7\\)"),
        ({"beams": 9}, "beams must be one of \\(1, 3, 5, 7\\)"),
        ({"grid": "S>", "start": (0, 1)}, "start must not hold a mover"),
        ({"grid": "S.x"}, "> v <"),
    ],
)
def test_bad_values_name_the_argument(kwargs, message):
    with pytest.raises(ValueError, match=message):
        UavGridEnv(**kwargs)


def test_bad_values_at_reset_name_the_argument():
    env = UavGridEnv(grid=MOVER_MAP)
    with pytest.raises(ValueError, match="start must not hold a mover"):
        env.reset(options={"start": (0, 5)})
    crowded = UavGridEnv(movers=500, n_obstacles=60, obstacle_size=(4, 4))
    with pytest.raises(ValueError, match=r"movers must be at most the \d+ free cells at least 3 cells from the"):
        crowded.reset(seed=0)
    vec = UavGridVecEnv(2, grid="S.>")
    vec.set_options({"grid": "S.."})
    with pytest.raises(ValueError, match="grid must give every env of the batched env 1 movers"):
        vec.reset()


@settings(max_examples=80, deadline=None)
@given(st.integers(0, 2**31), st.integers(1, 12), st.integers(1, 3), st.sampled_from([1, 5]))
@example(seed=0, n_movers=4, mover_speed=1, n_envs=5)  # in order
@example(seed=0, n_movers=10, mover_speed=1, n_envs=5)  # all at once
def test_advance_is_the_rule_read_literally(seed, n_movers, mover_speed, n_envs):
    """Each of the vectorised ways (in order up to ``IN_ORDER_MAX_MOVERS``, all at once beyond, the loop at
    higher speeds) and the one-env loop against the rule, mover after mover."""
    rng = np.random.default_rng(seed)
    grid = rng.random((6, 7)) < 0.25
    free = np.argwhere(~grid)
    width = grid.shape[1]
    blocked = np.concatenate([padded(grid)] * n_envs)
    base = np.arange(n_envs)[:, None] * len(padded(grid))
    picks = np.array([rng.choice(len(free), n_movers, replace=False) for _ in range(n_envs)])
    cells = flat_cells(free[picks][..., 0], free[picks][..., 1], width, base).T.copy()  # mover-major (K, N)
    headings = rng.integers(0, 8, (n_movers, n_envs))
    uav_cells = free[rng.integers(0, len(free), n_envs)]
    uav = flat_cells(uav_cells[:, 0], uav_cells[:, 1], width, base[:, 0])
    for _ in range(5):
        rows, cols = unflatten(cells, width, base.T)
        expected = []
        for e in range(n_envs):
            movers = [[int(rows[k, e]), int(cols[k, e]), int(headings[k, e])] for k in range(n_movers)]
            hit = False
            for mover in movers:
                for _ in range(mover_speed):
                    r, c = mover[0] + HEADINGS[mover[2]][0], mover[1] + HEADINGS[mover[2]][1]
                    held = any((m[0], m[1]) == (r, c) for m in movers if m is not mover)
                    if not (0 <= r < 6 and 0 <= c < 7) or grid[r, c] or held:
                        mover[2] = (mover[2] + 4) % 8
                    else:
                        mover[0], mover[1] = r, c
                        hit |= (r, c) == tuple(uav_cells[e])
            expected.append((movers, hit))
        hits = advance(blocked, cells, headings, uav, mover_speed, flat_moves(width))
        rows, cols = unflatten(cells, width, base.T)
        for e, (movers, hit) in enumerate(expected):
            assert [list(m) for m in zip(rows[:, e].tolist(), cols[:, e].tolist(), headings[:, e].tolist())] == movers
            assert hits[e] == hit


def test_renderings_show_the_movers_and_their_headings():
    env = UavGridEnv(grid="S...\n.>..\n...v", start_heading=EAST, render_mode="ansi")
    env.reset()
    assert env.render() == "→...\n.⇒..\n...⇓\n"
    image = UavGridEnv(grid="S...\n.>..", render_mode="rgb_array")
    image.reset()
    picture = image.render()
    assert (picture[16:32, 16:32] == [200, 40, 200]).all(axis=-1).any()


def test_flights_record_the_movers_and_pictures_draw_them(tmp_path, constant_agent):
    from sb3_adverse.flights import fly
    from sb3_adverse.plotting import save_flight

    env = UavGridEnv(grid="S.....\n......\n...<..", start_heading=EAST)
    flight = fly(constant_agent(envs.LEFT), env, max_steps=4)
    assert flight.movers == [[(2, 3, WEST)], [(2, 2, WEST)], [(2, 1, WEST)], [(2, 0, WEST)], [(2, 0, EAST)]]
    assert save_flight(flight, tmp_path / "flight.gif").stat().st_size > 0
    assert fly(constant_agent(envs.LEFT), UavGridEnv(), max_steps=2).movers == [[], [], []]
