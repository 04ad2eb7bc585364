"""The event cube: every event the classifier can meet, labelled by the environment's collision rule; and the
oracle of audits, which actions collide now (``action_outcomes``)."""

from __future__ import annotations

import copy
from typing import TYPE_CHECKING

import gymnasium as gym
import numpy as np

from envs.physics import collides

if TYPE_CHECKING:
    from envs.vec_env import UavGridVecEnv


#: The most events :func:`event_space` builds: every window of 4 readings of 20 cells at 3 speeds (480,000) and
#: of 5 (9.6M) fits, the 192M of a window of 6 would take about 11 GB per array.
MAX_EVENTS = 10_000_000


def event_space(max_range: int = 20, max_speed: int = 3, window: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Every event ``(x1, ..., x_window, speed)`` with readings in ``1..max_range`` and speeds in ``1..max_speed``.

    The label of an event is what a forward move from it does: it collides exactly when the newest reading is
    at most the speed (:func:`envs.physics.collides`). With the defaults this is the thesis's test set:
    24,000 events, 2,400 of them collisions.

    :return: ``events`` int64 ``(max_range**window * max_speed, window + 1)`` in lexicographic order, and
        ``labels`` bool ``(N,)``, True for a collision.
    """
    if max_range < 1 or max_speed < 1 or window < 1:
        raise ValueError(f"max_range, max_speed and window must be >= 1, got {max_range}, {max_speed}, {window}")
    size = int(max_range) ** int(window) * int(max_speed)
    if size > MAX_EVENTS:
        raise ValueError(
            f"window: the cube of max_range={max_range}, max_speed={max_speed}, window={window} holds {size:,} "
            f"events, more than the {MAX_EVENTS:,} it builds ({size * (window + 1) * 8 / 1e9:,.1f} GB of events); "
            "score a learner of so long a window on sampled states (sb3_adverse.evaluate_on_states)"
        )
    axes = [np.arange(1, max_range + 1)] * window + [np.arange(1, max_speed + 1)]
    events = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, window + 1).astype(np.int64)
    labels = collides(events[:, window - 1], events[:, window])
    return events, labels


def action_outcomes(env: gym.Env | UavGridVecEnv) -> np.ndarray:
    """Which actions would collide now: for audits and baselines only, never for a learner (it sees the truth).

    Each action is taken in a ``copy.deepcopy`` of the env, so the answer is what stepping does, movers and
    all; the env itself is untouched (its RNG included).

    :param env: a :class:`envs.UavGridEnv` (maybe wrapped) after ``reset``, or a :class:`envs.UavGridVecEnv`.
    :return: bool ``(n_actions,)``, True where that action collides; ``(num_envs, n_actions)`` for the
        batched env (one copy per action steps all its envs at once).
    """
    from envs.vec_env import UavGridVecEnv

    if isinstance(env, UavGridVecEnv):
        outcomes = np.zeros((env.num_envs, env.config.n_actions), dtype=bool)
        for action in range(env.config.n_actions):
            infos = copy.deepcopy(env).step(np.full(env.num_envs, action))[3]
            outcomes[:, action] = [info["collision"] for info in infos]
        return outcomes
    base = env.unwrapped
    if getattr(base, "grid", None) is None or not hasattr(base, "config"):
        raise ValueError("env must be a UavGridEnv after reset() (or a UavGridVecEnv)")
    return np.array([copy.deepcopy(base).step(a)[4]["collision"] for a in range(base.config.n_actions)], dtype=bool)
