"""``UavGridVecEnv``: many UAV grids stepped at once in NumPy, as a Stable-Baselines3 ``VecEnv``."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvStepReturn

from envs import movers as mover_rule
from envs import rendering
from envs.checks import check_integer, check_seed
from envs.config import FASTER, FORWARD, LEFT, RIGHT, SLOWER, UavGridConfig, build_info, build_step_infos
from envs.maps import Mover
from envs.physics import N_HEADINGS, add_noise, beam_offsets, collides, distance_table, noise_offsets
from envs.uav_grid import MOVER_BLOCK, NOISE_BLOCK

#: Each action's turn (in 45 degree steps) and change of speed, looked up for all envs in one gather.
TURNS = np.zeros(5, dtype=np.int64)
TURNS[LEFT], TURNS[RIGHT] = -1, 1
SPEED_CHANGES = np.zeros(5, dtype=np.int64)
SPEED_CHANGES[FASTER], SPEED_CHANGES[SLOWER] = 1, -1

# Rows of the batched env's state (one column per env). The UAV's cell is its flat cell in the padded maps
# (envs.movers), so moving, sensing and meeting movers each index by it directly.
POSITION, HEADING, SPEED, STEPS = 0, 1, 2, 3
FORWARD_TRUE = 4  # the last forward reading before noise, movers included
FORWARD_MAP = 5  # and from the map alone
FIRST_READING = 6  # the episode's first forward reading, for the info of an auto-reset (built when read)
MOVERS = 7  # then the movers' cells, their headings and every beam's window


class StepInfos(Sequence):
    """The infos of one batched step: a sequence of dicts, built when first read.

    Building ``num_envs`` dicts every step would cost more than the step itself, and a bare ``VecEnv.step``
    reads none. SB3 reads them by index, iteration and slicing, which all work here as on a list; its algorithms
    and ``VecMonitor`` iterate or slice them every step, which builds them all at once (``build_step_infos``), and
    an index builds one.
    """

    __slots__ = ("_columns", "_lists", "_read", "_complete", "terminal", "_by_mover", "_cell_tuples", "_base")

    def __init__(
        self, env: UavGridVecEnv, collision: np.ndarray, truncated: np.ndarray, by_mover: np.ndarray | None = None
    ) -> None:
        self._by_mover = by_mover
        self._cell_tuples, self._base = env._cell_tuples, env._base
        self._columns = (collision, env._state[env._info_rows], truncated)  # the fancy index copies the rows
        self._lists: list[list] | None = None
        self._read: dict[int, dict[str, Any]] = {}  # built one by one, by index
        self._complete: list[dict[str, Any]] | None = None  # all of them
        self.terminal: dict[int, np.ndarray] = {}

    def __len__(self) -> int:
        return len(self._columns[0])

    def _columns_as_lists(self) -> list:
        """The ``build_step_infos`` arguments, in its order."""
        if self._lists is None:
            collision, (distance, position, heading, speed, steps), truncated = self._columns
            cells = self._cell_tuples
            positions = [cells[cell] for cell in (position - self._base).tolist()]
            collided = np.flatnonzero(collision).tolist()
            by_mover = [False] * len(collided) if self._by_mover is None else self._by_mover[collided].tolist()
            causes = {i: "mover" if mover else "obstacle" for i, mover in zip(collided, by_mover)}
            distance, heading, speed, steps = np.vstack((distance, heading, speed, steps)).tolist()
            self._lists = [distance, positions, heading, speed, steps, truncated.tolist(), causes]
        return self._lists

    def _all(self) -> list[dict[str, Any]]:
        """Every info, those not read yet built now in one go (those read by index keep their identity)."""
        if self._complete is None:
            infos = build_step_infos(*self._columns_as_lists())
            for i, observation in self.terminal.items():
                infos[i]["terminal_observation"] = observation
            for i, info in self._read.items():
                infos[i] = info
            self._complete = infos
        return self._complete

    def __iter__(self):
        return iter(self._all())

    def __getitem__(self, index):
        if isinstance(index, slice):
            return self._all()[index]
        if self._complete is not None:
            return self._complete[index]
        index = range(len(self))[index]
        info = self._read.get(index)
        if info is None:
            *columns, causes = self._columns_as_lists()
            one = [[column[index]] for column in columns]
            info = build_step_infos(*one, {0: causes[index]} if index in causes else {})[0]
            if index in self.terminal:
                info["terminal_observation"] = self.terminal[index]
            self._read[index] = info
        return info

    def __repr__(self) -> str:
        return repr(self._all())

    # As a list compares and concatenates: equal to a list (or another step's infos) of the same dicts.
    __hash__ = None  # type: ignore[assignment]

    def __eq__(self, other: object) -> bool:
        if isinstance(other, (StepInfos, list)):
            return self._all() == list(other)
        return NotImplemented

    def __add__(self, other: list) -> list[dict[str, Any]]:
        return self._all() + list(other)

    def __radd__(self, other: list) -> list[dict[str, Any]]:
        return list(other) + self._all()


class UavGridVecEnv(VecEnv):
    """
    ``num_envs`` copies of :class:`envs.UavGridEnv` in one set of arrays: each step is a handful of NumPy
    operations on all envs, with the per-map sensor readings looked up in one table.

    It behaves exactly as ``DummyVecEnv`` of ``num_envs`` ``UavGridEnv(**env_kwargs)``: for the same seeds
    (``seed()``), options (``set_options()``) and actions it returns the same observations, rewards, dones and
    infos, including SB3's ``terminal_observation`` and ``TimeLimit.truncated``, and auto-resets finished envs.
    Spaces, rewards, start states and episode ends are :class:`envs.UavGridEnv`'s (see its tables), but for goal
    mode, which it refuses (``goal=``, or a ``G`` in the map: batch goal envs with ``make_vec_env``). As one set
    of arrays it has no per-env objects: ``set_attr`` and ``env_method`` raise, and ``get_attr`` gives the shared
    ``render_mode``, ``config``, spaces and ``metadata`` and the per-env ``grid``, ``start`` and ``movers``.
    Each env keeps its own RNG, seeded as ``gymnasium.Env.reset(seed=...)`` seeds it, so maps are drawn
    identically, and so are the movers and the sensor noise (each env draws its noise in blocks from its own
    RNG, as ``UavGridEnv`` does). Finished envs are reset at once (SB3's auto-reset), so stepping never meets a finished
    episode (where ``UavGridEnv.step`` raises). All maps must have one shape, and every env the same number of movers.
    ``get_attr("movers")`` lists each env's movers as ``UavGridEnv.movers`` does, ``envs.action_outcomes(vec)``
    the actions that would collide in each env. Movers, noise and beams cost nothing when they are off.

    :param num_envs: number of envs.
    :param render_mode: ``"rgb_array"`` or ``None``; ``get_images()`` then draws every env.
    :param env_kwargs: keyword arguments, those of :class:`envs.UavGridEnv` but goal mode's
        (``UavGridVecEnv(256, movers=4, beams=3)``).
    """

    def __init__(self, num_envs: int, render_mode: str | None = None, **env_kwargs: Any) -> None:
        num_envs = int(check_integer(num_envs, "num_envs", 1))  # an np.int64 count is a count, not a NumPy value
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be 'rgb_array' or None, got {render_mode!r}")
        self.config = UavGridConfig.of("UavGridVecEnv", env_kwargs, own=("num_envs", "render_mode"))
        if self.config.goal_mode:
            raise ValueError(
                "goal must be None for UavGridVecEnv (goal mode runs in UavGridEnv only): "
                "use make_vec_env('UavGrid-v0', env_kwargs={'goal': ...}) for batches of goal-reaching envs"
            )
        self._render_mode = render_mode
        super().__init__(num_envs, self.config.observation_space, self.config.action_space)
        self.metadata = {"render_modes": ["rgb_array"], "render_fps": 10}
        config = self.config
        shape = config.fixed_grid.shape if config.fixed_grid is not None else (config.height, config.width)
        self._shape = shape
        self._grids = np.zeros((num_envs, *shape), dtype=bool)
        self._starts = np.zeros((num_envs, 2), dtype=np.int64)
        self._has_map = np.zeros(num_envs, dtype=bool)
        #: Whether each env's map was drawn from its RNG (a reseeded reset that keeps it draws it again).
        self._map_drawn = np.zeros(num_envs, dtype=bool)
        self._rngs: list[np.random.Generator | None] = [None] * num_envs
        self._forward_reward = np.float32(config.forward_reward)
        self._collision_penalty = np.float32(config.collision_penalty)
        self._trails: list[list[tuple[int, int]]] = [[] for _ in range(num_envs)]
        # Movers, noise and beams (see UavGridEnv); none of it is touched when they are off.
        self._dynamic = config.dynamic
        self._n_movers = len(config.fixed_movers) + config.movers
        self._offsets = beam_offsets(config.beams)
        self._beam_headings = (np.arange(N_HEADINGS) + self._offsets[:, None]) % N_HEADINGS  # (beams, heading)
        self._all = np.arange(num_envs)
        padded_cells = (shape[0] + 2) * (shape[1] + 2)
        self._base = self._all * padded_cells
        self._padded = np.ones((num_envs, padded_cells), dtype=bool)
        self._flat_moves = mover_rule.flat_moves(shape[1])
        # Each padded cell's (row, col), one tuple for all envs and steps: infos share them, and as long-lived
        # tuples of ints they are not tracked by the garbage collector, nor then are the infos holding them.
        self._cell_tuples: list[tuple[int, int] | None] = [None] * padded_cells
        for row in range(shape[0]):
            for col in range(shape[1]):
                self._cell_tuples[mover_rule.flat_cells(row, col, shape[1])] = (row, col)
        self._ray_steps = mover_rule.ray_steps(*shape, config.max_range)
        # The sensor table over the padded maps, heading-major: a reading is the entry heading * stride + cell.
        self._table = np.zeros((N_HEADINGS, num_envs, padded_cells), dtype=np.int16)
        self._stride = num_envs * padded_cells
        # The state, one row per quantity and one column per env (the rows above, then the movers' cells and
        # headings, then every beam's window, oldest reading first): an auto-reset writes all of it in one go.
        self._first_window_row = MOVERS + 2 * self._n_movers
        self._n_rows = self._first_window_row + config.beams * config.window
        self._state = np.zeros((self._n_rows, num_envs), dtype=np.int64)
        forward_last = self._first_window_row + config.window - 1  # the forward window's latest reading
        self._info_rows = np.array([forward_last, POSITION, HEADING, SPEED, STEPS])
        # Each env's state at the start of its map's episodes, one for each row of its block of mover
        # placements (one in all when no mover is placed at random): an auto-reset at the start copies it.
        # The largest array of a large batch, so int32 while the last env's flat cells fit (4096 envs with
        # 7 beams: 38 MB instead of 75); the copy into the state widens it.
        start_dtype = np.int32 if num_envs * padded_cells < np.iinfo(np.int32).max else np.int64
        block = MOVER_BLOCK if config.movers else 1
        self._start_states = np.zeros((self._n_rows, num_envs, block), dtype=start_dtype)
        self._bind_views()
        self._map_movers: list[list[Mover]] = [[] for _ in range(num_envs)]
        n_fixed = self._n_movers - config.movers
        self._fixed_cells = np.zeros((num_envs, n_fixed), dtype=np.int64)  # without the env's base
        self._fixed_headings = np.zeros((num_envs, n_fixed), dtype=np.int64)
        self._start_candidates = np.zeros((num_envs, shape[0] * shape[1]), dtype=start_dtype)  # without the base
        self._start_counts = np.zeros(num_envs, dtype=np.int64)
        self._placement = np.zeros((num_envs, MOVER_BLOCK, 2 * config.movers))
        self._placement_row = np.full(num_envs, MOVER_BLOCK, dtype=np.int64)
        # Beam-major (beams, N, block): one gather gives every beam's offsets (-1, 0 or 1) of all envs.
        self._noise = np.zeros((config.beams, num_envs, NOISE_BLOCK), dtype=np.int8)
        self._noise_starts = (np.arange(config.beams)[:, None] * num_envs + self._all) * NOISE_BLOCK
        self._noise_row = np.full(num_envs, NOISE_BLOCK, dtype=np.int64)
        if config.fixed_grid is not None:
            for i in range(num_envs):
                self._set_map(i, config.fixed_grid, config.start, config.fixed_movers)
        self._actions = np.zeros(num_envs, dtype=np.int64)
        self._started = False  # as UavGridEnv, no step or picture before the first reset

    # Views of the state and of the sensor table, bound again in copies (deepcopy, pickle), where a copied view
    # would no longer be a view of the copied state.
    _VIEWS = ("_position", "_heading", "_speed", "_steps", "_forward_true", "_forward_map", "_first_reading")
    _VIEWS += ("_cells", "_mover_headings", "_windows", "_start_windows", "_flat_table")

    def _bind_views(self) -> None:
        state, k, config = self._state, self._n_movers, self.config
        # Unpacking the rows gives views of them, in the order of the row numbers above.
        self._position, self._heading, self._speed, self._steps = state[POSITION : STEPS + 1]
        self._forward_true, self._forward_map, self._first_reading = state[FORWARD_TRUE : FIRST_READING + 1]
        self._cells = state[MOVERS : MOVERS + k]  # (K, N), mover-major: reductions over movers are over rows
        self._mover_headings = state[MOVERS + k : MOVERS + 2 * k]
        windows, first = (config.beams, config.window), self._first_window_row
        self._windows = state[first:].reshape(*windows, self.num_envs)  # (beams, window, N)
        self._start_windows = self._start_states[first:].reshape(*windows, *self._start_states.shape[1:])
        self._flat_table = self._table.reshape(-1)

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        for name in self._VIEWS:
            del state[name]
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._bind_views()

    # -- state --------------------------------------------------------------------------------------------
    def _set_map(self, i: int, grid: np.ndarray, start: tuple[int, int], map_movers: list[Mover]) -> None:
        if grid.shape != self._shape:
            raise ValueError(f"grid must have the batched env's shape {self._shape}, got {grid.shape}")
        if len(map_movers) + self.config.movers != self._n_movers:
            raise ValueError(
                f"grid must give every env of the batched env {self._n_movers} movers (its own and movers="
                f"{self.config.movers}), got a map with {len(map_movers)}"
            )
        config = self.config
        height, width = self._shape
        self._grids[i] = grid
        self._starts[i] = start
        self._table[:, i].reshape(N_HEADINGS, height + 2, width + 2)[:, 1:-1, 1:-1] = distance_table(
            grid, config.max_range
        )
        self._has_map[i] = True
        self._map_movers[i] = map_movers
        self._padded[i] = mover_rule.padded(grid)
        if map_movers:
            rows, cols, headings = np.array(map_movers, dtype=np.int64).T
            self._fixed_cells[i] = mover_rule.flat_cells(rows, cols, width)
            self._fixed_headings[i] = headings
        starts = self._start_states[:, i]  # (rows, block)
        starts[POSITION] = mover_rule.flat_cells(start[0], start[1], width, self._base[i])
        starts[HEADING], starts[SPEED], starts[STEPS] = config.start_heading, config.start_speed, 0
        n_fixed = len(map_movers)
        starts[MOVERS : MOVERS + n_fixed] = (self._fixed_cells[i] + self._base[i])[:, None]
        starts[MOVERS + self._n_movers : MOVERS + self._n_movers + n_fixed] = self._fixed_headings[i][:, None]
        if config.movers:
            config.check_mover_start(map_movers, start)
            candidates = config.check_mover_room(grid, start, map_movers)
            self._start_candidates[i] = 0
            self._start_candidates[i, : len(candidates)] = mover_rule.flat_cells(
                candidates[:, 0], candidates[:, 1], width
            )
            self._start_counts[i] = len(candidates)
            if self._placement_row[i] < MOVER_BLOCK:
                self._precompute_placements(i)  # the rest of the block, around the new map's start
        elif not config.randomize_map:  # there every reset draws a new map and senses (_reset_env)
            self._start_readings(i)

    def _place_movers(self, envs: np.ndarray, positions: list[tuple[int, int]], rows: np.ndarray) -> None:
        """The random movers of ``envs`` placed not around their map's start but around ``positions``, from the
        rows ``rows`` of their blocks of placement uniforms (as ``UavGridEnv`` places them)."""
        if not self.config.movers:
            return
        candidates, counts = self._candidates_around(envs, positions)
        picks, headings = mover_rule.place(self._placement[envs, rows], counts)
        n_fixed = self._n_movers - self.config.movers
        self._cells[n_fixed:, envs] = (np.take_along_axis(candidates, picks, axis=1) + self._base[envs, None]).T
        self._mover_headings[n_fixed:, envs] = headings.T

    def _next_placements(self, envs: np.ndarray) -> np.ndarray:
        """The rows of their blocks of placement uniforms that the resets of ``envs`` take (a block used up is
        drawn anew from the env's RNG, as ``UavGridEnv`` draws it, and placed around the map's start)."""
        rows = self._placement_row[envs]
        used_up = rows == MOVER_BLOCK
        if used_up.any():
            for i in envs[used_up].tolist():
                self._placement[i] = self._rngs[i].random((MOVER_BLOCK, 2 * self.config.movers))
                self._placement_row[i] = 0
                self._precompute_placements(i)
            rows = self._placement_row[envs]
        self._placement_row[envs] = rows + 1
        return rows

    def _precompute_placements(self, i: int) -> None:
        """Place env ``i``'s random movers around its map's start for every row of its block at once: resets
        there then only copy them (``mover_rule.place`` is the same function ``UavGridEnv`` calls at each reset)."""
        if self._start_counts[i] < self.config.movers:
            return  # _set_map has refused this map already
        counts = np.full(MOVER_BLOCK, self._start_counts[i])
        picks, headings = mover_rule.place(self._placement[i], counts)
        starts, first = self._start_states[:, i], MOVERS + self._n_movers - self.config.movers
        starts[first : MOVERS + self._n_movers] = (self._start_candidates[i][picks] + self._base[i]).T
        starts[first + self._n_movers : self._first_window_row] = headings.T
        if not self.config.randomize_map:  # there every reset draws a new map and senses (_reset_env)
            self._start_readings(i)

    def _start_readings(self, i: int) -> None:
        """What env ``i``'s beams read at its map's start in each of its start states, before noise."""
        starts = self._start_states[:, i]
        readings, forward_map = self._beam_readings(
            starts[HEADING], starts[POSITION], starts[MOVERS : MOVERS + self._n_movers]
        )
        starts[FORWARD_TRUE] = starts[FIRST_READING] = readings[0]
        starts[FORWARD_MAP] = forward_map
        self._start_windows[:, :, i] = readings[:, None]

    def _candidates_around(self, envs: np.ndarray, positions: list[tuple[int, int]]) -> tuple[np.ndarray, np.ndarray]:
        """The flat cells (without the env's base) random movers may start on, around other cells than the start."""
        rows, counts = [], []
        for i, position in zip(envs.tolist(), positions):
            self.config.check_mover_start(self._map_movers[i], position)
            cells = self.config.check_mover_room(self._grids[i], position, self._map_movers[i])
            rows.append(mover_rule.flat_cells(cells[:, 0], cells[:, 1], self._shape[1]))
            counts.append(len(cells))
        candidates = np.zeros((len(rows), max(counts)), dtype=np.int64)
        for row, cells in zip(candidates, rows):
            row[: len(cells)] = cells
        return candidates, np.array(counts, dtype=np.int64)

    def _sense(self, envs: np.ndarray | None = None) -> np.ndarray:
        """Every beam's reading ``(beams, n)`` of ``envs`` (all when ``None``): ahead then left to right, movers
        included, with the sensor's noise (as ``UavGridEnv._sense``); all beams in one gather."""
        if envs is None:
            readings, forward_map = self._beam_readings(self._heading, self._position, self._cells)
            self._forward_map[:], self._forward_true[:] = forward_map, readings[0]
        else:
            readings, forward_map = self._beam_readings(self._heading[envs], self._position[envs], self._cells[:, envs])
            self._forward_map[envs], self._forward_true[envs] = forward_map, readings[0]
        if self.config.sensor_noise > 0:
            readings = self._noisy(envs, readings)
        return readings

    def _noisy(self, envs: np.ndarray | None, readings: np.ndarray) -> np.ndarray:
        """``readings`` ``(beams, n)`` of ``envs`` (all when ``None``) with the sensor's noise, each env's from
        the next row of its own block."""
        rows = self._noise_row if envs is None else self._noise_row[envs]
        used_up = np.flatnonzero(rows == NOISE_BLOCK)
        if len(used_up):
            for i in (used_up if envs is None else envs[used_up]).tolist():
                uniforms = self._rngs[i].random((NOISE_BLOCK, self.config.beams))
                self._noise[:, i] = noise_offsets(uniforms, self.config.sensor_noise).T
                self._noise_row[i] = 0
            rows = self._noise_row if envs is None else self._noise_row[envs]
        starts = self._noise_starts if envs is None else self._noise_starts[:, envs]
        off = self._noise.reshape(-1)[starts + rows]
        if envs is None:
            self._noise_row += 1  # rows is a view of it: off is taken already
        else:
            self._noise_row[envs] = rows + 1
        return add_noise(readings, off, self.config.max_range)

    def _beam_readings(
        self, heading: np.ndarray, position: np.ndarray, cells: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """What every beam reads ``(beams, n)`` before noise, movers included, and ahead from the map alone
        ``(n,)``, for UAVs at flat cells ``position`` (in the padded maps) facing ``heading``, among movers at
        flat cells ``(K, n)``."""
        beam_headings = heading[None] if self.config.beams == 1 else self._beam_headings[:, heading]
        readings = self._flat_table[beam_headings * self._stride + position].astype(np.int64)
        forward_map = readings[0]
        if self._n_movers:
            readings = mover_rule.mover_distance(readings, position, beam_headings, cells[:, None], self._ray_steps)
        return readings, forward_map

    def _map_reading(self) -> np.ndarray:
        """Every UAV's forward reading from its map alone."""
        return self._flat_table[self._heading * self._stride + self._position]

    def _obs(self, envs: np.ndarray | None = None) -> np.ndarray:
        """The forward window, the speed, then the other beams' windows (last readings in reading mode), of
        ``envs`` (all when ``None``)."""
        windows, speed = self._windows, self._speed
        if envs is not None:
            windows, speed = windows[:, :, envs], speed[envs]
        if self.config.observation == "reading":
            windows = windows[:, -1:]
        n, width = len(speed), windows.shape[1]
        obs = np.empty((n, width * self.config.beams + 1), dtype=np.float32)
        obs[:, :width] = windows[0].T
        obs[:, width] = speed
        if self.config.beams > 1:
            obs[:, width + 1 :] = windows[1:].reshape(-1, n).T
        return obs

    def _cell(self, i: int) -> tuple[int, int]:
        """The UAV's ``(row, col)`` in env ``i``."""
        return self._cell_tuples[int(self._position[i] - self._base[i])]

    def _reset_info(self, i: int) -> dict[str, Any]:
        return build_info(
            False,
            int(self._windows[0, -1, i]),
            self._cell(i),
            int(self._heading[i]),
            int(self._speed[i]),
            int(self._steps[i]),
        )

    def _copy_start(self, envs: np.ndarray, with_noise: bool = False) -> np.ndarray | int:
        """Put ``envs`` in their map's start state, with the movers of the next row of their placement blocks;
        return those rows. The readings are those before noise (stale on random maps, where nothing is sensed
        in advance), or with ``with_noise`` the sensor's noise drawn on them."""
        rows = self._next_placements(envs) if self.config.movers else 0
        starts = self._start_states[:, envs, rows]  # a copy: the noise goes on it before it is written back
        if with_noise:
            windows = starts[self._first_window_row :].reshape(self.config.beams, self.config.window, len(envs))
            readings = self._noisy(envs, windows[:, 0])  # before noise, all of a start window's readings are one
            windows[:] = readings[:, None]
            starts[FIRST_READING] = readings[0]
        self._state[:, envs] = starts
        return rows

    def _reset_env(self, i: int, seed: int | None, options: dict) -> dict[str, Any]:
        if seed is not None or self._rngs[i] is None:
            self._rngs[i] = seeding.np_random(seed)[0]
            # A new RNG: the blocks drawn from the old one are dropped.
            self._noise_row[i], self._placement_row[i] = NOISE_BLOCK, MOVER_BLOCK
        options = self.config.check_options(options)
        grid = self._grids[i] if self._has_map[i] else None
        start = tuple(int(v) for v in self._starts[i])
        redraw = seed is not None and bool(self._map_drawn[i])
        new_grid, start, position, heading, speed, movers = self.config.begin_episode(
            options, grid, start, self._rngs[i], redraw
        )
        if new_grid is not None:
            self._set_map(i, new_grid, start, movers)
            self._map_drawn[i] = "grid" not in options  # else from the option, not from the RNG
        envs = np.array([i])
        rows = self._copy_start(envs)
        self._heading[i], self._speed[i] = heading, speed
        if position != start:
            self._position[i] = mover_rule.flat_cells(position[0], position[1], self._shape[1], self._base[i])
            self._place_movers(envs, [position], rows)
        readings = self._sense(envs)
        self._windows[:, :, i] = readings
        self._first_reading[i] = readings[0, 0]
        self._trails[i] = [position]
        return self._reset_info(i)

    # -- VecEnv API ---------------------------------------------------------------------------------------
    def seed(self, seed: int | None = None) -> Sequence[None | int]:
        """SB3's ``seed``: env ``i`` is seeded with ``seed + i`` at the next reset; ``seed`` must be None or an
        integer >= 0."""
        if seed is not None:
            seed = int(check_seed(seed))
        return super().seed(seed)

    def reset(self) -> np.ndarray:
        self._started = True
        for i in range(self.num_envs):
            self.reset_infos[i] = self._reset_env(i, self._seeds[i], self._options[i])
        self._reset_seeds()
        self._reset_options()
        return self._obs()

    def step_async(self, actions: np.ndarray) -> None:
        if not self._started:
            raise RuntimeError("step: no episode has begun; call reset() first")
        actions = np.asarray(actions)
        n_actions = self.config.n_actions
        if actions.size != self.num_envs or actions.dtype.kind not in "iu":
            flat = actions.reshape(-1)
            if actions.size != self.num_envs or actions.dtype.kind not in "iuf" or not np.all(flat == np.round(flat)):
                raise ValueError(f"actions must be {self.num_envs} integers in 0..{n_actions - 1}, got {actions!r}")
        actions = actions.reshape(self.num_envs).astype(np.int64, copy=False)
        if actions.min() < 0 or actions.max() >= n_actions:
            self.config.check_action(actions[(actions < 0) | (actions >= n_actions)][0])
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        config = self.config
        actions = self._actions
        heading, speed, position = self._heading, self._speed, self._position
        forward = actions == FORWARD
        by_mover = None
        if self._n_movers:
            # The last observation saw the UAVs and the movers where they are now: its true reading is the distance.
            distance = self._forward_true
            collision = forward & collides(distance, speed)
            by_mover = collision & (distance < self._forward_map)
        else:
            collision = forward & collides(self._map_reading(), speed)
        move = forward & ~collision
        position += (speed * move) * self._flat_moves[heading]
        heading += TURNS[actions]
        heading &= N_HEADINGS - 1  # modulo 8, in place
        if config.speed_control:
            speed += SPEED_CHANGES[actions]  # faster at the top speed, or slower at 1, changes nothing:
            np.minimum(np.maximum(speed, 1, out=speed), config.max_speed, out=speed)
        self._steps += 1
        windows = self._windows
        windows[:, :-1] = windows[:, 1:]
        paid = move
        if self._dynamic:
            if self._n_movers:
                hit = mover_rule.advance(
                    self._padded.reshape(-1),
                    self._cells,
                    self._mover_headings,
                    position,
                    config.mover_speed,
                    self._flat_moves,
                )
                by_mover |= hit & ~collision
                collision |= hit
                paid = move & ~hit  # the move happened, but the step is a collision: it earns no forward reward
            windows[:, -1] = self._sense()
        else:
            windows[0, -1] = self._map_reading()
        rewards = paid * self._forward_reward - collision * self._collision_penalty
        if config.max_episode_steps is None:
            truncated = np.zeros(self.num_envs, dtype=bool)
        else:
            truncated = ~collision & (self._steps >= config.max_episode_steps)
        dones = collision | truncated
        if self._render_mode is not None:
            for i in np.flatnonzero(move).tolist():
                self._trails[i].append(self._cell(i))
        infos = StepInfos(self, collision, truncated, by_mover)
        obs = self._obs()
        done = np.flatnonzero(dones)
        if len(done):
            infos.terminal = dict(zip(done.tolist(), obs[done]))
            self._auto_reset(done)
            obs[done] = self._obs(done)
        return obs, rewards.astype(np.float32, copy=False), dones, infos

    def _auto_reset(self, done: np.ndarray) -> None:
        if self.config.randomize_map:
            for i in done.tolist():
                self.reset_infos[i] = self._reset_env(i, None, {})
            return
        # The map is kept, so every finished env goes back to its start at once, and reads what was read there.
        self._copy_start(done, with_noise=self.config.sensor_noise > 0)
        if self._render_mode is not None:
            for i in done.tolist():
                self._trails[i] = [self._cell(i)]
        self._reset_pending[done] = True

    @property
    def reset_infos(self) -> list[dict[str, Any]]:
        """SB3's ``reset_infos``: each env's info of its last reset. Those of auto-resets at the map's start are
        built when first read: most steps nobody reads them, and building the step's few cost 8 % of it."""
        pending = np.flatnonzero(self._reset_pending)
        if len(pending):
            config = self.config
            for i, distance in zip(pending.tolist(), self._first_reading[pending].tolist()):
                start = (int(self._starts[i, 0]), int(self._starts[i, 1]))
                self._reset_infos[i] = build_info(False, distance, start, config.start_heading, config.start_speed, 0)
            self._reset_pending[pending] = False
        return self._reset_infos

    @reset_infos.setter
    def reset_infos(self, infos: list[dict[str, Any]]) -> None:
        self._reset_infos = infos
        self._reset_pending = np.zeros(len(infos), dtype=bool)

    def close(self) -> None:
        pass

    def get_images(self) -> Sequence[np.ndarray | None]:
        if self._render_mode != "rgb_array":
            gym.logger.warn("get_images() needs render_mode='rgb_array'")
            return [None] * self.num_envs
        if not self._started:
            raise RuntimeError("call reset() before render()")
        return [
            rendering.rgb(self._grids[i], self._cell(i), int(self._heading[i]), self._trails[i], movers=self.movers(i))
            for i in range(self.num_envs)
        ]

    # Attributes that every copy shares, and those that differ between copies.
    _SHARED = ("render_mode", "config", "observation_space", "action_space", "metadata")
    _PER_ENV = ("grid", "start", "movers")

    def movers(self, i: int) -> list[Mover]:
        """The movers of env ``i`` now, as ``(row, col, heading)`` (``UavGridEnv.movers``: none before the first
        reset)."""
        if not self._started:
            return []
        rows, cols = mover_rule.unflatten(self._cells[:, i], self._shape[1], self._base[i])
        return list(zip(rows.tolist(), cols.tolist(), self._mover_headings[:, i].tolist()))

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        envs = list(self._get_indices(indices))
        if attr_name == "render_mode":
            return [self._render_mode for _ in envs]
        if attr_name in self._SHARED:
            return [getattr(self, attr_name) for _ in envs]
        if attr_name == "grid":
            return [self._grids[i].copy() for i in envs]
        if attr_name == "start":
            return [tuple(int(v) for v in self._starts[i]) for i in envs]
        if attr_name == "movers":
            return [self.movers(i) for i in envs]
        raise AttributeError(
            f"UavGridVecEnv has no per-env attribute {attr_name!r}; available: {self._SHARED + self._PER_ENV}"
        )

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        raise AttributeError(
            f"UavGridVecEnv cannot set {attr_name!r}: its envs share one config; pass env_kwargs at construction"
        )

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        raise AttributeError(f"UavGridVecEnv has no per-env method {method_name!r}; its envs are arrays")

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]
