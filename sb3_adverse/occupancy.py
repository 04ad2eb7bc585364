"""An occupancy memory built only from the UAV's own readings and actions, for :class:`MapSeeker`.

The observation has no position and no absolute heading, so the memory dead-reckons both from the actions
flown, in a frame anchored at the episode's start. A quarter turn of that frame is harmless (it is a symmetry
of the grid), but an eighth is not: a frame off by 45 degrees maps straight moves to diagonal ones, which is no
grid at all. So the memory keeps two frames, one per parity of the unknown starting heading, and drops the one
the goal's distance contradicts (one move at an odd speed changes the squared distance by an odd amount along
an axis and an even one along a diagonal). The goal's cell comes from the same observations: its squared
distance is a whole number, and the lattice cells at that distance within the observed 45-degree bearing are
few; each observation keeps only the cells that fit it.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from envs.config import FASTER, FORWARD, LEFT, RIGHT, SLOWER
from envs.goals import relative_bearing
from envs.physics import HEADINGS, N_HEADINGS

#: Moves of one cell and their lengths, per heading (a diagonal is sqrt(2) cells, as a flight's path length).
STEP_COST = np.hypot(HEADINGS[:, 0], HEADINGS[:, 1])
#: Cells of margin around what the memory has seen, where the planner may also route through unknown cells.
MARGIN = 2
NEVER = -1
#: Cells a frame widens by at the least (:meth:`Frame.ensure`), so that a long flight widens it seldom.
WIDEN_BY = 16
#: The heading of each course: ``COURSES[d_row, d_col]`` is the ``h`` with ``HEADINGS[h] == (d_row, d_col)``.
COURSES = np.full((3, 3), -1, dtype=np.int64)
COURSES[HEADINGS[:, 0], HEADINGS[:, 1]] = np.arange(N_HEADINGS)
#: Steps for which a cell seen to change (blocked after free, or free after blocked) marks something moving near.
MOVER_MEMORY = 3
#: Steps a guess about a thing first seen near the UAV lives (:meth:`Frame.track`'s ``suspect_range``).
SUSPECT_LIFE = 2


#: Vetoes of one move onto a goal cell after which it is barred (:meth:`Frame.veto`).
BAR_AFTER = 2


class Distances(NamedTuple):
    """What :meth:`Frame.distances` plans with, over the box around what was seen (cells relative to ``low``)."""

    #: The length of the shortest way to the nearest goal cell from every cell; ``inf`` where none is known.
    field: np.ndarray
    #: What a move of one cell into each cell costs, per cell of length.
    weight: np.ndarray
    #: The box's corner in the frame.
    low: tuple[int, int]
    #: ``(N_HEADINGS, height, width)``: True where a move along that heading out of that cell is barred (a move
    #: onto a goal cell the learner vetoed :data:`BAR_AFTER` times), so no way begins with it.
    bars: np.ndarray


class Frame:
    """One hypothesis of the starting heading's parity: a position, what was seen where, and the goal's cells.

    Cells are ``(row, col)`` of a square of ``2 * extent + 1`` cells with the start at its centre, steps are
    the memory's observations; ``NEVER`` marks a cell never seen so. The square widens (:meth:`ensure`) when
    the flight needs more, so ``extent`` is where it begins, not a bound on the map.
    """

    def __init__(self, parity: int, extent: int) -> None:
        size = 2 * extent + 1
        self.parity = parity
        self.extent = extent
        self.position = np.array([extent, extent], dtype=np.int64)
        self.seen_free = np.full((size, size), NEVER, dtype=np.int64)
        self.seen_blocked = np.full((size, size), NEVER, dtype=np.int64)
        self.vetoed = np.full((size, size), NEVER, dtype=np.int64)
        self.moved = np.full((size, size), NEVER, dtype=np.int64)  # last seen to change: something moving
        self.first_blocked = np.full((size, size), NEVER, dtype=np.int64)  # first seen blocked
        self.goals: np.ndarray | None = None  # (k, 2) candidate cells of the goal
        # What moves: row, col, course (d_row, d_col), step begun, and the group of courses begun with it (a
        # negative group: a track turned back at a wall, a guess that finds nothing).
        self.tracks = np.zeros((0, 6), dtype=np.int64)
        self.groups_begun = 0
        self.suspects = np.zeros((0, 4), dtype=np.int64)  # row, col, step, group: things first seen near, maybe moving
        self.barred = np.zeros((0, 4), dtype=np.int64)  # row, col, heading, step: moves onto a goal cell vetoed
        self.low = self.position.copy()  # the box of every cell marked so far
        self.high = self.position.copy()
        self._cached: tuple | None = None  # the last distances and what they were computed from

    def copy(self) -> Frame:
        other = Frame.__new__(Frame)
        other.__dict__ = {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in self.__dict__.items()}
        return other

    def inside(self, cells: np.ndarray) -> np.ndarray:
        return np.all((cells >= 0) & (cells < 2 * self.extent + 1), axis=-1)

    def ensure(self, cells: np.ndarray, margin: int) -> None:
        """Widen the square on every side, by at least :data:`WIDEN_BY` cells, until every cell of ``cells``
        (k, 2) lies ``margin`` cells or more inside it. What was seen keeps its cell: every cell and position
        moves by the cells added before it, and the start stays at the centre."""
        cells = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
        if not len(cells):
            return
        need = max(margin - int(cells.min()), int(cells.max()) + margin - 2 * self.extent, 0)
        if not need:
            return
        pad = max(need, WIDEN_BY)
        for name in ("seen_free", "seen_blocked", "vetoed", "moved", "first_blocked"):
            setattr(self, name, np.pad(getattr(self, name), pad, constant_values=NEVER))
        for name in ("tracks", "suspects", "barred"):
            moved = getattr(self, name).copy()
            moved[:, :2] += pad
            setattr(self, name, moved)
        self.position, self.low, self.high = self.position + pad, self.low + pad, self.high + pad
        if self.goals is not None:
            self.goals = self.goals + pad
        self.extent += pad
        self._cached = None  # its box corner is in the old cells

    def _grow(self, cells: np.ndarray) -> None:
        if len(cells):
            self.low = np.minimum(self.low, cells.min(axis=0))
            self.high = np.maximum(self.high, cells.max(axis=0))

    def look(self, heading: int, reading: int, max_range: int, step: int, free_margin: int = 0) -> None:
        """Mark one beam's reading: free up to it, blocked at it unless it is the sensor's range; with
        ``free_margin``, the last that many cells before a blocked cell are left as they were, not marked free
        (behind noise a reading one cell too long shows the wall's own cell free, and seen blocked again later
        it would look like something that came there, to be forgotten)."""
        ray = self.position + np.arange(1, reading + 1)[:, None] * HEADINGS[heading]
        ray = ray[self.inside(ray)]
        margin = free_margin if reading < max_range else 0
        free = ray[: max(reading - 1 - margin, 0)] if len(ray) >= reading else ray
        rows, cols = free[:, 0], free[:, 1]
        emptied = self.seen_blocked[rows, cols] > self.seen_free[rows, cols]  # something moved off
        self.moved[rows[emptied], cols[emptied]] = step
        self.seen_free[rows, cols] = step
        self._grow(ray)
        if reading < max_range and len(ray) == reading:
            row, col = ray[-1]
            if self.seen_free[row, col] > self.seen_blocked[row, col]:  # something moved in
                self.moved[row, col] = step
            self.seen_blocked[row, col] = step
            if self.first_blocked[row, col] == NEVER:
                self.first_blocked[row, col] = step

    def veto(self, heading: int, step: int, bar: bool = True) -> None:
        """The learner predicts the move of one cell along ``heading`` to collide: keep out of that cell, or,
        where it may be the goal's (which the planner keeps passable whatever was seen there), with ``bar``
        bar that move alone once vetoed :data:`BAR_AFTER` times (the verdict may change as the UAV waits and
        looks again), so that the way goes in from another side instead of turning back and forth at this one."""
        cell = self.position + HEADINGS[heading]
        if not self.inside(cell):
            return
        if self.goals is not None and np.all(self.goals == cell, axis=1).any():
            if bar:
                move = np.array([[*self.position, heading, step]], dtype=np.int64)
                self.barred = np.concatenate([self.barred, move])
        else:
            self.vetoed[cell[0], cell[1]] = step
            self._grow(cell[None])

    def barred_moves(self, step: int, forget_after: int | None) -> np.ndarray:
        """The moves onto a goal cell the learner vetoed :data:`BAR_AFTER` times (``(k, 3)``: row, col, heading),
        each veto counted ``forget_after`` steps as a vetoed cell is."""
        barred = self.barred if forget_after is None else self.barred[step - self.barred[:, 3] <= forget_after]
        moves, counts = np.unique(barred[:, :3], axis=0, return_counts=True)
        return moves[counts >= BAR_AFTER].reshape(-1, 3)

    def fit_goal(self, heading: int, bearing: int, squared: int) -> bool:
        """Keep the goal cells that lie ``sqrt(squared)`` cells away at ``bearing``; False when none is left."""
        if self.goals is None:
            reach = math.isqrt(squared)
            offsets = [
                (d_row, d_col)
                for d_row in range(-reach, reach + 1)
                for d_col in range(-reach, reach + 1)
                if d_row * d_row + d_col * d_col == squared
            ]
            self.goals = self.position + np.array(offsets, dtype=np.int64).reshape(-1, 2)
            self.ensure(self.goals, MARGIN + 1)  # every cell the goal may be in is planned with
        offsets = self.goals - self.position
        keep = (offsets**2).sum(axis=1) == squared
        position = tuple(self.position)
        keep &= np.array([relative_bearing(position, heading, tuple(g)) == bearing for g in self.goals], dtype=bool)
        self.goals = self.goals[keep]
        self._grow(self.goals)
        return len(self.goals) > 0

    def blocked(self, step: int, forget_after: int | None) -> np.ndarray:
        """Where the planner keeps out: seen blocked since last seen free, or vetoed by the learner (its verdict
        stands over the readings). With ``forget_after``, a veto and a cell seen blocked after it was seen free
        (something came there, and may go) count only that many steps; a cell never seen free stays blocked,
        for a wall forgotten would let a pocket look open again."""
        blocked = self.seen_blocked > self.seen_free
        vetoed = self.vetoed != NEVER
        if forget_after is not None:
            came = self.seen_free != NEVER
            blocked &= ~came | (step - self.seen_blocked <= forget_after)
            vetoed &= step - self.vetoed <= forget_after
        return blocked | vetoed

    def track(
        self, step: int, previous_free: np.ndarray, horizon: int, suspect_range: int = 0, turn_unseen: bool = False
    ) -> None:
        """Follow what was seen to move, presuming it keeps its course (the constant velocity of tracking: one
        cell a step along one of the 8 headings). A cell seen blocked this step after it was seen free came to
        hold something from a neighbour not seen free at the last observation (``previous_free``, the steps
        each cell was last seen free before this observation) and not seen blocked now: one track per such
        course. A cell seen blocked again after something came there holds what turned back (or waits): one
        track per course out of it. A cell seen free this step that was seen blocked at the last observation
        was left for a neighbour: one track per course into each neighbour not seen free now (where it went is
        among them); none where what came into a neighbour is followed already, nor along a course a track
        already follows out of the cell. So what was first seen where nothing had been seen free (it may have
        been a wall) is followed once it leaves.

        The courses begun together for one cell are one thing's possible courses, a group. Where a track moves
        into a cell seen filled this step (seen blocked after seen free), what it follows is there: the other
        courses of its group are dropped, and what came into that cell is begun again only along the courses
        of the tracks that found it there (so a course seen kept is followed twice, and outweighs a guess about
        another thing).
        Each step a track moves on by its course, and is dropped where a reading shows its cell free, and
        ``horizon`` steps after it began. A track whose next cell is a wall (seen blocked before this
        observation and never seen free) turns back instead: it stays in its cell this step with the opposite
        course, begun again (what cannot go on turns back, or at least stops; one guess, which finds nothing,
        for it may meet another thing's arrival by chance). With ``turn_unseen``, a track whose next cell was
        never seen at all goes on, and is turned back so as well, for a wall may be there: most movers lost from
        sight turn back at the map's edge, which the beams seldom show where they meet it (a guess turned back
        does not turn back again at the next such cell, lest each step of it beget another).

        With ``suspect_range``, what is first seen (in a cell never seen free) within that many cells of the UAV,
        alone (no neighbour last seen blocked: a wall's next cell lies beside one seen), may be something moving
        toward it rather than a wall: one track per course out of its cell, for
        :data:`SUSPECT_LIFE` steps, all dropped where the next observation shows the cell blocked still (it
        stayed: a wall, or at least not coming this step)."""
        tracks = self.tracks[step - self.tracks[:, 4] < horizon]
        rows, cols, begun = self.suspects[:, 0], self.suspects[:, 1], self.suspects[:, 2]
        over = (step - begun >= SUSPECT_LIFE) | ((begun == step - 1) & (self.seen_blocked[rows, cols] == step))
        tracks = tracks[~np.isin(tracks[:, 5], self.suspects[over, 3])]
        self.suspects = self.suspects[~over]
        ahead = tracks[:, :2] + tracks[:, 2:4]
        into = self.inside(ahead)
        rows, cols = np.where(into, ahead[:, 0], 0), np.where(into, ahead[:, 1], 0)
        # Not a cell first seen blocked now: that may be the very thing followed, moving on along a beam.
        wall = into & (self.first_blocked[rows, cols] != NEVER) & (self.first_blocked[rows, cols] < step)
        wall &= self.seen_free[rows, cols] == NEVER
        turning = wall
        if turn_unseen:  # a cell never seen may hold a wall too: what moves into one is guessed to turn back
            unseen = ~into | ((self.seen_free[rows, cols] == NEVER) & (self.seen_blocked[rows, cols] == NEVER))
            turning = wall | (unseen & (tracks[:, 5] >= 0))
        turned = tracks[turning]
        turned = turned[
            (self.seen_free[turned[:, 0], turned[:, 1]] != step) & ~np.isin(turned[:, 5], self.suspects[:, 3])
        ]
        turned[:, 2:4] *= -1
        turned[:, 4] = step
        tracks = tracks[~wall]
        tracks[:, :2] += tracks[:, 2:4]
        tracks = tracks[self.inside(tracks[:, :2])]
        tracks = tracks[self.seen_free[tracks[:, 0], tracks[:, 1]] != step]
        filled = (self.seen_blocked == step) & (self.moved == step)  # seen blocked now after seen free
        found = filled[tracks[:, 0], tracks[:, 1]] & (tracks[:, 5] >= 0)
        keep = found | ~np.isin(tracks[:, 5], tracks[found, 5])  # a group's other guesses are wrong
        tracks, found = tracks[keep], found[keep]
        came = np.argwhere(filled)
        inside, rows, cols = self._neighbours(came, -1)  # where each came from, per course
        possible = inside & (previous_free[rows, cols] != step - 1) & (self.seen_blocked[rows, cols] != step)
        # What a track found came along that track's course, not along the others it may have come by.
        finders = tracks[found]
        hit, at = np.nonzero((finders[:, None, :2] == came[None]).all(axis=-1))
        course = COURSES[finders[hit, 2], finders[hit, 3]]
        kept = possible[at, course]
        possible[at] = False
        possible[at, course] = kept
        stayed = np.argwhere(
            (self.seen_blocked == step)
            & (self.seen_free != NEVER)
            & (self.seen_blocked > self.seen_free)
            & (self.moved < step)
        )
        inside_too, rows, cols = self._neighbours(stayed, 1)  # where each may go next: it turned back
        leaving = inside_too & (self.seen_blocked[rows, cols] != step)
        left = np.argwhere((self.seen_free == step) & (self.seen_blocked == step - 1))
        inside_left, rows, cols = self._neighbours(left, 1)  # where each may have gone, per course
        followed = (inside_left & filled[rows, cols]).any(axis=1)
        gone = inside_left & (self.seen_free[rows, cols] != step) & ~followed[:, None]
        # A course a track follows out of the cell already is not begun again.
        track, k = np.nonzero(((tracks[:, None, :2] - tracks[:, None, 2:4]) == left[None]).all(axis=-1))
        gone[k, COURSES[tracks[track, 2], tracks[track, 3]]] = False
        born = [tracks]
        near, outward = np.zeros((0, 2), dtype=np.int64), np.zeros((0, N_HEADINGS), dtype=bool)
        if suspect_range:  # not a scan of the whole frame every step where no guess is asked for
            near = np.argwhere((self.first_blocked == step) & (self.seen_free == NEVER))
            near = near[np.abs(near - self.position).max(axis=1) <= suspect_range]
            inside_near, rows, cols = self._neighbours(near, 1)
            # Alone: a wall's next cell lies beside one seen blocked, a mover's seldom does.
            alone = ~(inside_near & (self.seen_blocked[rows, cols] > self.seen_free[rows, cols])).any(axis=1)
            near, outward = near[alone], inside_near[alone]
        for cells, courses, sign in ((came, possible, 0), (stayed, leaving, 0), (left, gone, 1), (near, outward, 0)):
            cell, course = np.nonzero(courses)
            at = cells[cell] + sign * HEADINGS[course]  # the cell it is in now
            group = self.groups_begun + cell
            self.groups_begun += len(cells)
            born.append(np.column_stack([at, HEADINGS[course], np.full(len(cell), step), group]).astype(np.int64))
        groups = self.groups_begun - len(near) + np.arange(len(near))  # begun last in the loop above
        self.suspects = np.concatenate([self.suspects, np.column_stack([near, np.full(len(near), step), groups])])
        turned[:, 5] = -1 - (self.groups_begun + np.arange(len(turned)))
        self.groups_begun += len(turned)
        self.tracks = np.concatenate([*born, turned])

    def _neighbours(self, cells: np.ndarray, sign: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For ``cells`` (k, 2) and each of the 8 courses, the neighbour ``cells + sign * course``: whether it is
        inside, and its row and column (0 where outside), each (k, 8)."""
        around = cells[:, None, :] + sign * HEADINGS[None, :, :]
        inside = self.inside(around)
        return inside, np.where(inside, around[..., 0], 0), np.where(inside, around[..., 1], 0)

    def threats(self, cells: np.ndarray, steps: int = 1) -> np.ndarray:
        """Per cell of ``cells`` (k, 2), how many tracks (:meth:`track`) move into it with their next step, or
        with their ``steps``-th step from now."""
        if not len(self.tracks):
            return np.zeros(len(cells), dtype=np.int64)
        ahead = self.tracks[:, :2] + steps * self.tracks[:, 2:4]
        return np.all(ahead[None, :, :] == np.asarray(cells)[:, None, :], axis=-1).sum(axis=1)

    def distances(
        self,
        step: int,
        forget_after: int | None,
        presume_gap: int = 0,
        unknown_cost: float = 1.0,
        mover_cost: float = 0.0,
    ) -> Distances:
        """The length of the shortest way to the nearest goal cell from every cell of the box around what was
        seen, the cost of a move of one cell into each cell, the box's corner and the barred moves out of each
        cell (:class:`Distances`); ``inf`` where no way is known or the cell is blocked. Unknown cells count as
        free (but see :func:`presumed_walls` for ``presume_gap``), a move into one ``unknown_cost`` times its
        length; a move into a cell next to one seen to change in the last ``MOVER_MEMORY`` steps (something
        moving was there) costs ``mover_cost`` more per cell. A barred move onto a goal cell
        (:meth:`barred_moves`) is no way."""
        size = 2 * self.extent + 1
        low = np.maximum(np.minimum(self.low, self.position) - MARGIN, 0)
        high = np.minimum(np.maximum(self.high, self.position) + MARGIN + 1, size)
        box = (slice(low[0], high[0]), slice(low[1], high[1]))
        blocked = self.blocked(step, forget_after)[box]
        if presume_gap > 1:
            free = self.seen_free[box] > self.seen_blocked[box]
            blocked = blocked | presumed_walls(blocked, free, presume_gap)
        blocked[tuple(self.position - low)] = False
        passable = ~blocked
        weight = np.where((self.seen_free[box] == NEVER) & (self.seen_blocked[box] == NEVER), unknown_cost, 1.0)
        if mover_cost > 0:
            moving = (self.moved[box] != NEVER) & (step - self.moved[box] <= MOVER_MEMORY)
            near = np.zeros((moving.shape[0] + 2, moving.shape[1] + 2), dtype=bool)
            for d_row in (-1, 0, 1):
                for d_col in (-1, 0, 1):
                    near[1 + d_row : 1 + d_row + moving.shape[0], 1 + d_col : 1 + d_col + moving.shape[1]] |= moving
            weight = weight + mover_cost * near[1:-1, 1:-1]
        barred = self.barred_moves(step, forget_after)
        key = (tuple(low), passable.shape, passable.tobytes(), self.goals.tobytes(), weight.tobytes(), barred.tobytes())
        if self._cached is not None and self._cached[0] == key:  # rotations and re-seen cells change nothing
            return self._cached[1]
        height, width = passable.shape
        distance = np.full((height + 2, width + 2), np.inf)
        goals = self.goals - low
        goals = goals[np.all((goals >= 0) & (goals < (height, width)), axis=1)]
        distance[goals[:, 0] + 1, goals[:, 1] + 1] = 0.0
        passable[goals[:, 0], goals[:, 1]] = True  # the goal is a free cell, whatever a misreading said
        through = np.full((height + 2, width + 2), np.inf)
        weights = np.ones((height + 2, width + 2))
        weights[1:-1, 1:-1] = weight
        bars = np.zeros((N_HEADINGS, height, width), dtype=bool)  # per heading, the cells it may not leave by
        cells = barred[:, :2] - low
        kept = np.all((cells >= 0) & (cells < (height, width)), axis=1)
        bars[barred[kept, 2], cells[kept, 0], cells[kept, 1]] = True
        for _ in range(height * width):
            through[1:-1, 1:-1] = np.where(passable, distance[1:-1, 1:-1], np.inf)
            inner = distance[1:-1, 1:-1]
            best = inner.copy()
            for heading, ((d_row, d_col), cost) in enumerate(zip(HEADINGS, STEP_COST)):
                rows, cols = slice(1 + d_row, 1 + d_row + height), slice(1 + d_col, 1 + d_col + width)
                way = through[rows, cols] + cost * weights[rows, cols]
                np.minimum(best, np.where(bars[heading], np.inf, way) if kept.any() else way, out=best)
            if np.array_equal(best, inner):
                break
            distance[1:-1, 1:-1] = best
        field = np.where(passable, distance[1:-1, 1:-1], np.inf)
        field.flags.writeable = weight.flags.writeable = bars.flags.writeable = False
        self._cached = (key, Distances(field, weight, (int(low[0]), int(low[1])), bars))
        return self._cached[1]


def presumed_walls(blocked: np.ndarray, free: np.ndarray, gap: int) -> np.ndarray:
    """The cells presumed blocked because walls run on: not known free, and between two blocked cells of one
    row, column or diagonal at most ``gap`` cells apart with no known free cell between them. Sparse rays
    show a wall as scattered cells; without this the planner tries every gap between them in turn."""
    height, width = blocked.shape
    pad = gap
    b = np.zeros((height + 2 * pad, width + 2 * pad), dtype=bool)
    f = np.zeros_like(b)
    b[pad:-pad, pad:-pad], f[pad:-pad, pad:-pad] = blocked, free
    presumed = np.zeros_like(b)
    for d_row, d_col in ((0, 1), (1, 0), (1, 1), (1, -1)):
        rows = [slice(pad + k * d_row, pad + k * d_row + height) for k in range(gap + 1)]
        cols = [slice(pad + k * d_col, pad + k * d_col + width) for k in range(gap + 1)]
        for g in range(2, gap + 1):
            ends = blocked & b[rows[g], cols[g]]
            for k in range(1, g):
                ends &= ~f[rows[k], cols[k]]
            for k in range(1, g):
                presumed[rows[k], cols[k]] |= ends
    return presumed[pad:-pad, pad:-pad] & ~free


class OccupancyMemory:
    """What one episode's flight has sensed, in both frames until the goal's distance rules one out.

    :param extent: cells the frames reach from the start in each direction at first; they widen as the flight
        needs (:meth:`Frame.ensure`), so a map of any size can be flown (on a map up to ``extent - max_range - 3``
        cells across the UAV's own moves never widen them, while ``max_range >= 2 * max_speed``).
    :param max_range: the sensor's range: a reading of it shows no blocked cell.
    :param track_horizon: steps for which each frame follows what it saw move (:meth:`Frame.track`; 0: never).
    :param suspect_range: cells from the UAV within which what is first seen may be moving (:meth:`Frame.track`).
    :param turn_unseen: whether a track moving into a cell never seen is guessed to turn back there as well
        (:meth:`Frame.track`).
    :param free_margin: cells before each reading's blocked cell not marked free (:meth:`Frame.look`).
    :param max_speed: the UAV's top speed: two forward moves at it stay inside the frames too.
    """

    def __init__(
        self,
        extent: int,
        max_range: int,
        track_horizon: int = 0,
        suspect_range: int = 0,
        turn_unseen: bool = False,
        free_margin: int = 0,
        max_speed: int = 0,
    ) -> None:
        self.extent = extent
        self.free_margin = free_margin
        self.suspect_range = suspect_range
        self.turn_unseen = turn_unseen
        self.max_range = max_range
        self.track_horizon = track_horizon
        #: Cells kept inside a frame around the UAV: a beam's reach (or two forward moves at the top speed, which
        #: keeping clear of a track looks along), the neighbours of what it saw and the planner's margin, so
        #: that a frame widened as the flight goes plans as one that was wide all along.
        self.reach = max(max_range, 2 * max_speed) + MARGIN + 2
        self.frames = [Frame(parity, extent) for parity in (0, 1)]
        self.turns = 0  # rotations flown, right positive: the frame heading is turns + parity
        self.step = 0
        self.last_action: int | None = None
        self.last_speed = 1
        self.waited = False  # the last action was a wait to look again (MapSeeker's confirm)
        #: Times every frame was contradicted and the memory began again where the UAV was (an action that was
        #: not flown as returned, e.g. replaced by a wrapper, is one way).
        self.restarts = 0

    def copy(self) -> OccupancyMemory:
        other = OccupancyMemory.__new__(OccupancyMemory)
        other.__dict__ = self.__dict__ | {"frames": [frame.copy() for frame in self.frames]}
        return other

    def heading(self, frame: Frame) -> int:
        return (self.turns + frame.parity) % N_HEADINGS

    @property
    def frame(self) -> Frame:
        """The frame the seeker plans in: the first one not ruled out."""
        return self.frames[0]

    def fly(self, action: int, speed: int) -> None:
        """Move every frame by the action just flown (from an observation of ``speed``)."""
        if action == FORWARD:
            for frame in self.frames:
                frame.position = frame.position + speed * HEADINGS[self.heading(frame)]
                frame.ensure(frame.position, self.reach)
        elif action == LEFT:
            self.turns -= 1
        elif action == RIGHT:
            self.turns += 1
        elif action not in (FASTER, SLOWER):
            raise ValueError(f"action must be one of {FORWARD}..{SLOWER}, got {action}")

    def observe(self, offsets: list[int], readings: list[int], bearing: int, distance: float) -> None:
        """Mark the readings and fit the goal in every frame; drop the frames the goal contradicts."""
        self.step += 1
        squared = round(distance * distance)
        kept = []
        for frame in self.frames:
            heading = self.heading(frame)
            if frame.fit_goal(heading, bearing, squared):
                kept.append(frame)
        if not kept:  # every frame contradicted: begin again from here
            self.restarts += 1
            self.frames, self.turns = [Frame(parity, self.extent) for parity in (0, 1)], 0
            kept = [frame for frame in self.frames if frame.fit_goal(self.heading(frame), bearing, squared)]
        self.frames = kept
        for frame in self.frames:
            heading = self.heading(frame)
            frame.ensure(frame.position, self.reach)
            if self.track_horizon:  # a track moves a cell and looks at the cells around it: keep those inside
                frame.ensure(frame.tracks[:, :2], 2)
            previous_free = frame.seen_free.copy() if self.track_horizon else None
            frame.seen_free[frame.position[0], frame.position[1]] = self.step
            for offset, reading in zip(offsets, readings):
                frame.look((heading + offset) % N_HEADINGS, int(reading), self.max_range, self.step, self.free_margin)
            if self.track_horizon:
                frame.track(self.step, previous_free, self.track_horizon, self.suspect_range, self.turn_unseen)
