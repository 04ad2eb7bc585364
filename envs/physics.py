"""The physics of the UAV grid: headings, the forward range sensor and the collision rule.

This is the only module that knows them. The environment, the batched environment and the event cube all
call these functions, so the rule the UAV flies by is the rule the classifier is scored against.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

#: Unit moves (d_row, d_col) for the 8 headings, clockwise from north in 45 degree steps (0 = north = row - 1).
HEADINGS = np.array(
    [(-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1)],
    dtype=np.int64,
)
N_HEADINGS = len(HEADINGS)
#: Text arrows of the headings, for ASCII rendering.
ARROWS = ("↑", "↗", "→", "↘", "↓", "↙", "←", "↖")


def collides(distance: npt.ArrayLike, speed: npt.ArrayLike) -> np.ndarray | bool:
    """Whether a forward move at ``speed`` cells hits something ``distance`` cells ahead.

    The sensor returns the distance to the first blocked cell, so a move of ``speed`` cells reaches it exactly
    when ``distance <= speed``. Works element-wise on NumPy arrays.
    """
    return distance <= speed


def ray_reach(height: int, width: int, max_range: int) -> int:
    """The longest reading on a map of ``height`` x ``width``: outside the map is wall, so every ray ends within
    ``max(height, width) + 1`` cells, and a longer range reads the same (padding or stepping by it would only cost
    memory and time: a range of 10**6 asked for terabytes)."""
    return min(max_range, max(height, width) + 1)


def distance_table(grid: np.ndarray, max_range: int) -> np.ndarray:
    """The sensor reading for every cell and heading of a map.

    :param grid: 2D bool array, True where a cell is blocked. Everything outside the grid is a wall.
    :param max_range: the sensor's range in cells; a reading is the smallest ``k`` in ``1..max_range`` with the
        cell ``k`` steps ahead blocked, or ``max_range`` when none is.
    :return: array of shape ``(8, height, width)`` (dtype int16, int32 on maps of over 32,766 cells a side)
        indexed ``[heading, row, col]``.
    """
    height, width = grid.shape
    reach = ray_reach(height, width, max_range)
    padded = np.ones((height + 2 * reach, width + 2 * reach), dtype=bool)
    padded[reach : reach + height, reach : reach + width] = grid
    table = np.full((N_HEADINGS, height, width), reach, dtype=np.int32 if reach > np.iinfo(np.int16).max else np.int16)
    # Walk from the far end inwards so the nearest blocked cell is written last.
    for heading, (d_row, d_col) in enumerate(HEADINGS):
        for k in range(reach, 0, -1):
            row0 = reach + k * d_row
            col0 = reach + k * d_col
            blocked = padded[row0 : row0 + height, col0 : col0 + width]
            table[heading][blocked] = k
    return table


def sense(grid: np.ndarray, row: int, col: int, heading: int, max_range: int) -> int:
    """The reading of the forward sensor at one cell and heading, by walking the ray (used to check tables)."""
    height, width = grid.shape
    d_row, d_col = HEADINGS[heading]
    for k in range(1, max_range + 1):
        r, c = row + k * d_row, col + k * d_col
        if not (0 <= r < height and 0 <= c < width) or grid[r, c]:
            return k
    return max_range


#: The most beams a UAV can carry: one per heading but the one straight behind.
MAX_BEAMS = N_HEADINGS - 1
BEAMS = tuple(range(1, MAX_BEAMS + 1, 2))


def beam_offsets(beams: int) -> np.ndarray:
    """Heading offsets of ``beams`` beams in observation order: ahead first, then the others left to right.

    ``beam_offsets(3)`` is ``[0, -1, 1]``: ahead, left diagonal, right diagonal (45 degrees each side).
    """
    half = beams // 2
    return np.array([0, *range(-half, 0), *range(1, half + 1)], dtype=np.int64)


def noise_offsets(uniforms, p: float):
    """How many cells each reading is off by, from one uniform ``u`` in [0, 1) per reading: -1 where
    ``u < p / 2``, +1 where ``p / 2 <= u < p``, else 0 (so off with probability ``p``). Element-wise."""
    return (uniforms < p).astype(np.int64) - 2 * (uniforms < p / 2)


def add_noise(readings, off, max_range: int):
    """Readings off by ``off`` cells (:func:`noise_offsets`), clipped to ``1..max_range``. Element-wise."""
    return np.minimum(np.maximum(readings + off, 1), max_range)
