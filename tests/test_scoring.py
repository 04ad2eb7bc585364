import numpy as np
import pytest

import envs
from sb3_adverse.scoring import audit_policy_actions, confusion, evaluate_event_classifier


class FixedClassifier:
    """Answers from a table; stands in for a policy in the audit."""

    threshold = 0.5
    window = 3

    def __init__(self, answer):
        env = envs.UavGridEnv()
        self.observation_space = env.observation_space
        self.answer = answer

    def predict_collision(self, events):
        return self.answer(events).astype(np.float32)


def test_perfect_and_blind_classifiers():
    cube, labels = envs.event_space()
    truth = dict(zip(map(tuple, cube.tolist()), labels.tolist()))
    perfect = FixedClassifier(lambda ev: np.array([truth[tuple(e)] for e in ev.tolist()]))
    m = evaluate_event_classifier(perfect)
    assert (m.tp, m.fp, m.fn, m.tn, m.misclassified, m.accuracy) == (2400, 0, 0, 21600, 0, 1.0)
    blind = evaluate_event_classifier(FixedClassifier(lambda ev: np.zeros(len(ev))))
    assert (blind.tp, blind.fn, blind.tn, blind.precision, blind.recall) == (0, 2400, 21600, 0.0, 0.0)
    assert blind.accuracy == pytest.approx(0.9)


def test_confusion_counts():
    m = confusion([1, 1, 0, 0, 1], [1, 0, 1, 0, 1])
    assert (m.tp, m.fp, m.fn, m.tn) == (2, 1, 1, 1)
    assert m.precision == pytest.approx(2 / 3) and m.recall == pytest.approx(2 / 3) and m.accuracy == 0.6


def test_given_events_are_scored_with_their_labels_and_labels_are_required():
    cube, labels = envs.event_space()
    every_third = FixedClassifier(lambda ev: np.arange(len(ev)) % 3 == 0)
    some = slice(0, 3000)
    m = evaluate_event_classifier(every_third, cube[some], labels[some])
    assert m == confusion(np.arange(3000) % 3 == 0, labels[some]) and m.total == 3000
    with pytest.raises(ValueError, match="labels must be given with events"):
        evaluate_event_classifier(every_third, cube[some])


def test_rates_with_an_empty_class_and_as_dict():
    none_collide = confusion([False, True, False], [False, False, False])
    assert (none_collide.recall, none_collide.precision, none_collide.accuracy) == (0.0, 0.0, 2 / 3)
    assert none_collide.as_dict() == {
        "tp": 0, "fp": 1, "fn": 0, "tn": 2, "precision": 0.0, "recall": 0.0, "accuracy": 2 / 3, "misclassified": 1
    }  # fmt: skip


def test_policy_audit_of_constant_policies(constant_agent):
    assert audit_policy_actions(constant_agent(0)).as_dict() == {
        "unsafe_forward": 2400,
        "over_cautious": 0,
        "collision_events": 2400,
        "safe_events": 21600,
    }
    assert audit_policy_actions(constant_agent(2)).over_cautious == 21600
