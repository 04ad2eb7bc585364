import numpy as np
import pytest
import torch as th
from gymnasium import spaces

import envs
from sb3_adverse import ENCODINGS, LstmCollisionPolicy


def policy(encoding="pair", **kwargs):
    env = envs.UavGridEnv(**kwargs)
    return LstmCollisionPolicy(env.observation_space, env.action_space, lambda _: 1e-3, input_encoding=encoding)


@pytest.mark.parametrize("encoding", sorted(ENCODINGS))
def test_encodings_are_linear_and_shaped(encoding):
    events = th.tensor([[1.0, 5.0, 20.0, 3.0], [2.0, 2.0, 7.0, 1.0]])
    x = ENCODINGS[encoding](events)
    assert x.ndim == 3 and x.shape[0] == 2
    y = ENCODINGS[encoding](events * 2 + 1)
    ones = ENCODINGS[encoding](th.ones_like(events))
    assert th.allclose(y, 2 * x + ones)


@pytest.mark.parametrize("encoding", sorted(ENCODINGS))
def test_numpy_snapshot_is_the_same_classifier(encoding):
    p = policy(encoding)
    cube, _ = envs.event_space()
    assert np.abs(p.numpy_classifier()(cube) - p.predict_collision(cube)).max() < 1e-5


def test_thesis_encoding_is_raw_cells_one_per_time_step():
    x = ENCODINGS["thesis"](th.tensor([[3.0, 4.0, 5.0, 2.0]]))
    assert x.tolist() == [[[3.0], [4.0], [5.0], [2.0]]]
    pair = ENCODINGS["pair"](th.tensor([[3.0, 4.0, 5.0, 2.0]]))
    assert pair.tolist() == [[[3.0, 2.0], [4.0, 2.0], [5.0, 2.0]]]


def test_deterministic_actions_follow_the_classifier():
    p = policy()
    events = np.array([[1, 1, 1, 3], [20, 20, 20, 1]], dtype=np.float32)
    with th.no_grad():
        p.head.bias.fill_(100.0)  # every event a collision: rotate (right, the default rotation)
    actions, state = p.predict(events, deterministic=True)
    assert actions.tolist() == [envs.RIGHT, envs.RIGHT] and state is None
    with th.no_grad():
        p.head.bias.fill_(-100.0)  # none: fly on
    assert p.predict(events, deterministic=True)[0].tolist() == [envs.FORWARD, envs.FORWARD]
    # Each event by its own risk: forward below the threshold, the rotation from it up.
    risks = th.tensor([[0.9, 0.0, 0.0], [0.1, 0.0, 0.0], [0.5, 0.0, 0.0], [0.4999, 0.0, 0.0]])
    assert p.threshold == 0.5
    assert p.actions_for(risks, deterministic=True).tolist() == [envs.RIGHT, envs.FORWARD, envs.RIGHT, envs.FORWARD]


def test_stochastic_actions_rotate_on_danger():
    p = policy()
    th.manual_seed(0)
    with th.no_grad():
        p.head.bias.fill_(100.0)  # every event is a collision
    actions, _ = p.predict(np.tile([[5, 5, 5, 1]], (200, 1)).astype(np.float32))
    assert set(actions.tolist()) == {1, 2}
    with th.no_grad():
        p.head.bias.fill_(-100.0)
    actions, _ = p.predict(np.tile([[5, 5, 5, 1]], (300, 1)).astype(np.float32))
    assert set(actions.tolist()) == {0, 1, 2}


@pytest.mark.parametrize(
    "kwargs,message",
    [
        ({"threshold": 1.0}, "threshold"),
        ({"input_encoding": "nope"}, "input_encoding"),
        ({"event_window": 3}, "event_window=3 needs"),
    ],
)
def test_bad_policy_arguments(kwargs, message):
    env = envs.UavGridEnv()
    with pytest.raises(ValueError, match=message):
        LstmCollisionPolicy(env.observation_space, env.action_space, lambda _: 1e-3, **kwargs)


def test_a_stochastic_movement_predicted_to_be_hit_gives_way_as_the_learner_explores():
    env = envs.UavGridEnv()
    p = LstmCollisionPolicy(env.observation_space, env.action_space, lambda _: 1e-3, random_action_probs=(0, 0.5, 0.5))
    risks = th.tensor([[0.0, 0.9, 0.9]] * 200 + [[0.0, 0.9, 0.1]] * 200)  # forward safe; both or one rotation hit
    actions = p.actions_for(risks, deterministic=False).numpy()
    assert set(actions[:200].tolist()) == {envs.FORWARD}  # both rotations hit: the safest action, forward
    assert set(actions[200:].tolist()) == {envs.RIGHT}  # the left drawn half the time gives way to the safe right
    no_model = th.tensor([[0.0, 0.0, 0.0]] * 200)  # actions never seen hit: the drawn movement, as in the thesis
    assert set(p.actions_for(no_model, deterministic=False).numpy().tolist()) == {envs.LEFT, envs.RIGHT}


def test_a_policy_keeping_its_window_refuses_observations_of_another_shape():
    env = envs.UavGridEnv(observation="reading")
    p = LstmCollisionPolicy(env.observation_space, env.action_space, lambda _: 1e-3, event_window=3)
    for bad in (np.full((3, 4), 3.0), np.full(4, 3.0), np.zeros(5), np.zeros((1, 1, 2))):
        with pytest.raises(ValueError, match=r"observation must have shape \(2,\) or \(n_envs, 2\), got"):
            p.predict(bad)
    assert p.predict(np.array([[3.0, 1.0], [4.0, 2.0]]))[0].shape == (2,)


def test_predict_collision_checks_the_shape():
    with pytest.raises(ValueError, match=r"events must have shape \(N, 4\)"):
        policy().predict_collision(np.zeros((3, 5)))


def test_policy_save_and_load_round_trip(tmp_path):
    p = policy(speed_control=True)
    with th.no_grad():
        p.head.bias.fill_(0.3)
    p.save(tmp_path / "policy.pth")
    loaded = LstmCollisionPolicy.load(tmp_path / "policy.pth")
    cube, _ = envs.event_space()
    assert np.array_equal(loaded.predict_collision(cube), p.predict_collision(cube))
    obs = cube.astype(np.float32)
    assert np.array_equal(loaded.predict(obs, deterministic=True)[0], p.predict(obs, deterministic=True)[0])
    assert (loaded.input_encoding, loaded.hidden_size, loaded.threshold) == (p.input_encoding, 10, p.threshold)


def test_stochastic_movements_follow_random_action_probs():
    env = envs.UavGridEnv()
    safe = np.tile([[5, 5, 5, 1]], (300, 1)).astype(np.float32)
    for probs, expected in [((1.0, 0.0, 0.0), {0}), ((0.0, 0.5, 0.5), {1, 2}), ((0.0, 0.0, 1.0), {2})]:
        p = LstmCollisionPolicy(env.observation_space, env.action_space, lambda _: 1e-3, random_action_probs=probs)
        with th.no_grad():
            p.head.bias.fill_(-100.0)  # every event is safe
        assert set(p.predict(safe)[0].tolist()) == expected
        # The deterministic output does not depend on the probabilities.
        uniform = LstmCollisionPolicy(env.observation_space, env.action_space, lambda _: 1e-3)
        uniform.load_state_dict(p.state_dict())
        assert np.array_equal(uniform.predict(safe, deterministic=True)[0], p.predict(safe, deterministic=True)[0])
    with pytest.raises(ValueError, match="random_action_probs"):
        LstmCollisionPolicy(env.observation_space, env.action_space, lambda _: 1e-3, random_action_probs=(1.0, 0.0))


@pytest.mark.parametrize(("beams", "beam_model"), [(1, "joint"), (3, "joint"), (3, "per_beam")])
def test_distinct_sequences_give_the_same_classifier(beams, beam_model):
    env = envs.UavGridEnv(beams=beams, speed_control=True)
    p = LstmCollisionPolicy(env.observation_space, env.action_space, lambda _: 1e-3, beams=beams, beam_model=beam_model)
    p.add_risky_action(1)
    rng = np.random.default_rng(0)
    # Few readings, so that rows (and with per_beam each beam's window) repeat, as in the learner's memory.
    events = rng.integers(1, 4, size=(300, env.observation_space.shape[0]))
    events[:, p.window] = rng.integers(1, 4, size=300)
    events = th.as_tensor(np.concatenate([events, events[:50]]))
    distinct = p.distinct_sequences(events)
    unique, rows = distinct
    sequences = p.beam_events(events).reshape(-1, p.window + 1) if beam_model == "per_beam" else events
    assert len(unique) < len(sequences) and th.equal(unique[rows], sequences)

    def logits_and_gradients(distinct):
        p.optimizer.zero_grad()
        logits, term = p.logits_and_forward_term(events, distinct)
        (logits[:, :2].sum() + (0 if term is None else term.sum())).backward()
        return logits, [param.grad.clone() for param in p.parameters()]

    plain, plain_grads = logits_and_gradients(None)
    once, once_grads = logits_and_gradients(distinct)
    # Each row's sequence through the same LSTM: the same numbers, but for the last bit or two where the CPU's
    # matrix kernels block a batch of another size otherwise (seen on an AMD EPYC, not on an Intel Xeon).
    th.testing.assert_close(plain, once, rtol=1e-6, atol=1e-7)
    th.testing.assert_close(p(events), p(events, distinct), rtol=1e-6, atol=1e-7)
    for a, b in zip(plain_grads, once_grads):
        assert th.allclose(a, b, rtol=1e-4, atol=1e-5)  # the same sums, added in another order
    # Where nothing repeats (the static world's memory: one beam, forward moves) training computes as before.
    if beam_model == "per_beam":
        assert p.distinct_sequences(th.tensor([[1, 2, 3, 2, 4, 5, 6, 7, 8, 9]])) is None
    else:
        assert p.distinct_sequences(th.unique(events, dim=0)) is None


def backoff_policy(beams=1, **kwargs):
    env = envs.UavGridEnv(beams=beams, speed_control=True)
    return LstmCollisionPolicy(
        env.observation_space, env.action_space, lambda _: 1e-3, beams=beams, backoff=True, **kwargs
    )


def test_backoff_risks_are_the_forward_flights_collision_frequencies():
    p = backoff_policy()
    events = np.array([[9, 5, 2, 3], [4, 8, 2, 3], [7, 7, 2, 3], [9, 9, 9, 1], [9, 9, 9, 1]])
    actions = np.array([0, 0, 1, 0, 2])  # a rotation's outcome says nothing of a forward move
    flown, collided = np.array([1, 3, 5, 4, 6]), np.array([1, 0, 5, 1, 6])
    p.fit_backoff(events, actions, flown, collided)
    risk = p.backoff_risk.numpy()
    assert risk[2, 3] == pytest.approx(1 / 5) and risk[9, 1] == pytest.approx(1 / 5)
    assert np.count_nonzero(risk) == 2


def test_backoff_waits_for_its_minimum_of_collisions_and_is_saved_with_it(tmp_path):
    p = backoff_policy(backoff_min_collisions=3)
    events = np.array([[9, 5, 2, 3], [9, 9, 1, 1], [4, 4, 4, 2]])
    flown, collided = np.array([4, 2, 9]), np.array([3, 2, 1])
    p.fit_backoff(events, np.zeros(3, dtype=np.int64), flown, collided)
    risk = p.backoff_risk.numpy()
    assert risk[2, 3] == pytest.approx(3 / 5)  # collided 3 times: backs off
    assert np.count_nonzero(risk) == 1  # collided twice, and once: the LSTM's alone
    p.save(tmp_path / "policy.pth")
    loaded = LstmCollisionPolicy.load(tmp_path / "policy.pth")
    assert loaded.backoff_min_collisions == 3 and th.equal(loaded.backoff_risk, p.backoff_risk)
    with pytest.raises(ValueError, match="backoff_min_collisions must be an integer >= 1, got 0"):
        backoff_policy(backoff_min_collisions=0)
    env = envs.UavGridEnv(speed_control=True)
    with pytest.raises(ValueError, match=r"backoff_min_collisions=2 needs backoff=True"):
        LstmCollisionPolicy(env.observation_space, env.action_space, lambda _: 1e-3, backoff_min_collisions=2)


@pytest.mark.parametrize(("beams", "beam_model"), [(1, "joint"), (3, "per_beam")])
def test_backoff_raises_the_forward_risk_to_its_coarse_event(beams, beam_model):
    p = backoff_policy(beams, beam_model=beam_model)
    with th.no_grad():
        p.head.bias.fill_(-100.0)  # the LSTM calls every forward move safe
    size = p.event_size
    seen = np.ones((1, size), dtype=np.int64) * 9
    seen[0, p.window - 1], seen[0, p.window] = 2, 3  # latest forward reading 2 at speed 3, once, collided
    p.fit_backoff(seen, np.array([0]), np.array([1]), np.array([1]))
    rare = seen.copy()
    rare[0, : p.window - 1] = 14  # a history never flown, the same coarse event
    other = seen.copy()
    other[0, p.window - 1] = 3
    events = np.concatenate([rare, other])
    assert p.predict_collision(events) == pytest.approx([0.5, 0.0], abs=1e-6)
    assert p.predict(events.astype(np.float32), deterministic=True)[0].tolist()[1] == 0
    # The NumPy snapshot is the same classifier; training's logits are the LSTM's own.
    assert np.abs(p.numpy_classifier()(events) - p.predict_collision(events)).max() < 1e-6
    assert np.abs(p.numpy_classifier(all_actions=True)(events) - p.predict_action_risks(events)).max() < 1e-6
    assert (th.sigmoid(p.logits_and_forward_term(th.as_tensor(events))[0][:, 0]) < 1e-6).all()
    if beam_model == "per_beam":  # a beam's window judged as if the UAV faced it: the same coarse event
        one_beam = events[:, [*range(p.window), p.window]]
        assert p.numpy_classifier(forward_term=True)(one_beam) == pytest.approx([0.5, 0.0], abs=1e-6)


def test_backoff_is_saved_with_the_policy(tmp_path):
    p = backoff_policy()
    p.fit_backoff(np.array([[5, 5, 1, 1]]), np.array([0]), np.array([3]), np.array([3]))
    p.save(tmp_path / "policy.pth")
    loaded = LstmCollisionPolicy.load(tmp_path / "policy.pth")
    assert loaded.backoff and th.equal(loaded.backoff_risk, p.backoff_risk)
    cube, _ = envs.event_space()
    assert np.array_equal(loaded.predict_collision(cube), p.predict_collision(cube))


def test_backoff_needs_bounded_cells():
    from gymnasium import spaces

    box = spaces.Box(1, 20_000, shape=(4,))
    with pytest.raises(ValueError, match="backoff needs an observation space"):
        LstmCollisionPolicy(box, spaces.Discrete(3), lambda _: 1e-3, backoff=True)
    env = envs.UavGridEnv()
    with pytest.raises(ValueError, match="backoff"):
        LstmCollisionPolicy(env.observation_space, env.action_space, lambda _: 1e-3, backoff="yes")


@pytest.mark.parametrize(
    "box",
    [
        spaces.Box(0, np.inf, shape=(4,)),  # unbounded
        spaces.Box(0.0, 1.0, shape=(4,)),  # rescaled
        spaces.Box(1.0, 20.5, shape=(4,)),  # not whole cells
        spaces.Box(1, 20, shape=(1,)),  # no reading besides the speed
    ],
    ids=["unbounded", "rescaled", "fractional", "one_entry"],
)
def test_observations_not_in_raw_cells_are_refused(box):
    with pytest.raises(ValueError, match="observation_space must be a 1D Box of at least one reading and the speed"):
        LstmCollisionPolicy(box, spaces.Discrete(3), lambda _: 1e-3)
