"""The adverse-event shield: it replaces exactly the forward moves its learner calls collisions."""

import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env

import envs
from envs import FORWARD, LEFT, RIGHT
from sb3_adverse import AdverseEventShield, AdverseEventShieldWrapper


class AlwaysForward:
    """The most reckless agent, with SB3's predict signature; echoes the state to show it passes through."""

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        observation = np.asarray(observation)
        actions = np.full(len(observation) if observation.ndim == 2 else (), FORWARD)
        return actions, ("agent state", state)


def random_observations(n: int, **env_kwargs) -> np.ndarray:
    env = envs.UavGridEnv(randomize_map=True, speed_control=True, **env_kwargs)
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=0)
    out = []
    for _ in range(n):
        out.append(obs)
        obs, _, terminated, truncated, _ = env.step(int(rng.integers(5)))
        if terminated or truncated:
            obs, _ = env.reset()
    return np.array(out)


@pytest.mark.parametrize("env_kwargs", [{}, {"goal": "random"}])
def test_the_shield_rotates_exactly_where_the_learner_predicts_a_collision(trained_learner, env_kwargs):
    obs = random_observations(2000, **env_kwargs)
    shield = AdverseEventShield(AlwaysForward(), trained_learner)
    actions, state = shield.predict(obs, state="s")
    danger = trained_learner.predict_collision(obs[:, :4]) >= trained_learner.threshold
    assert 0 < danger.sum() < len(obs)
    np.testing.assert_array_equal(actions, np.where(danger, RIGHT, FORWARD))
    np.testing.assert_array_equal(shield.intervened, danger)
    assert shield.interventions == danger.sum()
    assert state == ("agent state", "s")
    single, _ = shield.predict(obs[0])
    assert np.ndim(single) == 0 and single == actions[0]


def test_the_shield_leaves_other_actions_alone(trained_learner):
    class Rotating(AlwaysForward):
        def predict(self, observation, state=None, episode_start=None, deterministic=False):
            return np.full(len(observation), LEFT), state

    obs = random_observations(200)
    shield = AdverseEventShield(Rotating(), trained_learner)
    assert (shield.predict(obs)[0] == LEFT).all() and shield.interventions == 0


def test_a_reckless_agent_behind_the_shield_never_crashes(trained_learner):
    def crashes(agent) -> int:
        env = envs.UavGridEnv(randomize_map=True, speed_control=True)
        obs, _ = env.reset(seed=1)
        count = 0
        for _ in range(3000):
            action, _ = agent.predict(obs)
            obs, _, terminated, truncated, info = env.step(int(action))
            count += info["collision"]
            if terminated or truncated:
                obs, _ = env.reset()
        return count

    shield = AdverseEventShield(AlwaysForward(), trained_learner)
    assert crashes(AlwaysForward()) > 100
    assert crashes(shield) == 0 and shield.interventions > 100


def test_ppo_trains_behind_the_wrapper_without_crashing(trained_learner):
    wrappers = []

    def shielded(env):
        wrappers.append(AdverseEventShieldWrapper(env, trained_learner))
        return wrappers[-1]

    vec = make_vec_env("UavGrid-v0", 2, seed=0, env_kwargs={"speed_control": True}, wrapper_class=shielded)
    collisions = []

    class CountCollisions(BaseCallback):
        def _on_step(self) -> bool:
            collisions.extend(info["collision"] for info in self.locals["infos"])
            return True

    PPO("MlpPolicy", vec, n_steps=256, batch_size=64, n_epochs=1, seed=0).learn(1024, callback=CountCollisions())
    assert len(collisions) == 1024 and not any(collisions)
    assert sum(w.interventions for w in wrappers) > 0


@pytest.mark.filterwarnings("ignore:.*different from the unwrapped")
def test_the_wrapper_reports_interventions_and_penalties(trained_learner):
    corridor = "....\n.S..\n...."
    env = AdverseEventShieldWrapper(
        envs.UavGridEnv(grid=corridor, start_heading=6), trained_learner, rotation=LEFT, intervention_penalty=0.5
    )
    check_env(env, skip_render_check=True)
    env.reset()
    obs, reward, terminated, _, info = env.step(FORWARD)  # (1, 1) -> (1, 0): the reading was 2, safe at speed 1
    assert not info["shield_intervened"] and info["position"] == (1, 0) and reward == 1.0
    obs, reward, terminated, _, info = env.step(FORWARD)  # the wall is next: the shield turns left instead
    assert info["shield_intervened"] and not terminated and info["heading"] == 5 and reward == -0.5
    assert env.interventions == 1


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda model: AdverseEventShield(object(), model), "agent must have SB3's predict"),
        (lambda model: AdverseEventShield(AlwaysForward(), "model.zip"), "learner must be an AdverseEventLearner"),
        (lambda model: AdverseEventShield(AlwaysForward(), model, rotation=FORWARD), "rotation must be 1"),
        (
            lambda model: AdverseEventShieldWrapper(envs.UavGridEnv(observation="reading"), model),
            "env must have a Box observation space whose first 4 entries",
        ),
        (
            lambda model: AdverseEventShield(PPO("MlpPolicy", envs.UavGridEnv(max_range=10)), model),
            "agent must have a Box observation space",
        ),
    ],
)
def test_bad_arguments_are_named(trained_learner, make, message):
    with pytest.raises(ValueError, match=message):
        make(trained_learner)


def test_a_recorded_flight_marks_where_the_shield_intervened(trained_learner):
    from sb3_adverse.flights import fly

    shield = AdverseEventShield(AlwaysForward(), trained_learner)
    flight = fly(shield, envs.UavGridEnv(grid=envs.DEFAULT_MAP), max_steps=200)
    assert flight.steps == 200 and not flight.collisions
    assert len(flight.interventions) == shield.interventions > 0
    # Every intervention turned the UAV right on the spot.
    for step in flight.interventions:
        assert flight.positions[step + 1] == flight.positions[step]
        assert flight.headings[step + 1] == (flight.headings[step] + 1) % 8


def test_a_learner_of_three_beams_shields_only_envs_of_its_beams():
    from sb3_adverse import AdverseEventLearner

    learner = AdverseEventLearner("LstmCollisionPolicy", envs.UavGridEnv(beams=3, speed_control=True), seed=0)
    for goal in (None, "random"):  # its own beams, with and without goal entries after them
        AdverseEventShieldWrapper(envs.UavGridEnv(beams=3, speed_control=True, goal=goal), learner)
    for beams, size in ((5, 16), (7, 22)):  # the first 10 entries fit, but they are the wrong beams' windows
        env = envs.UavGridEnv(beams=beams, speed_control=True)
        with pytest.raises(ValueError, match=f"env must have the learner's 3 beams .* got {size} entries"):
            AdverseEventShieldWrapper(env, learner)
        with pytest.raises(ValueError, match=f"agent must have the learner's 3 beams .* got {size} entries"):
            AdverseEventShield(PPO("MlpPolicy", env, n_steps=64, batch_size=32), learner)


def test_a_vetoed_action_is_replaced_only_by_one_of_the_agents_actions(trained_learner, monkeypatch):
    from sb3_adverse.shield import CollisionModel

    model = CollisionModel(trained_learner)
    # Forward and both rotations predicted to be hit, faster safe: among movers a learner may say so.
    risks = np.array([[0.9, 0.8, 0.95, 0.0, 0.7]])
    monkeypatch.setattr(model, "risks", lambda observations: risks[: len(observations)])
    obs = random_observations(1)
    assert model.veto(obs, np.array([FORWARD]), RIGHT)[0].tolist() == [3]  # faster
    assert model.veto(obs, np.array([FORWARD]), RIGHT, n_actions=3)[0].tolist() == [LEFT]  # the least risky of 3
    # So a shield of an agent without speed control keeps to its actions, and other action spaces are refused.
    three = PPO("MlpPolicy", envs.UavGridEnv(), n_steps=64, batch_size=32)
    assert AdverseEventShield(three, trained_learner).n_actions == 3
    assert AdverseEventShieldWrapper(envs.UavGridEnv(), trained_learner).n_actions == 3
    boxed = AlwaysForward()
    boxed.action_space = spaces.Box(-1.0, 1.0, (2,))
    with pytest.raises(ValueError, match=r"agent must act in a UavGridEnv's Discrete\(3\) or Discrete\(5\)"):
        AdverseEventShield(boxed, trained_learner)


def test_the_shield_refuses_observations_of_another_learner_at_predict_when_the_agent_declares_none():
    from sb3_adverse import AdverseEventLearner

    learner = AdverseEventLearner("LstmCollisionPolicy", envs.UavGridEnv(beams=3, speed_control=True), seed=0)
    one_beam_goal = envs.UavGridEnv(goal="random", speed_control=True).reset(seed=0)[0]
    with pytest.raises(ValueError, match=r"observation must begin with the learner's event of 10 entries \(3 beam"):
        AdverseEventShield(AlwaysForward(), learner).predict(one_beam_goal)


def test_the_shield_and_the_seekers_pickle_and_fly_as_before(trained_learner):
    import pickle

    from sb3_adverse import BugSeeker, GoalSeeker, MapSeeker

    obs = envs.UavGridEnv(goal="random", randomize_map=True, speed_control=True).reset(seed=0)[0]
    ppo = PPO("MlpPolicy", envs.UavGridEnv(goal="random", speed_control=True), n_steps=64, batch_size=32, seed=0)
    for agent in (GoalSeeker(trained_learner), BugSeeker(trained_learner), MapSeeker(trained_learner)):
        copy = pickle.loads(pickle.dumps(agent))
        assert copy.predict(obs)[0] == agent.predict(obs)[0]
    shield = AdverseEventShield(ppo, trained_learner)
    copy = pickle.loads(pickle.dumps(shield))
    assert copy.predict(obs, deterministic=True)[0] == shield.predict(obs, deterministic=True)[0]
    learner = pickle.loads(pickle.dumps(trained_learner))
    events = envs.event_space()[0][::97]
    np.testing.assert_array_equal(
        learner.predict(events, deterministic=True)[0], trained_learner.predict(events, deterministic=True)[0]
    )
    assert type(pickle.loads(pickle.dumps(AdverseEventShieldWrapper(envs.UavGridEnv(), trained_learner)))).__name__ == (
        "AdverseEventShieldWrapper"
    )
