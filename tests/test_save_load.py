"""sb3-contrib's tests/test_save_load.py for AdverseEventLearner: parameters, save/load, policy-only save/load,
set_env, and learning continued after load."""

import io
from collections import OrderedDict
from copy import deepcopy

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.utils import get_device
from stable_baselines3.common.vec_env import DummyVecEnv

import envs
from sb3_adverse import AdverseEventLearner, LstmCollisionPolicy

FAST = {"train_epochs": 5, "test_predicted_collisions": 1.0}
CUBE, _ = envs.event_space()


def make_env(**kwargs):
    return envs.UavGridEnv(grid=envs.DEFAULT_MAP, speed_control=True, **kwargs)


def learner(env=None, **kwargs):
    return AdverseEventLearner("LstmCollisionPolicy", env or make_env(), seed=0, **{**FAST, **kwargs})


def assert_same_learning(a: AdverseEventLearner, b: AdverseEventLearner) -> None:
    for (name, pa), pb in zip(a.policy.state_dict().items(), b.policy.state_dict().values()):
        assert th.equal(pa, pb), name
    assert np.array_equal(a.memory.events, b.memory.events)
    assert np.array_equal(a.memory.labels, b.memory.labels)
    assert (a.num_timesteps, a.num_collision_events, a.num_crashes) == (
        b.num_timesteps,
        b.num_collision_events,
        b.num_crashes,
    )
    assert a.collision_event_timesteps == b.collision_event_timesteps


def test_get_and_set_parameters():
    model = learner(max_collision_events=2).learn(5_000)
    original = deepcopy(model.get_parameters())
    assert set(original) == {"policy", "policy.optimizer"}

    invalid = {**deepcopy(original), "I_should_not_be_a_valid_object": "and_I_am_an_invalid_tensor"}
    for exact_match in (True, False):
        with pytest.raises(ValueError, match="invalid object name"):
            model.set_parameters(invalid, exact_match=exact_match)
    with pytest.raises(ValueError, match="Names of parameters do not match"):
        model.set_parameters({"policy.optimizer": original["policy.optimizer"]}, exact_match=True)
    missing_tensor = {**original, "policy": OrderedDict(list(original["policy"].items())[:-1])}
    with pytest.raises(RuntimeError, match="Missing key"):
        model.set_parameters(missing_tensor, exact_match=True)
    wrong_shape = deepcopy(original)
    wrong_shape["policy"]["head.weight"] = th.zeros(1, 11)
    with pytest.raises(RuntimeError, match="size mismatch"):
        model.set_parameters(wrong_shape, exact_match=True)

    # Random weights (all but the last; risky_mask, a bool buffer, stays) change the classifier, and the
    # learner's own verdicts follow.
    weights = [k for k, v in original["policy"].items() if v.is_floating_point()]
    assert [k for k in original["policy"] if k not in weights] == ["risky_mask"]
    random = OrderedDict((k, th.rand_like(original["policy"][k])) for k in weights[:-1])
    model.set_parameters({"policy": random}, exact_match=False)
    changed = model.get_parameters()["policy"]
    for key in original["policy"]:
        assert th.equal(changed[key], original["policy"][key]) == (key not in random)
    assert np.abs(model._classify(CUBE) - model.predict_collision(CUBE)).max() < 1e-5

    # The round trip restores the classifier exactly.
    model.set_parameters(original, exact_match=True)
    for key, value in original["policy"].items():
        assert th.equal(model.get_parameters()["policy"][key], value)


@pytest.mark.parametrize("device", ["auto", "cpu"])
def test_save_load(tmp_path, device):
    model = learner(max_collision_events=3).learn(5_000)
    params = deepcopy(model.get_parameters())
    obs = CUBE[::97].astype(np.float32)
    actions, _ = model.predict(obs, deterministic=True)
    model.save(tmp_path / "model.zip")
    loaded = AdverseEventLearner.load(tmp_path / "model.zip", env=make_env(), device=device, max_collision_events=None)
    assert loaded.device.type == get_device(device).type == loaded.policy.device.type
    for key, value in params["policy"].items():
        assert th.equal(loaded.get_parameters()["policy"][key].cpu(), value.cpu())
    assert np.array_equal(loaded.predict(obs, deterministic=True)[0], actions)
    assert np.array_equal(loaded.predict_collision(CUBE), model.predict_collision(CUBE))
    assert loaded.policy.optimizer.state_dict()["state"].keys() == model.policy.optimizer.state_dict()["state"].keys()
    loaded.learn(500, reset_num_timesteps=False)
    assert loaded.num_timesteps == model.num_timesteps + 500


def test_exclude_include_saved_params(tmp_path):
    model = learner(verbose=2)
    model.save(tmp_path / "test_save", exclude=["verbose"])
    assert AdverseEventLearner.load(tmp_path / "test_save.zip").verbose != 2
    model.save(tmp_path / "test_save", exclude=["verbose"], include=["verbose"])
    assert AdverseEventLearner.load(tmp_path / "test_save.zip").verbose == 2
    # The memory is data like any other: excluded, a loaded model starts with an empty one.
    model.learn(2_000)
    model.save(tmp_path / "no_memory", exclude=["memory"])
    assert len(AdverseEventLearner.load(tmp_path / "no_memory.zip").memory) == 0 < len(model.memory)


@pytest.mark.parametrize("policy_kwargs", [{}, {"input_encoding": "thesis", "hidden_size": 6, "threshold": 0.3}])
def test_save_load_policy(tmp_path, policy_kwargs):
    model = learner(policy_kwargs=policy_kwargs, random_action_probs=(0.5, 0.25, 0.25), max_collision_events=2)
    model.learn(5_000)
    policy = model.policy
    params = deepcopy(policy.state_dict())
    random = {name: th.rand_like(value) if value.is_floating_point() else value for name, value in params.items()}
    policy.load_state_dict(random)
    for name in params:
        assert th.allclose(params[name], policy.state_dict()[name]) == (name == "risky_mask")
    probabilities = policy.predict_collision(CUBE)
    actions, _ = policy.predict(CUBE.astype(np.float32), deterministic=True)
    policy.save(tmp_path / "policy.pkl")
    loaded = LstmCollisionPolicy.load(tmp_path / "policy.pkl").to(policy.device)
    for name, value in policy.state_dict().items():
        assert th.equal(loaded.state_dict()[name], value)
    assert np.array_equal(loaded.predict_collision(CUBE), probabilities)
    assert np.array_equal(loaded.predict(CUBE.astype(np.float32), deterministic=True)[0], actions)
    assert loaded.random_action_probs == (0.5, 0.25, 0.25)
    assert (loaded.input_encoding, loaded.hidden_size, loaded.threshold) == (
        policy.input_encoding,
        policy.hidden_size,
        policy.threshold,
    )


def test_set_env():
    model = learner().learn(300)
    model.set_env(DummyVecEnv([make_env]))
    model.learn(300)
    model.set_env(make_env())  # wrapped into a VecEnv
    model.learn(300, reset_num_timesteps=False)
    assert model.num_timesteps == 600
    with pytest.raises(ValueError, match="env: its spaces differ"):
        model.set_env(envs.UavGridEnv(max_range=10, speed_control=True))
    with pytest.raises(ValueError, match="env: its spaces differ"):
        model.set_env(envs.UavGridEnv(grid=envs.DEFAULT_MAP))  # no speed actions
    with pytest.raises(ValueError, match="env: The number of environments"):
        model.set_env(envs.UavGridVecEnv(2, grid=envs.DEFAULT_MAP, speed_control=True))


def test_the_zip_keeps_the_world_the_model_last_learned_in(tmp_path):
    model = learner()
    assert model.training_world is None  # not yet learned
    model.learn(50)
    assert model.training_world == {"movers": 0, "mover_speed": 1, "sensor_noise": 0.0}
    # A map's own movers count in, besides the random ones; batched or wrapped, the env's config says it.
    world = {"grid": "S....>..\n..v.....\n........", "movers": 2, "mover_speed": 2, "sensor_noise": 0.25}
    model.set_env(envs.UavGridVecEnv(1, speed_control=True, **world))
    model.learn(50)
    assert model.training_world == {"movers": 4, "mover_speed": 2, "sensor_noise": 0.25}
    model.save(tmp_path / "model.zip")
    assert AdverseEventLearner.load(tmp_path / "model.zip").training_world == model.training_world


# Learning continued: learn(a) then learn(b, reset_num_timesteps=False) against learn(a + b) in one call.
A, B = 1_500, 1_500


@pytest.fixture(scope="module")
def in_one_go() -> AdverseEventLearner:
    return learner().learn(A + B)


def test_learning_in_two_calls_is_learning_in_one(in_one_go):
    model = learner().learn(A)
    model.learn(B, reset_num_timesteps=False)
    assert_same_learning(model, in_one_go)


def test_learning_continued_after_load_on_the_same_env_is_learning_in_one_call(tmp_path, in_one_go):
    model = learner().learn(A)
    model.save(tmp_path / "model.zip")
    loaded = AdverseEventLearner.load(tmp_path / "model.zip", env=model.get_env(), force_reset=False)
    loaded.learn(B, reset_num_timesteps=False)
    assert_same_learning(loaded, in_one_go)


def test_learning_continued_after_load_with_several_envs():
    def vec():
        return envs.UavGridVecEnv(4, grid=envs.DEFAULT_MAP, speed_control=True)

    one = learner(vec()).learn(A + B)
    model = learner(vec()).learn(A)  # A is a multiple of 4: the first call stops at A exactly
    buffer = io.BytesIO()
    model.save(buffer)
    buffer.seek(0)
    loaded = AdverseEventLearner.load(buffer, env=model.get_env(), force_reset=False)
    loaded.learn(B, reset_num_timesteps=False)
    assert_same_learning(loaded, one)


def test_learning_continued_after_load_on_more_envs_starts_new_episodes(tmp_path):
    learner().learn(300).save(tmp_path / "one.zip")
    vec = envs.UavGridVecEnv(4, grid=envs.DEFAULT_MAP, speed_control=True)
    loaded = AdverseEventLearner.load(tmp_path / "one.zip", env=vec, force_reset=False)
    loaded.learn(400, reset_num_timesteps=False)  # the zip's last observation is of one env
    assert loaded.num_timesteps == 700 and loaded._last_obs.shape[0] == 4


def test_learning_continued_on_a_new_env_starts_new_episodes(tmp_path, in_one_go):
    """The env's state is not in the zip: with a new env (or force_reset) the episodes start again, so the run
    differs from learning in one call, and is exactly the run in which the same model's env was reset."""
    model = learner().learn(A)
    model.save(tmp_path / "model.zip")
    loaded = AdverseEventLearner.load(tmp_path / "model.zip", env=make_env())
    loaded.learn(B, reset_num_timesteps=False)
    model._last_obs = None  # what force_reset does: the env is reset at the next learn
    model.learn(B, reset_num_timesteps=False)
    assert_same_learning(loaded, model)
    assert loaded.num_timesteps == in_one_go.num_timesteps == A + B
    # What was learned before the save is kept: the memory goes on from it.
    before = AdverseEventLearner.load(tmp_path / "model.zip")
    assert np.array_equal(loaded.memory.events[: len(before.memory)], before.memory.events)


def test_save_keeps_the_mode_of_the_file_it_replaces_and_gives_new_files_the_umasks(tmp_path):
    import os
    import stat

    model = AdverseEventLearner("LstmCollisionPolicy", envs.UavGridEnv(grid=envs.DEFAULT_MAP), seed=0)
    old_mask = os.umask(0o022)
    try:
        model.save(tmp_path / "new.zip")
        assert stat.S_IMODE((tmp_path / "new.zip").stat().st_mode) == 0o644  # not mkstemp's 0600
        (tmp_path / "shared.zip").write_bytes(b"")
        os.chmod(tmp_path / "shared.zip", 0o664)
        model.save(tmp_path / "shared.zip")
        assert stat.S_IMODE((tmp_path / "shared.zip").stat().st_mode) == 0o664
    finally:
        os.umask(old_mask)


def test_save_without_overwrite_never_replaces_a_file(tmp_path):
    model = AdverseEventLearner("LstmCollisionPolicy", envs.UavGridEnv(grid=envs.DEFAULT_MAP), seed=0)
    path = tmp_path / "model.zip"
    model.save(path, overwrite=False)
    assert AdverseEventLearner.load(path).num_timesteps == 0
    path.write_bytes(b"another run's model")
    with pytest.raises(FileExistsError, match="path: .* exists; it was not replaced"):
        model.save(path, overwrite=False)
    assert path.read_bytes() == b"another run's model"
    assert [p.name for p in tmp_path.iterdir()] == ["model.zip"]  # no temporary file left behind


def test_save_writes_through_a_symbolic_link_as_sb3s_does(tmp_path):
    model = AdverseEventLearner("LstmCollisionPolicy", envs.UavGridEnv(grid=envs.DEFAULT_MAP), seed=0)
    (tmp_path / "store").mkdir()
    target, link = tmp_path / "store" / "real.zip", tmp_path / "link.zip"
    link.symlink_to(target)  # dangling: the save creates the file it points to
    model.save(link, overwrite=False)
    assert link.is_symlink() and AdverseEventLearner.load(target).num_timesteps == 0
    with pytest.raises(FileExistsError, match="exists; it was not replaced"):
        model.save(link, overwrite=False)
    model.learn(10)
    model.save(link)
    assert link.is_symlink() and AdverseEventLearner.load(target).num_timesteps == 10
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["link.zip", "real.zip", "store"]


def test_learn_flies_weights_loaded_into_the_policy_by_hand(trained_learner):
    # SB3's way of moving weights: model.policy.load_state_dict. The learner decides while flying on NumPy copies
    # of its classifier, which learn takes again when the weights changed outside training.
    from torch.nn.utils import parameters_to_vector, vector_to_parameters

    cube, labels = envs.event_space()
    moves = {
        "load_state_dict": lambda model: model.policy.load_state_dict(trained_learner.policy.state_dict()),
        # Writes each parameter's .data, which leaves PyTorch's in-place version counts alone.
        "vector_to_parameters": lambda model: vector_to_parameters(
            parameters_to_vector(trained_learner.policy.parameters()).detach().clone(), model.policy.parameters()
        ),
    }
    for name, move in moves.items():
        model = learner()
        model.learn(1)
        move(model)
        model.learn(1, reset_num_timesteps=False)
        assert np.array_equal(model._classify(cube) >= model.threshold, labels), name  # the trained one is perfect
        assert np.allclose(model._classify(cube), model.policy.predict_collision(cube), atol=1e-5), name


def test_load_takes_numpy_numbers_for_the_seed_and_the_learning_rate(tmp_path):
    learner().save(tmp_path / "m.zip")
    loaded = AdverseEventLearner.load(tmp_path / "m.zip", seed=np.int64(3), learning_rate=np.float32(1e-3))
    assert (loaded.seed, type(loaded.seed)) == (3, int) and type(loaded.learning_rate) is float
    again = AdverseEventLearner.load(tmp_path / "m.zip", custom_objects={"learning_rate": np.float32(1e-3)})
    assert again.learning_rate == loaded.learning_rate == float(np.float32(1e-3))
