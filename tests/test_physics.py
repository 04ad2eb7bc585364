import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from envs import UavGridEnv, collides, distance_table, random_grid, sense
from envs.physics import HEADINGS


@st.composite
def maps(draw):
    seed = draw(st.integers(0, 2**31))
    height, width = draw(st.integers(3, 12)), draw(st.integers(3, 12))
    grid, _ = random_grid(np.random.default_rng(seed), height, width, draw(st.integers(0, 10)))
    return grid


@settings(max_examples=40, deadline=None)
@given(maps(), st.integers(1, 25))
def test_distance_table_equals_ray_walk(grid, max_range):
    table = distance_table(grid, max_range)
    height, width = grid.shape
    for heading in range(8):
        for row in range(height):
            for col in range(width):
                assert table[heading, row, col] == sense(grid, row, col, heading, max_range)


def walk_blocked(grid, row, col, heading, cells):
    """Independent of physics.py: step cell by cell and report whether any cell on the way is blocked."""
    d_row, d_col = HEADINGS[heading]
    for k in range(1, cells + 1):
        r, c = row + k * d_row, col + k * d_col
        if not (0 <= r < grid.shape[0] and 0 <= c < grid.shape[1]) or grid[r, c]:
            return True
    return False


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31), st.integers(1, 3), st.integers(0, 7), st.data())
def test_collision_rule_matches_simulated_forward_moves(seed, speed, heading, data):
    """A forward move collides exactly when a cell on its path is blocked; otherwise the UAV lands speed cells on."""
    env = UavGridEnv(map_seed=seed, n_obstacles=25, max_range=5)
    env.reset(seed=0)
    free = np.argwhere(~env.grid)
    row, col = (int(v) for v in free[data.draw(st.integers(0, len(free) - 1))])
    _, start = env.reset(options={"start": (row, col), "heading": heading, "speed": speed})
    _, reward, terminated, truncated, info = env.step(0)
    blocked = walk_blocked(env.grid, row, col, heading, speed)
    assert info["collision"] == blocked == terminated == collides(start["distance"], speed)  # the rule envs exports
    if blocked:
        assert info["position"] == (row, col) and reward == -10.0
    else:
        d_row, d_col = HEADINGS[heading]
        assert info["position"] == (row + speed * d_row, col + speed * d_col) and reward == 1.0


def test_a_range_longer_than_the_map_reads_as_the_map_allows_without_padding_by_it():
    """Every ray meets the outside wall within max(height, width) + 1 cells, so a range of 10**6 (which once
    asked for terabytes of padding) reads what a range of 100 reads, among movers too."""
    grid = np.random.default_rng(0).random((25, 30)) < 0.2
    np.testing.assert_array_equal(distance_table(grid, 10**6), distance_table(grid, 100))
    far, near = (UavGridEnv(map_seed=3, movers=3, max_range=r, speed_control=True) for r in (10**6, 100))
    obs_far, _ = far.reset(seed=1)
    obs_near, _ = near.reset(seed=1)
    for action in np.random.default_rng(1).integers(0, 5, size=200).tolist():
        np.testing.assert_array_equal(obs_far, obs_near)
        obs_far, _, done, trunc, _ = far.step(action)
        obs_near, _, done_near, _, _ = near.step(action)
        assert done == done_near
        if done or trunc:
            obs_far, _ = far.reset()
            obs_near, _ = near.reset()
