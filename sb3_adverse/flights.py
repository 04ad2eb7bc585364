"""Flights: recording and measuring episodes of any agent with SB3's ``predict``, one episode step by step
(``fly``), goal-reaching episodes (``fly_to_goals``) and flights on held-out random maps (``evaluate_flights``)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from envs.config import FORWARD, has_speed_actions
from envs.physics import N_HEADINGS


@dataclass
class Flight:
    """One episode of one agent, step by step: what ``sb3-adverse render`` draws.

    :param grid: the episode's map, True where blocked.
    :param positions: the UAV's ``(row, col)`` at reset, then after every step.
    :param headings: its heading (0 north, clockwise in 45 degree steps) at the same times.
    :param goal: the goal's cell in goal mode, else None.
    :param interventions: the steps at which a shield replaced the agent's action (at ``positions[step]``).
    :param collisions: the steps that ended in a collision (the UAV stays at ``positions[step]``).
    :param success: whether the UAV reached the goal.
    :param truncated: whether the episode ran out of steps.
    :param movers: the movers ``(row, col, heading)`` at reset, then after every step; empty lists in a static
        world.
    :param causes: what each collision of ``collisions`` hit: ``"obstacle"`` or ``"mover"`` (the env's
        ``info["collision_cause"]``).
    """

    grid: np.ndarray
    positions: list[tuple[int, int]]
    headings: list[int]
    goal: tuple[int, int] | None
    interventions: list[int]
    collisions: list[int]
    success: bool
    truncated: bool
    movers: list[list[tuple[int, int, int]]] = field(default_factory=list)
    causes: list[str] = field(default_factory=list)

    @property
    def steps(self) -> int:
        return len(self.positions) - 1

    @property
    def path_length(self) -> float:
        """Length in cells of the flown path (a diagonal cell counts sqrt(2))."""
        return path_length(self.positions)


def path_length(trajectory: list[tuple[int, int]]) -> float:
    """Length in cells of a path of cells (a diagonal cell counts sqrt(2))."""
    cells = np.asarray(trajectory, dtype=np.float64)
    return float(np.hypot(*np.diff(cells, axis=0).T).sum()) if len(cells) > 1 else 0.0


def fly(
    agent: Any,
    env: Any,
    seed: int | None = None,
    options: dict | None = None,
    deterministic: bool = True,
    max_steps: int | None = None,
) -> Flight:
    """Fly one episode of ``env`` (a ``UavGridEnv``, maybe wrapped) with ``agent`` (SB3's ``predict``).

    The episode ends when the env terminates or truncates it, or after ``max_steps`` steps. Where the agent
    is an :class:`AdverseEventShield`, the places it intervened are recorded.
    """
    base = env.unwrapped
    obs, info = env.reset(seed=seed, options=options)
    flight = Flight(base.grid, [info["position"]], [info["heading"]], info.get("goal"), [], [], False, False)
    has_movers = hasattr(base, "movers")
    if has_movers:
        flight.movers.append(base.movers)
    state, start = None, np.ones(1, dtype=bool)
    while max_steps is None or flight.steps < max_steps:
        action, state = agent.predict(obs[None], state=state, episode_start=start, deterministic=deterministic)
        if np.any(getattr(agent, "intervened", False)):
            flight.interventions.append(flight.steps)
        obs, _, terminated, truncated, info = env.step(int(np.asarray(action).reshape(-1)[0]))
        start = np.zeros(1, dtype=bool)
        flight.positions.append(info["position"])
        flight.headings.append(info["heading"])
        if has_movers:
            flight.movers.append(base.movers)
        if info["collision"]:
            flight.collisions.append(flight.steps)
            flight.causes.append(info["collision_cause"])
        if terminated or truncated:
            flight.success = bool(info.get("is_success", False))
            flight.truncated = truncated
            break
    return flight


@dataclass
class NavigationStats:
    """Goal-reaching episodes of one agent: how many arrived, crashed, or ran out of steps, and how far it flew.

    :param episodes: episodes flown.
    :param successes: episodes that reached the goal.
    :param crashes: collisions over all episodes (a collision ends its episode).
    :param steps: each episode's steps, in order.
    :param arrivals: whether each episode reached the goal, in order.
    :param path_lengths: the path length in cells of each successful episode (only those), in order.
    :param interventions: shield interventions over all episodes.
    :param flights: each episode's :class:`Flight` when ``fly_to_goals(keep_flights=True)``, else empty.
    """

    episodes: int
    successes: int
    crashes: int
    steps: list[int] = field(default_factory=list)
    arrivals: list[bool] = field(default_factory=list)
    path_lengths: list[float] = field(default_factory=list)
    interventions: int = 0
    flights: list[Flight] = field(default_factory=list, repr=False)

    @property
    def success_rate(self) -> float:
        return self.successes / self.episodes if self.episodes else 0.0

    @property
    def mean_path_length(self) -> float:
        """Mean path length in cells of the successful episodes (NaN when none succeeded)."""
        return float(np.mean(self.path_lengths)) if self.path_lengths else math.nan

    @property
    def mean_steps_to_goal(self) -> float:
        """Mean steps of the successful episodes (NaN when none succeeded)."""
        steps = [s for s, arrived in zip(self.steps, self.arrivals) if arrived]
        return float(np.mean(steps)) if steps else math.nan

    def as_dict(self) -> dict[str, Any]:
        out = {k: v for k, v in asdict(self).items() if k not in ("flights", "steps", "arrivals", "path_lengths")}
        return out | {
            "success_rate": self.success_rate,
            "mean_path_length": self.mean_path_length,
            "mean_steps_to_goal": self.mean_steps_to_goal,
        }


def fly_to_goals(
    agent: Any,
    env: Any,
    episodes: int,
    seed: int = 0,
    deterministic: bool = True,
    options: list[dict] | None = None,
    keep_flights: bool = False,
) -> NavigationStats:
    """Fly ``agent`` (anything with SB3's ``predict``) for ``episodes`` goal-mode episodes of ``env``.

    Episode ``i`` is reset with ``seed + i`` (and ``options[i]`` when given, such as a start and a goal), so
    every agent meets the same maps, starts and goals.

    :return: the episodes' outcomes; path lengths are of successful episodes only.
    """
    if not env.unwrapped.config.goal_mode:
        raise ValueError("env must be in goal mode: make it with goal= (a cell or 'random')")
    stats = NavigationStats(episodes=episodes, successes=0, crashes=0)
    for i in range(episodes):
        flight = fly(agent, env, seed + i, None if options is None else options[i], deterministic)
        stats.crashes += len(flight.collisions)
        stats.interventions += len(flight.interventions)
        if flight.success:
            stats.successes += 1
            stats.path_lengths.append(flight.path_length)
        stats.steps.append(flight.steps)
        stats.arrivals.append(flight.success)
        if keep_flights:
            stats.flights.append(flight)
    return stats


@dataclass(frozen=True)
class FlightStats:
    """What flights on some maps did: steps, collisions and forward moves, summed over the flights.

    :param flights: the flights (one per map).
    :param steps: their steps, summed.
    :param collisions: their collisions, summed (a flight goes on after one).
    :param forward: their forward moves, summed.
    """

    flights: int
    steps: int
    collisions: int
    forward: int

    @property
    def collisions_per_1000_steps(self) -> float:
        return 1000.0 * self.collisions / self.steps if self.steps else 0.0

    @property
    def forward_fraction(self) -> float:
        return self.forward / self.steps if self.steps else 0.0

    def as_dict(self) -> dict[str, Any]:
        return {
            **asdict(self),
            "collisions_per_1000_steps": self.collisions_per_1000_steps,
            "forward_fraction": self.forward_fraction,
        }


def env_kwargs_for(model) -> dict[str, Any]:
    """``UavGridEnv`` arguments that give the observation space a model was trained on."""
    policy = model.policy if hasattr(model, "policy") else model
    space = policy.observation_space
    max_speed = int(space.high[policy.speed_index])
    kwargs = {"max_range": int(space.high[0]), "max_speed": max_speed, "window": policy.window}
    if policy.event_window is not None:
        kwargs["observation"] = "reading"
    if policy.beams > 1:
        kwargs["beams"] = policy.beams
    if has_speed_actions(policy.action_space):
        kwargs["speed_control"] = True
    return kwargs


def held_out_maps(n_maps: int, map_seed: int, rng: np.random.Generator, env_kwargs: dict[str, Any]):
    """A :class:`envs.UavGridVecEnv` of ``n_maps`` random maps (map ``i`` from seed ``map_seed + i``), each UAV
    at a random free cell, heading and speed drawn from ``rng``; returns the env and its first observations."""
    from envs import UavGridVecEnv

    vec = UavGridVecEnv(n_maps, **env_kwargs)
    vec.seed(map_seed)
    vec.reset()  # draws the maps
    starts = []
    for grid in vec.get_attr("grid"):
        row, col = np.argwhere(~grid)[rng.integers(int((~grid).sum()))]
        heading, speed = int(rng.integers(N_HEADINGS)), int(rng.integers(1, vec.config.max_speed + 1))
        starts.append({"start": (int(row), int(col)), "heading": heading, "speed": speed})
    vec.set_options(starts)
    return vec, vec.reset()  # the maps are kept; the UAVs go to their starts


def evaluate_flights(
    model,
    n_maps: int = 10,
    map_seed: int = 10_000,
    steps: int = 1000,
    seed: int = 0,
    deterministic: bool = True,
    env_kwargs: dict[str, Any] | None = None,
    on_env: Callable[[Any], None] | None = None,
) -> FlightStats:
    """
    Fly a model on random maps it has not seen, all at once in a :class:`envs.UavGridVecEnv`: one flight of
    ``steps`` steps per map, each from a random free cell, heading and speed. A collision ends the episode and
    the flight goes on from the map's centre.

    :param model: anything with SB3's ``predict(obs, state, episode_start, deterministic)``.
    :param n_maps: number of maps; map ``i`` is drawn from seed ``map_seed + i``.
    :param map_seed: seed of the first map.
    :param steps: steps per flight.
    :param seed: seed of the random starts.
    :param deterministic: passed to ``predict``.
    :param env_kwargs: further ``UavGridEnv`` arguments; they must give the spaces the model was trained on.
    :param on_env: called with the batched env before the flights start (an oracle that looks ahead reads the
        env through it).
    """
    vec, obs = held_out_maps(n_maps, map_seed, np.random.default_rng(seed), env_kwargs or {})
    if on_env is not None:
        on_env(vec)
    state, episode_start = None, np.ones(n_maps, dtype=bool)
    collisions = forward = 0
    for _ in range(steps):
        actions, state = model.predict(obs, state=state, episode_start=episode_start, deterministic=deterministic)
        actions = np.asarray(actions).reshape(n_maps)
        obs, _, dones, infos = vec.step(actions)
        forward += int((actions == FORWARD).sum())
        collisions += sum(infos[i]["collision"] for i in np.flatnonzero(dones))
        episode_start = dones
    return FlightStats(flights=n_maps, steps=n_maps * steps, collisions=collisions, forward=forward)
