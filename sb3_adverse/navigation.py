"""Destination reaching with a trained collision model: the thesis's guided flight (section 5.5, Fig. 20)
and the measurements of any agent on goal-reaching episodes."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from envs.config import FASTER, FORWARD, LEFT, RIGHT, SLOWER
from sb3_adverse.adverse_event import AdverseEventLearner
from sb3_adverse.shield import CollisionModel, check_rotation


class GoalSeeker:
    """Fly to the goal by the thesis's simple guidelines, with a trained learner to avoid collisions.

    "We assigned a destination point within given maps and provided simple guidelines on when to rotate left
    or right depending on the relative position and angle with the destination point" (Han, 2018, 5.5).
    Each step, per env:

    1. during a detour, or when the goal is ahead: if the learner predicts a collision, slow down when a
       lower speed is predicted safe (speed control only), else rotate ``rotation`` and begin a detour of
       ``detour_steps`` forward moves; otherwise fly forward. With speed control it first changes speed
       toward a cruise speed of half the goal's distance (1..max_speed), speeding up only where the learner
       predicts the faster move safe;
    2. otherwise turn toward the goal by the shorter way.

    The detour keeps it from turning straight back into the obstacle it has just turned away from. Like the
    thesis's test it has no map and no planner, so it can circle forever behind a concave obstacle (a local
    minimum); the maps of Fig. 19 have none. ``predict`` has SB3's signature; the detour counters are the
    state, so pass the returned state back (``evaluate_policy`` does).

    :param learner: the trained :class:`AdverseEventLearner` (``observation="window"``).
    :param detour_steps: forward moves after an avoiding rotation before turning toward the goal again.
    :param rotation: the avoiding rotation: 1 (left) or 2 (right).
    :param speed_control: change speed as above when the env has the actions faster and slower (``None``:
        whenever it has them).
    """

    def __init__(
        self,
        learner: AdverseEventLearner,
        detour_steps: int = 1,
        rotation: int = RIGHT,
        speed_control: bool | None = None,
    ) -> None:
        if detour_steps < 0:
            raise ValueError(f"detour_steps must be >= 0, got {detour_steps}")
        self.model = CollisionModel(learner)
        self.detour_steps = detour_steps
        self.rotation = check_rotation(rotation)
        has_speed_actions = learner.action_space.n == 5
        if speed_control and not has_speed_actions:
            raise ValueError("speed_control=True needs a learner whose env has speed_control=True (5 actions)")
        self.speed_control = has_speed_actions if speed_control is None else speed_control

    def predict(
        self,
        observation: np.ndarray,
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
        observation = np.asarray(observation, dtype=np.float64)
        vectorized = observation.ndim == 2
        obs = observation.reshape(-1, observation.shape[-1])
        if obs.shape[1] != self.model.event_size + 2:
            raise ValueError(
                f"observation must be a goal-mode observation of {self.model.event_size + 2} values (the event, "
                f"then the goal's bearing and distance: UavGridEnv(goal=...)), got {obs.shape[1]}"
            )
        detour = np.zeros(len(obs), dtype=np.int64) if state is None else state[0].copy()
        if episode_start is not None:
            detour[np.asarray(episode_start, dtype=bool)] = 0
        bearing, distance, speed = obs[:, -2].astype(np.int64), obs[:, -1], obs[:, self.model.event_size - 1]
        danger = self.model.danger(obs)
        actions = np.where(bearing < 0, LEFT, RIGHT)  # rule 2, overridden below where rule 1 applies
        go = (detour > 0) | (bearing == 0)
        actions[go & ~danger] = FORWARD
        avoid = go & danger
        if self.speed_control:
            # Fast in the open, slow near the goal: a fast UAV circles a goal its moves keep missing.
            cruise = np.clip(distance // 2, 1, self.model.max_speed)
            slower = go & (speed > 1) & ((speed > cruise) | danger)
            slower &= ~self.model.danger(obs, np.maximum(speed - 1, 1))
            faster = go & ~danger & (speed < cruise) & ~self.model.danger(obs, np.minimum(speed + 1, cruise))
            actions[slower] = SLOWER
            actions[faster] = FASTER
            avoid &= ~slower
        actions[avoid] = self.rotation
        detour[avoid] = self.detour_steps
        detour[go & ~danger & (actions == FORWARD) & (detour > 0)] -= 1
        return (actions if vectorized else actions[0]), (detour,)


@dataclass
class NavigationStats:
    """Goal-reaching episodes of one agent: how many arrived, crashed, or ran out of steps, and how far it flew."""

    episodes: int
    successes: int
    crashes: int
    steps: list[int] = field(default_factory=list)
    path_lengths: list[float] = field(default_factory=list)
    interventions: int = 0
    trajectories: list[list[tuple[int, int]]] = field(default_factory=list, repr=False)

    @property
    def success_rate(self) -> float:
        return self.successes / self.episodes if self.episodes else 0.0

    @property
    def mean_path_length(self) -> float:
        """Mean path length in cells of the successful episodes (NaN when none succeeded)."""
        return float(np.mean(self.path_lengths)) if self.path_lengths else math.nan

    def as_dict(self) -> dict[str, Any]:
        out = {k: v for k, v in asdict(self).items() if k not in ("trajectories", "steps", "path_lengths")}
        return out | {"success_rate": self.success_rate, "mean_path_length": self.mean_path_length}


def path_length(trajectory: list[tuple[int, int]]) -> float:
    """Length in cells of a flown path (a diagonal cell counts sqrt(2))."""
    cells = np.asarray(trajectory, dtype=np.float64)
    return float(np.hypot(*np.diff(cells, axis=0).T).sum()) if len(cells) > 1 else 0.0


def fly_to_goals(
    agent: Any,
    env: Any,
    episodes: int,
    seed: int = 0,
    deterministic: bool = True,
    options: list[dict] | None = None,
    keep_trajectories: bool = False,
) -> NavigationStats:
    """Fly ``agent`` (anything with SB3's ``predict``) for ``episodes`` goal-mode episodes of ``env``.

    Episode ``i`` is reset with ``seed + i`` (and ``options[i]`` when given, such as a start and a goal), so
    every agent meets the same maps, starts and goals.

    :return: the episodes' outcomes; path lengths are of successful episodes only.
    """
    base = env.unwrapped
    if not base.config.goal_mode:
        raise ValueError("env must be in goal mode: make it with goal= (a cell or 'random')")
    stats = NavigationStats(episodes=episodes, successes=0, crashes=0)
    before = getattr(agent, "interventions", 0)
    for i in range(episodes):
        obs, info = env.reset(seed=seed + i, options=None if options is None else options[i])
        state, start, done = None, np.ones(1, dtype=bool), False
        while not done:
            action, state = agent.predict(obs[None], state=state, episode_start=start, deterministic=deterministic)
            obs, _, terminated, truncated, info = env.step(int(np.asarray(action).reshape(-1)[0]))
            start = np.zeros(1, dtype=bool)
            done = terminated or truncated
        stats.crashes += int(info["collision"])
        if info["is_success"]:
            stats.successes += 1
            stats.path_lengths.append(path_length(base.trajectory))
        stats.steps.append(int(info["movements"]))
        if keep_trajectories:
            stats.trajectories.append(list(base.trajectory))
    stats.interventions = getattr(agent, "interventions", 0) - before
    return stats
