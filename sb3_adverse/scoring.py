"""Scoring on the event cube: how a collision classifier, or any policy, treats every event the env can produce."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from envs.config import FORWARD
from envs.events import event_space

if TYPE_CHECKING:
    from sb3_adverse.adverse_event.adverse_event import AdverseEventLearner
    from sb3_adverse.adverse_event.policies import LstmCollisionPolicy


@dataclass(frozen=True)
class ClassifierMetrics:
    """Confusion counts on the cube (positive = collision) and the thesis's precision, recall and accuracy.

    :param tp: collision events the classifier calls collisions.
    :param fp: safe events it calls collisions (over-caution).
    :param fn: collision events it calls safe (the unsafe errors).
    :param tn: safe events it calls safe.
    """

    tp: int
    fp: int
    fn: int
    tn: int

    @property
    def total(self) -> int:
        return self.tp + self.fp + self.fn + self.tn

    @property
    def misclassified(self) -> int:
        return self.fp + self.fn

    @property
    def precision(self) -> float:
        return self.tp / (self.tp + self.fp) if self.tp + self.fp else 0.0

    @property
    def recall(self) -> float:
        return self.tp / (self.tp + self.fn) if self.tp + self.fn else 0.0

    @property
    def accuracy(self) -> float:
        return (self.tp + self.tn) / self.total

    def as_dict(self) -> dict[str, Any]:
        return {
            **asdict(self),
            "precision": self.precision,
            "recall": self.recall,
            "accuracy": self.accuracy,
            "misclassified": self.misclassified,
        }


def confusion(predicted: np.ndarray, labels: np.ndarray) -> ClassifierMetrics:
    predicted, labels = np.asarray(predicted, dtype=bool), np.asarray(labels, dtype=bool)
    return ClassifierMetrics(
        tp=int((predicted & labels).sum()),
        fp=int((predicted & ~labels).sum()),
        fn=int((~predicted & labels).sum()),
        tn=int((~predicted & ~labels).sum()),
    )


def classifier_of(model: Any) -> Any:
    """The collision classifier of ``model``: its policy, or ``model`` itself when it is one; anything with no
    ``predict_collision`` is a ValueError naming ``model``."""
    policy = model.policy if hasattr(model, "policy") else model
    if not hasattr(policy, "predict_collision"):
        raise ValueError(
            f"model must be an AdverseEventLearner or a collision classifier (predict_collision), got "
            f"{type(model).__name__}"
        )
    return policy


def cube_for(model) -> tuple[np.ndarray, np.ndarray]:
    """The event cube matching a model's observation space (its sensor range, top speed and window); one beam
    only: a learner of several beams is scored on sampled states (:func:`sb3_adverse.evaluate_on_states`)."""
    policy = classifier_of(model)
    if getattr(policy, "beams", 1) > 1:
        raise ValueError(
            f"model: the event cube holds one beam's events; this learner reads {policy.beams} beams "
            "(score it with sb3_adverse.evaluate_on_states)"
        )
    space = policy.observation_space
    speed = int(space.high[getattr(policy, "speed_index", -1)])  # a stand-in classifier: the speed comes last
    return event_space(int(space.high[0]), speed, policy.window)


def evaluate_event_classifier(
    model: AdverseEventLearner | LstmCollisionPolicy, events: np.ndarray | None = None, labels: np.ndarray | None = None
) -> ClassifierMetrics:
    """
    Score a collision classifier on every possible event (the thesis's test set, section 5.5).

    :param model: an ``AdverseEventLearner`` or its ``LstmCollisionPolicy``.
    :param events: events to score, int ``(N, window + 1)``; by default the whole cube of ``envs.event_space``
        for the model's observation space (24,000 events for the thesis's settings).
    :param labels: their labels (True: collision); required with ``events``.
    :return: TP, FP, FN, TN, precision, recall, accuracy and the number misclassified.
    """
    if events is None:
        events, labels = cube_for(model)
    elif labels is None:
        raise ValueError("labels must be given with events")
    policy = classifier_of(model)
    predicted = policy.predict_collision(events) >= policy.threshold
    return confusion(predicted, labels)


@dataclass(frozen=True)
class PolicyAudit:
    """What a policy's greedy action does on every event of the cube.

    :param unsafe_forward: collision events it would fly into.
    :param over_cautious: safe events it refuses to fly.
    :param collision_events: the cube's collision events.
    :param safe_events: the cube's safe events.
    """

    unsafe_forward: int
    over_cautious: int
    collision_events: int
    safe_events: int

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def audit_policy_actions(
    model,
    events: np.ndarray | None = None,
    labels: np.ndarray | None = None,
    reading_observations: bool = False,
) -> PolicyAudit:
    """
    Give every event of the cube to any SB3 model and read its greedy action: how many of the collision events
    it would fly into, and how many safe events it would not fly.

    :param model: anything with SB3's ``predict``; its observations are events ``(x1, ..., x_window, speed)``,
        or ``(reading, speed)`` with ``reading_observations``.
    :param events: events and ``labels`` to use instead of the thesis's cube.
    :param reading_observations: for recurrent policies on ``observation="reading"``: each event is given as
        its readings one after the other from a fresh state, and the action after the newest one is read.
    """
    if events is None:
        events, labels = event_space()
    observations = events.astype(np.float32)
    if reading_observations:
        state, start = None, np.ones(len(events), dtype=bool)
        for t in range(events.shape[1] - 1):
            step = np.stack([observations[:, t], observations[:, -1]], axis=1)
            actions, state = model.predict(step, state=state, episode_start=start, deterministic=True)
            start = np.zeros(len(events), dtype=bool)
    else:
        actions, _ = model.predict(observations, deterministic=True)
    forward = np.asarray(actions).reshape(-1) == FORWARD
    labels = np.asarray(labels, dtype=bool)
    return PolicyAudit(
        unsafe_forward=int((forward & labels).sum()),
        over_cautious=int((~forward & ~labels).sum()),
        collision_events=int(labels.sum()),
        safe_events=int((~labels).sum()),
    )
