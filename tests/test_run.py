"""sb3-contrib's tests/test_run.py for AdverseEventLearner: runs on several envs, the thesis's settings and
learning-rate schedules."""

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.utils import LinearSchedule
from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

import envs
from sb3_adverse import THESIS_HYPERPARAMS, AdverseEventLearner
from sb3_adverse.adverse_event import adverse_event

FAST = {"train_epochs": 5, "test_predicted_collisions": 1.0}


def make_env(**kwargs):
    return envs.UavGridEnv(grid=envs.DEFAULT_MAP, speed_control=True, **kwargs)


def check_labels(model: AdverseEventLearner) -> None:
    cube, labels = envs.event_space()
    index = {tuple(event): i for i, event in enumerate(cube.tolist())}
    for event, label in zip(model.memory.events.tolist(), model.memory.labels.tolist()):
        assert labels[index[tuple(event)]] == label


@pytest.mark.parametrize(
    "make_vec",
    [
        lambda: DummyVecEnv([make_env]),
        lambda: DummyVecEnv([make_env] * 4),
        lambda: VecMonitor(envs.UavGridVecEnv(4, grid=envs.DEFAULT_MAP, speed_control=True)),
    ],
    ids=["dummy1", "dummy4", "uavgridvec4"],
)
def test_run_on_several_envs(make_vec):
    vec = make_vec()
    model = AdverseEventLearner("LstmCollisionPolicy", vec, seed=0, **FAST).learn(2_000)
    assert model.n_envs == vec.num_envs
    assert 2_000 <= model.num_timesteps < 2_000 + vec.num_envs
    assert model.num_collision_events == model.memory.num_collisions > 0
    assert len(model.collision_event_timesteps) == model.num_collision_events
    check_labels(model)
    actions, _ = model.predict(vec.reset(), deterministic=True)
    assert actions.shape == (vec.num_envs,)


def test_every_thesis_setting_is_honoured(monkeypatch):
    assert set(THESIS_HYPERPARAMS) == {
        "learning_rate",
        "train_epochs",
        "class_weight",
        "test_predicted_collisions",
        "test_decay",
        "max_collision_events",
        "policy_kwargs",
    }
    pos_weights = []
    bce = adverse_event.F.binary_cross_entropy_with_logits

    def spy(logits, labels, weight=None, pos_weight=None):
        assert weight is None  # each distinct event is one example, as in the thesis
        pos_weights.append(pos_weight)
        return bce(logits, labels, weight=weight, pos_weight=pos_weight)

    monkeypatch.setattr(adverse_event.F, "binary_cross_entropy_with_logits", spy)
    model = AdverseEventLearner("LstmCollisionPolicy", make_env(), seed=0, **THESIS_HYPERPARAMS)
    assert model.max_collision_events == 100
    model.max_collision_events = 4  # the thesis's 100 takes too long for a test; the rule is the same
    model.learn(100_000)
    assert model.num_collision_events == 4
    lr = model.policy.optimizer.param_groups[0]["lr"]
    assert lr == 1e-3 == model.lr_schedule(0.5)
    assert model._n_updates == 4 * 100 and len(pos_weights) == 4 * 100  # train_epochs
    assert all(w is None for w in pos_weights)  # class_weight None: the plain binary cross-entropy
    assert model.test_probability == 1.0  # test_predicted_collisions: every unknown event is flown
    assert model.test_decay == 1.0  # and keeps being flown, whatever the tests showed
    check_labels(model)
    policy = model.policy
    assert policy.lstm.hidden_size == 10 and policy.lstm.input_size == 1  # thesis encoding: scalar time steps
    assert (policy.input_encoding, policy.input_scale, policy.threshold) == ("thesis", 1.0, 0.5)
    events = th.tensor([[3.0, 4.0, 5.0, 2.0]])
    assert th.equal(policy._encode(events) * policy.input_scale, events[..., None])  # raw cells


@pytest.mark.parametrize(
    ("class_weight", "expected"),
    [("balanced", lambda ratio: ratio), ("sqrt", lambda ratio: ratio**0.5)],
    ids=["balanced", "sqrt"],
)
def test_the_class_weights(monkeypatch, class_weight, expected):
    """The counterparts of the thesis's class_weight None: the default ("sqrt") weights collisions by the square
    root of n_safe / n_collisions, "balanced" by the ratio itself."""
    model = AdverseEventLearner(
        "LstmCollisionPolicy", make_env(), seed=0, **FAST, class_weight=class_weight, max_collision_events=2
    )
    assert AdverseEventLearner("LstmCollisionPolicy", make_env()).class_weight == "sqrt"  # the default
    seen = []
    bce = adverse_event.F.binary_cross_entropy_with_logits

    def spy(logits, labels, weight=None, pos_weight=None):
        assert weight is None  # pair_weight "pair": each distinct pair is one example
        seen.append((pos_weight, labels))
        return bce(logits, labels, weight=weight, pos_weight=pos_weight)

    monkeypatch.setattr(adverse_event.F, "binary_cross_entropy_with_logits", spy)
    model.learn(50_000)
    assert seen
    for weight, labels in seen:
        n = float(labels.sum())
        assert weight is not None and float(weight) == pytest.approx(expected((len(labels) - n) / n))


@pytest.mark.parametrize(
    "schedule",
    [lambda progress: 1e-2 * progress, LinearSchedule(1e-2, 1e-4, 1.0)],
    ids=["lambda", "LinearSchedule"],
)
def test_learning_rate_schedules(schedule):
    model = AdverseEventLearner("LstmCollisionPolicy", make_env(), seed=0, learning_rate=schedule, **FAST)
    used, logged, expected, train = [], [], [], model.train

    def recording_train():
        train()
        used.append(model.policy.optimizer.param_groups[0]["lr"])
        logged.append(model.logger.name_to_value["train/learning_rate"])
        # SB3's progress: 1 at the first step of learn, falling to 0 at total_timesteps.
        expected.append(schedule(1.0 - model.num_timesteps / model._total_timesteps))

    model.train = recording_train
    model.learn(1_500)
    assert len(used) >= 3
    assert all(b < a for a, b in zip(used, used[1:]))  # the lr the optimizer uses decreases
    assert used == pytest.approx(expected, rel=1e-12) and logged == pytest.approx(used)


def test_a_constant_learning_rate_stays_constant():
    model = AdverseEventLearner("LstmCollisionPolicy", make_env(), seed=0, learning_rate=3e-3, **FAST)
    model.learn(1_000)
    assert model.policy.optimizer.param_groups[0]["lr"] == 3e-3
    assert model._current_progress_remaining < 1.0


@pytest.mark.parametrize("observation", ["window", "reading"])
def test_run_with_either_observation(observation):
    policy_kwargs = {"event_window": 3} if observation == "reading" else {}
    env = make_env(observation=observation)
    model = AdverseEventLearner("LstmCollisionPolicy", env, seed=0, policy_kwargs=policy_kwargs, **FAST)
    model.learn(1_000)
    assert model.memory.event_size == 4 and model.num_collision_events > 0
    check_labels(model)


def test_run_with_test_decay_and_cautious_flights():
    model = AdverseEventLearner(
        "LstmCollisionPolicy", make_env(), seed=0, train_epochs=5, test_predicted_collisions=0.2, test_decay=0.5
    )
    model.learn(1_500)
    assert 0.0 < model.test_probability <= 0.2
    check_labels(model)
    assert np.all(model.movements_per_event > 0)
