"""The dynamic dataset of the thesis: every distinct event met so far, with the label the env gave it."""

from __future__ import annotations

from typing import Any

import numpy as np


class EventMemory:
    """
    Distinct events ``(x1, ..., x_window, speed)`` in raw cells and their labels (True: a forward move from it
    collided). An event is stored once, with the label of the first time it was flown; it is saved inside the
    model zip.

    :param event_size: number of integers in an event (``window + 1``).
    """

    def __init__(self, event_size: int) -> None:
        self.event_size = event_size
        self._events = np.zeros((64, event_size), dtype=np.int64)
        self._labels = np.zeros(64, dtype=bool)
        self._size = 0
        self._index: dict[tuple[int, ...], int] = {}

    def __len__(self) -> int:
        return self._size

    def __contains__(self, event) -> bool:
        return self.index(event) >= 0

    @property
    def events(self) -> np.ndarray:
        """``(len, event_size)`` int64, in the order they were met."""
        return self._events[: self._size]

    @property
    def labels(self) -> np.ndarray:
        """``(len,)`` bool, True for a collision event."""
        return self._labels[: self._size]

    @property
    def num_collisions(self) -> int:
        return int(self.labels.sum())

    def key(self, event) -> tuple[int, ...]:
        if type(event) is tuple and len(event) == self.event_size:
            return event  # already a key (the learner's hot path)
        key = tuple(int(v) for v in event)
        if len(key) != self.event_size:
            raise ValueError(f"event must have {self.event_size} values, got {len(key)}")
        return key

    def index(self, event) -> int:
        """Position of ``event`` in the memory, or -1 when it has not been met."""
        return self._index.get(self.key(event), -1)

    def add(self, event, label: bool) -> int:
        """Store a new event; an event already stored is an error, since it would be stored twice."""
        key = self.key(event)
        if key in self._index:
            raise ValueError(f"event {key} is already in the memory")
        if self._size == len(self._labels):
            self._events = np.concatenate([self._events, np.zeros_like(self._events)])
            self._labels = np.concatenate([self._labels, np.zeros_like(self._labels)])
        self._events[self._size] = key
        self._labels[self._size] = bool(label)
        self._index[key] = self._size
        self._size += 1
        return self._size - 1

    def __getstate__(self) -> dict[str, Any]:
        # The index is rebuilt on load; only the events and labels are data.
        return {"event_size": self.event_size, "events": self.events.copy(), "labels": self.labels.copy()}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(state["event_size"])
        for event, label in zip(state["events"], state["labels"]):
            self.add(event, label)

    def __repr__(self) -> str:
        return f"EventMemory({self._size} events, {self.num_collisions} collisions)"
