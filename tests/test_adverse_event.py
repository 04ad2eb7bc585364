import io
import json
import zipfile

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback, EvalCallback
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

import envs
from sb3_adverse import (
    THESIS_HYPERPARAMS,
    AdverseEventLearner,
    EventClassifierEvalCallback,
    FlightEvalCallback,
    StopTrainingOnCollisionEvents,
    evaluate_event_classifier,
)

FAST = {"train_epochs": 5, "test_predicted_collisions": 1.0}


def make_env(**kwargs):
    return envs.UavGridEnv(grid=envs.DEFAULT_MAP, speed_control=True, **kwargs)


def learner(env=None, **kwargs):
    return AdverseEventLearner("LstmCollisionPolicy", env or make_env(), seed=0, **{**FAST, **kwargs})


def test_learns_collision_events_and_stores_each_event_once():
    model = learner(max_collision_events=5).learn(50_000)
    assert model.num_collision_events == 5
    assert model.memory.num_collisions == 5
    events = model.memory.events
    assert len(np.unique(events, axis=0)) == len(events) == len(model.memory)
    assert model.num_crashes >= 5
    assert len(model.collision_event_timesteps) == 5 and model.movements_per_event.sum() <= model.num_timesteps


class OutcomeLog(gym.Wrapper):
    """Each step's event (the observation it was taken from), action and ``info["collision"]``, as the env
    reported them: the reference, with no rule restated."""

    def __init__(self, env):
        super().__init__(env)
        self.steps: list[tuple[tuple[int, ...], int, bool]] = []

    def reset(self, **kwargs):
        self.obs, info = self.env.reset(**kwargs)
        return self.obs, info

    def step(self, action):
        before = tuple(int(v) for v in self.obs)
        self.obs, reward, terminated, truncated, info = self.env.step(action)
        self.steps.append((before, int(action), bool(info["collision"])))
        return self.obs, reward, terminated, truncated, info


@pytest.mark.parametrize("world", [{}, {"movers": 4, "sensor_noise": 0.1}])
def test_the_memory_counts_what_the_env_reported_for_every_step(world):
    """Among movers and behind noise the static rule and the outcome differ: the memory holds the outcomes."""
    log = OutcomeLog(make_env(**world))
    model = learner(log, max_collision_events=8).learn(50_000)
    counted: dict[tuple, list[int]] = {}
    for event, action, collided in log.steps:
        counts = counted.setdefault((event, action), [0, 0])
        counts[0] += 1
        counts[1] += collided
    events, actions, flown, collided = model.memory.pairs()
    stored = {(tuple(e), int(a)): [int(f), int(c)] for e, a, f, c in zip(events.tolist(), actions, flown, collided)}
    assert stored == counted and len(log.steps) == model.num_timesteps
    if world:  # the rule "reading <= speed" would have labelled some of these otherwise
        assert model.memory.mixed_outcomes or any(c and a != envs.FORWARD for (_, a), (_, c) in stored.items())


def scalars(run_dir):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    accumulator = EventAccumulator(str(run_dir))
    accumulator.Reload()
    return {tag: [e.value for e in accumulator.Scalars(tag)] for tag in accumulator.Tags()["scalars"]}


def test_tensorboard_runs_carry_the_thesis_keys(tmp_path):
    model = learner(tensorboard_log=str(tmp_path), max_collision_events=3)
    model.learn(50_000, tb_log_name="run", callback=EventClassifierEvalCallback())
    assert (tmp_path / "run_1").is_dir()
    model.max_collision_events = 4
    model.learn(50_000, tb_log_name="run", reset_num_timesteps=False)
    assert not (tmp_path / "run_2").exists()
    model.learn(1, tb_log_name="run")
    assert (tmp_path / "run_2").is_dir()
    logged = scalars(tmp_path / "run_1")
    assert logged["rollout/collision_events"] == [1, 2, 3, 4]
    assert logged["train/dataset_collisions"] == [1, 2, 3, 4]
    assert len(logged["eval/accuracy"]) == 3 and all(0 <= a <= 1 for a in logged["eval/accuracy"])
    for key in ("train/loss", "train/dataset_size", "rollout/movements_per_event", "rollout/total_movements"):
        assert len(logged[key]) == 4
    assert "time/fps" in logged and "rollout/ep_len_mean" in logged
    assert model._n_updates == 4 * FAST["train_epochs"]


def test_same_seed_same_weights_and_memory():
    a = learner(max_collision_events=4).learn(50_000)
    b = learner(max_collision_events=4).learn(50_000)
    for pa, pb in zip(a.policy.parameters(), b.policy.parameters()):
        assert th.equal(pa, pb)
    assert np.array_equal(a.memory.events, b.memory.events)
    assert a.num_timesteps == b.num_timesteps


def test_save_load_round_trip_and_learning_continues(tmp_path):
    model = learner(max_collision_events=3).learn(50_000)
    path = tmp_path / "model.zip"
    model.save(path)
    loaded = AdverseEventLearner.load(path, env=make_env())
    assert np.array_equal(loaded.memory.events, model.memory.events)
    assert np.array_equal(loaded.memory.labels, model.memory.labels)
    cube, _ = envs.event_space()
    assert np.array_equal(loaded.predict_collision(cube), model.predict_collision(cube))
    obs = cube[:50].astype(np.float32)
    assert np.array_equal(loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])
    assert loaded.num_collision_events == 3
    loaded.max_collision_events = 5
    loaded.learn(50_000, reset_num_timesteps=False)
    assert loaded.num_collision_events == 5 and len(loaded.memory) > len(model.memory)


def test_load_errors_name_the_argument(tmp_path):
    model = learner(max_collision_events=1).learn(50_000)
    path = tmp_path / "model.zip"
    model.save(path)
    with pytest.raises(ValueError, match="env: its spaces differ"):
        AdverseEventLearner.load(path, env=envs.UavGridEnv(max_range=10))
    corrupt = tmp_path / "corrupt.zip"
    corrupt.write_bytes(path.read_bytes()[:200])
    with pytest.raises(ValueError, match="path: .* is not a saved AdverseEventLearner model"):
        AdverseEventLearner.load(corrupt)
    other = tmp_path / "other.zip"
    with zipfile.ZipFile(other, "w") as archive:
        archive.writestr("readme.txt", "hello")
    with pytest.raises(ValueError, match="path: .* is not a saved AdverseEventLearner model"):
        AdverseEventLearner.load(other)


def test_an_interrupted_save_leaves_the_previous_file(tmp_path, monkeypatch):
    model = learner(max_collision_events=1).learn(50_000)
    path = tmp_path / "model.zip"
    model.save(path)
    before = path.read_bytes()

    def broken(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr("stable_baselines3.common.base_class.save_to_zip_file", broken)
    with pytest.raises(KeyboardInterrupt):
        model.save(path)
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["model.zip"]


def test_predict_shapes_single_and_vectorized():
    model = learner(max_collision_events=2).learn(50_000)
    obs, _ = make_env().reset(seed=0)
    action, state = model.predict(obs, deterministic=True)
    assert action.shape == () and state is None
    vec = VecMonitor(envs.UavGridVecEnv(4, grid=envs.DEFAULT_MAP, speed_control=True))
    actions, _ = model.predict(vec.reset(), deterministic=True)
    assert actions.shape == (4,)
    danger = model.predict_collision(np.array([[5, 5, 1, 3], [20, 20, 20, 1]])) >= 0.5
    expected = np.where(danger, 2, 0)
    assert (
        model.predict(np.array([[5, 5, 1, 3], [20, 20, 20, 1]], dtype=np.float32), deterministic=True)[0].tolist()
        == expected.tolist()
    )


def test_reading_observations_keep_the_window_in_the_state():
    env = make_env(observation="reading")
    model = learner(env, policy_kwargs={"event_window": 3}, max_collision_events=2).learn(50_000)
    assert model.memory.event_size == 4
    window_model = learner(max_collision_events=2).learn(50_000)
    window_model.policy.load_state_dict(model.policy.state_dict())
    reading_env, window_env = make_env(observation="reading"), make_env()
    obs_r, _ = reading_env.reset(seed=1)
    obs_w, _ = window_env.reset(seed=1)
    state, start = None, np.array([True])
    rng = np.random.default_rng(0)
    for _ in range(30):
        action_r, state = model.predict(obs_r, state=state, episode_start=start, deterministic=True)
        action_w, _ = window_model.predict(obs_w, deterministic=True)
        assert int(action_r) == int(action_w)
        assert state[0].shape == (1, 3) and state[0][0].tolist() == obs_w[:3].tolist()
        action = int(rng.integers(0, 3))
        obs_r, _, term, trunc, _ = reading_env.step(action)
        obs_w, _, _, _, _ = window_env.step(action)
        start = np.array([term or trunc])
        if term or trunc:
            obs_r, _ = reading_env.reset()
            obs_w, _ = window_env.reset()


def test_the_batched_env_learns_exactly_as_a_dummy_vec_env_of_single_envs():
    def learned(vec):
        return AdverseEventLearner("LstmCollisionPolicy", vec, seed=0, max_collision_events=6, **FAST).learn(50_000)

    kwargs = {"grid": envs.DEFAULT_MAP, "speed_control": True, "max_episode_steps": 200}
    batched = learned(VecMonitor(envs.UavGridVecEnv(8, **kwargs)))
    singles = learned(VecMonitor(DummyVecEnv([lambda: envs.UavGridEnv(**kwargs)] * 8)))
    assert batched.num_collision_events >= 6 and batched.num_timesteps == singles.num_timesteps
    assert batched.num_collision_events == singles.num_collision_events
    assert len(batched.ep_info_buffer) > 0
    assert [(e["r"], e["l"]) for e in batched.ep_info_buffer] == [(e["r"], e["l"]) for e in singles.ep_info_buffer]
    for name, weights in batched.policy.state_dict().items():
        assert th.equal(weights, singles.policy.state_dict()[name]), name


def test_sb3_callbacks_progress_bar_and_evaluate_policy(tmp_path):
    model = learner(max_collision_events=3)
    eval_env = DummyVecEnv([make_env])
    callbacks = CallbackList(
        [
            CheckpointCallback(save_freq=20, save_path=str(tmp_path), name_prefix="ckpt"),
            EvalCallback(eval_env, eval_freq=30, n_eval_episodes=2, log_path=str(tmp_path / "eval"), verbose=0),
            EventClassifierEvalCallback(),
        ]
    )
    model.learn(5_000, callback=callbacks, progress_bar=True)
    assert any(p.name.startswith("ckpt") for p in tmp_path.iterdir())
    evaluation = callbacks.callbacks[1]
    assert evaluation.evaluations_timesteps == list(range(30, model.num_timesteps + 1, 30)) != []
    assert np.shape(evaluation.evaluations_results) == (len(evaluation.evaluations_timesteps), 2)
    assert np.load(tmp_path / "eval" / "evaluations.npz")["timesteps"].tolist() == evaluation.evaluations_timesteps
    # evaluate_policy's returns are those of the learner's greedy flights, episode by episode.
    episode_returns, _ = evaluate_policy(
        model, make_env(max_episode_steps=50), n_eval_episodes=2, return_episode_rewards=True
    )
    env, returns = make_env(max_episode_steps=50), []
    obs, _ = env.reset()
    state, start, total = None, np.ones(1, dtype=bool), 0.0
    while len(returns) < 2:
        action, state = model.predict(obs, state, start, deterministic=True)
        obs, reward, terminated, truncated, _ = env.step(int(action))
        total += reward
        start = np.array([terminated or truncated])
        if terminated or truncated:
            returns.append(total)
            total = 0.0
            obs, _ = env.reset()
    assert episode_returns == pytest.approx(returns)
    history = callbacks.callbacks[2].history
    assert [row["collision_events"] for row in history] == list(range(1, model.num_collision_events + 1))


def test_stop_callback_and_cube_audit():
    audit = EventClassifierEvalCallback(eval_every=2)
    model = learner().learn(100_000, callback=[StopTrainingOnCollisionEvents(4), audit])
    assert model.num_collision_events == 4
    assert [row["collision_events"] for row in audit.history] == [2, 4]
    metrics = evaluate_event_classifier(model)
    assert metrics.total == 24_000 and metrics.tp + metrics.fn == 2_400
    assert audit.history[-1]["misclassified"] == metrics.misclassified


def test_a_callback_that_stops_learning_leaves_the_learner_in_step_with_the_env():
    class StopAtTheFirstCrash(BaseCallback):
        def _on_step(self) -> bool:
            self.seen = self.locals["new_obs"].copy()
            return not any(info["collision"] for info in self.locals["infos"])

    stop = StopAtTheFirstCrash()
    model = learner().learn(5_000, callback=stop)
    assert model.num_crashes == 1 and model.num_collision_events == 0  # the stopping step is not learned from
    flown = int(model.memory.pairs()[2].sum())
    assert flown == model.num_timesteps - 1  # as SB3's buffers, the memory drops the step the callback stopped
    assert np.array_equal(model._last_obs, stop.seen) and model._last_episode_starts.tolist() == [True]
    model.learn(500, reset_num_timesteps=False)  # goes on from the env's observation after the crash
    assert int(model.memory.pairs()[2].sum()) == flown + 500


def test_thesis_hyperparams_build_the_thesis_model():
    model = AdverseEventLearner("LstmCollisionPolicy", make_env(), **THESIS_HYPERPARAMS)
    assert model.policy.input_encoding == "thesis" and model.policy.hidden_size == 10
    assert model.train_epochs == 100 and model.max_collision_events == 100
    assert model.policy.optimizer.param_groups[0]["lr"] == 1e-3


@pytest.mark.parametrize(
    "kwargs,message",
    [
        ({"train_epochs": 0}, "train_epochs"),
        ({"class_weight": "inverse"}, "class_weight"),
        ({"test_predicted_collisions": 2.0}, "test_predicted_collisions"),
        ({"random_action_probs": (0.5, 0.5)}, "random_action_probs"),
        ({"policy_kwargs": {"input_encoding": "bits"}}, "input_encoding must be one of"),
    ],
)
def test_bad_arguments(kwargs, message):
    with pytest.raises(ValueError, match=message):
        AdverseEventLearner("LstmCollisionPolicy", make_env(), **kwargs)


def test_memory_refuses_a_duplicate():
    model = learner(max_collision_events=1).learn(50_000)
    with pytest.raises(ValueError, match="already in the memory"):
        model.memory.add(model.memory.events[0], False)
    buffer = io.BytesIO()
    model.save(buffer)
    buffer.seek(0)
    loaded = AdverseEventLearner.load(buffer)  # saved to a buffer, the memory comes back whole
    assert np.array_equal(loaded.memory.events, model.memory.events) and len(loaded.memory) == len(model.memory)
    with pytest.raises(ValueError, match="already in the memory"):
        loaded.memory.add(model.memory.events[0], False)


def test_warns_when_the_speed_schedule_has_no_speed_actions(tmp_path):
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the defaults on the registered env's defaults: no warning
        AdverseEventLearner("LstmCollisionPolicy", "UavGrid-v0")
    with pytest.warns(UserWarning, match="speed_schedule needs the speed actions") as caught:
        model = AdverseEventLearner("LstmCollisionPolicy", envs.UavGridEnv(), speed_schedule=(1, 2))
    assert [w.filename for w in caught] == [__file__]  # the line that built it, not the library's
    model.save(tmp_path / "model.zip")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # said once, when it was built: not again at each load
        AdverseEventLearner.load(tmp_path / "model.zip")


class EpisodeSpeeds(BaseCallback):
    """The speed of each episode's last step while learning (the speed it was flown at)."""

    def __init__(self) -> None:
        super().__init__()
        self.speeds: list[int] = []

    def _on_step(self) -> bool:
        speed = self.model.policy.window  # the speed follows the forward window in an observation
        for i in np.flatnonzero(self.locals["dones"]):
            self.speeds.append(int(self.locals["obs"][i, speed]))
        return True


@pytest.mark.parametrize(("schedule", "speeds"), [(True, [1, 2, 3, 1, 2, 3]), ((1, 1, 3), [1, 1, 3, 1, 1, 3])])
def test_the_speed_schedule_flies_each_episode_at_its_speed(schedule, speeds, tmp_path):
    # Short episodes end by truncation: the 8 rotations, up to 2 speed changes, then 20 steps at that speed.
    env = envs.UavGridEnv(grid=envs.DEFAULT_MAP, speed_control=True, max_episode_steps=30)
    model = AdverseEventLearner("LstmCollisionPolicy", env, speed_schedule=schedule, train_epochs=1, seed=0)
    callback = EpisodeSpeeds()
    model.learn(600, callback=callback)
    assert callback.speeds[:6] == speeds
    model.save(tmp_path / "model.zip")
    assert AdverseEventLearner.load(tmp_path / "model.zip").speed_schedule == schedule


def test_test_decay_spends_fewer_crashes_on_confirmed_predictions(tmp_path):
    def run(decay: float) -> AdverseEventLearner:
        # Few epochs keep it fast; the halving and the saving in crashes do not depend on them.
        return AdverseEventLearner("LstmCollisionPolicy", make_env(), seed=0, train_epochs=5, test_decay=decay).learn(
            800
        )

    constant, decaying = run(1.0), run(0.5)
    assert constant.test_probability == 0.1
    # Each confirmed test halves the probability and a refuted one resets it, so it is 0.1 / 2**k.
    k = np.log2(0.1 / decaying.test_probability)
    assert k >= 1 and k == pytest.approx(round(k))
    assert decaying.num_crashes < constant.num_crashes
    decaying.save(tmp_path / "decaying.zip")
    loaded = AdverseEventLearner.load(tmp_path / "decaying.zip")
    assert (loaded.test_probability, loaded.test_decay) == (decaying.test_probability, 0.5)
    with pytest.raises(ValueError, match="test_decay must be in"):
        AdverseEventLearner("LstmCollisionPolicy", make_env(), test_decay=1.5)


def test_a_model_saved_before_test_decay_existed_loads_with_its_own_probability(tmp_path):
    model = learner(test_predicted_collisions=0.3, max_collision_events=1).learn(50_000)
    model.save(tmp_path / "new.zip")
    with zipfile.ZipFile(tmp_path / "new.zip") as archive:
        files = {name: archive.read(name) for name in archive.namelist()}
    data = json.loads(files["data"])
    del data["test_probability"], data["test_decay"]
    files["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(tmp_path / "old.zip", "w") as archive:
        for name, content in files.items():
            archive.writestr(name, content)
    old = AdverseEventLearner.load(tmp_path / "old.zip")
    assert (old.test_probability, old.test_decay) == (0.3, 1.0)


def test_a_learning_rate_schedule_advances_with_the_timesteps():
    model = learner(learning_rate=lambda progress: 1e-2 * progress, max_collision_events=4)
    used, train = [], model.train

    def recording_train():
        train()
        used.append((model.num_timesteps, model.policy.optimizer.param_groups[0]["lr"]))

    model.train = recording_train
    total = 2_000
    model.learn(total)
    assert len(used) >= 2
    for timesteps, lr in used:
        assert lr == pytest.approx(1e-2 * (1 - timesteps / total))
    assert all(b[1] < a[1] for a, b in zip(used, used[1:]))


def test_the_optimizer_state_is_saved_and_a_zip_saved_without_it_still_loads(tmp_path):
    model = learner(max_collision_events=2).learn(50_000)
    model.save(tmp_path / "model.zip")
    with zipfile.ZipFile(tmp_path / "model.zip") as archive:
        files = {name: archive.read(name) for name in archive.namelist()}
    assert "policy.optimizer.pth" in files
    loaded = AdverseEventLearner.load(tmp_path / "model.zip")
    saved_state, loaded_state = model.policy.optimizer.state_dict(), loaded.policy.optimizer.state_dict()
    assert saved_state["param_groups"] == loaded_state["param_groups"]
    for key, moments in saved_state["state"].items():
        assert moments["step"] == loaded_state["state"][key]["step"] > 0
        assert th.equal(moments["exp_avg"], loaded_state["state"][key]["exp_avg"])
        assert th.equal(moments["exp_avg_sq"], loaded_state["state"][key]["exp_avg_sq"])
    # A zip as the code before this change wrote it: the policy's weights and no optimizer.
    del files["policy.optimizer.pth"]
    with zipfile.ZipFile(tmp_path / "old.zip", "w") as archive:
        for name, content in files.items():
            archive.writestr(name, content)
    with pytest.warns(UserWarning, match="saved without its optimizer state"):
        old = AdverseEventLearner.load(tmp_path / "old.zip", env=make_env())
    cube, _ = envs.event_space()
    assert np.array_equal(old.predict_collision(cube), model.predict_collision(cube))
    assert old.policy.optimizer.state_dict()["state"] == {}
    old.max_collision_events = 3
    assert old.learn(50_000, reset_num_timesteps=False).num_collision_events == 3
    # Outside load, a parameter dict without the optimizer is refused, as in SB3.
    with pytest.raises(ValueError, match="Names of parameters do not match"):
        model.set_parameters({"policy": model.policy.state_dict()})


def test_the_policy_moves_at_random_with_the_learners_random_action_probs(tmp_path):
    model = learner(random_action_probs=(1.0, 0.0, 0.0), max_collision_events=1).learn(50_000)
    assert model.policy.random_action_probs == (1.0, 0.0, 0.0)
    with th.no_grad():
        model.policy.head.bias.fill_(-100.0)  # every event is safe
    safe = np.tile([[5, 5, 5, 1]], (100, 1)).astype(np.float32)
    assert set(model.predict(safe)[0].tolist()) == {0}
    model.save(tmp_path / "model.zip")
    assert AdverseEventLearner.load(tmp_path / "model.zip").policy.random_action_probs == (1.0, 0.0, 0.0)
    model.policy.save(tmp_path / "policy.pth")
    assert type(model.policy).load(tmp_path / "policy.pth").random_action_probs == (1.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="policy_kwargs: give random_action_probs to the learner"):
        learner(policy_kwargs={"random_action_probs": (1.0, 0.0, 0.0)})


def test_collision_events_are_timed_over_every_learn_call_when_num_timesteps_begins_again(tmp_path, zip_saved_before):
    model = learner(env=make_env(movers=2))
    model.learn(2_000)
    first = len(model.collision_event_timesteps)
    model.learn(2_000)  # reset_num_timesteps=True: num_timesteps begins again, the movements go on
    assert model.num_timesteps == 2_000 and model.total_movements == 4_000
    assert len(model.collision_event_timesteps) > first and first > 0
    assert (model.movements_per_event > 0).all()
    assert model.collision_event_timesteps[first] > 2_000
    model.save(tmp_path / "model.zip")
    loaded = AdverseEventLearner.load(tmp_path / "model.zip")
    assert loaded.total_movements == 4_000 and loaded.num_timesteps == 2_000
    # A zip saved before the model counted them: at least its steps and its last event's.
    assert zip_saved_before(tmp_path / "model.zip", tmp_path / "old.zip", "total_movements")
    old = AdverseEventLearner.load(tmp_path / "old.zip")
    assert old.total_movements == model.collision_event_timesteps[-1] > old.num_timesteps


def test_a_model_without_a_seed_repeats_under_a_global_seed_as_sb3s_do():
    from stable_baselines3.common.utils import set_random_seed

    def run() -> dict[str, th.Tensor]:
        set_random_seed(3)
        return AdverseEventLearner("LstmCollisionPolicy", make_env(), **FAST).learn(1_500).policy.state_dict()

    a, b = run(), run()
    assert all(th.equal(a[k], b[k]) for k in a)


def test_set_random_seed_repeats_a_model_built_with_that_seed():
    reference = learner(max_collision_events=4)
    initial = {k: v.clone() for k, v in reference.policy.state_dict().items()}
    reference.learn(50_000)
    other = AdverseEventLearner("LstmCollisionPolicy", make_env(), seed=1, max_collision_events=4, **FAST)
    other.policy.load_state_dict(initial)  # the seed also drew the initial weights, before set_random_seed
    other.set_random_seed(0)
    other.learn(50_000)
    for pa, pb in zip(reference.policy.parameters(), other.policy.parameters()):
        assert th.equal(pa, pb)
    assert np.array_equal(reference.memory.events, other.memory.events)
    assert np.array_equal(reference.memory.labels, other.memory.labels)
    assert (reference.num_timesteps, reference.num_crashes) == (other.num_timesteps, other.num_crashes)


def test_log_interval_counts_training_phases_with_many_envs():
    vec = envs.UavGridVecEnv(8, grid=envs.DEFAULT_MAP, speed_control=True)
    model = AdverseEventLearner("LstmCollisionPolicy", vec, seed=0, max_collision_events=20, **FAST)
    counts = {"train": 0, "dump": 0, "events": []}
    train, dump_logs = model.train, model.dump_logs

    def counting_train():
        train()
        counts["train"] += 1
        counts["events"].append(model.num_collision_events)

    def counting_dump():
        dump_logs()
        counts["dump"] += 1

    model.train, model.dump_logs = counting_train, counting_dump
    model.learn(50_000, log_interval=5)
    # Some phases learned several events at once (the case a test of the event count with % got wrong).
    assert len(counts["events"]) < counts["events"][-1]
    assert counts["dump"] == -(-counts["train"] // 5)
    assert counts["train"] % 5 != 0  # so the last write is the one at the end of learn


def test_a_learn_call_that_learns_no_event_still_writes_its_run_once(tmp_path):
    from stable_baselines3.common.logger import configure

    # The project's defaults: the cube is right after 10 events, and the decayed tests find no more here.
    model = AdverseEventLearner("LstmCollisionPolicy", make_env(), seed=0, max_collision_events=10).learn(50_000)
    model.max_collision_events = None
    crashes = model.num_crashes
    for steps in (0, 3_000):
        model.set_logger(configure(str(tmp_path / str(steps)), ["json"]))
        events = model.num_collision_events
        model.learn(steps, reset_num_timesteps=False)
        rows = [json.loads(line) for line in (tmp_path / str(steps) / "progress.json").read_text().splitlines()]
        if steps == 0:
            assert rows == []  # a call of no step writes nothing
            continue
        assert model.num_collision_events == events  # the classifier is right: no new event
        assert len(rows) == 1 and "train/loss" not in rows[0]
        assert rows[0]["time/total_timesteps"] == model.num_timesteps
        assert rows[0]["rollout/total_movements"] == model.total_movements
        assert rows[0]["rollout/crashes"] == model.num_crashes >= crashes
        assert rows[0]["rollout/ep_len_mean"] > 0


def test_stop_callback_counts_from_its_own_start_after_load(tmp_path):
    model = learner(max_collision_events=3).learn(50_000)
    model.save(tmp_path / "model.zip")
    loaded = AdverseEventLearner.load(tmp_path / "model.zip", env=make_env(), max_collision_events=None)
    stop = StopTrainingOnCollisionEvents(4)
    loaded.learn(50_000, callback=stop, reset_num_timesteps=False)
    assert loaded.num_collision_events == 3 + 4 and stop.events_at_start == 3


@pytest.mark.parametrize("n_envs", [1, 8])
def test_cube_audit_every_eval_freq_env_steps(n_envs):
    vec = envs.UavGridVecEnv(n_envs, grid=envs.DEFAULT_MAP, speed_control=True)
    audit = EventClassifierEvalCallback(eval_every=None, eval_freq=400)
    model = AdverseEventLearner("LstmCollisionPolicy", vec, seed=0, **FAST).learn(2_000, callback=audit)
    timesteps = [row["timesteps"] for row in audit.history]
    assert [t // 400 for t in timesteps] == [1, 2, 3, 4, 5]
    assert all(0 <= t - k * 400 < n_envs for k, t in enumerate(timesteps, 1))
    crashes = [row["crashes"] for row in audit.history]
    assert crashes == sorted(crashes) and crashes[-1] == model.num_crashes
    assert all(row["collision_events"] <= model.num_collision_events for row in audit.history)


def test_cube_audit_on_both_schedules():
    audit = EventClassifierEvalCallback(eval_every=2, eval_freq=50)
    model = learner(max_collision_events=4).learn(50_000, callback=audit)
    by_steps = [row for row in audit.history if row["timesteps"] % 50 == 0]
    assert len(by_steps) == model.num_timesteps // 50
    # The event audits come right after collision events 2 and 4 (one row where both schedules meet).
    audited = [(row["collision_events"], row["timesteps"]) for row in audit.history]
    after_events = [(k, model.collision_event_timesteps[k - 1]) for k in (2, 4)]
    assert all(row in audited for row in after_events)
    assert [row for row in audited if row[1] % 50 != 0] == [row for row in after_events if row[1] % 50 != 0]


@pytest.mark.parametrize(
    "kwargs,message",
    [
        ({"eval_every": None}, "eval_every and eval_freq are both None"),
        ({"eval_every": 0}, r"eval_every must be an integer >= 1 or None \(collision events\), got 0"),
        ({"eval_freq": 0}, r"eval_freq must be an integer >= 1 or None \(env steps\), got 0"),
        ({"eval_freq": 2.5}, "eval_freq must be an integer >= 1 or None .* got 2.5"),
        ({"eval_freq": "a"}, "eval_freq must be an integer >= 1 or None .* got 'a'"),
    ],
)
def test_cube_audit_bad_arguments(kwargs, message):
    with pytest.raises(ValueError, match=message):
        EventClassifierEvalCallback(**kwargs)


FLIGHTS = {"n_maps": 2, "steps": 50}


@pytest.mark.parametrize("n_envs", [1, 8])
def test_flight_audit_every_eval_freq_env_steps_in_the_models_world(n_envs):
    world = {"beams": 3, "movers": 2}
    vec = envs.UavGridVecEnv(n_envs, grid=envs.DEFAULT_MAP, speed_control=True, **world)
    audit = FlightEvalCallback(eval_freq=400, env_kwargs={"movers": 2}, **FLIGHTS)
    model = AdverseEventLearner("LstmCollisionPolicy", vec, seed=0, **FAST).learn(1_200, callback=audit)
    timesteps = [row["timesteps"] for row in audit.history]
    assert [t // 400 for t in timesteps] == [1, 2, 3]
    assert all(0 <= t - k * 400 < n_envs for k, t in enumerate(timesteps, 1))
    assert all(row["flights"] == 2 and row["steps"] == 100 for row in audit.history)
    crashes = [row["crashes"] for row in audit.history]
    assert crashes == sorted(crashes) and crashes[-1] <= model.num_crashes
    # The last audit, at the last step, flew the model as it ends: its flights again give the same figures.
    from sb3_adverse.flights import env_kwargs_for, evaluate_flights

    assert timesteps[-1] == model.num_timesteps
    again = evaluate_flights(model, 2, 10_000, 50, 0, env_kwargs=env_kwargs_for(model) | {"movers": 2}).as_dict()
    assert again == {name: audit.history[-1][name] for name in again}
    assert audit.audit_seconds > 0


def test_the_flight_audit_does_not_disturb_the_learner():
    def run(callback):
        env = make_env(beams=3, movers=3)
        return AdverseEventLearner("LstmCollisionPolicy", env, seed=4, **FAST).learn(1_500, callback=callback)

    plain, audited = run(None), run(FlightEvalCallback(eval_freq=250, **FLIGHTS))
    assert plain.num_crashes > 0
    assert (plain.num_timesteps, plain.num_crashes, plain.num_collision_events) == (
        audited.num_timesteps,
        audited.num_crashes,
        audited.num_collision_events,
    )
    for name, value in plain.policy.state_dict().items():
        assert th.equal(value, audited.policy.state_dict()[name]), name
    for mine, theirs in zip(plain.memory.pairs(), audited.memory.pairs()):
        np.testing.assert_array_equal(mine, theirs)


def steps_and_values(run_dir, tag):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    accumulator = EventAccumulator(str(run_dir))
    accumulator.Reload()
    return [(e.step, pytest.approx(e.value)) for e in accumulator.Scalars(tag)]


@pytest.mark.parametrize("log_interval", [1, 3])
def test_every_audit_is_written_at_its_own_step_and_the_learners_log_as_it_was(tmp_path, log_interval):
    """Audits made between collision events are each written at once, at their step (not at the learner's next
    dump, which a later audit would overwrite), and the learner's own log keeps its ``log_interval``."""
    flights = FlightEvalCallback(eval_freq=200, **FLIGHTS)
    cube = EventClassifierEvalCallback(eval_every=None, eval_freq=250)
    runs = {}
    for name, callback in (("plain", None), ("audited", [flights, cube])):
        model = AdverseEventLearner("LstmCollisionPolicy", make_env(), seed=0, tensorboard_log=str(tmp_path), **FAST)
        model.learn(1_000, callback=callback, tb_log_name=name, log_interval=log_interval)
        runs[name] = tmp_path / f"{name}_1"
    for tag in ("collisions_per_1000_steps", "forward_fraction"):
        written = steps_and_values(runs["audited"], f"eval/{tag}")
        assert written == [(row["timesteps"], pytest.approx(row[tag])) for row in flights.history]
    assert [step for step, _ in written] == [200, 400, 600, 800, 1000]
    accuracy = steps_and_values(runs["audited"], "eval/accuracy")
    assert accuracy == [(row["timesteps"], pytest.approx(row["accuracy"])) for row in cube.history]
    assert steps_and_values(runs["audited"], "train/loss") == steps_and_values(runs["plain"], "train/loss")


@pytest.mark.parametrize(
    "kwargs,message",
    [
        ({"eval_freq": 0}, "eval_freq must be an integer >= 1, got 0"),
        ({"n_maps": 0}, "n_maps must be an integer >= 1, got 0"),
        ({"steps": 1.5}, "steps must be an integer >= 1, got 1.5"),
        ({"map_seed": -1}, "map_seed must be an integer >= 0, got -1"),
        ({"seed": None}, "seed must be an integer >= 0, got None"),
        ({"env_kwargs": "movers"}, "env_kwargs must be a dict of UavGridEnv arguments or None, got 'movers'"),
    ],
)
def test_flight_audit_bad_arguments(kwargs, message):
    with pytest.raises(ValueError, match=message):
        FlightEvalCallback(**kwargs)


@pytest.mark.parametrize(
    "env_kwargs,message",
    [
        (
            {"beams": 1},
            r"env_kwargs must give the model's spaces \(Box\(1.0, \[20. 20. 20.  3. 20. 20. 20. 20. 20. 20.\]",
        ),
        ({"speed_control": False}, r"\{'speed_control': False\} gives Box\(.*\), Discrete\(3\)"),
        ({"movers": -1}, r"env_kwargs: the held-out flights' maps: movers must be an integer >= 0 \(random movers"),
        ({"nope": 1}, "env_kwargs: .*unexpected keyword argument 'nope'"),
        # Room for 600 movers on an empty map, not on the flights' own: refused on those, before learning.
        ({"movers": 600}, "env_kwargs: the held-out flights' maps: movers must be at most the .* free cells"),
    ],
)
def test_the_flight_audit_refuses_a_world_the_model_cannot_fly_before_learning(env_kwargs, message):
    model = learner(make_env(beams=3))
    with pytest.raises(ValueError, match=message):
        model.learn(1_000, callback=FlightEvalCallback(env_kwargs=env_kwargs))
    assert model.num_timesteps == 0 and len(model.memory) == 0


def test_an_audit_row_in_csv_and_json_names_its_step(tmp_path):
    """CSV, JSON and stdout keep no step of their own: each audit's row carries ``time/total_timesteps``."""
    from stable_baselines3.common.logger import configure

    model = learner()
    model.set_logger(configure(str(tmp_path), ["csv", "json"]))
    audit = FlightEvalCallback(eval_freq=300, **FLIGHTS)
    model.learn(900, callback=audit, log_interval=100)  # the learner's own log only at the end
    rows = [json.loads(line) for line in (tmp_path / "progress.json").read_text().splitlines()]
    audits = [r for r in rows if "eval/forward_fraction" in r]
    assert [r["time/total_timesteps"] for r in audits] == [300, 600, 900]
    assert [r["eval/forward_fraction"] for r in audits] == pytest.approx([r["forward_fraction"] for r in audit.history])
    assert rows[-1]["time/total_timesteps"] == 900 and "train/loss" in rows[-1]
    assert "time/total_timesteps" in (tmp_path / "progress.csv").read_text().splitlines()[0]


def test_a_pure_rl_baseline_carries_the_flight_audit_too():
    from stable_baselines3 import PPO

    ppo = PPO("MlpPolicy", make_env(), n_steps=128, batch_size=64, n_epochs=1, seed=0)
    with pytest.raises(ValueError, match=r"env_kwargs must give the model's spaces .* Discrete\(3\)"):
        ppo.learn(128, callback=FlightEvalCallback())  # a static world of three actions, PPO's has five
    audit = FlightEvalCallback(eval_freq=128, env_kwargs={"speed_control": True}, **FLIGHTS)
    ppo.learn(256, callback=audit)
    assert [row["timesteps"] for row in audit.history] == [128, 256]
    assert all(row["crashes"] is None and row["steps"] == 100 for row in audit.history)


def test_the_progress_bar_prints_a_pure_rl_baselines_audits_without_the_learners_counts(capsys):
    from stable_baselines3 import PPO

    from sb3_adverse.callbacks import LearningProgressBar

    ppo = PPO("MlpPolicy", make_env(), n_steps=128, batch_size=64, n_epochs=1, seed=0)
    audit = FlightEvalCallback(eval_freq=128, env_kwargs={"speed_control": True}, **FLIGHTS)
    ppo.learn(256, callback=[audit, LearningProgressBar(audit)])
    lines = [line for line in capsys.readouterr().out.splitlines() if line.startswith("steps")]
    assert [line.split(" | ")[0] for line in lines] == ["steps     128", "steps     256"]
    assert all("events" not in line and "crashes" not in line for line in lines)
    assert all(line.split(" | ")[1] == audit.describe(row) for line, row in zip(lines, audit.history))
    with pytest.raises(ValueError, match="total_events: counts the learner's collision events, and PPO has none"):
        ppo.learn(128, callback=LearningProgressBar(audit, total_events=3))


def test_the_cube_audit_says_it_is_an_oracle():
    doc = " ".join(EventClassifierEvalCallback.__doc__.split())
    assert "it reads the cube's true labels, which the learner never sees" in doc
    assert "it becomes an oracle" in doc and "never use that in a run whose cost (crashes, steps) is reported" in doc


def test_the_learner_reads_no_rule_no_cube_and_no_oracle():
    """The learner's modules import from ``envs`` only its checks, its action constants and the number of
    headings, and a learner flies and learns with the cube, the collision rule, the oracle and the scoring
    made to raise: what it knows of collisions comes from ``info["collision"]`` alone."""
    import ast
    from pathlib import Path

    import envs.events
    import envs.physics
    import sb3_adverse.adverse_event as package
    import sb3_adverse.scoring

    allowed = {"envs.checks": None, "envs.config": None, "envs.physics": {"N_HEADINGS"}}
    for path in Path(package.__file__).parent.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
                assert not any(n == "envs" or n.startswith(("envs.", "sb3_adverse.scoring")) for n in names), path
            elif isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "envs":
                imported = {alias.name for alias in node.names}
                assert node.module in allowed, f"{path.name} imports {sorted(imported)} from {node.module}"
                assert allowed[node.module] is None or imported <= allowed[node.module], path.name
            elif isinstance(node, ast.ImportFrom) and node.module:
                assert node.module not in ("sb3_adverse.scoring", "sb3_adverse.states"), path.name

    def forbidden(*args, **kwargs):
        raise AssertionError("the learner reached for an evaluation tool")

    with pytest.MonkeyPatch.context() as patch:
        for module, name in (
            (envs, "event_space"),
            (envs.events, "event_space"),
            (envs, "action_outcomes"),
            (envs.events, "action_outcomes"),
            (envs, "collides"),
            (envs.physics, "collides"),
            (sb3_adverse.scoring, "cube_for"),
            (sb3_adverse.scoring, "evaluate_event_classifier"),
        ):
            patch.setattr(module, name, forbidden)
        static = learner(max_collision_events=4).learn(50_000)
        among_movers = learner(make_env(movers=4, beams=3, sensor_noise=0.05)).learn(1_500)
    assert static.num_collision_events == 4 and among_movers.num_crashes > 0 and among_movers.risky_actions
