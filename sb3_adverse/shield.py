"""The learned collision model as a safety shield in front of any SB3 agent, at prediction or in training."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from envs.checks import check_number
from envs.config import ACTION_NAMES, FORWARD, LEFT, RIGHT
from sb3_adverse.adverse_event import AdverseEventLearner, check_learner
from sb3_adverse.adverse_event.policies import beam_windows, escape_actions


class CollisionModel:
    """A trained learner's verdict on the event at the head of an observation.

    Observations of ``UavGridEnv`` begin with the event (``window`` readings, then the speed, then the other
    beams' windows when the learner was trained with several beams), in goal mode too; the model reads those
    entries and ignores the rest. It works on a NumPy snapshot of the classifier
    (:meth:`LstmCollisionPolicy.numpy_classifier`), so call :meth:`refresh` after the learner trains again.

    :param learner: a trained :class:`AdverseEventLearner` on ``observation="window"``.
    """

    def __init__(self, learner: AdverseEventLearner) -> None:
        check_learner(learner, "learner")
        if learner.policy.event_window is not None:
            raise ValueError("learner must be trained on observation='window' (its events head the observation)")
        self.learner = learner
        self.event_space = learner.observation_space
        self.event_size = int(self.event_space.shape[0])
        self.window = learner.policy.window
        #: The beams the learner reads (its events hold every beam's window), and the size of one beam's event.
        self.beams = learner.policy.beams
        self.beam_event_size = self.window + 1
        self.max_speed = int(self.event_space.high[self.window])
        self.refresh()

    def check_one_beam(self, name: str) -> None:
        """Refuse a learner whose verdict on one beam's window alone is not defined: one of several beams that
        reads them jointly (``beam_model="joint"``). One beam, or ``"per_beam"`` (the forward beam's own term
        judges any beam's window), is accepted."""
        policy = self.learner.policy
        if policy.beams > 1 and policy.beam_model != "per_beam":
            raise ValueError(
                f"{name} must be trained on one beam or with beam_model='per_beam' (each beam's window is judged "
                f"as the forward one), got a learner of {policy.beams} beams with beam_model={policy.beam_model!r}"
            )

    def __getstate__(self) -> dict[str, Any]:
        # The snapshots are closures, which pickle cannot store: a copy takes its own from the learner.
        return {k: v for k, v in self.__dict__.items() if not k.startswith("_classify")}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        threshold = self.threshold
        self.refresh()
        self.threshold = threshold

    def refresh(self) -> None:
        """Take a new snapshot of the learner's classifier."""
        policy = self.learner.policy
        self._classify = policy.numpy_classifier()
        self._classify_actions = policy.numpy_classifier(all_actions=True)
        self._classify_beam = policy.numpy_classifier(forward_term=True) if policy.terms > 1 else self._classify
        self.threshold = self.learner.threshold

    def check_observation_space(self, observation_space: spaces.Space, name: str) -> None:
        """Refuse observations that do not begin with this learner's events."""
        event = self.event_space
        size = self.event_size
        if (
            not isinstance(observation_space, spaces.Box)
            or len(observation_space.shape) != 1
            or observation_space.shape[0] < size
            or not np.array_equal(observation_space.low[:size], event.low)
            or not np.array_equal(observation_space.high[:size], event.high)
        ):
            raise ValueError(
                f"{name} must have a Box observation space whose first {size} entries are the learner's event "
                f"(low {event.low.tolist()}, high {event.high.tolist()}), as UavGridEnv(observation='window') "
                f"gives; got {observation_space}"
            )
        if not self.fits(observation_space.shape[0]):
            raise ValueError(
                f"{name} must have the learner's {self.beams} beams (observations of {size} entries, or {size + 2} "
                f"in goal mode); got {observation_space.shape[0]} entries, another number of beams"
            )

    def check_action_space(self, action_space: spaces.Space, name: str) -> int:
        """The number of actions of ``action_space``, which must be a UavGridEnv's (3, or 5 with speed control):
        a vetoed action is replaced by one of these only (:meth:`veto`'s ``n_actions``)."""
        if not isinstance(action_space, spaces.Discrete) or int(action_space.n) not in (3, 5):
            raise ValueError(
                f"{name} must act in a UavGridEnv's Discrete(3) or Discrete(5) (forward, left, right[, faster, "
                f"slower]), got {action_space}"
            )
        return int(action_space.n)

    def fits(self, size: int) -> bool:
        """Whether observations of ``size`` entries can begin with this learner's events. A learner of several
        beams reads the windows that follow the speed: they must be its beams, not the first of more beams
        (beams=7's begin with the quarter turns, not the diagonals); goal entries (2) may follow."""
        extra = size - self.event_size
        return extra >= 0 and (self.beams == 1 or extra in (0, 2))

    def check_observation_size(self, size: int, name: str) -> None:
        """Refuse observations of ``size`` entries that cannot begin with this learner's events (checked per
        call for an agent that declares no observation space)."""
        if not self.fits(size):
            raise ValueError(
                f"{name} must begin with the learner's event of {self.event_size} entries ({self.beams} beam(s); "
                f"goal entries may follow), got observations of {size}"
            )

    def danger(self, observations: np.ndarray, speed: np.ndarray | None = None) -> np.ndarray:
        """Whether flying forward is predicted to collide, for observations ``(n, obs_size)``.

        :param speed: ask about these speeds instead of the current ones (a speed change the agent considers).
        """
        events = np.asarray(observations, dtype=np.float64)[:, : self.event_size].copy()
        if speed is not None:
            events[:, self.window] = speed
        return self._classify(events) >= self.threshold

    def risks(self, observations: np.ndarray) -> np.ndarray:
        """Every action's predicted collision probability, ``(n, n_actions)``; 0 for an action the learner never
        saw collide (in the thesis's static world, every action but forward)."""
        return self._classify_actions(np.asarray(observations, dtype=np.float64)[:, : self.event_size])

    def veto(
        self, observations: np.ndarray, actions: np.ndarray, rotation: int, n_actions: int | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """The actions to fly instead of ``actions``: each one predicted to collide is replaced by the action
        of lowest predicted risk, ``rotation`` first among equals (:func:`escape_actions`; in the static world
        forward becomes ``rotation``), among the first ``n_actions`` (the agent's; default the learner's), so
        that an agent without speed control is never given faster or slower. Returns the actions and where they
        were replaced."""
        actions = np.asarray(actions).reshape(-1)
        chosen, vetoed = actions.copy(), np.zeros(len(actions), dtype=bool)
        # Only an action with a risk model can be vetoed (forward, and those seen to collide): ask no more.
        asked = np.flatnonzero(np.isin(actions, [FORWARD, *self.learner.policy.risky_actions]))
        if len(asked):
            risks = self.risks(np.asarray(observations).reshape(len(actions), -1)[asked])[:, :n_actions]
            hit = risks[np.arange(len(asked)), actions[asked]] >= self.threshold
            vetoed[asked[hit]] = True
            left = np.full(int(hit.sum()), rotation == LEFT)
            chosen[asked[hit]] = escape_actions(risks[hit], left, self.threshold)
        return chosen, vetoed

    def beam_danger(self, observations: np.ndarray, beams: int, speeds: np.ndarray | None = None) -> np.ndarray:
        """Whether a forward move would collide if the UAV faced each beam, for observations of an env with
        ``beams`` beams: ``(n, beams, len(speeds))`` bools, beams in observation order (ahead, then the others
        left to right, :func:`envs.physics.beam_offsets`), at each speed of ``speeds`` (default ``1..max_speed``).

        Beam ``j``'s event is its own window of readings (the forward one at the head of the observation, the
        others after the speed) with the speed asked about, judged "as if the UAV were facing it": by a learner
        trained on the forward beam alone, or by a ``"per_beam"`` learner's forward term (its verdict from one
        beam's window). Such a learner judges the way ahead on every beam it reads (:meth:`danger`), so that a
        mover one of the others shows counts. One beam is :meth:`danger` at each speed.
        """
        self.check_one_beam("beam_danger's learner")
        if self.beams > 1 and beams != self.beams:
            raise ValueError(f"beams must be the learner's {self.beams} (it reads them all), got {beams}")
        obs = np.asarray(observations, dtype=np.float64)
        window, size = self.window, self.beam_event_size
        if obs.ndim != 2 or obs.shape[1] < size + (beams - 1) * window:
            needed = size + (beams - 1) * window
            raise ValueError(f"observations of {beams} beams must be (n, >= {needed}), got {obs.shape}")
        speeds = np.arange(1, self.max_speed + 1) if speeds is None else np.asarray(speeds)
        n = len(obs)
        # A learner of every beam judges the way ahead itself; the forward term then judges the other beams only.
        first = 1 if self.beams > 1 else 0
        windows = beam_windows(obs, window, beams)[first:]
        events = np.empty((n, len(windows), len(speeds), size))
        for j, readings in enumerate(windows):
            events[:, j, :, :window] = readings[:, None, :]
        events[..., window] = speeds
        verdict = np.empty((n, beams, len(speeds)), dtype=bool)
        judged = self._classify_beam(events.reshape(-1, size)) >= self.threshold
        verdict[:, first:] = judged.reshape(n, len(windows), len(speeds))
        if first:
            for k, speed in enumerate(speeds):
                verdict[:, 0, k] = self.danger(obs, np.full(n, speed))
        return verdict


def check_rotation(rotation: Any) -> int:
    if isinstance(rotation, bool) or rotation not in (LEFT, RIGHT):
        allowed = f"{LEFT} ({ACTION_NAMES[LEFT]}) or {RIGHT} ({ACTION_NAMES[RIGHT]})"
        raise ValueError(f"rotation must be {allowed}, got {rotation!r}")
    return int(rotation)


class AdverseEventShield:
    """A trained adverse-event learner guarding any SB3 model or policy while it flies.

    ``predict`` has SB3's signature (so ``evaluate_policy`` and the agent's own callers work unchanged): it
    asks the wrapped agent for its action and, where the learner predicts that action collides, returns the
    action of lowest predicted risk instead (:meth:`CollisionModel.veto`). In the thesis's static world only
    forward moves collide, and a vetoed one becomes ``rotation``; once the learner has seen rotations or speed
    changes hit by movers, those are vetoed too. Recurrent state passes through untouched.

    :param agent: anything with SB3's ``predict(observation, state, episode_start, deterministic)``, whose
        observations begin with the learner's event (``UavGridEnv(observation="window")``, with or without a
        goal).
    :param learner: the trained :class:`AdverseEventLearner` that judges the actions.
    :param rotation: the action that replaces a vetoed one among equally safe ones: 1 (left) or 2 (right).
    """

    def __init__(self, agent: Any, learner: AdverseEventLearner, rotation: int = RIGHT) -> None:
        if not callable(getattr(agent, "predict", None)):
            raise ValueError(f"agent must have SB3's predict() method, got {type(agent).__name__}")
        self.agent = agent
        self.model = CollisionModel(learner)
        if getattr(agent, "observation_space", None) is not None:
            self.model.check_observation_space(agent.observation_space, "agent")
        #: The agent's actions, among which a vetoed one is replaced (the learner's when it declares none).
        self.n_actions = None
        if getattr(agent, "action_space", None) is not None:
            self.n_actions = self.model.check_action_space(agent.action_space, "agent")
        self.rotation = check_rotation(rotation)
        self.observation_space = getattr(agent, "observation_space", None)
        self.action_space = getattr(agent, "action_space", None)
        #: Actions replaced so far, over every call.
        self.interventions = 0
        #: Which envs the last call intervened in.
        self.intervened = np.zeros(0, dtype=bool)

    def predict(
        self,
        observation: np.ndarray,
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        self.model.check_observation_size(np.shape(observation)[-1] if np.ndim(observation) else 0, "observation")
        actions, state = self.agent.predict(observation, state, episode_start, deterministic)
        observation = np.asarray(observation)
        vectorized = observation.ndim == 2
        chosen, self.intervened = self.model.veto(observation, np.asarray(actions), self.rotation, self.n_actions)
        self.interventions += int(self.intervened.sum())
        return (chosen.reshape(np.shape(actions)) if vectorized else chosen.squeeze(axis=0)), state


class AdverseEventShieldWrapper(gym.Wrapper):
    """The shield as a Gymnasium wrapper, so that an agent trains behind it.

    When the learner predicts that the agent's action collides, the env is stepped with the action of lowest
    predicted risk instead (``rotation`` for a forward move in the static world, :meth:`CollisionModel.veto`);
    ``info["shield_intervened"]`` says so and ``interventions`` counts it. The agent is not told: SB3's rollout
    and replay buffers store the action the policy chose (forward),
    with the reward and next observation of the rotation that was flown. A PPO or DQN agent behind the
    shield therefore learns that forward toward an obstacle is harmless, and needs the shield at deployment
    too (wrap the trained model in :class:`AdverseEventShield`); ``intervention_penalty`` makes such
    requests cost reward if the agent should learn to avoid them itself.

    :param env: a ``UavGridEnv`` (or a wrapper of one) whose observations begin with the learner's event.
    :param learner: the trained :class:`AdverseEventLearner` that judges the actions.
    :param rotation: the action that replaces a vetoed one among equally safe ones: 1 (left) or 2 (right).
    :param intervention_penalty: subtracted from the reward of every step the shield intervened in. (With
        ``make_vec_env(..., wrapper_class=...)`` SB3's ``Monitor`` sits inside this wrapper, so
        ``rollout/ep_rew_mean`` reports the env's reward without the penalty; the agent trains on it.)
    """

    def __init__(
        self, env: gym.Env, learner: AdverseEventLearner, rotation: int = RIGHT, intervention_penalty: float = 0.0
    ) -> None:
        if not isinstance(env, gym.Env):
            raise ValueError(f"env must be a Gymnasium env (a UavGridEnv, maybe wrapped), got {type(env).__name__}")
        super().__init__(env)
        self.model = CollisionModel(learner)
        self.model.check_observation_space(env.observation_space, "env")
        self.n_actions = self.model.check_action_space(env.action_space, "env")
        self.rotation = check_rotation(rotation)
        self.intervention_penalty = float(check_number(intervention_penalty, "intervention_penalty"))
        #: Actions replaced since the wrapper was made.
        self.interventions = 0
        self._obs: np.ndarray | None = None

    def reset(self, **kwargs: Any):
        obs, info = self.env.reset(**kwargs)
        self._obs = obs
        return obs, info

    def step(self, action):
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        config = getattr(self.env.unwrapped, "config", None)
        if config is not None:
            action = config.check_action(action)  # the env's own message for a bad action
        elif isinstance(action, bool) or not self.action_space.contains(action):
            raise ValueError(f"action must be in {self.action_space}, got {action!r}")
        chosen, vetoed = self.model.veto(self._obs[None], np.array([action]), self.rotation, self.n_actions)
        intervened = bool(vetoed[0])
        obs, reward, terminated, truncated, info = self.env.step(int(chosen[0]))
        self._obs = obs
        if intervened:
            self.interventions += 1
            reward -= self.intervention_penalty
        info["shield_intervened"] = intervened
        return obs, reward, terminated, truncated, info
