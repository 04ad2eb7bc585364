"""GoalSeeker, the thesis's guided flight."""

import numpy as np
import pytest
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor

import envs
from envs import FASTER, FORWARD, LEFT, RIGHT, SLOWER
from envs.goals import random_reachable_cell
from envs.maps import parse_grid
from sb3_adverse import GoalSeeker, fly_to_goals
from sb3_adverse.flights import path_length


def obs(readings, speed, bearing, distance):
    return np.array([[*readings, speed, bearing, distance]], dtype=np.float32)


@pytest.mark.parametrize(
    ("observation", "action"),
    [
        (obs((20, 20, 20), 1, -2, 10), LEFT),  # goal to the left: turn toward it
        (obs((20, 20, 20), 1, 4, 10), RIGHT),  # behind
        (obs((20, 20, 20), 1, 0, 10), FASTER),  # ahead, open sky, far: speed up first
        (obs((20, 20, 20), 3, 0, 10), FORWARD),
        (obs((20, 20, 20), 3, 0, 2), SLOWER),  # near the goal: slow down so as not to circle it
        (obs((3, 3, 3), 3, 0, 10), SLOWER),  # a collision at speed 3, none at 2
        (obs((1, 1, 1), 1, 0, 10), RIGHT),  # a collision at any speed: rotate
    ],
)
def test_goal_seeker_rules(trained_learner, observation, action):
    actions, _ = GoalSeeker(trained_learner).predict(observation)
    assert actions.tolist() == [action]


def test_goal_seeker_keeps_a_detour_in_its_state(trained_learner):
    seeker = GoalSeeker(trained_learner, detour_steps=1, speed_control=False)
    action, state = seeker.predict(obs((1, 1, 1), 1, 0, 10))
    assert action.tolist() == [RIGHT] and state[0].tolist() == [1]
    action, state = seeker.predict(obs((1, 1, 5), 1, -1, 10), state)  # the goal is left, but it flies on once
    assert action.tolist() == [FORWARD] and state[0].tolist() == [0]
    assert seeker.predict(obs((5, 5, 5), 1, -1, 10), state)[0].tolist() == [LEFT]
    assert seeker.predict(obs((1, 1, 5), 1, -1, 10), state, episode_start=np.array([True]))[0].tolist() == [LEFT]


@pytest.mark.parametrize("name", envs.SIMPLE_GOAL_MAPS)
def test_goal_seeker_reaches_every_goal_on_the_simple_maps(trained_learner, name):
    grid = envs.GOAL_MAPS[name]
    env = envs.UavGridEnv(grid=grid, speed_control=True, max_episode_steps=300)
    goal = env.reset()[1]["goal"]
    rng = np.random.default_rng(0)
    starts = [{"start": random_reachable_cell(rng, parse_grid(grid)[0], goal, 10)} for _ in range(20)]
    stats = fly_to_goals(GoalSeeker(trained_learner), env, 20, options=starts, keep_flights=True)
    assert (stats.successes, stats.crashes) == (20, 0)
    assert all(f.positions[0] == s["start"] and f.positions[-1] == goal for f, s in zip(stats.flights, starts))
    assert stats.mean_path_length == pytest.approx(np.mean([path_length(f.positions) for f in stats.flights]))


def test_goal_seeker_works_with_evaluate_policy(trained_learner):
    env = Monitor(envs.UavGridEnv(grid=envs.GOAL_MAPS["wall"], speed_control=True, max_episode_steps=300))
    rewards, lengths = evaluate_policy(GoalSeeker(trained_learner), env, n_eval_episodes=3, return_episode_rewards=True)
    assert len(rewards) == 3 and all(r > 10 for r in rewards)  # each arrival earns the bonus of 10


def test_bad_goal_seeker_inputs_are_named(trained_learner):
    with pytest.raises(ValueError, match="observation must be a goal-mode observation of 6 values"):
        GoalSeeker(trained_learner).predict(np.ones((1, 4), dtype=np.float32))
    with pytest.raises(ValueError, match="detour_steps must be an integer >= 0"):
        GoalSeeker(trained_learner, detour_steps=-1)


def test_every_agent_answers_one_observation_with_a_0d_action_as_sb3_does(trained_learner):
    from stable_baselines3 import PPO

    from sb3_adverse import AdverseEventLearner, AdverseEventShield, BugSeeker, MapSeeker

    reading = envs.UavGridEnv(grid=envs.DEFAULT_MAP, speed_control=True, observation="reading")
    windowed = AdverseEventLearner("LstmCollisionPolicy", reading, seed=0, policy_kwargs={"event_window": 3})
    env = envs.UavGridEnv(grid=envs.DEFAULT_MAP, speed_control=True)
    obs, _ = env.reset(seed=0)
    goal_obs, _ = envs.UavGridEnv(goal="random", speed_control=True).reset(seed=0)
    ppo = PPO("MlpPolicy", env, n_steps=32, batch_size=32, seed=0)
    agents = {
        "ppo": (ppo, obs),  # the reference: SB3 squeezes the batch axis of one observation away
        "learner": (trained_learner, obs),
        "event_window": (windowed, reading.reset(seed=0)[0]),
        "shield": (AdverseEventShield(ppo, trained_learner), obs),
        **{cls.__name__: (cls(trained_learner), goal_obs) for cls in (GoalSeeker, BugSeeker, MapSeeker)},
    }
    for name, (agent, observation) in agents.items():
        action, _ = agent.predict(observation, deterministic=True)
        assert isinstance(action, np.ndarray) and action.shape == (), name
        batched, _ = agent.predict(observation[None], deterministic=True)
        assert batched.shape == (1,) and batched[0] == action, name
