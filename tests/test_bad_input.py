"""Bad input at every public entry point gets one line that names the argument, the value and what is allowed
(README, "Bad input"); the CLI prints it without a traceback and exits 2 for usage errors, 1 for failures."""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecFrameStack, VecNormalize

import envs
from envs import UavGridEnv, UavGridVecEnv
from sb3_adverse import AdverseEventLearner, AdverseEventShield, AdverseEventShieldWrapper, GoalSeeker
from sb3_adverse.cli import main

WALLED = "S....\n.....\n..###\n..#.#\n..###"  # the cell (3, 3) is walled in


# -- the envs -----------------------------------------------------------------------------------------------
ENV_ARGUMENTS = [
    ({"max_speed": 2.5}, "max_speed must be an integer >= 1, got 2.5"),
    ({"max_range": 0}, "max_range must be an integer >= 1, got 0"),
    ({"window": 2.0}, "window must be an integer >= 1, got 2.0"),
    ({"height": 25.0}, "height must be an integer >= 1, got 25.0"),
    ({"width": "25"}, "width must be an integer >= 1, got '25'"),
    ({"n_obstacles": -1}, "n_obstacles must be an integer >= 0, got -1"),
    ({"n_obstacles": 2.5}, "n_obstacles must be an integer >= 0, got 2.5"),
    ({"obstacle_size": (30, 40)}, r"obstacle_size must have min <= the map's 25 x 25 sides, got \(30, 40\)"),
    ({"obstacle_size": (1, 2.5)}, r"obstacle_size must be a \(min, max\) pair of integers"),
    ({"obstacle_size": (3, 1)}, "with 1 <= min <= max, got"),
    ({"obstacle_size": 3}, r"obstacle_size must be a \(min, max\) pair"),
    ({"map_seed": -1}, "map_seed must be None or an integer >= 0, got -1"),
    ({"map_seed": 1.5}, "map_seed must be None or an integer >= 0, got 1.5"),
    ({"randomize_map": "yes"}, "randomize_map must be True or False, got 'yes'"),
    ({"speed_control": "yes"}, "speed_control must be True or False, got 'yes'"),
    ({"max_episode_steps": 1.5}, "max_episode_steps must be an integer >= 1 or None, got 1.5"),
    ({"max_episode_steps": 0}, "max_episode_steps must be an integer >= 1 or None, got 0"),
    ({"collision_penalty": "x"}, "collision_penalty must be a finite number, got 'x'"),
    ({"forward_reward": float("nan")}, "forward_reward must be a finite number or None, got nan"),
    ({"goal_min_distance": -1, "goal": "random"}, "goal_min_distance must be a finite number >= 0.0, got -1"),
    ({"goal": (1.5, 2)}, r"goal must be a \(row, col\) pair of integers, got \(1.5, 2\)"),
    ({"start": (1.5, 2)}, r"start must be a \(row, col\) pair of integers, got \(1.5, 2\)"),
    ({"grid": WALLED, "goal": (3, 3)}, r"goal must be a cell the UAV can fly to from the start \(0, 0\)"),
    ({"grid": envs.DEFAULT_MAP, "map_seed": 3}, "grid gives the map and map_seed draws a random one"),
    ({"max_range": 3}, r"max_range must be greater than max_speed .*, got max_range=3, max_speed=3"),
    ({"beams": 3.0}, r"beams must be one of \(1, 3, 5, 7\) \(odd, centred on the heading\), got 3.0"),
    ({"grid": "S.\n\n.."}, "grid must have no blank line between its rows; line 2 is blank"),
]


@pytest.mark.parametrize(
    ("kwargs", "options", "message"),
    [
        ({}, {"grid": "S.G"}, "reset option grid has a goal G, but the env is not in goal mode"),
        ({"grid": "S..G"}, {"grid": "S" + "." * 9}, "reset option grid is 1 x 10, larger than the goal env was built"),
    ],
)
def test_a_reset_map_the_env_cannot_fly_is_named(kwargs, options, message):
    with pytest.raises(ValueError, match=message):
        UavGridEnv(**kwargs).reset(options=options)


@pytest.mark.parametrize(("kwargs", "message"), ENV_ARGUMENTS)
def test_env_constructors_name_the_bad_argument(kwargs, message):
    with pytest.raises(ValueError, match=message):
        UavGridEnv(**kwargs)
    if "goal" not in kwargs:  # the batched env refuses goals anyway
        with pytest.raises(ValueError, match=message):
            UavGridVecEnv(2, **kwargs)


def test_an_unknown_env_argument_names_the_env_the_closest_argument_and_all_of_them():
    import gymnasium as gym

    with pytest.raises(TypeError, match=r"^UavGridEnv got an unexpected keyword argument 'mover' \(did you mean "):
        UavGridEnv(mover=4)
    with pytest.raises(TypeError, match=r"^UavGridVecEnv got an unexpected keyword argument 'nope'; its arguments "):
        UavGridVecEnv(2, nope=1)
    with pytest.raises(TypeError, match=r"arguments are render_mode, grid, height, .*, sensor_noise, beams was raised"):
        gym.make("UavGrid-v0", nope=1)
    with pytest.raises(TypeError, match=r"its arguments are num_envs, render_mode, grid, "):
        UavGridVecEnv(2, nope=1)


@pytest.mark.parametrize("seed", [-1, 1.5, "0", True])
def test_reset_and_the_batched_seed_name_a_bad_seed(seed):
    with pytest.raises(ValueError, match="seed must be None or an integer >= 0, got"):
        UavGridEnv().reset(seed=seed)
    with pytest.raises(ValueError, match="seed must be None or an integer >= 0, got"):
        UavGridVecEnv(2).seed(seed)


def test_numpy_values_are_accepted_where_python_ones_are():
    assert np.array_equal(UavGridEnv().reset(seed=np.int64(3))[0], UavGridEnv().reset(seed=3)[0])
    a = UavGridEnv(obstacle_size=np.array([2, 3]), max_speed=np.int64(3), collision_penalty=np.float32(5))
    b = UavGridEnv(obstacle_size=(2, 3), max_speed=3, collision_penalty=5.0)
    a.reset(seed=1), b.reset(seed=1)
    assert np.array_equal(a.grid, b.grid)


@pytest.mark.parametrize(("num_envs", "value"), [(0, "0"), (2.5, "2.5"), ("2", "'2'")])
def test_the_batched_env_names_num_envs(num_envs, value):
    with pytest.raises(ValueError, match=f"num_envs must be an integer >= 1, got {value}"):
        UavGridVecEnv(num_envs)


@pytest.mark.parametrize("action", [np.array([0, 1]), np.array([0]), [0], "0", None, 1.5, True, np.bool_(False)])
def test_step_refuses_what_is_no_action(action):
    env = UavGridEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action must be one of 0 forward, 1 left, 2 right; got"):
        env.step(action)
    assert env.step(np.array(1))[4]["movements"] == 1  # a 0-d array is an action, as in Gymnasium


def test_step_before_reset_and_after_the_episode_ended_raises():
    for env in (UavGridEnv(), UavGridEnv(grid=envs.DEFAULT_MAP)):
        with pytest.raises(RuntimeError, match=r"step: no episode has begun; call reset\(\) first"):
            env.step(0)
    env = UavGridEnv(grid="S#")
    env.reset()
    assert env.step(envs.FORWARD)[2]  # terminated: a collision
    for action in (envs.FORWARD, envs.LEFT):  # neither pays -10 again nor says terminated=False
        with pytest.raises(RuntimeError, match=r"the episode has ended \(terminated\); call reset\(\) first"):
            env.step(action)
    env.reset()
    assert env.step(envs.LEFT)[4]["movements"] == 1
    env = UavGridEnv(max_episode_steps=2)
    env.reset(seed=0)
    env.step(envs.LEFT)
    assert env.step(envs.LEFT)[3]  # truncated
    with pytest.raises(RuntimeError, match=r"the episode has ended \(truncated\)"):
        env.step(envs.LEFT)


@pytest.mark.parametrize("movers", [0, 4])
def test_the_batched_env_before_its_first_reset_refuses_as_the_single_env(movers):
    vec = UavGridVecEnv(2, render_mode="rgb_array", movers=movers)
    with pytest.raises(RuntimeError, match=r"step: no episode has begun; call reset\(\) first"):
        vec.step(np.array([envs.FORWARD, envs.LEFT]))
    with pytest.raises(RuntimeError, match=r"call reset\(\) before render\(\)"):
        vec.render()
    assert vec.get_attr("movers") == [[], []] == [UavGridEnv(movers=movers).movers] * 2
    vec.reset()
    assert [len(m) for m in vec.get_attr("movers")] == [movers, movers]
    assert vec.step(np.array([envs.LEFT, envs.LEFT]))[0].shape == (2, 4)
    assert vec.render().ndim == 3


def test_the_batched_env_resets_finished_envs_itself():
    vec = UavGridVecEnv(1, grid="S#")
    vec.reset()
    assert vec.step(np.array([envs.FORWARD]))[2][0]  # done, and reset at once
    assert not vec.step(np.array([envs.LEFT]))[2][0]


# -- the learner --------------------------------------------------------------------------------------------
def make_env():
    return UavGridEnv(grid=envs.DEFAULT_MAP, speed_control=True)


class BoxActions(gym.Env):
    observation_space = spaces.Box(1, 20, (4,))
    action_space = spaces.Box(-1, 1, (1,))


class OneReading(gym.Env):
    """An env of one entry: the speed, or a reading, not both."""

    observation_space = spaces.Box(1, 20, (1,))
    action_space = spaces.Discrete(3)


LEARNER_ARGUMENTS = [
    ({"learning_rate": -0.01}, "learning_rate must be a number > 0 or a schedule, got -0.01"),
    ({"learning_rate": lambda progress: -1.0}, r"learning_rate: the schedule gave -1.0 at progress_remaining 1.000"),
    ({"policy_kwargs": {"nope": 1}}, r"policy_kwargs: 'nope' is not an argument of LstmCollisionPolicy \(backoff,"),
    ({"learning_rate": "fast"}, "learning_rate must be a finite number, got 'fast'"),
    ({"seed": -1}, r"seed must be None or an integer in 0..4294967295, got -1"),
    ({"seed": 1.5}, r"seed must be None or an integer in 0..4294967295, got 1.5"),
    ({"seed": 2**32}, r"seed must be None or an integer in 0..4294967295, got 4294967296"),
    ({"train_epochs": 1.5}, "train_epochs must be an integer >= 1, got 1.5"),
    ({"train_epochs": "1"}, "train_epochs must be an integer >= 1, got '1'"),
    ({"test_predicted_collisions": "a"}, "test_predicted_collisions must be a finite number, got 'a'"),
    ({"test_decay": 2}, r"test_decay must be in \[0, 1\], got 2"),
    ({"forward_term_weight": -0.5}, "forward_term_weight must be a finite number >= 0, got -0.5"),
    ({"forward_term_weight": "high"}, "forward_term_weight must be a finite number >= 0, got 'high'"),
    ({"random_action_probs": "abc"}, "random_action_probs must be 3 probabilities .* got 'abc'"),
    ({"initial_rotation_steps": -1}, "initial_rotation_steps must be an integer >= 0, got -1"),
    ({"speed_schedule": "yes"}, "speed_schedule must be True, False or a non-empty sequence of speeds >= 1, got 'yes'"),
    ({"speed_schedule": ()}, r"speed_schedule must be True, False or a non-empty sequence of speeds >= 1, got \(\)"),
    ({"speed_schedule": (1, 0)}, r"speed_schedule must be .* got \(1, 0\)"),
    ({"speed_schedule": (1, 4)}, r"speed_schedule must hold speeds 1..3 \(the env's max_speed\), got \(1, 4\)"),
    ({"max_collision_events": 0}, "max_collision_events must be an integer >= 1 or None, got 0"),
    ({"max_collision_events": 1.5}, "max_collision_events must be an integer >= 1 or None, got 1.5"),
    ({"collision_info_key": 3}, "collision_info_key must be a string"),
    ({"stats_window_size": 0}, "stats_window_size must be an integer >= 1, got 0"),
    ({"verbose": -1}, "verbose must be an integer >= 0, got -1"),
    ({"tensorboard_log": 3}, "tensorboard_log must be a directory path or None, got 3"),
    ({"policy_kwargs": [("hidden_size", 4)]}, "policy_kwargs must be a dict or None"),
    ({"policy_kwargs": {"hidden_size": 0}}, "hidden_size must be an integer >= 1, got 0"),
    ({"policy_kwargs": {"input_scale": 0}}, "input_scale must be a number > 0, got 0"),
    ({"policy_kwargs": {"input_scale": "a"}}, "input_scale must be a finite number, got 'a'"),
    ({"policy_kwargs": {"threshold": "a"}}, "threshold must be a finite number, got 'a'"),
    ({"policy_kwargs": {"event_window": 0}}, "event_window must be an integer >= 1 or None, got 0"),
    ({"policy_kwargs": {"optimizer_kwargs": 3}}, "optimizer_kwargs must be a dict or None, got 3"),
    ({"policy": "MlpPolicy"}, r"policy must be one of \['LstmCollisionPolicy'\] .* got 'MlpPolicy'"),
    ({"env": BoxActions()}, "env: The algorithm only supports"),
    # Observations it would misread without an error: goal entries after the readings, rescaled cells.
    ({"env": UavGridEnv(goal="random")}, r"env: the learner learns the collision task, .* a goal-mode UavGridEnv"),
    ({"env": UavGridEnv(goal="random", beams=3)}, "env: the learner learns the collision task"),
    ({"env": VecNormalize(UavGridVecEnv(2))}, r"env: VecNormalize\(norm_obs=True\) rescales the observations"),
    # Wrappers that rescale, normalise or stack them.
    ({"env": gym.wrappers.NormalizeObservation(UavGridEnv())}, "env: a wrapper changes the UavGridEnv's observations"),
    ({"env": VecFrameStack(UavGridVecEnv(2), 2)}, r"env: a wrapper changes .* \(8,\), float32\); the learner reads"),
    ({"env": OneReading()}, "observation_space must be a 1D Box of at least one reading and the speed in whole cells"),
    ({"device": "gpu"}, "device must be 'auto' or a torch device such as 'cpu', got 'gpu'"),
]


def test_set_env_names_an_env_that_is_none():
    model = AdverseEventLearner("LstmCollisionPolicy", make_env())
    for bad in (None, "UavGrid-v0"):
        with pytest.raises(ValueError, match=f"env must be a Gymnasium env or an SB3 VecEnv, got {bad!r}"):
            model.set_env(bad)


@pytest.mark.parametrize(("kwargs", "message"), LEARNER_ARGUMENTS)
def test_the_learners_constructor_names_the_bad_argument(kwargs, message):
    kwargs = {"policy": "LstmCollisionPolicy", "env": make_env(), **kwargs}
    with pytest.raises(ValueError, match=message):
        AdverseEventLearner(**kwargs)


@pytest.fixture(scope="module")
def model():
    return AdverseEventLearner("LstmCollisionPolicy", make_env(), seed=0, max_collision_events=2).learn(20_000)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"total_timesteps": -5}, r"total_timesteps must be an integer >= 0 \(env steps\), got -5"),
        ({"total_timesteps": 1.5}, "total_timesteps must be an integer >= 0 .* got 1.5"),
        ({"total_timesteps": "100"}, "total_timesteps must be an integer >= 0 .* got '100'"),
        ({"total_timesteps": 10, "log_interval": 0}, "log_interval must be an integer >= 1, got 0"),
        ({"total_timesteps": 10, "tb_log_name": 3}, "tb_log_name must be a string, got 3"),
        ({"total_timesteps": 10, "progress_bar": "yes"}, "progress_bar must be True or False, got 'yes'"),
        ({"total_timesteps": 10, "reset_num_timesteps": None}, "reset_num_timesteps must be True or False"),
    ],
)
def test_learn_names_the_bad_argument(model, kwargs, message):
    with pytest.raises(ValueError, match=message):
        model.learn(**kwargs)


def test_learn_takes_an_integral_float_budget():
    a = AdverseEventLearner("LstmCollisionPolicy", make_env(), seed=0).learn(300.0)
    assert a.num_timesteps == 300


def test_a_missing_collision_info_key_is_named():
    model = AdverseEventLearner("LstmCollisionPolicy", make_env(), collision_info_key="crash")
    with pytest.raises(ValueError, match="collision_info_key: the env's info has no key 'crash'"):
        model.learn(50)


@pytest.mark.parametrize(
    ("observation", "kwargs", "message"),
    [
        (np.zeros(3), {}, r"observation must have shape \(4,\) or \(n_envs, 4\), got \(3,\)"),
        ("x", {}, r"observation must have shape \(4,\) or \(n_envs, 4\), got \(\)"),
        (np.ones(4), {"deterministic": "yes"}, "deterministic must be True or False, got 'yes'"),
        # A NaN reading was flown forward: NaN passes no threshold, so it read as safe.
        (np.array([1, 1, np.nan, 3], np.float32), {}, "observation must be finite"),
        (
            np.array([[1, 1, 1, 3], [1, 1, 1, 9]]),
            {},
            r"observation\[\.\.\., 3\] must lie in .* 1\.\.3, got \[3\.0, 9\.0\]",
        ),
        (np.array([1, 1, 100, 3]), {}, r"observation\[\.\.\., 2\] must lie in the observation space's 1\.\.20"),
        (
            np.array([5.5, 5, 5, 1]),
            {},
            r"observation\[\.\.\., 0\] must be whole cells \(readings and speed\), got \[5\.5\]",
        ),
    ],
)
def test_predict_names_the_bad_argument(model, observation, kwargs, message):
    with pytest.raises(ValueError, match=message):
        model.predict(observation, **kwargs)


@pytest.mark.parametrize(
    ("state", "described"),
    [((np.zeros((3, 3)),), r"a tuple of 1: shape \(3, 3\)"), (np.zeros((2, 3)), r"an array of shape \(2, 3\)")],
)
def test_predict_names_a_state_of_other_envs_in_reading_mode(state, described):
    env = envs.UavGridEnv(grid=envs.DEFAULT_MAP, speed_control=True, observation="reading")
    model = AdverseEventLearner("LstmCollisionPolicy", env, seed=0, policy_kwargs={"event_window": 3})
    observations = np.array([[5, 1], [6, 2]])
    _, given = model.predict(observations)
    model.predict(observations, state=given)  # the state predict returned is taken
    message = r"state must be None or the state predict returned for these 2 envs, .* shape \(2, 3\); got "
    with pytest.raises(ValueError, match=message + described):
        model.predict(observations, state=state)


def test_predict_names_a_state_of_impossible_readings_and_episode_starts_of_other_envs():
    env = envs.UavGridEnv(grid=envs.DEFAULT_MAP, speed_control=True, observation="reading")
    model = AdverseEventLearner("LstmCollisionPolicy", env, seed=0, policy_kwargs={"event_window": 3})
    observations = np.array([[5, 1], [6, 2]])
    _, state = model.predict(observations)
    with pytest.raises(ValueError, match=r"state must hold readings in 1..20, as the state predict returned does"):
        model.predict(observations, state=(np.full((2, 3), 99.0),))
    with pytest.raises(ValueError, match=r"episode_start must be None or one flag per env \(2\), got shape \(3,\)"):
        model.predict(observations, state=state, episode_start=np.array([True, False, True]))


def test_save_never_replaces_a_read_only_file(model, tmp_path):
    path = tmp_path / "model.zip"
    path.write_bytes(b"keep me")
    path.chmod(0o444)
    with pytest.raises(PermissionError, match="path: .*model.zip is read-only; it was not replaced"):
        model.save(path)
    assert path.read_bytes() == b"keep me" and path.stat().st_mode & 0o777 == 0o444
    assert [p.name for p in tmp_path.iterdir()] == ["model.zip"]  # no temporary file left behind


@pytest.mark.parametrize(
    ("path", "kwargs", "error", "message"),
    [
        (3, {}, ValueError, "path must be a file path or a binary file object, got 3"),
        ("dir", {}, IsADirectoryError, r"path: .*dir\.zip is a directory"),
        ("m.zip", {"overwrite": "yes"}, ValueError, "overwrite must be True or False, got 'yes'"),
    ],
)
def test_save_names_the_bad_argument(model, tmp_path, path, kwargs, error, message):
    (tmp_path / "dir.zip").mkdir()
    path = tmp_path / "dir.zip" if path == "dir" else (tmp_path / path if isinstance(path, str) else path)
    with pytest.raises(error, match=message):
        model.save(path, **kwargs)


def test_load_names_the_path(model, tmp_path):
    from stable_baselines3 import PPO

    with pytest.raises(FileNotFoundError, match=r"path: .*nope.zip does not exist$"):
        AdverseEventLearner.load(tmp_path / "nope.zip")  # not "nope.zip.zip"
    with pytest.raises(IsADirectoryError, match=r"path: .* is a directory; name the saved model's zip file$"):
        AdverseEventLearner.load(tmp_path)
    with pytest.raises(ValueError, match="path must be a file path or a binary file object"):
        AdverseEventLearner.load(3)
    PPO("MlpPolicy", UavGridEnv(), n_steps=64, batch_size=32).save(tmp_path / "ppo.zip")
    with pytest.raises(ValueError, match="ppo.zip is not a saved AdverseEventLearner model .*another algorithm"):
        AdverseEventLearner.load(tmp_path / "ppo.zip")
    model.save(tmp_path / "m.zip")
    for member, damage in (("data", "corrupt data"), ("policy.pth", "PytorchStreamReader")):
        broken = tmp_path / f"broken-{member}.zip"
        with zipfile.ZipFile(tmp_path / "m.zip") as source, zipfile.ZipFile(broken, "w") as out:
            for name in source.namelist():
                data = source.read(name)
                out.writestr(name, data[: len(data) // 2] if name == member else data)
        with pytest.raises(ValueError, match=f"is not a saved AdverseEventLearner model \\({damage}"):
            AdverseEventLearner.load(broken)
    # A bad device is named as such, not blamed on the good file.
    with pytest.raises(ValueError, match="device must be 'auto' or a torch device such as 'cpu', got 'gpu'"):
        AdverseEventLearner.load(tmp_path / "m.zip", device="gpu")
    # So is a bad argument to set on the loaded model, as the constructor names it.
    with pytest.raises(ValueError, match="^learning_rate must be a finite number, got 'x'$"):
        AdverseEventLearner.load(tmp_path / "m.zip", learning_rate="x")
    with pytest.raises(ValueError, match="^train_epochs must be an integer >= 1, got 'x'$"):
        AdverseEventLearner.load(tmp_path / "m.zip", custom_objects={"train_epochs": "x"})
    assert AdverseEventLearner.load(tmp_path / "m.zip", train_epochs=3).train_epochs == 3


def test_save_under_a_file_and_learn_without_an_env_say_so(model, tmp_path):
    (tmp_path / "f").write_text("a file")
    with pytest.raises(NotADirectoryError, match=r"path: .*f/x.zip lies in .*f, which is a file, not a folder"):
        model.save(tmp_path / "f" / "x.zip")
    model.save(tmp_path / "m.zip")
    loaded = AdverseEventLearner.load(tmp_path / "m.zip")
    with pytest.raises(RuntimeError, match=r"learn: the model has no env \(loaded without one\); call set_env"):
        loaded.learn(10)


def test_an_audit_callback_that_cannot_audit_is_named():
    from stable_baselines3 import PPO

    from sb3_adverse import (
        EventClassifierEvalCallback,
        FlightEvalCallback,
        StopTrainingOnCollisionEvents,
        evaluate_event_classifier,
    )

    model = AdverseEventLearner("LstmCollisionPolicy", make_env(), seed=0)

    with pytest.raises(ValueError, match=r"eval_freq must be an integer >= 1 or None \(env steps\), got 0"):
        EventClassifierEvalCallback(eval_freq=0)
    for bad in ("a", 2.5, 0):
        with pytest.raises(ValueError, match=r"max_events must be an integer >= 1 \(collision events\), got"):
            StopTrainingOnCollisionEvents(bad)
    with pytest.raises(ValueError, match="n_maps must be an integer >= 1, got 0"):
        FlightEvalCallback(n_maps=0)
    with pytest.raises(ValueError, match=r"env_kwargs must give the model's spaces .*\{'beams': 3\} gives Box"):
        model.learn(100, callback=FlightEvalCallback(env_kwargs={"beams": 3}))
    assert model.num_timesteps == 0  # refused before a step was learned
    ppo = PPO("MlpPolicy", UavGridEnv(), n_steps=32, batch_size=32, seed=0)
    for callback in (StopTrainingOnCollisionEvents(2), EventClassifierEvalCallback()):
        name = type(callback).__name__
        with pytest.raises(ValueError, match=f"model must be an AdverseEventLearner for {name}, got PPO"):
            ppo.learn(64, callback=callback)
    with pytest.raises(ValueError, match="model must be an AdverseEventLearner or a collision classifier .* got PPO"):
        evaluate_event_classifier(ppo)
    with pytest.raises(ValueError, match=r"window: the cube of max_range=20, max_speed=3, window=6 holds 192,000,000"):
        AdverseEventLearner("LstmCollisionPolicy", UavGridEnv(window=6), seed=0).learn(
            10, callback=EventClassifierEvalCallback()
        )


# -- the shield and GoalSeeker ------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda m: AdverseEventShield(object(), m), "agent must have SB3's predict"),
        (lambda m: AdverseEventShield(m, object()), "learner must be an AdverseEventLearner, got object"),
        (lambda m: AdverseEventShield(m, m, rotation=0), "rotation must be 1 .* or 2 .* got 0"),
        (lambda m: AdverseEventShieldWrapper(make_env(), m, intervention_penalty="a"), "intervention_penalty must be"),
        (lambda m: AdverseEventShieldWrapper("UavGrid-v0", m), "env must be a Gymnasium env"),
        (lambda m: GoalSeeker(m, detour_steps=1.5), "detour_steps must be an integer >= 0 .* got 1.5"),
        (lambda m: GoalSeeker(m, detour_steps="1"), "detour_steps must be an integer >= 0 .* got '1'"),
        (lambda m: GoalSeeker(m, speed_control="yes"), "speed_control must be True or False or None, got 'yes'"),
    ],
)
def test_the_shield_and_goal_seeker_name_the_bad_argument(model, make, message):
    with pytest.raises(ValueError, match=message):
        make(model)


# -- the CLI ------------------------------------------------------------------------------------------------
def run_cli(argv, capsys) -> tuple[int, str]:
    """Run ``main``; return the exit status and what went to stderr."""
    try:
        status = main(argv)
    except SystemExit as error:
        status = error.code
    return status, capsys.readouterr().err


USAGE_ERRORS = [
    (["train", "--timesteps", "0"], "argument --timesteps: must be an integer >= 1, got '0'"),
    (["train", "--events", "0"], "argument --events: must be an integer >= 1, got '0'"),
    (["train", "--eval-every", "0"], "argument --eval-every: must be an integer >= 1, got '0'"),
    (["train", "--eval-freq", "0"], "argument --eval-freq: must be an integer >= 1, got '0'"),
    (["train", "--seed", "-1"], "argument --seed: must be an integer in 0..4294967295, got '-1'"),
    (["train", "--seed", "1.5"], "argument --seed: must be an integer in 0..4294967295, got '1.5'"),
    (
        ["train", "--map", "nomap.txt"],
        "--map: nomap.txt is neither 'default', an ASCII map file nor a map of envs.GOAL_MAPS (pillars, ",
    ),
    (["train", "--map", "bad.txt"], "--map: bad.txt: grid may only contain"),
    (["train", "--out", "folder"], "--out: folder.zip is a directory"),
    (["train", "--out", "taken.zip"], "--out: taken.zip exists; pass --overwrite"),
    (["train", "--out", "locked.zip", "--overwrite"], "--out: locked.zip is read-only; it is not replaced"),
    (["evaluate", "nope.zip"], "MODEL: nope.zip does not exist"),
    (["evaluate", "taken.zip"], "MODEL: taken.zip is not a saved AdverseEventLearner model (not a zip file)\n"),
    (["train", "--sensor-noise", "2"], "--sensor-noise: sensor_noise must be a probability in [0, 1], got 2.0"),
    (["train", "--movers", "700"], "--movers: movers must be at most the 507 free cells at least 3 cells from"),
    (["train", "--out", "model.txt"], "--out must end in .zip (or have no suffix, which gets .zip, as SB3's save)"),
    (["evaluate", "m.zip", "--sensor-noise", "1.5"], "--sensor-noise: sensor_noise must be a probability in [0, 1]"),
    (["evaluate", "folder.zip"], "MODEL: folder.zip is a directory; name the saved model's zip file"),
    (["train", "--tensorboard-log", "taken.zip"], "--tensorboard-log: taken.zip is a file; name a directory"),
    (["train", "--tensorboard-log", "taken.zip/runs"], "--tensorboard-log: cannot write to taken.zip/runs"),
    (["evaluate", "m.zip", "--maps", "0"], "argument --maps: must be an integer >= 1, got '0'"),
    (["evaluate", "m.zip", "--steps", "0"], "argument --steps: must be an integer >= 1, got '0'"),
    (["evaluate", "m.zip", "--map-seed", "-1"], "argument --map-seed: must be an integer >= 0, got '-1'"),
    (["render", "m.zip", "--fps", "0"], "argument --fps: must be an integer >= 1, got '0'"),
    (["render", "m.zip", "--goal", "a", "b"], "sb3-adverse render: error: argument --goal: takes ROW COL (two"),
    (["render", "m.zip", "--start", "-1", "0"], "argument --start: must be an integer >= 0, got '-1'"),
    (["render", "m.zip", "--algo", "sac"], "argument --algo: invalid choice: 'sac'"),
    (["render", "m.zip", "--out", "x.jpg"], "--out must end in one of"),
    (["render", "m.zip", "--algo", "goal_seeker", "--goal", "30", "1"], "--goal: goal must be inside"),
    (["render", "m.zip", "--start", "0", "30"], "--start: start must be inside"),
    (["render", "m.zip", "--out", "taken.png"], "--out: taken.png exists; pass --overwrite"),
    (["frobnicate"], "invalid choice: 'frobnicate'"),
    (["train", "--map", "goal.txt"], "--map: goal.txt marks a goal G; train learns the collision task"),
    (["train", "--map", "binary.txt"], "--map: binary.txt is not a text file (UTF-8)"),
    (["train", "--out", ""], "--out: '' is a directory; name the model's file"),
    (["train", "--out", ".."], "--out: '..' is a directory; name the model's file"),
    (["train", "--out", "models/"], "--out: 'models/' is a directory; name the model's file"),
    (["train", "--out", "dangling.zip"], "--out: dangling.zip is a symbolic link; name the file itself"),
    (["render", "m.zip", "--map", "goal.txt"], "--map: goal.txt marks a goal G, which the learner alone does not"),
    (["render", "m.zip", "--map", "goal.txt", "--map-seed", "3"], "--map-seed: draws a random map, and --map"),
    (["train", "--eval-every", "5"], "--eval-every: audits every N collision events with --events or --thesis"),
    (["train", "--beams", "3", "--thesis"], "--thesis: applies to one beam (the cube's events); --beams 3 has no cube"),
    (["train", "--beams", "5", "--stop-when-perfect"], "--stop-when-perfect: applies to one beam (the cube's events)"),
    (["train", "--beams", "3", "--events", "4", "--eval-every", "2"], "--eval-every: --beams 3 is audited by held-out"),
    (["train", "--beams", "4"], "argument --beams: invalid choice: 4 (choose from 1, 3, 5, 7)"),
    (["train", "--beams", "3", "--eval-every", "1"], "--eval-every: --beams 3 is audited by held-out flights"),
    (["train", "--eval-every", "1"], "--eval-every: audits every N collision events with --events or --thesis"),
    (
        ["train", "--beams", "3", "--map", "open30.txt", "--movers", "600"],
        "--movers: the held-out flights' random maps: movers must be at most the",
    ),
    (["render", "ppo_range10.zip", "--algo", "ppo"], "MODEL was trained on observations in Box(1.0, [10. 10. 10.  3.]"),
]


@pytest.fixture
def cli_dir(tmp_path, monkeypatch, model):
    monkeypatch.chdir(tmp_path)
    model.save("m.zip")
    Path("taken.zip").write_text("someone's")
    Path("taken.png").write_text("someone's")
    Path("locked.zip").write_text("someone's")
    Path("locked.zip").chmod(0o444)
    Path("folder.zip").mkdir()
    Path("bad.txt").write_text("S..\n.x.\n")
    Path("open30.txt").write_text("\n".join(["." * 30] * 30))  # room for 600 movers, unlike a 25 x 25 map
    Path("goal.txt").write_text("#####\n#S..#\n#..G#\n#####\n")
    Path("binary.txt").write_bytes(b"\xff\xfe\x00\x01")
    Path("models").mkdir()
    Path("dangling.zip").symlink_to(tmp_path / "nowhere")
    from stable_baselines3 import PPO

    # Of the shape of the grid's observations, not of their bounds: a sensor of range 10.
    PPO("MlpPolicy", UavGridEnv(max_range=10), n_steps=64, batch_size=32).save("ppo_range10.zip")
    return tmp_path


@pytest.mark.parametrize(("argv", "message"), USAGE_ERRORS)
def test_cli_usage_errors_are_one_line_and_exit_2(cli_dir, capsys, argv, message):
    status, err = run_cli(argv, capsys)
    assert status == 2, err
    assert message in err, err
    assert "Traceback" not in err
    assert [line for line in err.splitlines() if not line.startswith(("usage:", " "))] == [err.splitlines()[-1]]


def test_cli_failures_exit_1_and_keep_the_work(cli_dir, capsys, monkeypatch):
    from sb3_adverse import cli

    # The budget runs out before the requested events: the model is saved, the status and a line say so.
    status, err = run_cli(["train", "--events", "50", "--timesteps", "200", "--out", "short.zip"], capsys)
    assert status == 1 and Path("short.zip").is_file()
    assert re.search(r"--events: learned \d+ of 50 collision events before the budget of 200 env steps ran out", err)
    # Another run created --out meanwhile: it is kept, and this run fails.
    original = cli.AdverseEventLearner.learn

    def learn(self, *args, **kwargs):
        Path("late.zip").write_text("the other run's")
        return original(self, *args, **kwargs)

    monkeypatch.setattr(cli.AdverseEventLearner, "learn", learn)
    status, err = run_cli(["train", "--timesteps", "100", "--out", "late.zip", "--tensorboard-log", ""], capsys)
    assert status == 1 and "created by someone else while this run learned" in err
    assert Path("late.zip").read_text() == "the other run's"


def test_ctrl_c_leaves_the_earlier_model_and_exits_130(cli_dir, capsys, monkeypatch):
    from sb3_adverse import cli

    def learn(self, *args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli.AdverseEventLearner, "learn", learn)
    before = Path("m.zip").read_bytes()
    status, err = run_cli(["train", "--out", "m.zip", "--overwrite", "--tensorboard-log", ""], capsys)
    assert (
        status == 130
        and err.strip() == "sb3-adverse train: interrupted; --out was not written (an earlier file there is intact)"
    )
    assert Path("m.zip").read_bytes() == before


def test_cli_render_never_replaces_a_picture_created_meanwhile(cli_dir, capsys, monkeypatch):
    from sb3_adverse import plotting

    original = plotting.save_flight

    def save_flight(flight, path, **kwargs):
        Path("flight.png").write_text("the other run's")
        return original(flight, path, **kwargs)

    monkeypatch.setattr(plotting, "save_flight", save_flight)
    status, err = run_cli(["render", "m.zip", "--steps", "5"], capsys)
    assert status == 1 and "--out: flight.png was created by someone else while this run worked" in err
    assert Path("flight.png").read_text() == "the other run's"
    assert sorted(p.name for p in cli_dir.iterdir() if p.name.startswith(".")) == []  # no temporary file left


def test_cli_render_gives_a_new_picture_the_umask_mode(cli_dir, capsys):
    old = os.umask(0o022)
    try:
        assert run_cli(["render", "m.zip", "--steps", "5", "--out", "new.png"], capsys)[0] == 0
    finally:
        os.umask(old)
    assert Path("new.png").stat().st_mode & 0o777 == 0o644


def subcommand(name: str) -> argparse.ArgumentParser:
    from sb3_adverse.cli import build_parser

    (commands,) = [a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)]
    return commands.choices[name]


def test_cli_help_shows_defaults_and_version(capsys):
    from importlib.metadata import version

    for command, shown in (("train", "(default: 2000)"), ("evaluate", "(default: 10)"), ("render", "(default: 8)")):
        with pytest.raises(SystemExit) as exit_info:
            main([command, "--help"])
        assert exit_info.value.code == 0
        text = capsys.readouterr().out
        assert shown in text
        for action in subcommand(command)._actions:  # every argument has help text, positionals too
            assert action.help and action.help.strip(), f"{command} {action.option_strings or action.dest}: no help"
    with pytest.raises(SystemExit) as exit_info:
        main(["--version"])
    assert exit_info.value.code == 0 and capsys.readouterr().out.strip() == f"sb3-adverse {version('sb3-adverse')}"


def test_the_command_prints_no_traceback(tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "sb3_adverse.cli", "evaluate", str(tmp_path / "nope.zip")],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])},
    )
    assert result.returncode == 2
    expected = f"sb3-adverse evaluate: error: MODEL: {tmp_path}/nope.zip does not exist"
    assert result.stderr.strip().splitlines() == [expected]


def test_a_schedule_that_turns_non_positive_while_learning_is_named():
    model = AdverseEventLearner(
        "LstmCollisionPolicy", make_env(), learning_rate=lambda progress: 1e-3 if progress > 0.999 else 0.0, seed=0
    )
    with pytest.raises(ValueError, match=r"learning_rate: the schedule gave 0.0 at progress_remaining 0\.9"):
        model.learn(50_000)
