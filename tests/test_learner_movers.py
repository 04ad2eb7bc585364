"""The learner in a world where history matters: the (event, action) memory with counts, the other actions'
risk heads, escapes by lowest risk, several beams, and scoring on sampled states (``evaluate_on_states``)."""

import copy
import itertools

import numpy as np
import pytest
import torch as th
from hypothesis import given, settings
from hypothesis import strategies as st

import envs
from envs import FORWARD, LEFT, RIGHT, UavGridEnv, UavGridVecEnv
from sb3_adverse import AdverseEventLearner, EventMemory, LstmCollisionPolicy, evaluate_on_states
from sb3_adverse.adverse_event.policies import ENCODINGS, escape_actions, noisy_or_logit
from sb3_adverse.states import (
    FORWARD_BIASED,
    best_event_verdicts,
    cross_fitted_event_verdicts,
    decision_errors,
    sample_states,
)

FAST = {"train_epochs": 5}
#: A small open map crowded with movers: rotations in place get hit within a few thousand steps.
CROWDED = {"grid": "\n".join(["." * 12] * 12), "movers": 12, "speed_control": True}


def crowded_learner(steps: int = 3_000, seed: int = 0, **kwargs) -> AdverseEventLearner:
    env = UavGridEnv(**{**CROWDED, **kwargs})
    return AdverseEventLearner("LstmCollisionPolicy", env, seed=seed, **FAST).learn(steps)


def test_the_memory_counts_flights_and_collisions_per_event_and_action():
    memory = EventMemory(4)
    assert memory.record((5, 4, 3, 1), FORWARD, collided=False) is False
    assert memory.record((5, 4, 3, 1), FORWARD, collided=True) is True  # the pair's first collision
    assert memory.record((5, 4, 3, 1), FORWARD, collided=True) is False
    assert memory.record((5, 4, 3, 1), LEFT, collided=True) is True  # another pair
    assert memory.counts((5, 4, 3, 1)) == (3, 2) and memory.counts((5, 4, 3, 1), LEFT) == (1, 1)
    assert memory.counts((1, 1, 1, 1), RIGHT) == (0, 0)
    assert memory.mixed_outcomes  # one pair had both outcomes
    # The thesis's dataset is the forward pairs.
    assert len(memory) == 1 and memory.num_pairs == 2 and (5, 4, 3, 1) in memory
    assert memory.events.tolist() == [[5, 4, 3, 1]] and memory.labels.tolist() == [True]
    events, actions, flown, collided = memory.pairs()
    assert actions.tolist() == [FORWARD, LEFT] and flown.tolist() == [3, 1] and collided.tolist() == [2, 1]


def test_the_memory_round_trips_and_reads_a_memory_saved_before_it_counted():
    memory = EventMemory(2)
    for i in range(100):  # past the first growth of the arrays
        memory.record((i % 7 + 1, i % 3 + 1), i % 3, collided=i % 5 == 0)
    copy = EventMemory(1)
    copy.__setstate__(memory.__getstate__())
    assert all(np.array_equal(a, b) for a, b in zip(copy.pairs(), memory.pairs()))
    assert copy.mixed_outcomes == memory.mixed_outcomes
    old = EventMemory(2)
    old.__setstate__({"event_size": 2, "events": np.array([[3, 1], [1, 2]]), "labels": np.array([False, True])})
    assert old.pairs()[2].tolist() == [1, 1] and old.labels.tolist() == [False, True] and not old.mixed_outcomes


def test_in_the_static_world_every_action_is_recorded_and_only_forward_is_modelled():
    env = UavGridEnv(grid=envs.DEFAULT_MAP, speed_control=True)
    model = AdverseEventLearner("LstmCollisionPolicy", env, seed=0, **FAST).learn(3_000)
    events, actions, flown, collided = model.memory.pairs()
    assert set(actions.tolist()) >= {FORWARD, LEFT, RIGHT} and flown.sum() == 3_000  # every step of the env
    assert collided[actions != FORWARD].sum() == 0 and model.risky_actions == []
    assert model.policy.action_head is None and not model.memory.mixed_outcomes
    risks = model.policy.predict_action_risks(events[:50])
    np.testing.assert_allclose(risks[:, FORWARD], model.predict_collision(events[:50]), atol=1e-6)
    assert (risks[:, 1:] == 0).all()
    # Crashes are the forward moves that collided, and each first collision of an event a collision event.
    assert model.num_crashes == collided.sum() and model.num_collision_events == (collided > 0).sum()


def test_set_random_seed_repeats_a_model_built_with_that_seed_among_movers():
    """The heads of the rotations hit in place are drawn mid-learning from PyTorch's global generator, which
    ``set_random_seed`` leaves where building the model leaves it."""
    reference = AdverseEventLearner("LstmCollisionPolicy", UavGridEnv(**CROWDED), seed=0, **FAST)
    built = th.get_rng_state()
    initial = copy.deepcopy(reference.policy.state_dict())
    reference.learn(1_500)
    assert reference.risky_actions  # the heads were drawn
    other = AdverseEventLearner("LstmCollisionPolicy", UavGridEnv(**CROWDED), seed=1, **FAST)
    other.policy.load_state_dict(initial)
    other.set_random_seed(0)
    assert th.equal(th.get_rng_state(), built)
    other.learn(1_500)
    assert other.risky_actions == reference.risky_actions
    reference_weights, other_weights = reference.policy.state_dict(), other.policy.state_dict()
    assert list(reference_weights) == list(other_weights)
    assert all(th.equal(reference_weights[k], other_weights[k]) for k in reference_weights)
    assert [np.array_equal(a, b) for a, b in zip(reference.memory.pairs(), other.memory.pairs())] == [True] * 4
    assert (reference.num_timesteps, reference.num_crashes) == (other.num_timesteps, other.num_crashes)


def test_parameters_move_between_models_that_met_other_risky_actions(tmp_path):
    """sb3-contrib's get/set_parameters test where the heads differ: one model has met rotations that collide,
    the other has not, and the parameters go either way (as a dict and from a zip)."""
    grown = crowded_learner(2_000)
    assert grown.risky_actions and grown.policy.action_head is not None
    events = grown.memory.pairs()[0]
    fresh = AdverseEventLearner("LstmCollisionPolicy", UavGridEnv(**CROWDED), seed=1, **FAST)
    before = th.get_rng_state()
    fresh.set_parameters(grown.get_parameters())
    assert th.equal(th.get_rng_state(), before)  # the heads made to take the weights drew nothing
    assert fresh.risky_actions == grown.risky_actions
    np.testing.assert_array_equal(fresh.policy.predict_action_risks(events), grown.policy.predict_action_risks(events))
    assert len(fresh.policy.optimizer.param_groups) == 2
    grown.save(tmp_path / "grown.zip")
    from_zip = AdverseEventLearner("LstmCollisionPolicy", UavGridEnv(**CROWDED), seed=1, **FAST)
    from_zip.set_parameters(str(tmp_path / "grown.zip"))
    np.testing.assert_array_equal(
        from_zip.policy.predict_action_risks(events), grown.policy.predict_action_risks(events)
    )
    # The other way: a new model's parameters drop the heads, and learning models the memory's rotations again.
    risky = grown.risky_actions
    grown.set_parameters(AdverseEventLearner("LstmCollisionPolicy", UavGridEnv(**CROWDED), seed=1).get_parameters())
    assert grown.risky_actions == [] and grown.policy.action_head is None
    assert len(grown.policy.optimizer.param_groups) == 1
    grown.learn(1)
    assert set(risky) <= set(grown.risky_actions)
    # exact_match=False too: the parameters say, by their risky_mask, that they model no other action.
    grown.set_parameters(
        AdverseEventLearner("LstmCollisionPolicy", UavGridEnv(**CROWDED), seed=1).get_parameters(), False
    )
    assert grown.risky_actions == [] and len(grown.policy.optimizer.param_groups) == 1


def test_a_policy_state_saved_before_it_held_its_risky_actions_keeps_the_policys():
    model = crowded_learner(2_000)
    state = model.policy.state_dict()
    del state["risky_mask"]
    policy = LstmCollisionPolicy(
        model.observation_space, model.action_space, lambda _: 0.01, risky_actions=model.risky_actions
    )
    policy.load_state_dict(state)
    assert list(policy.risky_actions) == model.risky_actions
    headless = model.policy.state_dict()
    del headless["action_head.weight"], headless["action_head.bias"]
    bare = LstmCollisionPolicy(model.observation_space, model.action_space, lambda _: 0.01)
    with pytest.raises(ValueError, match=r"state_dict: models the risky actions \[1.* but has no heads of them"):
        bare.load_state_dict(headless, strict=False)


def test_movers_make_rotations_risky_and_the_heads_learn_their_collision_rates():
    model = crowded_learner()
    events, actions, flown, collided = model.memory.pairs()
    hit_in_place = sorted({int(a) for a in actions[(collided > 0) & (actions != FORWARD)]})
    assert hit_in_place and model.risky_actions and sorted(model.risky_actions) == hit_in_place
    assert model.num_crashes == collided.sum()
    risks = model.policy.predict_action_risks(events)
    modelled = [FORWARD, *model.risky_actions]
    unmodelled = [a for a in range(model.action_space.n) if a not in modelled]
    assert (risks[:, unmodelled] == 0).all() and (risks[:, modelled] > 0).all()
    # The heads were trained on the rows of the modelled actions, each towards its observed collision rate.
    rows = np.isin(actions, modelled)
    target = collided[rows] / flown[rows]
    fitted = risks[rows, actions[rows]]
    assert np.corrcoef(fitted, target)[0, 1] > 0.5


def test_the_numpy_classifier_is_the_torch_one_for_every_action_and_several_beams():
    model = crowded_learner(beams=3)
    assert model.policy.beams == 3 and model.policy.event_size == 3 * 3 + 1 and model.risky_actions
    rng = np.random.default_rng(0)
    space = model.observation_space
    events = rng.integers(space.low, space.high + 1, size=(2_000, space.shape[0]))
    torch_risks = model.policy.predict_action_risks(events)
    numpy_risks = model.policy.numpy_classifier(all_actions=True)(events)
    np.testing.assert_allclose(numpy_risks, torch_risks, atol=1e-5)
    np.testing.assert_allclose(model.policy.numpy_classifier()(events), torch_risks[:, FORWARD], atol=1e-5)


@pytest.mark.parametrize("encoding", ["pair", "pair_delta", "thesis"])
def test_per_beam_numpy_classifier_is_the_torch_one_and_save_load_keeps_it(tmp_path, encoding):
    kwargs = {"beam_model": "per_beam", "input_encoding": encoding}
    env = UavGridEnv(**CROWDED, beams=3)
    model = AdverseEventLearner("LstmCollisionPolicy", env, seed=0, policy_kwargs=kwargs, **FAST).learn(2_000)
    assert model.policy.terms == 3 and model.risky_actions
    rng = np.random.default_rng(1)
    space = model.observation_space
    events = rng.integers(space.low, space.high + 1, size=(2_000, space.shape[0]))
    torch_risks = model.policy.predict_action_risks(events)
    np.testing.assert_allclose(model.policy.numpy_classifier(all_actions=True)(events), torch_risks, atol=1e-5)
    np.testing.assert_allclose(model.policy.numpy_classifier()(events), torch_risks[:, FORWARD], atol=1e-5)
    model.save(tmp_path / "per_beam")
    loaded = AdverseEventLearner.load(tmp_path / "per_beam", env=UavGridEnv(**CROWDED, beams=3))
    assert loaded.policy.beam_model == "per_beam"
    np.testing.assert_array_equal(loaded.policy.predict_action_risks(events), torch_risks)


def test_several_beams_default_to_per_beam_and_a_saved_joint_model_stays_joint(tmp_path):
    env = UavGridEnv(**CROWDED, beams=3)
    assert AdverseEventLearner("LstmCollisionPolicy", env).policy.beam_model == "per_beam"
    one_beam = UavGridEnv(speed_control=True)
    assert AdverseEventLearner("LstmCollisionPolicy", one_beam).policy.beam_model == "joint"  # no effect
    joint = AdverseEventLearner("LstmCollisionPolicy", env, seed=0, policy_kwargs={"beam_model": "joint"}, **FAST)
    joint.learn(1_000).save(tmp_path / "joint")
    loaded = AdverseEventLearner.load(tmp_path / "joint", env=env)
    assert loaded.policy.beam_model == "joint" and loaded.policy.terms == 1


def test_policy_kwargs_are_the_callers_and_build_learners_of_other_beams():
    # dynamic.py builds every run's learner from one dict of --learner-hyperparams, worlds of 1 and 3 beams alike.
    policy_kwargs = {"threshold": 0.3}
    three = AdverseEventLearner("LstmCollisionPolicy", UavGridEnv(beams=3), policy_kwargs=policy_kwargs)
    one = AdverseEventLearner("LstmCollisionPolicy", UavGridEnv(), policy_kwargs=policy_kwargs)
    assert policy_kwargs == {"threshold": 0.3}
    assert (three.policy.beams, three.policy.beam_model, three.policy.event_size) == (3, "per_beam", 10)
    assert (one.policy.beams, one.policy.beam_model, one.policy.event_size) == (1, "joint", 4)
    assert three.policy.threshold == one.policy.threshold == 0.3


def test_per_beam_risk_is_the_noisy_or_of_each_beams_own_term():
    env = UavGridEnv(beams=3, movers=2, speed_control=True)
    policy = AdverseEventLearner("LstmCollisionPolicy", env, seed=0, policy_kwargs={"beam_model": "per_beam"}).policy
    event = th.tensor([[9.0, 8.0, 7.0, 1.0, 5.0, 5.0, 5.0, 12.0, 13.0, 14.0]])
    # Each beam's term is the shared LSTM on that beam's window and the speed, through that beam's output row.
    beam_events = policy.beam_events(event)[0]
    assert beam_events.tolist() == [[9, 8, 7, 1], [5, 5, 5, 1], [12, 13, 14, 1]]
    with th.no_grad():
        hidden = [policy._hidden(th.cat([e[None, :3], e[None, 3:], th.ones((1, 6))], 1))[0, 0] for e in beam_events]
        terms = th.stack([policy.head.weight[b] @ hidden[b] + policy.head.bias[b] for b in range(3)])
        expected = 1 - th.prod(1 - th.sigmoid(terms))
        assert th.isclose(th.sigmoid(policy(event))[0], expected, atol=1e-6)
    # The forward term does not depend on what the other beams read.
    other = event.clone()
    other[0, 4:] = 3.0
    with th.no_grad():
        assert th.equal(policy._hidden(event)[0, 0], policy._hidden(other)[0, 0])


def test_noisy_or_logit_is_the_probability_that_some_term_collides():
    logits = th.tensor([[0.0, 0.0], [-3.0, 2.0], [-200.0, -200.0], [40.0, -5.0]])
    p = th.sigmoid(logits)
    expected = 1 - (1 - p).prod(dim=1)
    got = th.sigmoid(noisy_or_logit(logits))
    assert th.allclose(got[:2], expected[:2], atol=1e-6) and got[3] == 1.0
    assert th.isfinite(noisy_or_logit(logits)).all() and got[2] < 1e-20


def test_pair_delta_encoding_adds_each_beams_change_of_reading():
    event = th.tensor([[11.0, 9.0, 8.0, 2.0, 21.0, 23.0, 26.0, 31.0, 31.0, 30.0]])
    steps = ENCODINGS["pair_delta"](event, beams=3)[0].tolist()
    assert steps == [[11, 0, 2, 21, 0, 31, 0], [9, -2, 2, 23, 2, 31, 0], [8, -1, 2, 26, 3, 30, -1]]


def test_several_beams_are_time_steps_of_forward_speed_and_the_other_beams():
    env = UavGridEnv(beams=3, speed_control=True)
    policy = AdverseEventLearner("LstmCollisionPolicy", env, seed=0, policy_kwargs={"beam_model": "joint"}).policy
    event = th.tensor([[11.0, 12.0, 13.0, 2.0, 21.0, 22.0, 23.0, 31.0, 32.0, 33.0]])
    steps = policy._encode(event)[0].tolist()
    assert steps == [[11, 2, 21, 31], [12, 2, 22, 32], [13, 2, 23, 33]]
    assert policy.lstm.input_size == 4


def test_save_and_load_keep_the_risk_heads_and_their_optimizer(tmp_path):
    model = crowded_learner()
    events = model.memory.pairs()[0]
    model.save(tmp_path / "movers")
    loaded = AdverseEventLearner.load(tmp_path / "movers", env=UavGridEnv(**CROWDED))
    assert loaded.risky_actions == model.risky_actions and loaded.policy.risky_actions == model.policy.risky_actions
    np.testing.assert_array_equal(loaded.policy.predict_action_risks(events), model.policy.predict_action_risks(events))
    assert len(loaded.policy.optimizer.param_groups) == 2
    loaded.learn(1_000, reset_num_timesteps=False)  # learning goes on with the heads
    model.policy.save(tmp_path / "policy.pth")
    policy = LstmCollisionPolicy.load(tmp_path / "policy.pth")
    assert policy.risky_actions == model.policy.risky_actions
    np.testing.assert_array_equal(policy.predict_action_risks(events), model.policy.predict_action_risks(events))


def test_same_seed_same_learner_among_movers():
    a, b = crowded_learner(2_000), crowded_learner(2_000)
    assert all(np.array_equal(x, y) for x, y in zip(a.memory.pairs(), b.memory.pairs()))
    for key, value in a.policy.state_dict().items():
        assert th.equal(value, b.policy.state_dict()[key])


@pytest.mark.parametrize(
    ("risks", "left", "expected"),
    [
        ([0.9, 0.0, 0.0], False, RIGHT),  # the thesis's world: no other risk, the drawn rotation
        ([0.9, 0.0, 0.0], True, LEFT),
        ([0.9, 0.4, 0.1], True, LEFT),  # the drawn rotation while it is predicted safe: a steady sweep
        ([0.9, 0.6, 0.1], True, RIGHT),  # the other one where the drawn one is predicted to collide
        ([0.9, 0.1, 0.1, 0.1, 0.0], False, RIGHT),  # a safe rotation before a safer speed change
        ([0.9, 0.8, 0.7, 0.3, 0.1], True, 4),  # both rotations predicted to collide: the safer speed change
        ([0.9, 0.8, 0.7, 0.3, 0.1], False, 4),
        ([0.9, 0.8, 0.7, 0.6, 0.55], True, 4),  # everything predicted to collide: the lowest risk
        ([0.6, 0.9, 0.95], False, FORWARD),  # forward only where every other action is riskier
    ],
)
def test_an_escape_takes_the_action_of_lowest_risk(risks, left, expected):
    assert escape_actions(np.array([risks]), np.array([left]))[0] == expected


@pytest.mark.parametrize(
    ("risks", "left", "steady", "expected"),
    [
        ([0.9, 0.4, 0.1], True, True, LEFT),  # steady: the drawn rotation while it is predicted safe
        ([0.9, 0.4, 0.1], True, False, RIGHT),  # not steady: the safer rotation, whatever was drawn
        ([0.9, 0.1, 0.1], True, False, LEFT),  # the drawn one on a tie
        ([0.9, 0.1, 0.6], False, False, LEFT),  # only the other one is predicted safe
    ],
)
def test_a_steady_escape_keeps_the_drawn_rotation(risks, left, steady, expected):
    assert escape_actions(np.array([risks]), np.array([left]), steady=steady)[0] == expected


def test_a_deterministic_policy_sweeps_every_heading_in_front_of_a_wall():
    # Every heading of a cell between walls is blocked ahead: the old rule, the safer of two small risks of
    # being hit in place, turned the UAV back and forth between two of them; a steady rotation visits all 8.
    risks = np.array([[0.99, 0.02, 0.03], [0.99, 0.03, 0.02]] * 4)
    headings, heading = [], 0
    for step in range(8):
        action = escape_actions(risks[[step % 2]], np.array([False]))[0]
        heading = (heading + (1 if action == RIGHT else -1)) % 8
        headings.append(heading)
    assert sorted(headings) == list(range(8))


def test_the_policy_flies_forward_below_the_threshold_and_escapes_above_it():
    policy = crowded_learner().policy
    rng = np.random.default_rng(1)
    space = policy.observation_space
    obs = rng.integers(space.low, space.high + 1, size=(500, space.shape[0])).astype(np.float32)
    risks = policy.predict_action_risks(obs)
    actions, _ = policy.predict(obs, deterministic=True)
    danger = risks[:, FORWARD] >= policy.threshold
    assert danger.any() and (~danger).any()  # both halves are checked
    assert (actions[~danger] == FORWARD).all() and not (actions[danger] == FORWARD).any()
    assert np.array_equal(
        actions[danger], escape_actions(risks[danger], np.zeros(danger.sum(), dtype=bool), policy.threshold)
    )


def test_decision_errors_are_rates_of_each_class():
    predicted = np.array([True, False, False, True, False])
    collides = np.array([True, True, False, False, False])
    errors = decision_errors(predicted, collides)
    assert errors["unsafe_rate"] == 0.5 and errors["over_cautious_rate"] == pytest.approx(1 / 3)
    assert errors["balanced_error"] == pytest.approx((0.5 + 1 / 3) / 2) and errors["collisions"] == 2


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 3), st.booleans()), min_size=2, max_size=14))
def test_the_best_event_classifier_has_the_least_balanced_error_of_all(rows):
    """Against brute force: no labelling of the distinct events has a lower balanced error on the sample."""
    events = np.array([[e] for e, _ in rows])
    collides = np.array([c for _, c in rows])
    if collides.all() or not collides.any():
        return
    best = decision_errors(best_event_verdicts(events, collides), collides)["balanced_error"]
    distinct = sorted(set(events[:, 0].tolist()))
    for labels in itertools.product([False, True], repeat=len(distinct)):
        verdict = dict(zip(distinct, labels))
        other = decision_errors(np.array([verdict[e] for e in events[:, 0]]), collides)["balanced_error"]
        assert best <= other + 1e-12


def test_cross_fitted_verdicts_judge_each_state_by_the_other_folds_only():
    # An event met once has no other fold to learn from: called safe, whatever its label.
    events = np.arange(10)[:, None]
    collides = np.array([True] * 3 + [False] * 7)
    assert not cross_fitted_event_verdicts(events, collides, folds=5).any()
    # An event met in many states, always colliding, is learned from the other folds; a safe one stays safe.
    events = np.array([[1]] * 20 + [[2]] * 20)
    collides = np.array([True] * 20 + [False] * 20)
    np.testing.assert_array_equal(cross_fitted_event_verdicts(events, collides, folds=4), collides)
    # Brute force on one fold: verdicts equal best_event_verdicts fitted on the others, unseen events safe.
    rng = np.random.default_rng(0)
    events, collides = rng.integers(0, 6, size=(300, 1)), rng.random(300) < 0.3
    verdicts = cross_fitted_event_verdicts(events, collides, folds=3, seed=5)
    fold = np.random.default_rng(5).permutation(300) % 3
    for f in range(3):
        train = fold != f
        fitted = dict(zip(events[train, 0].tolist(), best_event_verdicts(events[train], collides[train]).tolist()))
        expected = [fitted.get(e, False) for e in events[fold == f, 0].tolist()]
        assert verdicts[fold == f].tolist() == expected
    with pytest.raises(ValueError, match="folds must be an integer >= 2"):
        cross_fitted_event_verdicts(events, collides, folds=1)


def test_sample_states_are_the_states_evaluate_on_states_scores():
    model = crowded_learner(beams=1)
    kwargs = {k: v for k, v in CROWDED.items() if k != "grid"}
    events, outcomes = sample_states(300, seed=3, n_maps=3, **kwargs)
    evaluation = evaluate_on_states(model, 300, seed=3, n_maps=3, **kwargs)
    assert np.array_equal(events, evaluation.events) and np.array_equal(outcomes, evaluation.outcomes)
    band = evaluation.band()
    crossfit = evaluation.cross_fitted_errors(where=band)
    in_sample = evaluation.errors(where=band)
    assert crossfit["states"] == in_sample["states"] == band.sum() > 0 and crossfit["collisions"] > 0
    # Fitted on other folds, no classifier of the event beats the best one fitted on the scored states.
    assert crossfit["balanced_error"] >= in_sample["best_balanced_error"] - 1e-12


def test_evaluate_on_states_labels_every_action_by_stepping_and_scores_the_learner(monkeypatch):
    model = crowded_learner(beams=1)
    kwargs = {k: v for k, v in CROWDED.items() if k != "grid"}
    observations, flown = [], []  # what the behaviour flight saw, and each step's actions and collisions
    reset, step = UavGridVecEnv.reset, UavGridVecEnv.step
    flight = []  # the env flown; the oracle steps copies of it, which are not recorded

    def recorded_reset(vec):
        obs = reset(vec)
        flight[:], observations[:] = [vec], [obs.copy()]  # the last reset puts the UAVs at their starts
        return obs

    def recorded_step(vec, actions):
        obs, rewards, dones, infos = step(vec, actions)
        if vec is flight[0]:
            observations.append(obs.copy())  # the env's buffer: the next step writes over it
            flown.append((np.array(actions), np.array([info["collision"] for info in infos])))
        return obs, rewards, dones, infos

    monkeypatch.setattr(UavGridVecEnv, "reset", recorded_reset)
    monkeypatch.setattr(UavGridVecEnv, "step", recorded_step)
    evaluation = evaluate_on_states(model, 400, seed=0, n_maps=4, **kwargs)
    monkeypatch.undo()
    assert evaluation.events.shape == (400, 4) and evaluation.outcomes.shape == (400, 5)
    # State t of map i is the observation the flight saw, and the label of the action it then took is what
    # that step did.
    assert np.array_equal(evaluation.events, np.concatenate(observations[:100]))
    assert len(flown) == 100
    for t, (actions, collided) in enumerate(flown):
        assert evaluation.outcomes[4 * t + np.arange(4), actions].tolist() == collided.tolist()
    assert sum(collided.sum() for _, collided in flown) > 0  # movers hit the flights
    # The verdict on forward is the learner's: it flies forward exactly where it predicts no collision.
    actions, _ = model.policy.predict(evaluation.events, deterministic=True)
    assert np.array_equal(actions == FORWARD, ~evaluation.predicted[:, FORWARD])
    band = evaluation.band()
    assert np.array_equal(band, evaluation.events[:, 2] == evaluation.events[:, 3] + 1)
    summary = evaluation.as_dict()
    assert summary["all"]["states"] == 400 and summary["band"]["states"] == band.sum()
    assert summary["all"]["best_balanced_error"] <= summary["all"]["balanced_error"] + 1e-12
    again = evaluate_on_states(model, 400, seed=0, n_maps=4, **kwargs)  # seeds reproduce
    assert np.array_equal(again.outcomes, evaluation.outcomes) and np.array_equal(again.events, evaluation.events)


def test_sample_states_flies_the_behaviour_policy_of_action_probs():
    # Only "faster": the UAVs never move, so in a static world each map's readings stay those of its start, and
    # the speed climbs to the maximum (a collision never happens to reset it).
    events, outcomes = sample_states(40, seed=1, n_maps=4, action_probs=(0, 0, 0, 1, 0), speed_control=True)
    per_map = events.reshape(10, 4, 4)
    assert (per_map[:, :, :3] == per_map[:1, :, :3]).all() and not outcomes[:, 1:].any()
    assert (per_map[3:, :, 3] == 3).all() and (np.diff(per_map[:, :, 3], axis=0) >= 0).all()
    # Only forward: the speed never rises (a collision's reset may lower it), and the flights do collide.
    events, outcomes = sample_states(400, seed=1, n_maps=4, action_probs=(1, 0, 0, 0, 0), speed_control=True)
    assert (np.diff(events.reshape(100, 4, 4)[:, :, 3], axis=0) <= 0).all() and outcomes[:, 0].any()
    # FORWARD_BIASED reproduces, and differs from uniform flight.
    kwargs = {k: v for k, v in CROWDED.items() if k != "grid"}
    biased = sample_states(200, seed=2, n_maps=2, action_probs=FORWARD_BIASED, **kwargs)
    assert all(
        np.array_equal(a, b) for a, b in zip(biased, sample_states(200, 2, 2, action_probs=FORWARD_BIASED, **kwargs))
    )
    assert not np.array_equal(biased[0], sample_states(200, seed=2, n_maps=2, **kwargs)[0])


@pytest.mark.parametrize(
    "probs", [(1.0, 0.0, 0.0), (0.5, 0.5, 0.5, 0.0, 0.0), (1.2, -0.2, 0, 0, 0), "forward", (np.nan,) * 5]
)
def test_sample_states_bad_action_probs_names_the_argument(probs):
    with pytest.raises(ValueError, match=r"action_probs must be 5 probabilities \(one per action of the env\)"):
        sample_states(10, n_maps=1, action_probs=probs, speed_control=True)


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda m: evaluate_on_states(object(), 10), "model must be an AdverseEventLearner"),
        (lambda m: evaluate_on_states(m, 0, speed_control=True), "n_states must be an integer >= 1"),
        (lambda m: evaluate_on_states(m, 10, beams=3), r"env_kwargs give observations Box\(.*\(10,\)"),
        # As many entries as the model's 3 beams would give, but a window of 9 readings of one beam:
        (lambda m: evaluate_on_states(m, 10, window=9), r"env_kwargs give observations .*another beams, window"),
        (lambda m: evaluate_on_states(m, 10, speed_control=False), r"env_kwargs give actions Discrete\(3\), the model"),
    ],
)
def test_evaluate_on_states_bad_input_names_the_argument(trained_learner, call, message):
    with pytest.raises(ValueError, match=message):
        call(trained_learner)


def test_evaluate_on_states_takes_the_models_spaces_from_the_model(trained_learner):
    inferred = evaluate_on_states(trained_learner, 60, seed=2, n_maps=3, movers=2)  # speed control: the model's
    given = evaluate_on_states(trained_learner, 60, seed=2, n_maps=3, movers=2, speed_control=True, window=3)
    assert inferred.outcomes.shape == (60, 5)
    assert np.array_equal(inferred.events, given.events) and np.array_equal(inferred.outcomes, given.outcomes)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"policy_kwargs": {"risky_actions": [1]}}, "policy_kwargs: risky_actions are learned"),
        ({"policy_kwargs": {"beams": 2}}, "beams=2 needs an odd number of beams"),
        (
            {"policy_kwargs": {"input_encoding": "thesis", "beam_model": "joint"}, "env_beams": 3},
            "joint' needs input_encoding='pair'",
        ),
        ({"policy_kwargs": {"beam_model": "both"}}, r"beam_model must be one of \['joint', 'per_beam'\]"),
        ({"policy_kwargs": {"beams": 3}}, r"policy_kwargs\['beams'\] must be the env's beams, 1, got 3"),
        (
            {"policy_kwargs": {"beams": 1}, "env_beams": 3},
            r"policy_kwargs\['beams'\] must be the env's beams, 3, got 1",
        ),
    ],
)
def test_beams_and_risky_actions_bad_input(kwargs, message):
    env = UavGridEnv(beams=kwargs.pop("env_beams", 1))
    with pytest.raises(ValueError, match=message):
        AdverseEventLearner("LstmCollisionPolicy", env, **kwargs)


class Always:
    """An agent that always asks for the same action."""

    def __init__(self, action: int) -> None:
        self.action = action

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        return np.full(len(np.atleast_2d(observation)), self.action), state


def test_the_shield_vetoes_every_action_predicted_to_collide():
    from sb3_adverse import AdverseEventShield, AdverseEventShieldWrapper

    learner = crowded_learner()
    rng = np.random.default_rng(2)
    space = learner.observation_space
    obs = rng.integers(space.low, space.high + 1, size=(400, space.shape[0])).astype(np.float32)
    risks = learner.policy.predict_action_risks(obs)
    vetoed_somewhere = []
    for action in [FORWARD, *learner.risky_actions]:
        shield = AdverseEventShield(Always(action), learner)
        chosen, _ = shield.predict(obs)
        vetoed = risks[:, action] >= learner.threshold
        assert np.array_equal(shield.intervened, vetoed)
        if vetoed.any():
            vetoed_somewhere.append(action)
        assert (chosen[~vetoed] == action).all()
        assert np.array_equal(
            chosen[vetoed], escape_actions(risks[vetoed], np.zeros(vetoed.sum(), dtype=bool), learner.threshold)
        )
    assert FORWARD in vetoed_somewhere and {LEFT, RIGHT} & set(vetoed_somewhere)  # rotations are vetoed too
    # The wrapper steps the env with the same replacement and says so.
    env = AdverseEventShieldWrapper(UavGridEnv(**CROWDED), learner)
    observation, _ = env.reset(seed=0)
    for _ in range(200):
        action = learner.risky_actions[0]
        expected, vetoed = env.model.veto(observation[None], np.array([action]), RIGHT)
        twin = copy.deepcopy(env.env)  # the env stepped with the replacement, by hand
        observation, _, terminated, truncated, info = env.step(action)
        assert info["shield_intervened"] == bool(vetoed[0])
        assert np.array_equal(observation, twin.step(int(expected[0]))[0])
        if terminated or truncated:
            observation, _ = env.reset()


@pytest.mark.parametrize("agent", ["GoalSeeker", "BugSeeker"])
def test_the_seekers_refuse_a_learner_of_several_joint_beams(agent):
    import sb3_adverse

    env = UavGridEnv(beams=3, speed_control=True)
    learner = AdverseEventLearner("LstmCollisionPolicy", env, seed=0, policy_kwargs={"beam_model": "joint"})
    with pytest.raises(ValueError, match="learner must be trained on one beam or with beam_model='per_beam'"):
        getattr(sb3_adverse, agent)(learner)


@pytest.fixture(scope="module")
def per_beam_learner():
    env = UavGridEnv(**CROWDED, beams=3)
    return AdverseEventLearner("LstmCollisionPolicy", env, seed=0, **FAST).learn(2_000)


def test_a_per_beam_learner_judges_each_beam_by_its_forward_term_and_ahead_by_every_beam(per_beam_learner):
    from sb3_adverse.shield import CollisionModel

    policy = per_beam_learner.policy
    model = CollisionModel(per_beam_learner)
    rng = np.random.default_rng(2)
    space = per_beam_learner.observation_space
    obs = rng.integers(space.low, space.high + 1, size=(300, space.shape[0])).astype(np.float64)
    danger = model.beam_danger(obs, 3)
    assert danger.shape == (300, 3, model.max_speed)
    with th.no_grad():
        for j, start in enumerate((4, 7)):  # the left and right beams' windows
            for speed in (1, 2, 3):
                # That window as the forward one, at that speed: the forward beam's own term (head row 0).
                event = obs.copy()
                event[:, :3], event[:, 3] = obs[:, start : start + 3], speed
                hidden = policy._hidden(th.as_tensor(event))[:, 0]
                term = th.sigmoid(hidden @ policy.head.weight[0] + policy.head.bias[0]).numpy()
                np.testing.assert_array_equal(danger[:, j + 1, speed - 1], term >= policy.threshold)
        for speed in (1, 2, 3):  # ahead: the whole classifier, which reads every beam
            event = obs.copy()
            event[:, 3] = speed
            np.testing.assert_array_equal(danger[:, 0, speed - 1], policy.predict_collision(event) >= policy.threshold)
    with pytest.raises(ValueError, match="beams must be the learner's 3"):
        model.beam_danger(obs, 1)


@pytest.mark.parametrize("agent", ["GoalSeeker", "BugSeeker"])
def test_the_seekers_fly_with_a_per_beam_learner(per_beam_learner, agent):
    import sb3_adverse

    seeker = getattr(sb3_adverse, agent)(per_beam_learner)
    grid = "\n".join(["." * 12] * 12)
    env = UavGridEnv(grid=grid, goal="random", movers=2, beams=3, speed_control=True, max_episode_steps=100)
    obs, _ = env.reset(seed=3)
    state, actions, done = None, [], False
    while not done:
        action, state = seeker.predict(obs[None], state)
        actions.append(int(action[0]))
        obs, _, terminated, truncated, _ = env.step(actions[-1])
        done = terminated or truncated
    assert actions and all(env.action_space.contains(a) for a in actions)
    with pytest.raises(ValueError, match="goal-mode observation of the learner's 3 beams"):
        seeker.predict(np.zeros((1, 4 + 2)))


def test_the_cube_refuses_a_learner_of_several_beams():
    from sb3_adverse import evaluate_event_classifier

    learner = AdverseEventLearner("LstmCollisionPolicy", UavGridEnv(beams=3), seed=0)
    with pytest.raises(ValueError, match="model: the event cube holds one beam's events"):
        evaluate_event_classifier(learner)


def test_pair_weight_flight_counts_every_flight_of_a_pair(monkeypatch):
    from sb3_adverse.adverse_event import adverse_event

    with pytest.raises(ValueError, match="pair_weight must be 'pair' or 'flight', got 'event'"):
        AdverseEventLearner("LstmCollisionPolicy", UavGridEnv(**CROWDED), pair_weight="event")
    env = UavGridEnv(**CROWDED)
    model = AdverseEventLearner("LstmCollisionPolicy", env, seed=0, pair_weight="flight", **FAST)
    seen = []
    bce = adverse_event.F.binary_cross_entropy_with_logits

    def spy(logits, labels, weight=None, pos_weight=None):
        seen.append((labels, weight, pos_weight, model.memory.pairs(), model.risky_actions))
        return bce(logits, labels, weight=weight, pos_weight=pos_weight)

    monkeypatch.setattr(adverse_event.F, "binary_cross_entropy_with_logits", spy)
    model.learn(2_000)
    assert seen and model.risky_actions
    labels, weight, pos_weight, (events, actions, flown, collided), risky = seen[-1]
    rows = np.isin(actions, [FORWARD, *risky])
    # One example per flight: the weights are the flights per pair (scaled to mean 1), the targets the rates.
    assert np.allclose(weight.numpy(), flown[rows] / flown[rows].mean())
    assert np.allclose(labels.numpy(), collided[rows] / flown[rows])
    # The class weight counts flights too: sqrt(safe flights / collided flights) of forward's pairs.
    forward = actions[rows] == FORWARD
    n_hit, n = collided[rows][forward].sum(), flown[rows][forward].sum()
    assert float(pos_weight[np.flatnonzero(forward)[0]]) == pytest.approx(((n - n_hit) / n_hit) ** 0.5, rel=1e-5)


@pytest.mark.parametrize("agent", ["GoalSeeker", "BugSeeker"])
def test_the_seekers_fly_no_action_predicted_to_collide_where_another_is_predicted_safe(agent):
    import sb3_adverse
    from sb3_adverse import fly_to_goals

    learner = crowded_learner()
    seeker = getattr(sb3_adverse, agent)(learner, shield=True)
    env = UavGridEnv(**CROWDED, goal="random", goal_min_distance=4, max_episode_steps=60)
    replaced = 0
    for episode in range(20):
        obs, _ = env.reset(seed=episode)
        state, start = None, np.array([True])
        while True:
            risks = seeker.model.risks(obs[None])[0]
            action, state = seeker.predict(obs[None], state, start)
            start[:] = False
            action = int(action[0])
            assert risks[action] < learner.threshold or (risks >= learner.threshold).all()
            replaced += int(seeker.intervened[0])
            obs, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                break
    assert replaced == seeker.interventions > 0  # among these movers the learner vetoes rotations too
    # Without the shield (the default) the seeker flies its own rules: the same learner, nothing replaced.
    plain = getattr(sb3_adverse, agent)(learner)
    fly_to_goals(plain, env, 3, seed=0)
    assert plain.interventions == 0


@pytest.mark.parametrize("weight", [0.0, 0.5])
def test_forward_term_weight_adds_the_forward_terms_own_loss_on_forward_moves(weight):
    env = UavGridEnv(**CROWDED, beams=3)
    model = AdverseEventLearner("LstmCollisionPolicy", env, seed=0, forward_term_weight=weight, **FAST).learn(2_000)
    assert model.policy.terms == 3 and model.risky_actions and model.forward_term_weight == weight
    events, actions, flown, collided = model.memory.pairs()
    rows = np.isin(actions, [FORWARD, *model.risky_actions])
    events, actions, labels = events[rows], actions[rows], (collided / flown)[rows]
    # The loss at the current weights, from the NumPy classifiers: each action's class weight on the noisy-OR of
    # its terms, plus the forward term alone (on the forward beam's window and the speed) on the forward moves.
    risks = model.policy.numpy_classifier(all_actions=True)(events)[np.arange(len(events)), actions]
    term = model.policy.numpy_classifier(forward_term=True)(events[:, : model.policy.window + 1])
    pos_weight = np.ones(len(events))
    for action in np.unique(actions):
        mine = actions == action
        hits = labels[mine].sum()
        pos_weight[mine] = ((mine.sum() - hits) / hits) ** 0.5 if 0 < hits < mine.sum() else 1.0

    def bce(p, y, w):
        return float(np.mean(-(w * y * np.log(p) + (1 - y) * np.log(1 - p))))

    forward = actions == FORWARD
    expected = bce(risks, labels, pos_weight) + weight * bce(term[forward], labels[forward], pos_weight[forward])
    model.train_epochs = 1  # the logged loss is the one of the first step, at these weights
    model.train()
    assert model.logger.name_to_value["train/loss"] == pytest.approx(expected, rel=1e-4)


def test_forward_term_weight_changes_nothing_with_one_beam():
    weights = []
    for weight in (0.0, 1.0):
        env = UavGridEnv(**CROWDED)
        model = AdverseEventLearner("LstmCollisionPolicy", env, seed=0, forward_term_weight=weight, **FAST)
        model.learn(1_500)
        weights.append([p.detach().clone() for p in model.policy.parameters()])
    assert all(th.equal(a, b) for a, b in zip(*weights, strict=True))


def test_a_model_saved_before_forward_term_weight_loads_with_the_weight_it_trained_with(tmp_path):
    import json
    import zipfile

    env = UavGridEnv(**CROWDED, beams=3)
    AdverseEventLearner("LstmCollisionPolicy", env, seed=0, forward_term_weight=0.5, **FAST).save(tmp_path / "new")
    assert AdverseEventLearner.load(tmp_path / "new").forward_term_weight == 0.5
    # The same zip without the key, as saved before it existed.
    with zipfile.ZipFile(tmp_path / "new.zip") as src, zipfile.ZipFile(tmp_path / "old.zip", "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == "data":
                fields = json.loads(data)
                del fields["forward_term_weight"]
                data = json.dumps(fields).encode()
            dst.writestr(item, data)
    assert AdverseEventLearner.load(tmp_path / "old").forward_term_weight == 0.0


def test_the_backoff_is_refitted_from_the_memory_at_each_training_and_saved_with_the_model(tmp_path):
    env = UavGridEnv(**CROWDED)
    model = AdverseEventLearner("LstmCollisionPolicy", env, seed=0, policy_kwargs={"backoff": True}, **FAST)
    model.learn(3_000)
    model.train()  # the flights since the last new collision event count too
    flights: dict[tuple[int, int], list[int]] = {}
    for event, action, flown, collided in zip(*model.memory.pairs()):
        if action == FORWARD:
            counts = flights.setdefault((int(event[2]), int(event[3])), [0, 0])
            counts[0] += int(flown)
            counts[1] += int(collided)
    expected = np.zeros(tuple(model.policy.backoff_risk.shape))
    for (reading, speed), (flown, collided) in flights.items():
        expected[reading, speed] = collided / (flown + 1)
    np.testing.assert_allclose(model.policy.backoff_risk.numpy(), expected, rtol=1e-6)
    assert (expected >= model.threshold).any()  # some coarse event mostly collided: the back-off has a say
    events = model.memory.pairs()[0]
    lstm = th.sigmoid(model.policy.logits_and_forward_term(th.as_tensor(events))[0][:, FORWARD]).detach().numpy()
    np.testing.assert_allclose(
        model.predict_collision(events), np.maximum(lstm, expected[events[:, 2], events[:, 3]]), atol=1e-6
    )
    model.save(tmp_path / "backoff")
    loaded = AdverseEventLearner.load(tmp_path / "backoff", env=UavGridEnv(**CROWDED))
    assert loaded.policy.backoff
    np.testing.assert_array_equal(loaded.predict_collision(events), model.predict_collision(events))
