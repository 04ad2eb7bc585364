import numpy as np
import pytest
import torch as th

# The classifier is tiny: one thread is many times faster than several contending for two cores.
th.set_num_threads(1)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


class ConstantAgent:
    """Takes one action everywhere, with SB3's ``predict``."""

    def __init__(self, action: int) -> None:
        self.action = action

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return np.full(len(obs), self.action), state


@pytest.fixture
def constant_agent() -> type[ConstantAgent]:
    """Agents that take one action everywhere: ``constant_agent(action)``."""
    return ConstantAgent


@pytest.fixture(scope="session")
def trained_learner():
    """Project defaults, seed 0, 10 collision events (4,000 env steps): its classifier is right on all 24,000
    events."""
    import envs
    from sb3_adverse import AdverseEventLearner, evaluate_event_classifier

    env = envs.UavGridEnv(grid=envs.DEFAULT_MAP, speed_control=True)
    model = AdverseEventLearner("LstmCollisionPolicy", env, seed=0, max_collision_events=10).learn(100_000)
    assert evaluate_event_classifier(model).misclassified == 0  # the precondition of the tests that use it
    return model
