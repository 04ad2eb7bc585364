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
from envs.config import FASTER, FORWARD, LEFT, RIGHT, SLOWER, UavGridConfig, build_info
from envs.maps import Mover
from envs.physics import HEADINGS, N_HEADINGS, add_noise, beam_offsets, collides, distance_table
from envs.uav_grid import MOVER_BLOCK, NOISE_BLOCK

#: Each action's turn (in 45 degree steps) and change of speed, looked up for all envs in one gather.
TURNS = np.zeros(5, dtype=np.int64)
TURNS[LEFT], TURNS[RIGHT] = -1, 1
SPEED_CHANGES = np.zeros(5, dtype=np.int64)
SPEED_CHANGES[FASTER], SPEED_CHANGES[SLOWER] = 1, -1


class StepInfos(Sequence):
    """The infos of one batched step: a sequence of dicts, each built when first read.

    Building ``num_envs`` dicts every step would cost more than the step itself, and most steps nobody reads
    them; SB3 reads them by index, iteration and slicing, which all work here as on a list.
    """

    __slots__ = ("_columns", "_lists", "_built", "terminal", "_by_mover")

    def __init__(
        self, env: UavGridVecEnv, collision: np.ndarray, truncated: np.ndarray, by_mover: np.ndarray | None = None
    ) -> None:
        self._by_mover = by_mover
        self._columns = (
            collision,
            env._window[:, -1].astype(np.int64),
            env._row.copy(),
            env._col.copy(),
            env._heading.copy(),
            env._speed.copy(),
            env._steps.copy(),
            truncated,
        )
        self._lists: tuple[list, ...] | None = None
        self._built: list[dict[str, Any] | None] = [None] * len(collision)
        self.terminal: dict[int, np.ndarray] = {}

    def __len__(self) -> int:
        return len(self._built)

    def __getitem__(self, index):
        if isinstance(index, slice):
            return [self[i] for i in range(*index.indices(len(self)))]
        info = self._built[index]
        if info is None:
            if self._lists is None:
                self._lists = tuple(column.tolist() for column in self._columns)
            index = range(len(self))[index]
            collision, distance, row, col, heading, speed, steps, truncated = (c[index] for c in self._lists)
            cause = "mover" if self._by_mover is not None and self._by_mover[index] else "obstacle"
            info = build_info(collision, distance, (row, col), heading, speed, steps, cause=cause)
            info["TimeLimit.truncated"] = truncated
            if index in self.terminal:
                info["terminal_observation"] = self.terminal[index]
            self._built[index] = info
        return info

    def __repr__(self) -> str:
        return repr(list(self))


class UavGridVecEnv(VecEnv):
    """
    ``num_envs`` copies of :class:`envs.UavGridEnv` in one set of arrays: each step is a handful of NumPy
    operations on all envs, with the per-map sensor readings looked up in one table.

    It behaves exactly as ``DummyVecEnv`` of ``num_envs`` ``UavGridEnv(**env_kwargs)``: for the same seeds
    (``seed()``), options (``set_options()``) and actions it returns the same observations, rewards, dones and
    infos, including SB3's ``terminal_observation`` and ``TimeLimit.truncated``, and auto-resets finished envs.
    Each env keeps its own RNG, seeded as ``gymnasium.Env.reset(seed=...)`` seeds it, so maps are drawn
    identically, and so are the movers and the sensor noise (each env draws its noise in blocks from its own
    RNG, as ``UavGridEnv`` does). Finished envs are reset at once (SB3's auto-reset), so stepping never meets a finished
    episode (where ``UavGridEnv.step`` raises). All maps must have one shape, and every env the same number of movers.
    ``get_attr("movers")`` lists each env's movers as ``UavGridEnv.movers`` does, ``envs.action_outcomes(vec)``
    the actions that would collide in each env. Movers, noise and beams cost nothing when they are off.

    :param num_envs: number of envs.
    :param render_mode: ``"rgb_array"`` or ``None``; ``get_images()`` then draws every env.
    :param env_kwargs: the constructor arguments of :class:`envs.UavGridEnv`.
    """

    def __init__(self, num_envs: int, render_mode: str | None = None, **env_kwargs: Any) -> None:
        check_integer(num_envs, "num_envs", 1)
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be 'rgb_array' or None, got {render_mode!r}")
        self.config = UavGridConfig(**env_kwargs)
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
        self._table = np.zeros((num_envs, N_HEADINGS, *shape), dtype=np.int16)
        self._flat_table = self._table.reshape(-1)
        self._rngs: list[np.random.Generator | None] = [None] * num_envs
        self._row = np.zeros(num_envs, dtype=np.int64)
        self._col = np.zeros(num_envs, dtype=np.int64)
        self._heading = np.zeros(num_envs, dtype=np.int64)
        self._speed = np.zeros(num_envs, dtype=np.int64)
        self._steps = np.zeros(num_envs, dtype=np.int64)
        self._window = np.zeros((num_envs, config.window), dtype=np.float32)
        self._env_offset = np.arange(num_envs, dtype=np.int64) * N_HEADINGS
        self._row_moves, self._col_moves = HEADINGS[:, 0].copy(), HEADINGS[:, 1].copy()
        self._forward_reward = np.float32(config.forward_reward)
        self._collision_penalty = np.float32(config.collision_penalty)
        self._trails: list[list[tuple[int, int]]] = [[] for _ in range(num_envs)]
        # Movers, noise and beams (see UavGridEnv); none of it is touched when they are off.
        self._dynamic = config.dynamic
        self._n_movers = len(config.fixed_movers) + config.movers
        self._offsets = beam_offsets(config.beams)
        self._all = np.arange(num_envs)
        padded_cells = (shape[0] + 2) * (shape[1] + 2)
        self._base = self._all * padded_cells
        self._padded = np.ones((num_envs, padded_cells), dtype=bool)
        self._flat_moves = mover_rule.flat_moves(shape[1])
        self._ray_steps = mover_rule.ray_steps(*shape, config.max_range)
        # Mover-major (K, N): a mover's row is contiguous, and reductions over movers are over rows.
        self._cells = np.zeros((self._n_movers, num_envs), dtype=np.int64)
        self._mover_headings = np.zeros((self._n_movers, num_envs), dtype=np.int64)
        self._map_movers: list[list[Mover]] = [[] for _ in range(num_envs)]
        n_fixed = self._n_movers - config.movers
        self._fixed_cells = np.zeros((num_envs, n_fixed), dtype=np.int64)  # without the env's base
        self._fixed_headings = np.zeros((num_envs, n_fixed), dtype=np.int64)
        self._start_candidates = np.zeros((num_envs, shape[0] * shape[1]), dtype=np.int64)
        self._start_counts = np.zeros(num_envs, dtype=np.int64)
        self._placement = np.zeros((num_envs, MOVER_BLOCK, 2 * config.movers))
        self._placement_row = np.full(num_envs, MOVER_BLOCK, dtype=np.int64)
        self._placed_cells = np.zeros((num_envs, MOVER_BLOCK, config.movers), dtype=np.int64)  # with the env's base
        self._placed_headings = np.zeros((num_envs, MOVER_BLOCK, config.movers), dtype=np.int64)
        # What the beams read at the start among each row's movers, before noise, and ahead from the map alone:
        # an auto-reset looks them up instead of sensing again (a handful of envs a step, at a whole step's cost).
        self._placed_readings = np.zeros((num_envs, MOVER_BLOCK, config.beams), dtype=np.int64)
        self._start_forward_map = np.zeros(num_envs, dtype=np.int64)
        self._forward_true = np.zeros(num_envs, dtype=np.int64)  # the last forward readings, movers included
        self._forward_map = np.zeros(num_envs, dtype=np.int64)  # and from the map alone
        self._noise = np.zeros((num_envs, NOISE_BLOCK, config.beams))
        self._noise_row = np.full(num_envs, NOISE_BLOCK, dtype=np.int64)
        self._beam_windows = np.zeros((num_envs, config.beams - 1, config.window), dtype=np.float32)
        if config.fixed_grid is not None:
            for i in range(num_envs):
                self._set_map(i, config.fixed_grid, config.start, config.fixed_movers)
        self._actions = np.zeros(num_envs, dtype=np.int64)
        self._reset_distance = np.zeros(num_envs, dtype=np.int64)  # the first reading of a pending reset info

    def __setstate__(self, state: dict[str, Any]) -> None:
        # Copies (deepcopy, pickle) must keep the flat table a view of the table, not a copy of its old contents.
        self.__dict__.update(state)
        self._flat_table = self._table.reshape(-1)

    # -- state --------------------------------------------------------------------------------------------
    def _set_map(self, i: int, grid: np.ndarray, start: tuple[int, int], map_movers: list[Mover]) -> None:
        if grid.shape != self._shape:
            raise ValueError(f"grid must have the batched env's shape {self._shape}, got {grid.shape}")
        if len(map_movers) + self.config.movers != self._n_movers:
            raise ValueError(
                f"grid must give every env of the batched env {self._n_movers} movers (its own and movers="
                f"{self.config.movers}), got a map with {len(map_movers)}"
            )
        self._grids[i] = grid
        self._starts[i] = start
        self._table[i] = distance_table(grid, self.config.max_range)
        self._has_map[i] = True
        self._map_movers[i] = map_movers
        self._padded[i] = mover_rule.padded(grid)
        if map_movers:
            rows, cols, headings = np.array(map_movers, dtype=np.int64).T
            self._fixed_cells[i] = mover_rule.flat_cells(rows, cols, grid.shape[1])
            self._fixed_headings[i] = headings
        if self.config.movers:
            self.config.check_mover_start(map_movers, start)
            candidates = self.config.check_mover_room(grid, start, map_movers)
            self._start_candidates[i] = 0
            self._start_candidates[i, : len(candidates)] = mover_rule.flat_cells(
                candidates[:, 0], candidates[:, 1], grid.shape[1]
            )
            self._start_counts[i] = len(candidates)
            if self._placement_row[i] < MOVER_BLOCK:
                self._precompute_placements(i)  # the rest of the block, around the new map's start

    def _place_movers(self, envs: np.ndarray, positions: list[tuple[int, int]] | None = None) -> np.ndarray | None:
        """This episode's movers in ``envs``: the maps', then ``movers`` random ones (as ``UavGridEnv``'s) placed
        around each map's start, or around ``positions`` when given. Placed around the start, it returns the
        rows of the block they came from (:meth:`_precompute_placements`), else None."""
        config = self.config
        n_fixed = self._n_movers - config.movers
        if n_fixed:
            self._cells[:n_fixed, envs] = self._fixed_cells[envs].T + self._base[envs]
            self._mover_headings[:n_fixed, envs] = self._fixed_headings[envs].T
        if not config.movers:
            return None
        rows = self._placement_row[envs]
        used_up = rows == MOVER_BLOCK
        if used_up.any():
            for i in envs[used_up].tolist():
                self._placement[i] = self._rngs[i].random((MOVER_BLOCK, 2 * config.movers))
                self._placement_row[i] = 0
                self._precompute_placements(i)
            rows = self._placement_row[envs]
        self._placement_row[envs] = rows + 1
        if positions is None:  # around the map's start: placed when the block was drawn
            cells, headings = self._placed_cells[envs, rows], self._placed_headings[envs, rows]
        else:
            candidates, counts = self._candidates_around(envs, positions)
            picks, headings = mover_rule.place(self._placement[envs, rows], counts)
            cells = np.take_along_axis(candidates, picks, axis=1) + self._base[envs, None]
        self._cells[n_fixed:, envs] = cells.T
        self._mover_headings[n_fixed:, envs] = headings.T
        return rows if positions is None else None

    def _precompute_placements(self, i: int) -> None:
        """Place env ``i``'s random movers around its map's start for every row of its block at once: resets
        then only look them up (``mover_rule.place`` is the same function ``UavGridEnv`` calls at each reset)."""
        if self._start_counts[i] < self.config.movers:
            return  # _set_map has refused this map already
        counts = np.full(MOVER_BLOCK, self._start_counts[i])
        picks, self._placed_headings[i] = mover_rule.place(self._placement[i], counts)
        self._placed_cells[i] = self._start_candidates[i][picks] + self._base[i]
        if self.config.randomize_map:
            return  # every reset draws a new map and senses (_reset_env): only _auto_reset reads the readings below
        # The UAV at the start, facing the start heading, among each row's movers (the map's, then the random ones);
        # the UAV's arrays of one element broadcast over the rows.
        movers = self._placed_cells[i].T
        if self._fixed_cells.shape[1]:
            fixed = np.repeat((self._fixed_cells[i] + self._base[i])[:, None], MOVER_BLOCK, axis=1)
            movers = np.concatenate((fixed, movers))
        one = np.ones(1, dtype=np.int64)
        readings, forward_map = self._beam_readings(
            one * self.config.start_heading,
            one * self._starts[i, 0],
            one * self._starts[i, 1],
            one * self._env_offset[i],
            movers,
            one * self._base[i],
        )
        self._placed_readings[i] = readings.T
        self._start_forward_map[i] = forward_map[0]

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

    def _sense(
        self,
        envs: np.ndarray | None = None,
        known: tuple[np.ndarray, np.ndarray] | None = None,
        uav: np.ndarray | None = None,
    ) -> np.ndarray:
        """Every beam's reading ``(beams, n)`` of ``envs`` (all when ``None``): ahead then left to right, movers
        included, with the sensor's noise (as ``UavGridEnv._sense``); all beams in one gather. ``known``: the
        readings before noise and the forward ones of the map alone, where they were computed before; ``uav``:
        all UAVs' flat cells in the padded maps, where known."""
        target = slice(None) if envs is None else envs
        if known is not None:
            readings, forward_map = known
        elif envs is None:
            readings, forward_map = self._beam_readings(
                self._heading, self._row, self._col, self._env_offset, self._cells, self._base, uav
            )
        else:
            readings, forward_map = self._beam_readings(
                self._heading[envs],
                self._row[envs],
                self._col[envs],
                self._env_offset[envs],
                self._cells[:, envs],
                self._base[envs],
            )
        if self._n_movers:
            self._forward_map[target] = forward_map
        self._forward_true[target] = readings[0]
        p = self.config.sensor_noise
        if p > 0:
            envs = self._all if envs is None else envs
            used_up = envs[self._noise_row[envs] == NOISE_BLOCK]
            for i in used_up.tolist():
                self._noise[i] = self._rngs[i].random((NOISE_BLOCK, self.config.beams))
                self._noise_row[i] = 0
            readings = add_noise(readings, self._noise[envs, self._noise_row[envs]].T, p, self.config.max_range)
            self._noise_row[envs] += 1
        return readings

    def _beam_readings(
        self,
        heading: np.ndarray,
        row: np.ndarray,
        col: np.ndarray,
        offset: np.ndarray,
        cells: np.ndarray,
        base: np.ndarray,
        uav: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """What every beam reads ``(beams, n)`` before noise, movers included, and ahead from the map alone
        ``(n,)``, for UAVs at ``(row, col)`` facing ``heading`` in the maps at ``offset`` (in the sensor table) and
        ``base`` (in the padded maps; ``uav``: their flat cells there, where known), among movers at flat cells
        ``(K, n)``."""
        height, width = self._shape
        beam_headings = heading[None] if self.config.beams == 1 else (heading + self._offsets[:, None]) % N_HEADINGS
        readings = self._flat_table[((offset + beam_headings) * height + row) * width + col].astype(np.int64)
        forward_map = readings[0]
        if self._n_movers:
            if uav is None:
                uav = mover_rule.flat_cells(row, col, width, base)
            readings = mover_rule.mover_distance(readings, uav, beam_headings, cells[:, None], self._ray_steps)
        return readings, forward_map

    def _set_windows(self, envs: np.ndarray, readings: np.ndarray) -> None:
        """Fill the windows of ``envs`` with their first readings ``(beams, n)``, as at a reset."""
        self._window[envs] = readings[0, :, None]
        self._beam_windows[envs] = readings[1:].T[:, :, None]

    def _readings(self) -> np.ndarray:
        height, width = self._shape
        index = ((self._env_offset + self._heading) * height + self._row) * width + self._col
        return self._flat_table[index]

    def _obs(self, envs: np.ndarray | None = None) -> np.ndarray:
        """The observations of ``envs`` (all when ``None``)."""
        if self.config.beams > 1:
            return self._beam_obs(envs)
        window = self._window if envs is None else self._window[envs]
        speed = self._speed if envs is None else self._speed[envs]
        if self.config.observation == "window":
            obs = np.empty((len(window), self.config.window + 1), dtype=np.float32)
            obs[:, :-1] = window
        else:
            obs = np.empty((len(window), 2), dtype=np.float32)
            obs[:, 0] = window[:, -1]
        obs[:, -1] = speed
        return obs

    def _beam_obs(self, envs: np.ndarray | None = None) -> np.ndarray:
        """The forward window, the speed, then the other beams' windows (last readings in reading mode), of
        ``envs`` (all when ``None``)."""
        forward, others, speed = self._window, self._beam_windows, self._speed
        if envs is not None:
            forward, others, speed = forward[envs], others[envs], speed[envs]
        if self.config.observation == "reading":
            forward, others = forward[:, -1:], others[:, :, -1:]
        n = forward.shape[1]
        obs = np.empty((len(forward), n * self.config.beams + 1), dtype=np.float32)
        obs[:, :n] = forward
        obs[:, n] = speed
        obs[:, n + 1 :] = others.reshape(len(forward), -1)
        return obs

    def _reset_info(self, i: int) -> dict[str, Any]:
        return build_info(
            False,
            int(self._window[i, -1]),
            (int(self._row[i]), int(self._col[i])),
            int(self._heading[i]),
            int(self._speed[i]),
            int(self._steps[i]),
        )

    def _reset_env(self, i: int, seed: int | None, options: dict) -> dict[str, Any]:
        if seed is not None or self._rngs[i] is None:
            self._rngs[i] = seeding.np_random(seed)[0]
            # A new RNG: the blocks drawn from the old one are dropped.
            self._noise_row[i], self._placement_row[i] = NOISE_BLOCK, MOVER_BLOCK
        options = self.config.check_options(options)
        grid = self._grids[i] if self._has_map[i] else None
        start = tuple(int(v) for v in self._starts[i])
        new_grid, start, position, heading, speed, movers = self.config.begin_episode(
            options, grid, start, self._rngs[i]
        )
        if new_grid is not None:
            self._set_map(i, new_grid, start, movers)
        self._row[i], self._col[i] = position
        self._heading[i], self._speed[i], self._steps[i] = heading, speed, 0
        if self._dynamic:
            envs = np.array([i])
            self._place_movers(envs, None if position == start else [position])
            self._set_windows(envs, self._sense(envs))
        else:
            self._window[i] = self._table[i, heading, position[0], position[1]]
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
        for i in range(self.num_envs):
            self.reset_infos[i] = self._reset_env(i, self._seeds[i], self._options[i])
        self._reset_seeds()
        self._reset_options()
        return self._obs()

    def step_async(self, actions: np.ndarray) -> None:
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
        speed = self._speed
        forward = actions == FORWARD
        by_mover = None
        if self._dynamic and self._n_movers:
            # The last observation saw the UAVs and the movers where they are now: its true reading is the distance.
            static, distance = self._forward_map, self._forward_true
            collision = forward & collides(distance, speed)
            by_mover = collision & (distance < static)
        else:
            collision = forward & collides(self._readings(), speed)
        move = forward & ~collision
        step = speed * move
        self._row += step * self._row_moves[self._heading]
        self._col += step * self._col_moves[self._heading]
        self._heading = (self._heading + TURNS[actions]) % N_HEADINGS
        if config.speed_control:
            speed += SPEED_CHANGES[actions]  # faster at the top speed, or slower at 1, changes nothing:
            np.minimum(np.maximum(speed, 1, out=speed), config.max_speed, out=speed)
        self._steps += 1
        window = self._window
        window[:, :-1] = window[:, 1:]
        paid = move
        if self._dynamic:
            uav = None
            if self._n_movers:
                uav = mover_rule.flat_cells(self._row, self._col, self._shape[1], self._base)
                hit = mover_rule.advance(
                    self._padded.reshape(-1),
                    self._cells,
                    self._mover_headings,
                    uav,
                    config.mover_speed,
                    self._flat_moves,
                )
                by_mover |= hit & ~collision
                collision |= hit
                paid = move & ~hit  # the move happened, but the step is a collision: it earns no forward reward
            readings = self._sense(uav=uav)
            window[:, -1] = readings[0]
            if config.beams > 1:
                beams = self._beam_windows
                beams[:, :, :-1] = beams[:, :, 1:]
                beams[:, :, -1] = readings[1:].T
        else:
            window[:, -1] = self._readings()
        rewards = paid * self._forward_reward - collision * self._collision_penalty
        if config.max_episode_steps is None:
            truncated = np.zeros(self.num_envs, dtype=bool)
        else:
            truncated = ~collision & (self._steps >= config.max_episode_steps)
        dones = collision | truncated
        if self._render_mode is not None:
            for i in np.flatnonzero(move):
                self._trails[i].append((int(self._row[i]), int(self._col[i])))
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
        # The map is kept, so every finished env goes back to its start at once.
        config = self.config
        self._row[done] = self._starts[done, 0]
        self._col[done] = self._starts[done, 1]
        self._heading[done] = config.start_heading
        self._speed[done] = config.start_speed
        self._steps[done] = 0
        if self._dynamic:
            rows = self._place_movers(done)
            known = None if rows is None else (self._placed_readings[done, rows].T, self._start_forward_map[done])
            self._set_windows(done, self._sense(done, known))
        else:
            height, width = self._shape
            index = ((self._env_offset[done] + config.start_heading) * height + self._row[done]) * width
            self._window[done] = self._flat_table[index + self._col[done]][:, None]
        if self._render_mode is not None:
            for i in done.tolist():
                self._trails[i] = [(int(self._row[i]), int(self._col[i]))]
        self._reset_distance[done] = self._window[done, -1]
        self._reset_pending[done] = True

    @property
    def reset_infos(self) -> list[dict[str, Any]]:
        """SB3's ``reset_infos``: each env's info of its last reset. Those of auto-resets at the map's start are
        built when first read: most steps nobody reads them, and building the step's few cost 8 % of it."""
        pending = np.flatnonzero(self._reset_pending)
        if len(pending):
            config = self.config
            for i, distance in zip(pending.tolist(), self._reset_distance[pending].tolist()):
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
        return [
            rendering.rgb(
                self._grids[i],
                (int(self._row[i]), int(self._col[i])),
                int(self._heading[i]),
                self._trails[i],
                movers=self.movers(i),
            )
            for i in range(self.num_envs)
        ]

    # Attributes that every copy shares, and those that differ between copies.
    _SHARED = ("render_mode", "config", "observation_space", "action_space", "metadata")
    _PER_ENV = ("grid", "start", "movers")

    def movers(self, i: int) -> list[Mover]:
        """The movers of env ``i`` now, as ``(row, col, heading)`` (``UavGridEnv.movers``)."""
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
