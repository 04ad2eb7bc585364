"""Maps of the UAV grid: random obstacle fields, ASCII maps, and their validation.

A map is a 2D bool array, True where a cell is an obstacle. ASCII maps use ``#`` for an obstacle, ``.`` for a
free cell, ``S`` for the (free) start cell and ``G`` for a (free) goal cell.
"""

from __future__ import annotations

import numpy as np

GridLike = str | np.ndarray | list
Cell = tuple[int, int]

OBSTACLE, FREE, START, GOAL = "#", ".", "S", "G"

#: The map the ``sb3-adverse`` commands fly on by default: 25 x 25 with rectangles of 1-4 cells a side,
#: drawn once by ``random_grid(np.random.default_rng(2018), 25, 25, 15)`` and kept here verbatim so that it
#: never changes with the generator.
DEFAULT_MAP = """
.........................
.....................###.
.....................###.
....##..........####.###.
....##..........########.
................#####.##.
................#########
....................#.##.
.........................
.........................
...####..................
...####.......###........
...####.###.S.####.......
........###.....##.......
#.....######....##.......
#...#.######....##.......
......##.................
.........................
.........................
.........................
..................##.....
..............#...##.....
..................##.....
.........................
.........................
"""


def random_grid(
    rng: np.random.Generator,
    height: int,
    width: int,
    n_obstacles: int,
    obstacle_size: tuple[int, int] = (1, 4),
    start: Cell | None = None,
) -> tuple[np.ndarray, Cell]:
    """Draw ``n_obstacles`` axis-aligned rectangles at random and clear the 3 x 3 block around the start.

    :return: the grid and the start cell (the centre unless ``start`` is given).
    """
    _check_dims(height, width)
    lo, hi = obstacle_size
    if not (1 <= lo <= hi):
        raise ValueError(f"obstacle_size must be (min, max) with 1 <= min <= max, got {obstacle_size!r}")
    if n_obstacles < 0:
        raise ValueError(f"n_obstacles must be >= 0, got {n_obstacles}")
    grid = np.zeros((height, width), dtype=bool)
    for _ in range(n_obstacles):
        h = int(rng.integers(lo, min(hi, height) + 1))
        w = int(rng.integers(lo, min(hi, width) + 1))
        r = int(rng.integers(0, height - h + 1))
        c = int(rng.integers(0, width - w + 1))
        grid[r : r + h, c : c + w] = True
    if start is None:
        start = (height // 2, width // 2)
    row, col = check_start(np.zeros_like(grid), start)  # bounds only: the block is cleared next
    # A cleared 3 x 3 block: the start is free and never enclosed.
    grid[max(row - 1, 0) : row + 2, max(col - 1, 0) : col + 2] = False
    return grid, start


def parse_grid(grid: GridLike) -> tuple[np.ndarray, Cell | None]:
    """Turn an ASCII map or a 2D bool/int array (0 free, 1 obstacle) into a bool grid and its ``S`` cell.

    :raises ValueError: naming ``grid`` when it is empty, ragged, not 2D, has characters other than
        ``#``, ``.``, ``S`` (or values other than 0/1), more than one start, or no free cell.
    """
    start = None
    if isinstance(grid, str):
        lines = [line.strip() for line in grid.strip("\n").splitlines()]
        lines = [line for line in lines if line]
        if not lines:
            raise ValueError("grid must have at least one row; got an empty string")
        lengths = {len(line) for line in lines}
        if len(lengths) != 1:
            raise ValueError(f"grid must be rectangular; its rows have lengths {sorted(lengths)}")
        bad = set("".join(lines)) - {OBSTACLE, FREE, START, GOAL}
        if bad:
            raise ValueError(
                f"grid may only contain {OBSTACLE!r} (obstacle), {FREE!r} (free), {START!r} (start) and "
                f"{GOAL!r} (goal); found {sorted(bad)}"
            )
        chars = np.array([list(line) for line in lines])
        start = _marked(chars, START, "start")
        _marked(chars, GOAL, "goal")
        array = chars == OBSTACLE
    else:
        try:
            raw = np.asarray(grid)
        except ValueError as error:  # NumPy refuses ragged nested lists
            raise ValueError(f"grid must be a rectangular 2D array; {error}") from None
        if raw.dtype == object or raw.ndim != 2:
            raise ValueError(f"grid must be a rectangular 2D array, got shape {raw.shape} of {raw.dtype}")
        if raw.size == 0:
            raise ValueError(f"grid must not be empty, got shape {raw.shape}")
        if raw.dtype != bool:
            if not np.issubdtype(raw.dtype, np.number) or not np.isin(raw, (0, 1)).all():
                raise ValueError("grid values must be bool or 0 (free) / 1 (obstacle)")
        array = raw.astype(bool)
    if array.all():
        raise ValueError("grid must have at least one free cell")
    return array, start


def marked_goal(grid: GridLike) -> Cell | None:
    """The ``G`` cell of an ASCII map (``None`` for arrays and maps without one)."""
    if not isinstance(grid, str):
        return None
    parse_grid(grid)  # the same validation as the map itself
    lines = [line.strip() for line in grid.strip("\n").splitlines() if line.strip()]
    return _marked(np.array([list(line) for line in lines]), GOAL, "goal")


def _marked(chars: np.ndarray, symbol: str, name: str) -> Cell | None:
    cells = np.argwhere(chars == symbol)
    if len(cells) > 1:
        raise ValueError(f"grid may have at most one {name} {symbol!r}; found {len(cells)}")
    return (int(cells[0][0]), int(cells[0][1])) if len(cells) else None


def default_start(grid: np.ndarray) -> Cell:
    """The free cell nearest the centre (ties broken in row-major order)."""
    height, width = grid.shape
    free = np.argwhere(~grid)
    centre = np.array([height // 2, width // 2])
    row, col = free[np.argmin(np.abs(free - centre).sum(axis=1))]
    return int(row), int(col)


def check_start(grid: np.ndarray, start, name: str = "start") -> Cell:
    """Validate a start (or goal) cell: two integers inside the grid, on a free cell."""
    try:
        row, col = (int(v) for v in start)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a (row, col) pair of integers, got {start!r}") from None
    height, width = grid.shape
    if not (0 <= row < height and 0 <= col < width):
        raise ValueError(f"{name} must be inside the {height} x {width} grid, got {(row, col)}")
    if grid[row, col]:
        raise ValueError(f"{name} must be a free cell, but {(row, col)} is an obstacle")
    return row, col


def to_ascii(grid: np.ndarray, start: Cell | None = None, goal: Cell | None = None) -> str:
    """The ASCII form of a grid (the inverse of :func:`parse_grid` and :func:`marked_goal`)."""
    chars = np.where(grid, OBSTACLE, FREE)
    if start is not None:
        chars[start] = START
    if goal is not None:
        chars[goal] = GOAL
    return "\n".join("".join(row) for row in chars)


def _check_dims(height: int, width: int) -> None:
    if height < 1 or width < 1:
        raise ValueError(f"height and width must be >= 1, got {height} x {width}")
