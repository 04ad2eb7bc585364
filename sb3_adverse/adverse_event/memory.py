"""The dynamic dataset of the thesis, for every action: each distinct (event, action) pair flown so far, how
often it was flown and how often it collided."""

from __future__ import annotations

from typing import Any

import numpy as np

from envs.config import FORWARD


class EventMemory:
    """
    Distinct ``(event, action)`` pairs, events ``(x1, ..., x_window, speed[, other beams' readings])`` in raw
    cells, each with the number of times it was flown and the number of those that collided. In the thesis's
    static world an event always has the same outcome; with movers or sensor noise one pair can have both,
    and ``collided / flown`` is its observed collision rate. It is saved inside the model zip.

    The thesis's dataset is the forward pairs: ``events``, ``labels``, ``len()`` and ``in`` speak of them
    (an event is *known* once it was flown forward); :meth:`pairs` gives every action's rows.

    :param event_size: number of integers in an event.
    """

    def __init__(self, event_size: int) -> None:
        self.event_size = event_size
        self._events = np.zeros((64, event_size), dtype=np.int64)
        self._actions = np.zeros(64, dtype=np.int64)
        self._flown = np.zeros(64, dtype=np.int64)
        self._collided = np.zeros(64, dtype=np.int64)
        self._size = 0
        self._index: dict[tuple[tuple[int, ...], int], int] = {}
        self._forward_rows: list[int] = []
        #: Whether some pair was flown with both outcomes: the world is not a function of the event (movers the
        #: event does not show, sensor noise), so one flight does not settle a pair.
        self.mixed_outcomes = False

    # -- the forward pairs: the thesis's dataset ------------------------------------------------------------
    def __len__(self) -> int:
        return len(self._forward_rows)

    def __contains__(self, event) -> bool:
        return self.index(event) >= 0

    @property
    def events(self) -> np.ndarray:
        """``(len, event_size)`` int64: the events flown forward, in the order they were met."""
        return self._events[self._forward_rows]

    @property
    def labels(self) -> np.ndarray:
        """``(len,)`` bool, True for an event whose forward move collided (at least once)."""
        return self._collided[self._forward_rows] > 0

    @property
    def num_collisions(self) -> int:
        return int(self.labels.sum())

    # -- every action -----------------------------------------------------------------------------------------
    @property
    def num_pairs(self) -> int:
        """Distinct (event, action) pairs, every action."""
        return self._size

    def pairs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Every row, in the order met: events ``(n, event_size)``, actions, times flown, times collided; copies,
        so that what a caller keeps does not change as the learner goes on counting."""
        n = self._size
        return self._events[:n].copy(), self._actions[:n].copy(), self._flown[:n].copy(), self._collided[:n].copy()

    def risky_actions(self) -> tuple[int, ...]:
        """The actions other than forward that collided at least once, in order."""
        actions, collided = self._actions[: self._size], self._collided[: self._size]  # read, not kept: no copy
        return tuple(sorted({int(a) for a in actions[(collided > 0) & (actions != FORWARD)]}))

    def key(self, event) -> tuple[int, ...]:
        if type(event) is tuple and len(event) == self.event_size:
            return event  # already a key (the learner's hot path)
        key = tuple(int(v) for v in event)
        if len(key) != self.event_size:
            raise ValueError(f"event must have {self.event_size} values, got {len(key)}")
        return key

    def index(self, event, action: int = FORWARD) -> int:
        """Row of ``(event, action)`` in the memory, or -1 when that pair has not been flown."""
        return self._index.get((self.key(event), action), -1)

    def counts(self, event, action: int = FORWARD) -> tuple[int, int]:
        """``(flown, collided)`` of a pair; ``(0, 0)`` when it was never flown."""
        row = self.index(event, action)
        return (0, 0) if row < 0 else (int(self._flown[row]), int(self._collided[row]))

    def record(self, event, action: int, collided: bool) -> bool:
        """Count one flight of ``(event, action)``; True when it is the pair's first collision (a new adverse
        event, the thesis's collision event when the action is forward)."""
        key = (self.key(event), int(action))
        row = self._index.get(key, -1)
        if row < 0:
            row = self._append(key)
        self._flown[row] += 1
        if collided:
            self._collided[row] += 1
        if 0 < self._collided[row] < self._flown[row]:
            self.mixed_outcomes = True
        return bool(collided and self._collided[row] == 1)

    def add(self, event, label: bool, action: int = FORWARD) -> int:
        """Store a pair flown once with this outcome; a pair already stored is an error (use :meth:`record`)."""
        key = (self.key(event), int(action))
        if key in self._index:
            raise ValueError(f"event {key[0]} with action {key[1]} is already in the memory")
        row = self._append(key)
        self._flown[row] = 1
        self._collided[row] = int(bool(label))
        return row

    def _append(self, key: tuple[tuple[int, ...], int]) -> int:
        if self._size == len(self._flown):
            self._events = np.concatenate([self._events, np.zeros_like(self._events)])
            for name in ("_actions", "_flown", "_collided"):
                setattr(self, name, np.concatenate([getattr(self, name), np.zeros_like(getattr(self, name))]))
        row = self._size
        self._events[row] = key[0]
        self._actions[row] = key[1]
        self._index[key] = row
        if key[1] == FORWARD:
            self._forward_rows.append(row)
        self._size += 1
        return row

    def __getstate__(self) -> dict[str, Any]:
        # The index is rebuilt on load; only the rows are data.
        events, actions, flown, collided = (a.copy() for a in self.pairs())
        return {
            "event_size": self.event_size,
            "events": events,
            "actions": actions,
            "flown": flown,
            "collided": collided,
        }

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(state["event_size"])
        if "actions" not in state:  # saved before the memory kept every action: forward events, one flight each
            for event, label in zip(state["events"], state["labels"]):
                self.add(event, label)
            return
        for event, action, flown, collided in zip(state["events"], state["actions"], state["flown"], state["collided"]):
            row = self._append((self.key(event), int(action)))
            self._flown[row], self._collided[row] = flown, collided
            self.mixed_outcomes |= bool(0 < collided < flown)

    def __repr__(self) -> str:
        return f"EventMemory({len(self)} events, {self.num_collisions} collisions, {self._size} pairs)"
