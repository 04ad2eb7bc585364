"""The event cube: every event the classifier can meet, labelled by the environment's collision rule."""

from __future__ import annotations

import numpy as np

from envs.physics import collides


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
    axes = [np.arange(1, max_range + 1)] * window + [np.arange(1, max_speed + 1)]
    events = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, window + 1).astype(np.int64)
    labels = collides(events[:, window - 1], events[:, window])
    return events, labels
