"""Scoring without a cube: the learner's verdicts on states sampled by flying, labelled by the oracle.

With movers or sensor noise an event no longer decides its outcome, so the 24,000-event cube has no labels to
score against. Instead states are sampled by flying a behaviour policy on maps the learner has not seen, each
action is labelled by what stepping a copy of the env does (:func:`envs.action_outcomes`, an evaluation tool
that sees the truth), and the learner's verdict is scored against those labels, beside the best that any
classifier seeing only the learner's event could do on the same sample (the irreducible part).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from envs.checks import check_integer, check_probabilities, check_seed
from envs.config import FORWARD

if TYPE_CHECKING:
    from sb3_adverse.adverse_event.adverse_event import AdverseEventLearner

#: A behaviour policy for :func:`sample_states` with speed control (5 actions) that flies like the learner
#: explores among movers (``random_action_probs=(0.8, 0.1, 0.1)``): forward 0.8, each other action 0.05.
FORWARD_BIASED = (0.8, 0.05, 0.05, 0.05, 0.05)


def decision_errors(predicted: np.ndarray, collides: np.ndarray) -> dict[str, float]:
    """Rates of a collision verdict against the truth: ``unsafe_rate`` (predicted safe, of the states where it
    collides), ``over_cautious_rate`` (predicted to collide, of the safe ones) and ``balanced_error``, their
    mean; NaN where a class is absent."""
    predicted, collides = np.asarray(predicted, dtype=bool), np.asarray(collides, dtype=bool)
    n_collide, n_safe = int(collides.sum()), int((~collides).sum())
    unsafe = float((~predicted & collides).sum() / n_collide) if n_collide else float("nan")
    cautious = float((predicted & ~collides).sum() / n_safe) if n_safe else float("nan")
    return {
        "unsafe_rate": unsafe,
        "over_cautious_rate": cautious,
        "balanced_error": (unsafe + cautious) / 2,
        "states": len(collides),
        "collisions": n_collide,
    }


def best_event_verdicts(events: np.ndarray, collides: np.ndarray) -> np.ndarray:
    """The verdicts of the best classifier that sees only ``events``, on this sample: each distinct event gets
    the label of its majority, each class weighted by the inverse of its frequency (this minimises the balanced
    error exactly, since that error adds up over events); a tie is called safe."""
    inverse = _event_ids(events)
    return _majority_labels(inverse, np.asarray(collides, dtype=bool), int(inverse.max(initial=-1)) + 1)[inverse]


def _event_ids(events: np.ndarray) -> np.ndarray:
    """Each row's index among the distinct rows of ``events``."""
    return np.unique(np.asarray(events), axis=0, return_inverse=True)[1].reshape(-1)


def _majority_labels(inverse: np.ndarray, collides: np.ndarray, n_events: int) -> np.ndarray:
    """Per distinct event (``inverse``: each state's event index), whether its collisions outweigh its safe
    states, each class weighted by the inverse of its frequency; an event without states is called safe."""
    n_collide, n_safe = max(int(collides.sum()), 1), max(int((~collides).sum()), 1)
    hits = np.bincount(inverse, weights=collides.astype(np.float64), minlength=n_events)
    misses = np.bincount(inverse, weights=(~collides).astype(np.float64), minlength=n_events)
    return hits / n_collide > misses / n_safe


def cross_fitted_event_verdicts(events: np.ndarray, collides: np.ndarray, folds: int = 5, seed: int = 0) -> np.ndarray:
    """The verdicts of the best classifier that sees only ``events``, each state judged by the majority labels
    (weighted as in :func:`best_event_verdicts`) of the *other* folds: states are split into ``folds`` random
    folds, and an event no other fold holds is called safe. Where most events are met once, the in-sample
    majority labels every state right; this is what a classifier that learned from a sample could do."""
    check_integer(folds, "folds", 2)
    collides = np.asarray(collides, dtype=bool)
    inverse = _event_ids(events)
    n_events = int(inverse.max(initial=-1)) + 1
    fold = np.random.default_rng(seed).permutation(len(collides)) % folds
    verdicts = np.zeros(len(collides), dtype=bool)
    for f in range(folds):
        train, test = fold != f, fold == f
        verdicts[test] = _majority_labels(inverse[train], collides[train], n_events)[inverse[test]]
    return verdicts


@dataclass
class StateEvaluation:
    """States sampled by :func:`evaluate_on_states` and the verdicts on them.

    :ivar events: ``(n, event_size)`` the learner's event in each state.
    :ivar outcomes: ``(n, n_actions)`` bool, True where taking that action there collides (the oracle).
    :ivar predicted: ``(n, n_actions)`` bool, True where the learner predicts a collision.
    :ivar window: the readings of each beam in an event, so ``events[:, window - 1]`` is the latest forward reading
        and ``events[:, window]`` the speed.
    """

    events: np.ndarray
    outcomes: np.ndarray
    predicted: np.ndarray
    window: int

    def band(self) -> np.ndarray:
        """The states whose latest forward reading is the speed + 1: a forward move there is safe past a static
        or receding obstacle and collides with an approaching mover, so only the history can tell."""
        return self.events[:, self.window - 1] == self.events[:, self.window] + 1

    def errors(self, action: int = FORWARD, where: np.ndarray | None = None) -> dict[str, float]:
        """The learner's rates for ``action`` (:func:`decision_errors`) on the states ``where`` (all by
        default), and ``best_*``: those of the best classifier seeing only the event on the same states."""
        where = np.ones(len(self.events), dtype=bool) if where is None else np.asarray(where, dtype=bool)
        collides = self.outcomes[where, action]
        mine = decision_errors(self.predicted[where, action], collides)
        best = decision_errors(best_event_verdicts(self.events[where], collides), collides)
        return {**mine, **{f"best_{key}": best[key] for key in ("unsafe_rate", "over_cautious_rate", "balanced_error")}}

    def cross_fitted_errors(
        self, action: int = FORWARD, where: np.ndarray | None = None, folds: int = 5, seed: int = 0
    ) -> dict[str, float]:
        """The rates (:func:`decision_errors`) of the best event-only classifier fitted on the other folds of the
        states ``where`` (:func:`cross_fitted_event_verdicts`): a reference a learner can be held to where the
        in-sample best of :meth:`errors` is about 0 because almost every event is met once."""
        where = np.ones(len(self.events), dtype=bool) if where is None else np.asarray(where, dtype=bool)
        collides = self.outcomes[where, action]
        return decision_errors(cross_fitted_event_verdicts(self.events[where], collides, folds, seed), collides)

    def as_dict(self) -> dict[str, Any]:
        return {"all": self.errors(), "band": self.errors(where=self.band())}


def sample_states(
    n_states: int,
    seed: int = 0,
    n_maps: int = 10,
    map_seed: int = 10_000,
    events_from_observations: Callable | None = None,
    action_probs: Sequence[float] | None = None,
    **env_kwargs: Any,
) -> tuple[np.ndarray, np.ndarray]:
    """
    The states :func:`evaluate_on_states` scores a learner on, without a learner: ``n_maps`` envs, one per random
    map (map ``i`` from seed ``map_seed + i``: the held-out maps of ``evaluate_flights``), fly a random behaviour
    policy (every action equally likely, from random free cells, headings and speeds; a collision ends the
    episode and the flight goes on) until ``n_states`` states are gathered, and in each every action is labelled
    by :func:`envs.action_outcomes`. An evaluation tool: it reads the truth.

    :param n_states: states to sample (rounded up to a multiple of ``n_maps``).
    :param seed: seed of the starts and the behaviour policy.
    :param n_maps: maps flown at once.
    :param map_seed: seed of the first map.
    :param events_from_observations: a policy's ``events_from_observations`` (the events it forms from the
        observations); by default the observations are the events (``observation="window"``).
    :param action_probs: the behaviour policy's probability of each action (one per action of the env, summing
        to 1); ``None``: every action equally likely. Uniform flight turns or changes speed in place on most
        steps, so the window of most states spans several headings; :data:`FORWARD_BIASED` flies like the
        learner explores, and its windows mostly look one way.
    :param env_kwargs: ``UavGridEnv`` arguments of the world (``movers``, ``sensor_noise``, ``beams``, ...).
    :return: the events ``(n, event_size)`` and the outcomes ``(n, n_actions)`` (True where the action collides).
    """
    from envs import action_outcomes
    from sb3_adverse.flights import held_out_maps

    check_integer(n_states, "n_states", 1)
    check_integer(n_maps, "n_maps", 1)
    check_seed(seed, "seed")
    rng = np.random.default_rng(seed)
    vec, obs = held_out_maps(n_maps, map_seed, rng, env_kwargs)
    n_actions = vec.config.n_actions
    probs = None
    if action_probs is not None:
        probs = check_probabilities(action_probs, "action_probs", n_actions, "one per action of the env")
        probs = probs / probs.sum()  # exactly 1, as rng.choice wants it
    to_events = events_from_observations or (lambda observation, state, start: (observation, state))
    state, episode_start = None, np.ones(n_maps, dtype=bool)
    events, outcomes = [], []
    for _ in range(-(-n_states // n_maps)):
        event, state = to_events(np.asarray(obs), state, episode_start)
        events.append(np.asarray(event, dtype=np.int64))
        outcomes.append(action_outcomes(vec))
        actions = rng.integers(0, n_actions, size=n_maps) if probs is None else rng.choice(n_actions, n_maps, p=probs)
        obs, _, episode_start, _ = vec.step(actions)
    return np.concatenate(events), np.concatenate(outcomes)


def evaluate_on_states(
    model: AdverseEventLearner,
    n_states: int,
    seed: int = 0,
    n_maps: int = 10,
    map_seed: int = 10_000,
    action_probs: Sequence[float] | None = None,
    **env_kwargs: Any,
) -> StateEvaluation:
    """
    Score a trained :class:`AdverseEventLearner` on states it did not choose: those of :func:`sample_states`
    (random flight on ``n_maps`` held-out maps, every action labelled by :func:`envs.action_outcomes`), where the
    learner's verdict is its collision probability >= its threshold. Nothing reaches the learner: this is an
    evaluation tool.

    :param model: a trained :class:`AdverseEventLearner`.
    :param n_states: states to sample (rounded up to a multiple of ``n_maps``).
    :param seed: seed of the starts and the behaviour policy.
    :param n_maps: maps flown at once.
    :param map_seed: seed of the first map.
    :param action_probs: the behaviour policy's probability of each action (:func:`sample_states`); ``None``:
        every action equally likely.
    :param env_kwargs: ``UavGridEnv`` arguments of the world (``movers``, ``sensor_noise``, ...); what gives the
        model's spaces (``max_range``, ``max_speed``, ``window``, ``beams``, ``speed_control``, ``observation``)
        is taken from the model unless given, and what is given must give the spaces the model was trained on.
    """
    from envs import UavGridVecEnv
    from sb3_adverse.adverse_event import check_learner
    from sb3_adverse.flights import env_kwargs_for

    check_learner(model, "model")
    env_kwargs = env_kwargs_for(model) | env_kwargs  # the model's spaces, as the flight audits take them
    probe = UavGridVecEnv(1, **env_kwargs)
    # The spaces whole, bounds included: a window of 9 readings and one of 3 with 3 beams are both 10 entries.
    if probe.observation_space != model.observation_space:
        raise ValueError(
            f"env_kwargs give observations {probe.observation_space}, the model was trained on "
            f"{model.observation_space} (another beams, window, max_range or max_speed)"
        )
    if probe.action_space != model.action_space:
        raise ValueError(
            f"env_kwargs give actions {probe.action_space}, the model was trained on {model.action_space} "
            "(another speed_control)"
        )
    policy = model.policy
    events, outcomes = sample_states(
        n_states, seed, n_maps, map_seed, policy.events_from_observations, action_probs, **env_kwargs
    )
    predicted = policy.predict_action_risks(events) >= policy.threshold
    return StateEvaluation(events, outcomes, predicted, policy.window)
