"""Movers: single-cell obstacles that fly straight and turn back at whatever blocks them.

The rule (the only place it lives; both envs call it, vectorised over envs): after the UAV has acted, the
movers, in order, each advance ``mover_speed`` cells one cell at a time; a mover whose next cell is blocked
(a wall, an obstacle or another mover) reverses its heading instead of entering it, and one that enters the
UAV's cell collides with it. The UAV's cell is not blocked for movers: they enter it.

Movers live in a padded map: the grid with a ring of wall cells around it, flattened, one row of
``(height + 2) * (width + 2)`` cells per env, True where a cell is a wall or an obstacle. A mover's cell is its
index into the flattened ``(N, padded cells)`` array, so looking up what is ahead of all movers is one gather;
movers meet movers by comparing their cells (there are few).
"""

from __future__ import annotations

import functools

import numpy as np

from envs.maps import Cell, Mover
from envs.physics import HEADINGS, N_HEADINGS, ray_reach

#: Placed movers keep at least this Chebyshev distance (cells) from the UAV's start.
MIN_START_DISTANCE = 3


def padded(grid: np.ndarray) -> np.ndarray:
    """The grid with a ring of walls, flattened: ``(height + 2) * (width + 2)`` bools."""
    out = np.ones((grid.shape[0] + 2, grid.shape[1] + 2), dtype=bool)
    out[1:-1, 1:-1] = grid
    return out.reshape(-1)


def flat_moves(width: int) -> np.ndarray:
    """The 8 headings' unit moves as steps in a flattened padded map of ``width`` columns (unpadded)."""
    return HEADINGS[:, 0] * (width + 2) + HEADINGS[:, 1]


def flat_cells(rows, cols, width: int, base=0):
    """Indices in the flattened padded maps of cells ``(rows, cols)``; ``base`` is each env's row offset."""
    return base + (rows + 1) * (width + 2) + cols + 1


def unflatten(cells, width: int, base=0) -> tuple[np.ndarray, np.ndarray]:
    """``(rows, cols)`` of flattened padded cells: the inverse of :func:`flat_cells`."""
    rows, cols = np.divmod(cells - base, width + 2)
    return rows - 1, cols - 1


_FAR = 2**62  # farther than any reading


def ray_steps(height: int, width: int, max_range: int) -> np.ndarray:
    """For each heading and each offset between two cells of a padded map, how many steps along the heading
    lead from the one to the other (``_FAR`` when none in ``1..max_range`` does): flat ``(8 * 2 * cells,)``,
    indexed ``heading * 2 * cells + cells + offset`` for ``cells = (height + 2) * (width + 2)``."""
    size = (height + 2) * (width + 2)
    table = np.full((N_HEADINGS, 2 * size), _FAR, dtype=np.int64)
    reach = ray_reach(height, width, max_range)  # a reading never exceeds it
    for heading, move in enumerate(flat_moves(width).tolist()):
        for k in range(reach, 0, -1):
            if abs(k * move) < size:
                table[heading, size + k * move] = k
    return table.reshape(-1)


def mover_distance(distance, uav, heading, cells, steps: np.ndarray):
    """The reading of a beam when movers count as blocked cells: the nearer of ``distance`` (the map's reading,
    :func:`envs.physics.distance_table`) and the nearest mover on the ray.

    Vectorised over envs: ``distance``, ``uav`` (flat cells) and ``heading`` have shape ``(N,)``, the movers'
    flat cells ``(K, N)``; ``steps`` is :func:`ray_steps` of the map. The cells ``1..distance`` steps along the
    ray are inside the padded map (the last may be its wall ring), where flat indices do not wrap: a mover
    ``q < distance`` steps ahead is exactly one whose offset from the UAV is ``q`` times the heading's flat
    move. Farther movers lose the ``min`` whatever their offset says.
    """
    size = len(steps) // (2 * N_HEADINGS)
    ahead = steps[cells + (heading * (2 * size) + size - uav)]
    return np.minimum(distance, ahead.min(axis=0))


def advance(
    blocked: np.ndarray,
    cells: np.ndarray,
    headings: np.ndarray,
    uav: np.ndarray,
    mover_speed: int,
    moves: np.ndarray,
) -> np.ndarray:
    """Advance every env's movers by the rule, in place.

    :param blocked: flat bool array of all envs' padded maps (:func:`padded`): walls and obstacles, no movers.
    :param cells: ``(K, N)`` int64 flat cells of the movers (into ``blocked``), mover-major, changed in place.
    :param headings: ``(K, N)`` int64 headings of the movers, changed in place.
    :param uav: ``(N,)`` flat cells of the UAVs (after their actions).
    :param mover_speed: cells per step, one at a time.
    :param moves: :func:`flat_moves` of the map's width.
    :return: ``(N,)`` bool, True where a mover entered the UAV's cell.
    """
    if cells.shape[1] == 1:
        return _advance_one_env(blocked, cells, headings, uav, mover_speed, moves)
    if mover_speed == 1:
        if len(cells) <= IN_ORDER_MAX_MOVERS:
            return _advance_in_order(blocked, cells, headings, uav, moves)
        return _advance_one_cell(blocked, cells, headings, uav, moves)
    hit = np.zeros(len(uav), dtype=bool)
    for k in range(len(cells)):
        for _ in range(mover_speed):
            cell, heading = cells[k], headings[k]
            new = cell + moves[heading]
            stop = blocked[new]
            for i in range(len(cells)):
                if i != k:
                    stop |= new == cells[i]
            # A reversal is 4 turns of 45 degrees: heading ^ 4 for headings 0..7.
            headings[k] = heading ^ (stop * 4)
            go = ~stop
            cells[k] = np.where(go, new, cell)
            hit |= go & (new == uav)
    return hit


def _advance_one_env(
    blocked: np.ndarray, cells: np.ndarray, headings: np.ndarray, uav: np.ndarray, mover_speed: int, moves: np.ndarray
) -> np.ndarray:
    """The rule as it reads, for one env (``UavGridEnv``): in plain Python, as NumPy costs more than it saves
    on a handful of movers. A test holds it to the vectorised rule."""
    where, facing, moves_list = cells[:, 0].tolist(), headings[:, 0].tolist(), moves.tolist()
    target, hit = int(uav[0]), False
    for k in range(len(where)):
        for _ in range(mover_speed):
            new = where[k] + moves_list[facing[k]]
            if blocked[new] or new in where:  # where[k] itself is never new: every move changes the cell
                facing[k] ^= 4
            else:
                where[k] = new
                hit = hit or new == target
    cells[:, 0], headings[:, 0] = where, facing
    return np.array([hit])


#: Up to this many movers, :func:`advance` at ``mover_speed=1`` takes them one after the other
#: (:func:`_advance_in_order`); beyond, all at once (:func:`_advance_one_cell`), which needs fewer NumPy calls
#: for many movers and more for few (at N = 256: 4 movers about 40 % faster in order, 8 alike, 16 1.5-2x slower).
IN_ORDER_MAX_MOVERS = 8


def _advance_in_order(
    blocked: np.ndarray, cells: np.ndarray, headings: np.ndarray, uav: np.ndarray, moves: np.ndarray
) -> np.ndarray:
    """The rule for ``mover_speed=1`` as it reads, mover after mover, each one over all envs: mover ``k`` meets
    the movers before it where they moved to (already in ``cells``) and those after it where they are."""
    new = cells + moves[headings]
    stop = blocked[new]
    for k in range(len(cells)):
        blocked_k, new_k = stop[k], new[k]  # views: the or-ing below fills stop
        for i in range(len(cells)):
            if i != k:
                blocked_k |= new_k == cells[i]
        np.copyto(cells[k], new_k, where=~blocked_k)
    hit = ((new == uav) & ~stop).any(axis=0)
    headings ^= stop * 4  # a reversal is 4 turns of 45 degrees: heading ^ 4 for headings 0..7
    return hit


def _advance_one_cell(
    blocked: np.ndarray, cells: np.ndarray, headings: np.ndarray, uav: np.ndarray, moves: np.ndarray
) -> np.ndarray:
    """The rule for ``mover_speed=1``, all movers at once.

    Mover ``k`` meets movers before it where they have moved to and movers after it where they are. So its
    outcome depends on earlier movers' outcomes only: guessing them all and re-deciding every mover from the
    guess is exact for one more mover at each pass, and stops changing after at most ``K`` passes (mostly
    one or two, as movers rarely meet). Mover 0 never waits for another, so ``K - 1`` passes suffice.
    """
    n_movers = len(cells)
    new = cells + moves[headings]
    later, earlier = _order_masks(n_movers)
    # Movers after k are still where they were; movers before k are where they moved to.
    walls = blocked[new] | ((new[:, None] == cells[None]) & later).any(axis=1)
    stop = walls
    for _ in range(n_movers - 1):
        where = np.where(stop, cells, new)
        again = walls | ((new[:, None] == where[None]) & earlier).any(axis=1)
        if np.array_equal(again, stop):
            break
        stop = again
    go = ~stop
    hit = (go & (new == uav)).any(axis=0)
    headings ^= stop * 4  # a reversal is 4 turns of 45 degrees: heading ^ 4 for headings 0..7
    np.copyto(cells, new, where=go)
    return hit


@functools.cache
def _order_masks(n_movers: int) -> tuple[np.ndarray, np.ndarray]:
    """``later[k, i]``: mover ``i`` moves after mover ``k``; ``earlier`` the transpose; shaped to broadcast."""
    later = np.triu(np.ones((n_movers, n_movers), dtype=bool), 1)[:, :, None]
    return later, later.transpose(1, 0, 2)


def candidate_cells(grid: np.ndarray, origin: Cell, fixed: list[Mover] = ()) -> np.ndarray:
    """The cells random movers may be placed on, in row-major order: free, without a map's mover, and at least
    :data:`MIN_START_DISTANCE` cells (Chebyshev) from ``origin``, the UAV's start."""
    rows, cols = np.indices(grid.shape)
    far = np.maximum(np.abs(rows - origin[0]), np.abs(cols - origin[1])) >= MIN_START_DISTANCE
    allowed = ~grid & far
    for row, col, _ in fixed:
        allowed[row, col] = False
    return np.argwhere(allowed)


def place(uniforms: np.ndarray, counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Random movers from uniforms, vectorised over envs: which candidates they start on, and their headings.

    :param uniforms: ``(n, 2 K)`` uniforms in [0, 1) for ``K`` movers: ``floor(u_j * (count - j))`` picks mover
        ``j``'s cell among the candidates not taken yet (in row-major order), ``floor(u_{K + j} * 8)`` its heading.
    :param counts: ``(n,)`` candidates per env, each at least ``K``.
    :return: ``(n, K)`` indices into each env's candidates (distinct) and ``(n, K)`` headings.
    """
    k = uniforms.shape[1] // 2
    left = counts[:, None] - np.arange(k)
    picks = np.minimum((uniforms[:, :k] * left).astype(np.int64), left - 1)
    for j in range(1, k):
        taken = np.sort(picks[:, :j], axis=1)
        for t in range(j):  # the pick-th candidate not taken yet: skip the taken ones below it, lowest first
            picks[:, j] += picks[:, j] >= taken[:, t]
    headings = (uniforms[:, k:] * N_HEADINGS).astype(np.int64)
    return picks, headings
