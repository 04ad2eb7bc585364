"""``UavGrid-v0``: the 2D grid world of the thesis, with its forward range sensor (and, beyond it, more beams,
sensor noise and moving obstacles)."""

from __future__ import annotations

import copy
from typing import Any

import gymnasium as gym
import numpy as np

from envs import movers as mover_rule
from envs import rendering
from envs.checks import check_seed
from envs.config import FASTER, FORWARD, LEFT, RIGHT, SLOWER, UavGridConfig, build_info
from envs.goals import goal_distance, reaches, relative_bearing
from envs.maps import Mover
from envs.physics import HEADINGS, N_HEADINGS, add_noise, beam_offsets, collides, distance_table, noise_offsets

#: Sensor noise is drawn from the env's RNG in blocks of this many observations (see ``UavGridEnv``).
NOISE_BLOCK = 256
#: Random movers are placed from uniforms drawn from the env's RNG in blocks of this many resets.
MOVER_BLOCK = 64


class UavGridEnv(gym.Env):
    """
    ## Description

    The flight environment of "Learning Through Experience: A Self-Learning Collision Avoidance System"
    (Han, GIST, 2018), sections 4.1, 5.2 and 5.3. A UAV flies on an ``height x width`` grid (25 x 25) of free
    and obstacle cells; everything outside the grid is a wall. It faces one of 8 headings (45 degree steps)
    and moves ``speed`` cells per forward move. Its sensor measures the distance to the first blocked cell
    straight ahead, up to ``max_range`` cells (the thesis's only sensor; ``beams=`` below adds more).

    The map is either given (``grid=``: a 2D bool/int array or an ASCII string with ``#`` obstacle, ``.`` free,
    ``S`` start, ``^ > v <`` movers) or random: ``n_obstacles`` rectangles of ``obstacle_size`` cells a side,
    drawn from the env's seeded RNG at the first reset (or from ``map_seed`` at construction) and kept across
    resets, as in the thesis; ``randomize_map=True`` draws a new one at every reset. The 3 x 3 block around a
    random map's start is always free.

    The world can move (all off by default, and then everything, the RNG stream included, is as in the
    static world):

    - ``movers=K``: K moving single-cell obstacles, placed at every reset on free cells at least 3 cells
      (Chebyshev) from the UAV's start, each with one of the 8 headings; in ASCII maps ``^ > v <`` are movers
      heading N, E, S, W, kept at every reset (the map's movers come first, then the K random ones). One step:
      the UAV acts first (a forward move collides if any cell on its path is blocked or holds a mover); then
      the movers, in order, advance ``mover_speed`` cells one cell at a time; one whose next cell is blocked
      (wall, obstacle, another mover) reverses its heading instead of entering it, and one that enters the
      UAV's cell collides with it, whatever the UAV did. The sensor sees movers as blocked cells.
      ``env.movers`` lists them as ``(row, col, heading)``. The rule is :mod:`envs.movers`.
    - ``sensor_noise=p``: each reading is independently off by one cell (up or down, clipped to
      ``1..max_range``) with probability ``p``; collisions follow the true state.
    - ``beams=B`` (1, 3, 5 or 7): B beams at 45 degree steps centred on the heading (3: left diagonal, ahead,
      right diagonal).

    Random draws, all from the env's RNG (``np_random``), so that ``UavGridVecEnv`` can make the same ones
    for many envs at once: a random map (as before), then in goal mode a random goal, both at reset. Random
    movers are placed from the rows of a block ``np_random.random((64, 2 K))``, drawn when a reset needs a row
    and the block is used up: each reset takes the next row ``u``; ``floor(u_j * (n - j))`` picks mover ``j``'s
    cell among the ``n`` candidate cells not taken yet (row-major order), ``floor(u_{K + j} * 8)`` its heading
    (:func:`envs.movers.place`). The noise takes, for every observation (reset or step), the next row of a
    block ``np_random.random((256, B))``, drawn likewise when used up: one uniform ``u`` per beam, ahead first
    then left to right; ``u < p / 2`` reads one cell less, ``p / 2 <= u < p`` one more
    (:func:`envs.physics.noise_offsets`, :func:`envs.physics.add_noise`). Blocks are dropped when
    ``reset(seed=...)`` reseeds the RNG. With ``movers=0`` and ``sensor_noise=0`` nothing more is drawn than in
    the static world (a map's ``^ > v <`` draw nothing). ``copy.deepcopy(env)`` continues identically (audits
    rely on it).

    ## Action Space

    ``Discrete(3)``, or ``Discrete(5)`` with ``speed_control=True``:

    | Num | Action                                     |
    |-----|--------------------------------------------|
    | 0   | forward ``speed`` cells along the heading  |
    | 1   | rotate left 45 degrees                     |
    | 2   | rotate right 45 degrees                    |
    | 3   | faster: speed + 1 (clamped at max_speed)   |
    | 4   | slower: speed - 1 (clamped at 1)           |

    Only a forward move can run into something; among movers any action collides when a mover enters the UAV's
    cell in that step. An action is an integer in ``0..n-1`` (an integral float or a 0-d array of one is taken
    as that integer); anything else (a bool included) raises ``ValueError``.

    ## Observation Space

    ``observation="window"`` (default): ``Box(window + 1,)`` float32 in raw cells, the thesis's event
    ``X = (x1, x2, x3, xs)``:

    | Index        | Observation                        | Min | Max         |
    |--------------|------------------------------------|-----|-------------|
    | 0..window-1  | sensor readings, oldest first      | 1   | max_range   |
    | window       | speed (cells per forward move)     | 1   | max_speed   |

    ``observation="reading"``: ``Box(2,)`` = (current reading, speed), for recurrent policies that keep their
    own history. A reading ``d`` is the smallest ``k`` in ``1..max_range`` with the cell ``k`` steps ahead
    blocked (or holding a mover), ``max_range`` when none is. At reset the window is filled with the current
    reading.

    With ``beams=B`` the other beams' windows follow the speed, left to right: ``Box(window * B + 1,)``

    | Index                                       | Observation                                 | Min | Max       |
    |---------------------------------------------|---------------------------------------------|-----|-----------|
    | 0..window-1                                 | the forward beam's readings, oldest first   | 1   | max_range |
    | window                                      | speed                                       | 1   | max_speed |
    | window+1+j*window .. window+(j+1)*window    | other beam j (leftmost j = 0), oldest first | 1   | max_range |

    and with ``observation="reading"`` ``Box(B + 1,)`` = (forward reading, speed, the other beams' readings
    left to right). For ``B = 3`` the others are the left diagonal, then the right diagonal.

    In goal mode (``goal=`` a cell or ``"random"``, or a ``G`` in an ASCII map) two entries follow:

    | Index | Observation                                                                  | Min | Max      |
    |-------|------------------------------------------------------------------------------|-----|----------|
    | -2    | bearing of the goal from the heading, in 45 degree turns (- left, + right)   | -3  | 4 (behind) |
    | -1    | straight-line distance to the goal, in cells                                 | 0   | the map's diagonal |

    The forward readings and the speed stay first, so ``obs[:window + 1]`` is always the thesis's event (and
    ``obs[:2]`` the (reading, speed) of reading mode); goal entries stay last.

    ## Rewards

    | Event                              | Reward               |
    |------------------------------------|----------------------|
    | forward move that does not collide | ``forward_reward``   |
    | collision (obstacle or mover)      | ``-collision_penalty`` |
    | rotation or speed change           | 0                    |

    A step in which a mover runs into the UAV earns ``-collision_penalty`` only, whatever the UAV did.

    In goal mode ``forward_reward`` defaults to 0 (a reward per move would pay for circling) and a safe forward
    move also earns ``progress_reward`` times the decrease in distance to the goal, plus ``goal_reward`` when it
    arrives.

    ## Starting State

    The UAV is on the start cell (``start``, the map's ``S``, or else the free cell nearest the centre by
    Manhattan distance, ties in row-major order; the centre itself on a random map) facing ``start_heading`` at
    ``start_speed``. ``reset(seed=s)`` reseeds the RNG but keeps a map already drawn (``map_seed``'s, or the
    first reset's random map without ``randomize_map``); the first reset's map is drawn again from the new RNG
    and dropped, so that the same seed gives the same episode (goal, movers, noise) every time.
    ``reset(options=...)`` accepts ``grid`` (a new map, kept until a reset draws one: with ``randomize_map`` the
    next reset without ``grid`` does; in goal mode its ``G`` is this episode's goal, and it may be no larger than
    the map the env was built for, whose diagonal bounds the goal's distance in the observation space; a ``G``
    outside goal mode is a ``ValueError``), ``start``, ``heading``, ``speed`` and, in goal mode, ``goal`` (a cell or
    ``"random"``, for this episode); any other key is a ``ValueError``. ``goal="random"`` draws the goal at every
    reset from the env's RNG: a free cell the UAV can fly to from its start, at least ``goal_min_distance`` cells
    away.

    ## Episode End

    | Kind        | When                                                                                  |
    |-------------|---------------------------------------------------------------------------------------|
    | Termination | a forward move with the true reading ``<= speed``: the UAV stays put, ``info["collision"]`` |
    | Termination | a mover enters the UAV's cell (after the UAV's action): ``info["collision"]``         |
    | Termination | goal mode: a safe forward move passes over the goal; it stops there, ``info["is_success"]`` |
    | Truncation  | ``max_episode_steps`` steps (1000; ``None`` for never)                                 |

    The collision rule is judged over all ``speed`` cells of the move, beyond the goal too: a move that would
    stop on the goal collides when something is within ``speed`` cells, as anywhere else (so an event's outcome
    does not depend on the goal). Random movers may start on the goal cell.

    Once an episode has ended (terminated, or truncated at the env's own ``max_episode_steps``), ``step`` raises
    ``RuntimeError`` ("call reset() first") instead of going on, as it does before the first reset: Gymnasium
    leaves stepping a finished episode undefined, and SB3's ``Monitor`` refuses it the same way. (Truncation by
    ``gym.make``'s ``TimeLimit`` is the wrapper's; the env does not see it.) ``UavGridVecEnv`` resets finished
    envs itself, as SB3's VecEnvs do, so it never meets the case.

    ## Info

    ``collision`` (bool), ``distance`` (current forward reading, as observed: with noise when there is
    noise), ``position`` ((row, col)), ``heading``, ``speed`` and ``movements`` (steps taken this episode);
    on a collision only, ``collision_cause``: ``"obstacle"`` (a wall or an obstacle was the first blocked cell
    on a forward move's path) or ``"mover"`` (a mover was, or a mover entered the UAV's cell); the key is
    absent otherwise (``info.get("collision_cause")`` is ``None``). In goal mode also ``goal`` and
    ``is_success`` (True on arrival, which SB3 counts as ``rollout/success_rate``; False when a mover hits
    the UAV as it arrives). ``envs.action_outcomes(env)`` says which actions would collide now (for audits
    only).

    ## Arguments

    ```python
    import gymnasium as gym
    import envs  # registers UavGrid-v0
    env = gym.make("UavGrid-v0", render_mode="rgb_array", speed_control=True)
    ```

    :param grid: a fixed map (array or ASCII); ``None`` for random maps.
    :param height: rows of a random map.
    :param width: columns of a random map.
    :param n_obstacles: rectangles in a random map.
    :param obstacle_size: ``(min, max)`` side of the rectangles, in cells.
    :param map_seed: draw the random map from this seed at construction instead of at the first reset.
    :param randomize_map: draw a new random map at every reset.
    :param start: the start cell ``(row, col)``.
    :param start_heading: heading at reset, 0 (north) to 7, clockwise.
    :param start_speed: speed at reset, ``1..max_speed``.
    :param max_speed: highest speed.
    :param max_range: the sensor's range in cells; more than ``max_speed`` (a reading of ``max_range`` means nothing
        in range).
    :param window: number of readings in the observation.
    :param observation: ``"window"`` or ``"reading"``.
    :param speed_control: add the actions faster and slower.
    :param forward_reward: reward of a safe forward move; ``None``: 1, or 0 in goal mode.
    :param collision_penalty: the collision costs this much reward.
    :param max_episode_steps: truncate after this many steps; ``None`` for never.
    :param goal: goal mode: a destination cell ``(row, col)`` or ``"random"``; ``None`` (default) for the
        collision task alone, unless the ASCII map marks a ``G``. On random maps a fixed goal cell is kept
        free, like the start, but it may be walled in; ``"random"`` goals are always reachable.
    :param goal_min_distance: the least distance in cells of a random goal from the start.
    :param progress_reward: goal mode: reward per cell of progress toward the goal.
    :param goal_reward: goal mode: the bonus on arrival.
    :param movers: random movers per episode (besides an ASCII map's ``^ > v <``).
    :param mover_speed: cells per step of every mover, one at a time.
    :param sensor_noise: probability that a reading is off by one cell, in [0, 1].
    :param beams: number of beams, 1, 3, 5 or 7, at 45 degree steps centred on the heading.
    :param render_mode: ``"ansi"`` or ``"rgb_array"``.
    """

    metadata = {"render_modes": ["ansi", "rgb_array"], "render_fps": 10}

    def __init__(self, render_mode: str | None = None, **kwargs: Any) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        self.render_mode = render_mode
        self.config = UavGridConfig.of("UavGridEnv", kwargs, own=("render_mode",))
        self.observation_space = self.config.observation_space
        self.action_space = self.config.action_space
        self.grid: np.ndarray | None = None
        self.start: tuple[int, int] | None = None
        self._table: list | None = None
        self._map_movers: list[Mover] = []
        self._dynamic = self.config.dynamic
        self._offsets = beam_offsets(self.config.beams)
        self._noise = np.zeros((NOISE_BLOCK, self.config.beams), dtype=np.int64)  # offsets (physics.noise_offsets)
        self._noise_row = NOISE_BLOCK  # used up: the first observation with noise draws a block
        self._placement = np.zeros((MOVER_BLOCK, 2 * self.config.movers))
        self._placement_row = MOVER_BLOCK
        self._cells = np.zeros((0, 1), dtype=np.int64)  # the movers' flat cells in the padded map
        self._mover_headings = np.zeros((0, 1), dtype=np.int64)
        self._beam_windows: list[list[float]] = []
        #: Whether the map was drawn from the env's RNG (a reseeded reset that keeps it draws it again).
        self._map_drawn = False
        if self.config.fixed_grid is not None:
            self._set_map(self.config.fixed_grid, self.config.start, self.config.fixed_movers)
        self._max_speed = self.config.max_speed
        self._window_obs = self.config.observation == "window"
        self._moves = [tuple(int(v) for v in move) for move in HEADINGS]
        self._row = self._col = self._heading = self._speed = self._steps = 0
        self._window: list[float] = []
        self.trajectory: list[tuple[int, int]] = []
        self.goal: tuple[int, int] | None = None
        #: Why ``step`` must not be called now (``None``: it may): before the first reset, and once an episode ended.
        self._ended: str | None = "no episode has begun"

    def _set_map(self, grid: np.ndarray, start: tuple[int, int], map_movers: list[Mover]) -> None:
        self.grid, self.start = grid, start
        # Nested lists: a step reads one reading, and list indexing is several times faster than NumPy's.
        self._table = distance_table(grid, self.config.max_range).tolist()
        self._map_movers = map_movers
        config = self.config
        # A map with movers makes the world dynamic even when the env was built without any.
        self._dynamic = config.movers > 0 or config.sensor_noise > 0 or config.beams > 1 or bool(map_movers)
        self._cells = np.zeros((0, 1), dtype=np.int64)
        self._mover_headings = np.zeros((0, 1), dtype=np.int64)
        self._padded = mover_rule.padded(grid)
        self._flat_moves = mover_rule.flat_moves(grid.shape[1])
        self._ray_steps = mover_rule.ray_steps(*grid.shape, config.max_range)
        self._candidates: dict[tuple[int, int], np.ndarray] = {}

    @property
    def movers(self) -> list[Mover]:
        """The movers now, as ``(row, col, heading)`` in their order of moving (none before the first reset)."""
        if self.grid is None:
            return []
        rows, cols = mover_rule.unflatten(self._cells[:, 0], self.grid.shape[1])
        return list(zip(rows.tolist(), cols.tolist(), self._mover_headings[:, 0].tolist()))

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None:
            seed = int(check_seed(seed))  # Gymnasium takes Python ints only
        super().reset(seed=seed)
        if seed is not None:
            # A new RNG: the blocks drawn from the old one are dropped.
            self._noise_row, self._placement_row = NOISE_BLOCK, MOVER_BLOCK
        options = self.config.check_options(options)
        redraw = seed is not None and self._map_drawn
        grid, start, position, self._heading, self._speed, map_movers = self.config.begin_episode(
            options, self.grid, self.start, self.np_random, redraw
        )
        if grid is not None:
            self._set_map(grid, start, map_movers)
            self._map_drawn = "grid" not in options  # else from the option, not from the RNG
        self._row, self._col = position
        if self.config.goal_mode:
            self.goal = self.config.episode_goal(options, self.grid, position, self.np_random)
        self._steps = 0
        self._ended = None
        self.trajectory = [(self._row, self._col)]
        if not self._dynamic:
            reading = self._table[self._heading][self._row][self._col]
            self._window = [float(reading)] * self.config.window
            return self._obs(), self._info(False, reading)
        self._place_movers(position)
        readings = [float(r) for r in self._sense()]
        self._window = [readings[0]] * self.config.window
        self._beam_windows = [[r] * self.config.window for r in readings[1:]]
        return self._obs(), self._info(False, int(readings[0]))

    def _place_movers(self, position: tuple[int, int]) -> None:
        config = self.config
        config.check_mover_start(self._map_movers, position)
        placed = list(self._map_movers)
        if config.movers:
            candidates = self._candidates.get(position)
            if candidates is None:
                candidates = config.check_mover_room(self.grid, position, self._map_movers)
                self._candidates[position] = candidates
            if self._placement_row == MOVER_BLOCK:
                self._placement = self.np_random.random((MOVER_BLOCK, 2 * config.movers))
                self._placement_row = 0
            uniforms = self._placement[self._placement_row : self._placement_row + 1]
            self._placement_row += 1
            picks, headings = mover_rule.place(uniforms, np.array([len(candidates)]))
            placed += [(*candidates[p].tolist(), h) for p, h in zip(picks[0].tolist(), headings[0].tolist())]
        rows = np.array([m[0] for m in placed], dtype=np.int64)
        cols = np.array([m[1] for m in placed], dtype=np.int64)
        self._cells = mover_rule.flat_cells(rows, cols, self.grid.shape[1])[:, None]
        self._mover_headings = np.array([m[2] for m in placed], dtype=np.int64)[:, None]

    def _sense(self) -> np.ndarray:
        """Every beam's reading now (ahead, then left to right), movers included, with the sensor's noise."""
        headings = (self._heading + self._offsets) % N_HEADINGS
        table, row, col = self._table, self._row, self._col
        readings = np.array([table[h][row][col] for h in headings.tolist()], dtype=np.int64)
        if len(self._cells):
            uav = mover_rule.flat_cells(row, col, self.grid.shape[1])
            readings = mover_rule.mover_distance(readings, uav, headings, self._cells, self._ray_steps)
        self._forward_true = int(readings[0])
        p = self.config.sensor_noise
        if p > 0:
            if self._noise_row == NOISE_BLOCK:
                # Each uniform is turned into its reading's offset once, for the whole block.
                self._noise = noise_offsets(self.np_random.random((NOISE_BLOCK, self.config.beams)), p)
                self._noise_row = 0
            readings = add_noise(readings, self._noise[self._noise_row], self.config.max_range)
            self._noise_row += 1
        return readings

    def __deepcopy__(self, memo: dict) -> UavGridEnv:
        # The sensor table is never changed in place (a new map gets a new table): the copy shares it, so that
        # copying an env for an audit (envs.action_outcomes) costs little.
        memo[id(self._table)] = self._table
        clone = self.__class__.__new__(self.__class__)
        memo[id(self)] = clone
        for key, value in self.__dict__.items():
            setattr(clone, key, copy.deepcopy(value, memo))
        return clone

    def step(self, action):
        if self._ended is not None:
            raise RuntimeError(f"step: {self._ended}; call reset() first")
        if action.__class__ is not int and not isinstance(action, np.integer):
            action = self.config.check_action(action)  # a 0-d array or an integral float; anything else raises
        heading, speed = self._heading, self._speed
        collision = arrived = False
        cause = None
        reward = 0.0
        if action == FORWARD:
            distance = self._table[heading][self._row][self._col]
            # The last observation saw the UAV and the movers where they are now: its true reading is the distance.
            true_distance = self._forward_true if self._dynamic else distance
            if collides(true_distance, speed):
                collision = True
                cause = "mover" if true_distance < distance else "obstacle"
                reward = -self.config.collision_penalty
            else:
                cells = speed
                if self.goal is not None:
                    before = (self._row, self._col)
                    k = reaches(before, heading, speed, self.goal)
                    arrived = k > 0
                    cells = k or speed  # a move that passes over the goal stops on it
                d_row, d_col = self._moves[heading]
                self._row += cells * d_row
                self._col += cells * d_col
                self.trajectory.append((self._row, self._col))
                reward = self.config.forward_reward
                if self.goal is not None:
                    progress = goal_distance(before, self.goal) - goal_distance((self._row, self._col), self.goal)
                    reward += self.config.progress_reward * progress + (self.config.goal_reward if arrived else 0.0)
        elif action == LEFT:
            self._heading = (heading - 1) % N_HEADINGS
        elif action == RIGHT:
            self._heading = (heading + 1) % N_HEADINGS
        elif action == FASTER and self.config.speed_control:
            self._speed = min(speed + 1, self._max_speed)
        elif action == SLOWER and self.config.speed_control:
            self._speed = max(speed - 1, 1)
        else:
            self.config.check_action(action)  # raises a ValueError that lists the allowed actions
        self._steps += 1
        if self._dynamic:
            if len(self._cells):
                uav = np.array([mover_rule.flat_cells(self._row, self._col, self.grid.shape[1])])
                hit = mover_rule.advance(
                    self._padded, self._cells, self._mover_headings, uav, self.config.mover_speed, self._flat_moves
                )
                if hit[0] and not collision:
                    # A mover that runs into the UAV ends the episode whatever the UAV did, arrival included.
                    collision, cause, arrived = True, "mover", False
                    reward = -self.config.collision_penalty
            readings = self._sense().tolist()
            reading = readings[0]
            for window, value in zip([self._window, *self._beam_windows], readings):
                window.pop(0)
                window.append(float(value))
        else:
            reading = self._table[self._heading][self._row][self._col]
            window = self._window
            window.pop(0)
            window.append(float(reading))
        limit = self.config.max_episode_steps
        terminated = collision or arrived
        truncated = not terminated and limit is not None and self._steps >= limit
        if terminated or truncated:
            self._ended = "the episode has ended (" + ("terminated" if terminated else "truncated") + ")"
        return self._obs(), reward, terminated, truncated, self._info(collision, reading, arrived, cause)

    def _obs(self) -> np.ndarray:
        readings = self._window if self._window_obs else self._window[-1:]
        others = ()
        if self._beam_windows:
            others = [r for w in self._beam_windows for r in (w if self._window_obs else w[-1:])]
        if self.goal is None:
            return np.array((*readings, self._speed, *others), dtype=np.float32)
        position = (self._row, self._col)
        bearing = relative_bearing(position, self._heading, self.goal)
        goal = (bearing, goal_distance(position, self.goal))
        return np.array((*readings, self._speed, *others, *goal), dtype=np.float32)

    def _info(self, collision: bool, reading: int, arrived: bool = False, cause: str | None = None) -> dict[str, Any]:
        position = (self._row, self._col)
        return build_info(
            collision, reading, position, self._heading, self._speed, self._steps, self.goal, arrived, cause
        )

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() was called without a render_mode; pass render_mode='ansi' or 'rgb_array'.")
            return None
        if self.grid is None:
            raise RuntimeError("call reset() before render()")
        position = (self._row, self._col)
        movers = self.movers
        if self.render_mode == "ansi":
            return rendering.ansi(self.grid, position, self._heading, self.trajectory, self.goal, movers)
        return rendering.rgb(self.grid, position, self._heading, self.trajectory, goal=self.goal, movers=movers)
