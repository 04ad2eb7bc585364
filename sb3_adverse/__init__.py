"""sb3-adverse: adverse-event-based self-learning collision avoidance for Stable-Baselines3."""

from sb3_adverse.adverse_event import (
    ENCODINGS,
    THESIS_HYPERPARAMS,
    AdverseEventLearner,
    EventMemory,
    LstmCollisionPolicy,
)
from sb3_adverse.agents import BugSeeker, GoalSeeker
from sb3_adverse.callbacks import EventClassifierEvalCallback, FlightEvalCallback, StopTrainingOnCollisionEvents
from sb3_adverse.flights import NavigationStats, fly_to_goals
from sb3_adverse.map_seeker import MapSeeker
from sb3_adverse.scoring import ClassifierMetrics, evaluate_event_classifier
from sb3_adverse.shield import AdverseEventShield, AdverseEventShieldWrapper
from sb3_adverse.states import StateEvaluation, evaluate_on_states, sample_states

__all__ = [
    "ENCODINGS",
    "THESIS_HYPERPARAMS",
    "AdverseEventLearner",
    "AdverseEventShield",
    "AdverseEventShieldWrapper",
    "BugSeeker",
    "ClassifierMetrics",
    "EventClassifierEvalCallback",
    "EventMemory",
    "FlightEvalCallback",
    "GoalSeeker",
    "LstmCollisionPolicy",
    "MapSeeker",
    "NavigationStats",
    "StateEvaluation",
    "StopTrainingOnCollisionEvents",
    "evaluate_event_classifier",
    "evaluate_on_states",
    "sample_states",
    "fly_to_goals",
]
