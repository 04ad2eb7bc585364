"""The settings of a UAV grid, validated once, and what the single and the batched environment share so that they
cannot drift apart: the action numbers, what a reset does, and the info dict."""

from __future__ import annotations

import difflib
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np
from gymnasium import spaces

from envs.checks import check_bool, check_integer, check_number, check_seed, is_integer
from envs.goals import BEARING_RANGE, random_reachable_cell, reachable
from envs.maps import (
    Cell,
    GridLike,
    Mover,
    ParsedMap,
    check_start,
    default_start,
    random_grid,
    read_map,
)
from envs.movers import MIN_START_DISTANCE, candidate_cells
from envs.physics import BEAMS, N_HEADINGS


def cell_value(value: Any) -> Any:
    """A cell given as a NumPy array as a tuple, so that it compares with ``"random"`` as a tuple does; anything
    else as it is (the cell checks name what is wrong with it)."""
    return tuple(value.tolist()) if isinstance(value, np.ndarray) else value


FORWARD, LEFT, RIGHT, FASTER, SLOWER = range(5)
ACTION_NAMES = ("forward", "left", "right", "faster", "slower")
OBSERVATIONS = ("window", "reading")
RESET_OPTIONS = ("grid", "start", "heading", "speed", "goal")
RANDOM_GOAL = "random"
COLLISION_CAUSES = ("obstacle", "mover")


def has_speed_actions(action_space: spaces.Space) -> bool:
    """Whether an action space has the actions faster and slower (``UavGridEnv(speed_control=True)``)."""
    return isinstance(action_space, spaces.Discrete) and int(action_space.n) > SLOWER


def build_info(
    collision: bool,
    distance: int,
    position: Cell,
    heading: int,
    speed: int,
    movements: int,
    goal: Cell | None = None,
    arrived: bool = False,
    cause: str | None = None,
) -> dict[str, Any]:
    """The info dict of a reset or step (see ``UavGridEnv``'s Info); ``goal`` and ``is_success`` in goal mode
    only, ``collision_cause`` (``"obstacle"`` or ``"mover"``) on collisions only."""
    info = {
        "collision": collision,
        "distance": distance,
        "position": position,
        "heading": heading,
        "speed": speed,
        "movements": movements,
    }
    if collision:
        info["collision_cause"] = cause
    if goal is not None:
        info["goal"] = goal
        info["is_success"] = arrived
    return info


def build_step_infos(
    distance: list[int],
    position: list[Cell],
    heading: list[int],
    speed: list[int],
    movements: list[int],
    truncated: list[bool],
    causes: dict[int, str],
) -> list[dict[str, Any]]:
    """The info dicts of many envs' steps (no goal mode), each as :func:`build_info` builds it and then SB3's
    ``VecEnv`` adds ``TimeLimit.truncated``. Element ``i`` of every list is env ``i``'s; ``causes`` maps the envs
    that collided to the cause. The envs that did not, nearly all, get one dict display each, as calling
    ``build_info`` for each costs about three times as much; those that did get ``build_info``'s own dict."""
    infos = [
        {
            "collision": False,
            "distance": d,
            "position": p,
            "heading": h,
            "speed": s,
            "movements": m,
            "TimeLimit.truncated": t,
        }
        for d, p, h, s, m, t in zip(distance, position, heading, speed, movements, truncated)
    ]
    for i, cause in causes.items():
        infos[i] = build_info(True, distance[i], position[i], heading[i], speed[i], movements[i], cause=cause)
        infos[i]["TimeLimit.truncated"] = truncated[i]
    return infos


@dataclass
class UavGridConfig:
    """All constructor arguments of :class:`envs.UavGridEnv` but ``render_mode``, checked; its docstring's
    ``:param`` lines, one per field in this order, say what each means (``tests/test_docstrings.py`` keeps them
    matched); ``UavGridVecEnv`` takes the same keyword arguments but goal mode's."""

    grid: GridLike | None = None
    height: int = 25
    width: int = 25
    n_obstacles: int = 15
    obstacle_size: tuple[int, int] = (1, 4)
    map_seed: int | None = None
    randomize_map: bool = False
    start: Cell | None = None
    start_heading: int = 0
    start_speed: int = 1
    max_speed: int = 3
    max_range: int = 20
    window: int = 3
    observation: str = "window"
    speed_control: bool = False
    forward_reward: float | None = None
    collision_penalty: float = 10.0
    max_episode_steps: int | None = 1000
    goal: Cell | str | None = None
    goal_min_distance: float = 5.0
    progress_reward: float = 1.0
    goal_reward: float = 10.0
    movers: int = 0
    mover_speed: int = 1
    sensor_noise: float = 0.0
    beams: int = 1
    fixed_grid: np.ndarray | None = field(init=False, default=None, repr=False)
    fixed_movers: list[Mover] = field(init=False, default_factory=list, repr=False)

    @classmethod
    def of(cls, owner: str, kwargs: dict[str, Any], own: tuple[str, ...] = ()) -> UavGridConfig:
        """The config of ``owner``'s keyword arguments, besides its ``own``; an unknown one is a TypeError
        (Python's, for an unexpected keyword) naming ``owner``, the argument, the closest known one and every
        argument ``owner`` takes."""
        known = [*own, *(f.name for f in fields(cls) if f.init)]
        unknown = [name for name in kwargs if name not in known]
        if unknown:
            close = difflib.get_close_matches(unknown[0], known, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise TypeError(
                f"{owner} got an unexpected keyword argument {unknown[0]!r}{hint}; its arguments are {', '.join(known)}"
            )
        return cls(**kwargs)

    def __post_init__(self) -> None:
        for name in ("max_range", "max_speed", "window", "height", "width"):
            check_integer(getattr(self, name), name, 1)
        if self.max_range <= self.max_speed:
            # A reading of max_range means nothing in range; were it <= the speed, the rule would call a clear
            # path a collision.
            raise ValueError(
                f"max_range must be greater than max_speed (a reading of max_range is 'nothing in range'), got "
                f"max_range={self.max_range}, max_speed={self.max_speed}"
            )
        check_integer(self.n_obstacles, "n_obstacles", 0)
        size = self.obstacle_size
        if not (
            isinstance(size, (tuple, list, np.ndarray)) and len(size) == 2 and all(is_integer(v) for v in size)
        ) or not (1 <= size[0] <= size[1]):
            raise ValueError(f"obstacle_size must be a (min, max) pair of integers with 1 <= min <= max, got {size!r}")
        if self.grid is None and size[0] > min(self.height, self.width):
            raise ValueError(
                f"obstacle_size must have min <= the map's {self.height} x {self.width} sides, got {tuple(size)}"
            )
        self.map_seed = check_seed(self.map_seed, "map_seed")
        for name in ("randomize_map", "speed_control"):
            check_bool(getattr(self, name), name)
        check_number(self.forward_reward, "forward_reward", none=True)
        for name in ("collision_penalty", "progress_reward", "goal_reward"):
            check_number(getattr(self, name), name)
        check_number(self.goal_min_distance, "goal_min_distance", 0.0)
        check_integer(self.max_episode_steps, "max_episode_steps", 1, none=True)
        if self.grid is not None and self.map_seed is not None:
            raise ValueError("grid gives the map and map_seed draws a random one: pass only one of them")
        if self.observation not in OBSERVATIONS:
            raise ValueError(f"observation must be one of {OBSERVATIONS}, got {self.observation!r}")
        if isinstance(self.movers, bool) or not isinstance(self.movers, (int, np.integer)) or self.movers < 0:
            raise ValueError(f"movers must be an integer >= 0 (random movers per episode), got {self.movers!r}")
        self.movers = int(self.movers)
        speed = self.mover_speed
        if isinstance(speed, bool) or not isinstance(speed, (int, np.integer)) or speed < 1:
            raise ValueError(f"mover_speed must be an integer >= 1 (cells per step), got {speed!r}")
        self.mover_speed = int(speed)
        noise = self.sensor_noise
        if isinstance(noise, bool) or not isinstance(noise, (int, float, np.number)) or not 0.0 <= noise <= 1.0:
            raise ValueError(f"sensor_noise must be a probability in [0, 1], got {noise!r}")
        self.sensor_noise = float(noise)
        if self.beams not in BEAMS or not is_integer(self.beams):
            raise ValueError(f"beams must be one of {BEAMS} (odd, centred on the heading), got {self.beams!r}")
        self.beams = int(self.beams)
        self.start_speed = self.check_speed(self.start_speed, "start_speed")
        self.start_heading = self.check_heading(self.start_heading, "start_heading")
        if self.map_seed is not None and self.randomize_map:
            raise ValueError(
                "map_seed fixes one map and randomize_map draws a new one at every reset: pass only one of them"
            )
        if self.grid is not None:
            if self.randomize_map:
                raise ValueError("randomize_map cannot be used with a fixed grid: pass only one of them")
            parsed = read_map(self.grid)
            self.fixed_grid, self.start = self.parse(parsed, self.start)
            self.fixed_movers = self.map_movers(parsed, self.start)
            self.check_mover_room(self.fixed_grid, self.start, self.fixed_movers)
            if self.goal is None:
                self.goal = parsed.goal
        elif self.start is not None:
            self.start = check_start(np.zeros((self.height, self.width), dtype=bool), self.start)  # bounds, integers
        self.goal = cell_value(self.goal)
        if not (self.goal is None or self.goal == RANDOM_GOAL):
            self.goal = self.check_goal_cell(self.goal)
        if self.forward_reward is None:
            self.forward_reward = 0.0 if self.goal_mode else 1.0
        if self.map_seed is not None:
            self.fixed_grid, self.start = self.draw_map(np.random.default_rng(self.map_seed))
        if isinstance(self.goal, tuple) and self.fixed_grid is not None:
            check_start(self.fixed_grid, self.goal, "goal")
            if not reachable(self.fixed_grid, self.start)[self.goal]:
                raise ValueError(
                    f"goal must be a cell the UAV can fly to from the start {tuple(self.start)}, but {self.goal} is "
                    "walled in on this map"
                )
        if self.fixed_grid is None:
            # Random maps are checked at each reset, with their obstacles; no map of this size has room for more.
            origin = self.start or self.centre
            room = len(candidate_cells(np.zeros((self.height, self.width), dtype=bool), origin))
            if self.movers > room:
                raise ValueError(
                    f"movers must be at most {room}, the cells of an empty {self.height} x {self.width} map at least "
                    f"{MIN_START_DISTANCE} cells from the start {tuple(origin)} (each random map is checked again "
                    f"with its obstacles at reset), got movers={self.movers}"
                )

    @property
    def centre(self) -> Cell:
        return self.height // 2, self.width // 2

    @property
    def dynamic(self) -> bool:
        """Whether any of movers, sensor noise or extra beams is on (all off: the thesis's static world)."""
        return self.movers > 0 or bool(self.fixed_movers) or self.sensor_noise > 0 or self.beams > 1

    def map_movers(self, parsed: ParsedMap, start: Cell) -> list[Mover]:
        """The ``^ > v <`` movers of an ASCII map; none may start on the UAV's start cell."""
        movers = parsed.movers
        for row, col, _ in movers:
            if (row, col) == tuple(start):
                raise ValueError(f"start must not hold a mover, but a mover starts on {(row, col)}")
        return movers

    def check_mover_room(self, grid: np.ndarray, origin: Cell, fixed: list[Mover]) -> np.ndarray:
        """The cells random movers may start on; a ValueError naming ``movers`` when they are too few."""
        candidates = candidate_cells(grid, origin, fixed)
        if self.movers > len(candidates):
            raise ValueError(
                f"movers must be at most the {len(candidates)} free cells at least {MIN_START_DISTANCE} cells from "
                f"the start {tuple(origin)} (without the map's movers), got movers={self.movers}"
            )
        return candidates

    def check_mover_start(self, fixed: list[Mover], position: Cell) -> None:
        """The UAV may not start on a map's mover."""
        for row, col, _ in fixed:
            if (row, col) == tuple(position):
                raise ValueError(f"start must not hold a mover, but a mover starts on {(row, col)}")

    @property
    def goal_mode(self) -> bool:
        """Whether episodes have a destination (``goal`` given, or a ``G`` in the map)."""
        return self.goal is not None

    def check_goal_cell(self, goal: Any) -> Cell:
        if isinstance(goal, str):
            raise ValueError(f"goal must be a (row, col) cell, {RANDOM_GOAL!r} or None, got {goal!r}")
        shape = self.fixed_grid.shape if self.fixed_grid is not None else (self.height, self.width)
        return check_start(np.zeros(shape, dtype=bool), goal, "goal")  # bounds; freedom is checked per map

    @property
    def n_actions(self) -> int:
        return 5 if self.speed_control else 3

    @property
    def observation_space(self) -> spaces.Box:
        """The forward beam's ``window`` readings then the speed, then the other beams' windows (left to right);
        one reading per beam with ``observation="reading"``."""
        n_readings = self.window if self.observation == "window" else 1
        low = [1.0] * (n_readings * self.beams + 1)
        high = [self.max_range] * n_readings + [self.max_speed] + [self.max_range] * n_readings * (self.beams - 1)
        if self.goal_mode:
            height, width = self.fixed_grid.shape if self.fixed_grid is not None else (self.height, self.width)
            low += [BEARING_RANGE[0], 0.0]
            high += [BEARING_RANGE[1], float(np.hypot(height - 1, width - 1))]
        return spaces.Box(low=np.array(low, dtype=np.float32), high=np.array(high, dtype=np.float32))

    @property
    def action_space(self) -> spaces.Discrete:
        return spaces.Discrete(self.n_actions)

    def parse(self, parsed: ParsedMap, start: Any = None) -> tuple[np.ndarray, Cell]:
        """A read custom map and its start: ``start``, else the map's ``S``, else the cell nearest the centre."""
        if start is None:
            start = parsed.start if parsed.start is not None else default_start(parsed.grid)
        return parsed.grid, check_start(parsed.grid, start)

    def draw_map(self, rng: np.random.Generator) -> tuple[np.ndarray, Cell]:
        grid, start = random_grid(rng, self.height, self.width, self.n_obstacles, self.obstacle_size, self.start)
        if isinstance(self.goal, tuple):
            grid[self.goal] = False  # a fixed goal stays free on every random map, as the start does
        return grid, start

    def check_speed(self, speed: Any, name: str = "speed") -> int:
        if isinstance(speed, bool) or not isinstance(speed, (int, np.integer)) or not 1 <= speed <= self.max_speed:
            raise ValueError(f"{name} must be an integer in 1..{self.max_speed} (max_speed), got {speed!r}")
        return int(speed)

    def check_heading(self, heading: Any, name: str = "heading") -> int:
        if isinstance(heading, bool) or not isinstance(heading, (int, np.integer)) or not 0 <= heading < N_HEADINGS:
            raise ValueError(
                f"{name} must be an integer in 0..{N_HEADINGS - 1} (0 = north, clockwise), got {heading!r}"
            )
        return int(heading)

    def check_options(self, options: dict | None) -> dict:
        """Validate ``reset(options=...)``; unknown keys are an error rather than silently ignored."""
        if not options:
            return {}
        if not isinstance(options, dict):
            raise ValueError(f"options must be a dict with keys from {RESET_OPTIONS}, got {type(options).__name__}")
        unknown = set(options) - set(RESET_OPTIONS)
        if unknown:
            raise ValueError(f"unknown reset option(s) {sorted(unknown)}; allowed keys are {RESET_OPTIONS}")
        checked = dict(options)
        if "speed" in checked:
            checked["speed"] = self.check_speed(checked["speed"])
        if "heading" in checked:
            checked["heading"] = self.check_heading(checked["heading"])
        if "goal" in checked:
            checked["goal"] = cell_value(checked["goal"])
            if not self.goal_mode:
                raise ValueError("the reset option goal needs an env in goal mode: construct it with goal=")
            if checked["goal"] != RANDOM_GOAL:
                checked["goal"] = self.check_goal_cell(checked["goal"])
        if "grid" in checked:
            self.check_option_grid(checked)
        return checked

    def check_option_grid(self, checked: dict) -> None:
        """A ``grid`` reset option's own checks: its ``G`` is this episode's goal (unless the ``goal`` option gives
        one), only in goal mode; and in goal mode it may not be larger than the map the observation space was
        built for, whose diagonal bounds the goal's distance there. The option becomes the map as read
        (:class:`ParsedMap`), so that the reset reads it once."""
        checked["grid"] = read_map(checked["grid"])
        grid, marked = checked["grid"].grid, checked["grid"].goal
        if marked is not None and not self.goal_mode:
            raise ValueError(
                "the reset option grid has a goal G, but the env is not in goal mode: construct it with goal= "
                "(or leave the G out)"
            )
        if self.goal_mode:
            high = self.observation_space.high[-1]
            # Compared in the space's float32, where a map of the built size has exactly its bound.
            if np.float32(np.hypot(grid.shape[0] - 1, grid.shape[1] - 1)) > high:
                raise ValueError(
                    f"the reset option grid is {grid.shape[0]} x {grid.shape[1]}, larger than the goal env was built "
                    f"for: the observation space bounds the goal's distance by its map's diagonal ({high:.2f})"
                )
            if marked is not None:
                checked.setdefault("goal", marked)

    def episode_goal(self, options: dict, grid: np.ndarray, position: Cell, rng: np.random.Generator) -> Cell:
        """This episode's destination: the ``goal`` option, else the env's goal; ``"random"`` draws one."""
        goal = options.get("goal", self.goal)
        if goal == RANDOM_GOAL:
            return random_reachable_cell(rng, grid, position, self.goal_min_distance)
        check_start(grid, goal, "goal")
        if tuple(goal) == tuple(position):
            raise ValueError(f"goal must differ from the start cell, both are {tuple(goal)}")
        return goal

    def begin_episode(
        self,
        options: dict,
        grid: np.ndarray | None,
        start: Cell | None,
        rng: np.random.Generator,
        redraw: bool = False,
    ) -> tuple[np.ndarray | None, Cell, Cell, int, int, list[Mover] | None]:
        """What a reset does, shared by both envs so that they start every episode identically.

        :param options: checked ``reset`` options.
        :param grid: the current map and ``start`` its start cell (``None`` before the first map).
        :param rng: the env's RNG, used only when a random map is drawn.
        :param redraw: the env was reseeded, and has a map it drew from its RNG: where it keeps it (no ``grid``
            option, no ``randomize_map``) the map is drawn again and dropped, so that the RNG is where the first
            reset with that seed left it, and the same seed gives the same episode (goal, movers, noise) again.
        :return: ``(new_grid, start, position, heading, speed, new_movers)``, where ``new_grid`` is ``None``
            when the map is kept, and ``new_movers`` the new map's movers (``None`` when the map is kept).
        """
        new_grid = new_movers = None
        if "grid" in options:
            new_grid, start = self.parse(options["grid"], options.get("start"))
            new_movers = self.map_movers(options["grid"], start)
        elif grid is None or self.randomize_map:
            new_grid, start = self.draw_map(rng)
            new_movers = []
        elif redraw:
            self.draw_map(rng)
        position = start
        if "start" in options:
            position = check_start(grid if new_grid is None else new_grid, options["start"])
        heading = options.get("heading", self.start_heading)
        speed = options.get("speed", self.start_speed)
        return new_grid, start, position, heading, speed, new_movers

    def check_action(self, action: Any) -> int:
        """The action as an int: an integer, an integral float or a 0-d array in ``0..n_actions - 1``."""
        value = -1
        # An array of actions is no action, and a bool no action number (the batched env refuses bool arrays too).
        if not isinstance(action, str) and np.ndim(action) == 0 and np.asarray(action).dtype != bool:
            try:
                value = int(action) if action == int(action) else -1
            except (TypeError, ValueError, OverflowError):
                pass
        if not 0 <= value < self.n_actions:
            names = ", ".join(f"{i} {ACTION_NAMES[i]}" for i in range(self.n_actions))
            raise ValueError(f"action must be one of {names}; got {action!r}")
        return value
