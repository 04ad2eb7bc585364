import numpy as np
import pytest

from envs import DEFAULT_MAP, parse_grid, random_grid, to_ascii


def test_random_grid_is_reproducible_and_clears_the_start():
    a, start = random_grid(np.random.default_rng(7), 25, 25, 30)
    b, _ = random_grid(np.random.default_rng(7), 25, 25, 30)
    assert np.array_equal(a, b) and start == (12, 12)
    assert not a[11:14, 11:14].any()
    c, _ = random_grid(np.random.default_rng(8), 25, 25, 30)
    assert not np.array_equal(a, c)


def test_default_map_is_the_documented_draw():
    grid, start = parse_grid(DEFAULT_MAP)
    drawn, drawn_start = random_grid(np.random.default_rng(2018), 25, 25, 15)
    assert grid.shape == (25, 25) and start == drawn_start == (12, 12)
    assert np.array_equal(grid, drawn)


def test_ascii_round_trip():
    text = "#..\n.S.\n..#"
    grid, start = parse_grid(text)
    assert start == (1, 1)
    assert grid.tolist() == [[True, False, False], [False, False, False], [False, False, True]]
    assert to_ascii(grid, start) == text


def test_arrays_of_bool_and_int():
    grid, start = parse_grid([[0, 1], [0, 0]])
    assert grid.dtype == bool and grid[0, 1] and start is None
    assert parse_grid(np.array([[False, True]]))[0].tolist() == [[False, True]]


@pytest.mark.parametrize(
    "grid,message",
    [
        ("", "at least one row"),
        ("..\n...", "rectangular"),
        (".x.", "may only contain"),
        ("S.S", "at most one start"),
        ("##\n##", "at least one free cell"),
        ([[0, 1], [0]], "rectangular"),
        ([[0, 2]], "0 \\(free\\) / 1"),
        (np.zeros((2, 2, 2)), "2D"),
        (np.zeros((0, 3)), "empty"),
    ],
)
def test_malformed_maps_are_refused(grid, message):
    with pytest.raises(ValueError, match=message):
        parse_grid(grid)


def test_a_reset_with_a_map_option_reads_the_map_once(monkeypatch) -> None:
    import envs.config
    from envs import UavGridEnv, UavGridVecEnv

    text = "S....\n.#...\n....G\n..>..\n....."
    reads = []
    real = envs.config.read_map
    monkeypatch.setattr(envs.config, "read_map", lambda grid: reads.append(grid) or real(grid))
    env = UavGridEnv(grid=text.replace("G", "."), goal=(0, 4))
    assert len(reads) == 1  # construction: its grid, start, goal and movers
    env.reset(seed=0, options={"grid": text})
    assert len(reads) == 2 and env.goal == (2, 4) and env.movers == [(3, 2, 2)]
    vec = UavGridVecEnv(2, grid=text.replace("G", "."))
    vec.set_options({"grid": text.replace("G", ".").replace(">", "<")})
    vec.reset()
    assert len(reads) == 2 + 1 + 2  # one per env's reset option
    assert vec.get_attr("movers") == [[(3, 2, 6)], [(3, 2, 6)]]
