from sb3_adverse.adverse_event.adverse_event import THESIS_HYPERPARAMS, AdverseEventLearner, check_learner
from sb3_adverse.adverse_event.memory import EventMemory
from sb3_adverse.adverse_event.policies import ENCODINGS, LstmCollisionPolicy

__all__ = [
    "ENCODINGS",
    "THESIS_HYPERPARAMS",
    "AdverseEventLearner",
    "EventMemory",
    "LstmCollisionPolicy",
    "check_learner",
]
