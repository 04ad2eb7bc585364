"""sb3-adverse: adverse-event-based self-learning collision avoidance for Stable-Baselines3."""

from sb3_adverse.adverse_event import (
    ENCODINGS,
    THESIS_HYPERPARAMS,
    AdverseEventLearner,
    EventMemory,
    LstmCollisionPolicy,
)
from sb3_adverse.callbacks import EventClassifierEvalCallback, StopTrainingOnCollisionEvents
from sb3_adverse.evaluation import ClassifierMetrics, evaluate_event_classifier

__all__ = [
    "ENCODINGS",
    "THESIS_HYPERPARAMS",
    "AdverseEventLearner",
    "ClassifierMetrics",
    "EventClassifierEvalCallback",
    "EventMemory",
    "LstmCollisionPolicy",
    "StopTrainingOnCollisionEvents",
    "evaluate_event_classifier",
]
