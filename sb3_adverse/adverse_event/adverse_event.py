"""Adverse-event-based self-learning (Han, 2018, Algorithm 3) as a Stable-Baselines3 algorithm."""

from __future__ import annotations

import inspect
import io
import json
import os
import pathlib
import pickle
import sys
import time
import warnings
import zipfile
from collections.abc import Iterable, Sequence
from contextvars import ContextVar
from typing import Any, ClassVar, TypeVar

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import safe_mean
from stable_baselines3.common.vec_env import VecEnv, VecNormalize, unwrap_vec_wrapper
from torch.nn import functional as F

from envs.checks import check_bool, check_integer, check_number, check_probabilities, check_seed, is_integer
from envs.config import FASTER, FORWARD, LEFT, RIGHT, SLOWER, has_speed_actions
from envs.physics import N_HEADINGS
from sb3_adverse.adverse_event.memory import EventMemory
from sb3_adverse.adverse_event.policies import LstmCollisionPolicy, escape_actions
from sb3_adverse.files import file_in_the_way, write_new

SelfAdverseEventLearner = TypeVar("SelfAdverseEventLearner", bound="AdverseEventLearner")


# Set while ``load`` restores a zip: one saved before the optimizer state was saved has only "policy".
_LOADING: ContextVar[bool] = ContextVar("_LOADING", default=False)

#: The settings of the thesis (sections 4.3 and 5.4): scalar time steps, 10 hidden units, Adam at 0.001, full
#: batch, 100 training iterations per collision event, threshold 0.5, 100 collision events, and every unknown
#: event flown forward.
THESIS_HYPERPARAMS: dict[str, Any] = {
    "learning_rate": 1e-3,
    "train_epochs": 100,
    "class_weight": None,
    "test_predicted_collisions": 1.0,
    "test_decay": 1.0,
    "max_collision_events": 100,
    "policy_kwargs": {"hidden_size": 10, "input_encoding": "thesis", "input_scale": 1.0, "threshold": 0.5},
}


def _check_speed_schedule(value: Any) -> bool | tuple[int, ...]:
    """``speed_schedule`` as a bool or a tuple of speeds, else a ValueError naming it."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (list, tuple)) and value and all(is_integer(v) and v >= 1 for v in value):
        return tuple(int(v) for v in value)
    raise ValueError(f"speed_schedule must be True, False or a non-empty sequence of speeds >= 1, got {value!r}")


def world_of(config: Any) -> dict[str, Any] | None:
    """The movers and sensor noise of a ``UavGridConfig`` (the parts of a world its spaces do not show), None for
    another env's config."""
    if not all(hasattr(config, name) for name in ("movers", "fixed_movers", "mover_speed", "sensor_noise")):
        return None
    movers = int(config.movers) + len(config.fixed_movers)
    return {"movers": movers, "mover_speed": int(config.mover_speed), "sensor_noise": float(config.sensor_noise)}


def check_learner(value: Any, name: str, purpose: str = "") -> None:
    """``value`` must be an :class:`AdverseEventLearner` (what reads its collision events or its classifier asks
    for one), else a ValueError naming ``name`` and, when given, what it is for."""
    if not isinstance(value, AdverseEventLearner):
        use = f" for {purpose}" if purpose else ""
        raise ValueError(f"{name} must be an AdverseEventLearner{use}, got {type(value).__name__}")


def check_device(device: Any) -> None:
    """``"auto"`` or a torch device, else a ValueError naming ``device`` (torch's own error names no argument)."""
    if isinstance(device, str) and device == "auto":
        return
    try:
        th.device(device)
    except (RuntimeError, TypeError) as error:
        raise ValueError(f"device must be 'auto' or a torch device such as 'cpu', got {device!r}") from error


class AdverseEventLearner(BaseAlgorithm):
    """
    Adverse-event-based self-learning collision avoidance.

    Paper: J. Han, "Learning Through Experience: A Self-Learning Collision Avoidance System", MSc thesis,
    Gwangju Institute of Science and Technology (GIST), 2018; Algorithm 3 (Table III).

    The agent alternates two phases. *Data gathering* (an SB3 rollout): every step forms the event
    ``X = (x1, ..., x_window, speed)`` of each env; an unknown event is flown forward and stored in the memory
    with the label the env reported (``info["collision"]``); a known event the classifier calls a collision
    makes the UAV rotate, any other known event a random movement. *Training*: each newly discovered collision
    event ends the rollout and trains the classifier full-batch on the whole memory for ``train_epochs``; the
    collision has ended the episode, so the UAV starts again from its start cell. Each episode begins with a
    full rotation (``initial_rotation_steps``) and, with ``speed_schedule`` on an env with speed actions, flies
    one speed higher than the last (1, 2, ..., max, 1, ...) so the memory covers every speed.

    Actions follow ``UavGridEnv``: 0 forward, 1 left, 2 right, and 3 faster / 4 slower when present.
    One env step of one env is one timestep (a movement, in the thesis's words).

    ``AdverseEventLearner("LstmCollisionPolicy", env, **THESIS_HYPERPARAMS)`` is the thesis exactly. The defaults
    differ in six places, each measured (``benchmarks/learner_accuracy.py``, figures in the README): the input
    is the ``"pair"`` encoding in cells times 2 instead of four scalar time steps in raw cells; the learning
    rate is 0.01 instead of 0.001; each training phase takes 200 full-batch steps instead of 100; the loss
    weights collision events by ``sqrt(n_safe / n_collisions)``; an
    unknown event the classifier already calls a collision is flown with probability 0.1 instead of always;
    and that probability falls tenfold each time such a test collides as predicted (``test_decay=0.1``).
    Together they take the cube from about 98.9 % to 100 % within 30 collision events, and spend about 9
    crashes in 50,000 env steps instead of one every few dozen movements. With the decay, collision events
    become rare once the classifier is right: learn by ``total_timesteps``, not by collision events.

    :param policy: the policy model (``"LstmCollisionPolicy"``).
    :param env: the environment (a Gymnasium env, its registered id, or a VecEnv of any size).
    :param learning_rate: learning rate of the classifier's optimizer; a constant or a schedule of the progress
        remaining (1 at the start of ``learn``, 0 at ``total_timesteps``), evaluated before each training phase
        and logged as ``train/learning_rate``.
    :param train_epochs: full-batch optimisation steps per training phase (the thesis's ``t_max_iter``, 100 there).
    :param class_weight: ``"sqrt"`` weights collision events by ``sqrt(n_safe / n_collisions)`` in the loss;
        ``"balanced"`` by ``n_safe / n_collisions`` itself, a stronger push toward calling events collisions
        (it leaves more safe events called collisions where the memory has no example of them, and the
        decayed tests then never try them); ``None`` is the thesis's plain binary cross-entropy. Both weights
        are counted on the memory, the learner's own outcomes.
    :param pair_weight: what one example of the loss is. ``"pair"``: each distinct (event, action) pair once,
        towards its observed collision rate (the thesis's dataset, where each event is one example);
        ``"flight"``: each flight of a pair once, so that a pair flown 500 times weighs 500 times one flown
        once and the classifier is the maximum-likelihood estimate of the collision probability per flight
        (the class weight then counts flights too). In a world where the event decides the outcome the two
        differ only in how often an event was flown.
    :param forward_term_weight: with several beams judged each on its own (``beam_model="per_beam"``), the
        weight in the loss of the forward beam's own term fitted, by itself, to the forward moves' outcomes
        (the term the seekers judge each beam's window by). 0 trains only the terms' noisy-OR, where a crash
        the side beams' terms explain teaches the forward term nothing. No effect with one beam. On
        ``benchmarks/dynamic.py``'s tuning maps (seeds 0, 6, 7; 3 beams, 4 movers) 1 crashed 41, 21 and 66 times
        in 50,000 steps instead of 94, 119 and 76 (43, 21 and 65 against 86, 114 and 73 at 501082f), but on the
        reporting seeds 1-5 it did not hold: 107.8 crashes on average against 78.0 with 0 (README, Results), so
        the default stays 0.
    :param test_predicted_collisions: probability of flying forward into an *unknown* event that the
        classifier already calls a collision (1.0 in the thesis: every unknown event is flown); otherwise the
        UAV rotates, so that collisions are spent where the classifier is wrong.
    :param test_decay: after each such test that collided, as the classifier said it would, the probability is
        multiplied by this; a test that did not collide resets it to ``test_predicted_collisions``. Below 1
        the learner stops spending crashes on predictions it keeps confirming, so collision events become rare
        once the classifier is right (learn by timesteps then); 1.0 keeps the probability constant. It uses
        nothing but the learner's own outcomes.
    :param random_action_probs: probabilities of forward, left and right in a random movement, while learning
        and in ``predict(deterministic=False)`` (the policy is given them and saves them).
    :param initial_rotation_steps: rotations at the start of each episode (8: one full turn).
    :param speed_schedule: the speed of each new episode, reached with the speed actions: ``True`` raises it by
        one per episode (1, 2, ..., max_speed, 1, ...), a sequence of speeds is flown in turn instead (``(1, 1,
        2, 3)``: half the episodes at speed 1), ``False`` leaves the speed to the env and the movements. An env
        without the speed actions keeps its own speeds (a sequence of speeds there is a warning). On
        ``benchmarks/dynamic.py``'s 3-beam world ``(1, 1, 2, 3)`` crashed 13 % less than ``True`` on six tuning
        seeds and 14 % more on the reporting seeds 1-5 (README, Results).
    :param max_collision_events: stop learning after this many collision events (``s_max_iter``), the model's
        total over all ``learn`` calls (``StopTrainingOnCollisionEvents`` counts from its own start instead);
        ``None`` for no limit but ``total_timesteps``.
    :param collision_info_key: the ``info`` key that tells whether a step collided.
    :param stats_window_size: window size for the rollout logging (episode reward and length means).
    :param tensorboard_log: the log location for TensorBoard (if None, no logging).
    :param policy_kwargs: additional arguments for the policy on creation (``hidden_size``,
        ``input_encoding``, ``threshold``, ``event_window``, ``beam_model``, ``optimizer_kwargs``, ``backoff``,
        ``backoff_min_collisions``).
        With several beams ``beam_model`` defaults to ``"per_beam"``.
    :param verbose: 0 no output, 1 info messages, 2 debug messages.
    :param seed: seed for the pseudo random generators.
    :param device: device (cpu, cuda, ...) on which the code should be run.
    :param _init_setup_model: whether or not to build the network at the creation of the instance.
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"LstmCollisionPolicy": LstmCollisionPolicy}
    policy: LstmCollisionPolicy

    def __init__(
        self,
        policy: str | type[LstmCollisionPolicy],
        env: GymEnv | str | None,
        learning_rate: float | Schedule = 1e-2,
        train_epochs: int = 200,
        class_weight: str | None = "sqrt",
        pair_weight: str = "pair",
        forward_term_weight: float = 0.0,
        test_predicted_collisions: float = 0.1,
        test_decay: float = 0.1,
        random_action_probs: Iterable[float] = (1 / 3, 1 / 3, 1 / 3),
        initial_rotation_steps: int = N_HEADINGS,
        speed_schedule: bool | Sequence[int] = True,
        max_collision_events: int | None = None,
        collision_info_key: str = "collision",
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ) -> None:
        if not (isinstance(policy, str) and policy in self.policy_aliases) and not (
            isinstance(policy, type) and issubclass(policy, LstmCollisionPolicy)
        ):
            raise ValueError(
                f"policy must be one of {sorted(self.policy_aliases)} or a subclass of LstmCollisionPolicy, "
                f"got {policy!r}"
            )
        if not callable(learning_rate):
            check_number(learning_rate, "learning_rate")
            if learning_rate <= 0:
                raise ValueError(f"learning_rate must be a number > 0 or a schedule, got {learning_rate!r}")
            learning_rate = float(learning_rate)  # SB3's schedules take Python numbers only (np.float32 is none)
        check_integer(train_epochs, "train_epochs", 1)
        check_number(forward_term_weight, "forward_term_weight", minimum=0)
        check_number(test_predicted_collisions, "test_predicted_collisions")
        check_number(test_decay, "test_decay")
        check_integer(initial_rotation_steps, "initial_rotation_steps", 0)
        speed_schedule = _check_speed_schedule(speed_schedule)
        check_integer(max_collision_events, "max_collision_events", 1, none=True)
        if not isinstance(collision_info_key, str):
            raise ValueError(
                f"collision_info_key must be a string (a key of the env's info), got {collision_info_key!r}"
            )
        check_integer(stats_window_size, "stats_window_size", 1)
        check_integer(verbose, "verbose", 0)
        check_seed(seed, "seed", below=2**32)  # SB3 seeds np.random with it
        seed = None if seed is None else int(seed)  # SB3 takes Python ints only (np.int64 is none)
        if policy_kwargs is not None and not isinstance(policy_kwargs, dict):
            raise ValueError(f"policy_kwargs must be a dict or None, got {policy_kwargs!r}")
        if tensorboard_log is not None and not isinstance(tensorboard_log, (str, os.PathLike)):
            raise ValueError(f"tensorboard_log must be a directory path or None, got {tensorboard_log!r}")
        probs = check_probabilities(random_action_probs, "random_action_probs", 3, "forward, left, right")
        check_device(device)
        try:
            super().__init__(
                policy,
                env,
                learning_rate,
                policy_kwargs=policy_kwargs,
                stats_window_size=stats_window_size,
                tensorboard_log=tensorboard_log,
                verbose=verbose,
                device=device,
                support_multi_env=True,
                seed=seed,
                supported_action_spaces=(spaces.Discrete,),
            )
        except AssertionError as error:  # SB3 asserts the env's spaces
            raise ValueError(f"env: {error}") from None
        if class_weight not in (None, "balanced", "sqrt"):
            raise ValueError(f"class_weight must be None, 'balanced' or 'sqrt', got {class_weight!r}")
        if pair_weight not in ("pair", "flight"):
            raise ValueError(f"pair_weight must be 'pair' or 'flight', got {pair_weight!r}")
        if not 0.0 <= test_predicted_collisions <= 1.0:
            raise ValueError(f"test_predicted_collisions must be in [0, 1], got {test_predicted_collisions}")
        if not 0.0 <= test_decay <= 1.0:
            raise ValueError(f"test_decay must be in [0, 1], got {test_decay}")
        self.train_epochs = train_epochs
        self.class_weight = class_weight
        self.pair_weight = pair_weight
        self.forward_term_weight = float(forward_term_weight)
        self.test_predicted_collisions = test_predicted_collisions
        self.test_decay = test_decay
        self.random_action_probs = tuple(float(p) for p in probs)
        self.initial_rotation_steps = initial_rotation_steps
        self.speed_schedule = speed_schedule
        self.max_collision_events = max_collision_events
        self.collision_info_key = collision_info_key
        self.memory: EventMemory | None = None
        #: Collision events learned (the thesis's ``s_iter``) and every collision during learning.
        self.num_collision_events = 0
        self.num_crashes = 0
        #: Env steps over every ``learn`` call (the thesis's accumulated movements): ``num_timesteps`` begins again
        #: at 0 in a call with ``reset_num_timesteps=True``, this does not. None until the model is set up.
        self.total_movements: int | None = None
        #: ``total_movements`` at each collision event found: the thesis's Figs 15-16 come from it.
        self.collision_event_timesteps: list[int] = []
        #: Wall time spent in training phases, in seconds.
        self.train_seconds = 0.0
        #: The moving obstacles and sensor noise of the ``UavGridEnv`` the model last learned on
        #: (``{"movers", "mover_speed", "sensor_noise"}``, a map's own movers counted in), saved with it so that
        #: ``sb3-adverse evaluate`` flies it in that world; None before ``learn``, or after learning on another env.
        self.training_world: dict[str, Any] | None = None
        self._rng: np.random.Generator | None = None
        if _init_setup_model:
            self._setup_model()

    # -- set-up -------------------------------------------------------------------------------------------
    def _setup_model(self) -> None:
        self._setup_lr_schedule()
        loaded_rng = self._rng  # a loaded model goes on with the generator it was saved with
        if self.total_movements is None:  # a new model, or one saved before it counted them (then a lower bound)
            self.total_movements = max([self.num_timesteps, *self.collision_event_timesteps])
        self.set_random_seed(self.seed)
        if loaded_rng is not None:
            self._rng = loaded_rng
        elif self._rng is None:
            # Without a seed, from NumPy's global generator, as SB3's algorithms draw: a run seeded globally
            # (stable_baselines3.common.utils.set_random_seed) repeats.
            self._rng = np.random.default_rng(
                self.seed if self.seed is not None else np.random.randint(2**32, dtype=np.int64)
            )
        if not hasattr(self, "test_probability"):  # a new model, or one saved before test_decay existed
            if self.memory is not None:  # loaded from such a zip: it learned without the decay
                self.test_decay = 1.0
            #: The probability of testing a predicted collision now (``test_decay`` changes it as tests come in).
            self.test_probability = self.test_predicted_collisions
        if "random_action_probs" in self.policy_kwargs:
            raise ValueError("policy_kwargs: give random_action_probs to the learner, which passes it to the policy")
        if "risky_actions" in self.policy_kwargs:
            raise ValueError("policy_kwargs: risky_actions are learned (the actions seen to collide), not given")
        # A copy: the caller's dict may build the next learner, for an env of other beams.
        self.policy_kwargs = dict(self.policy_kwargs)
        self._check_env_observation(self.env)
        env_beams = self._env_beams()
        beams = env_beams or 1
        if beams > 1 and "beams" not in self.policy_kwargs:
            self.policy_kwargs["beams"] = beams  # saved with the model, so load needs no env to rebuild it
        if beams > 1 and self.memory is None:
            # A new model of several beams judges each beam on its own (chosen on the maps of seeds 0, 6 and 7,
            # dynamic.py's 3-beam world); a loaded one keeps the beam model it was saved with ("joint" before).
            self.policy_kwargs.setdefault("beam_model", "per_beam")
        self._check_rate(1.0)  # the optimizer starts at the schedule's first value
        # A loaded model's memory says which actions collided, so its policy gets their heads back.
        self.policy = self._build_policy(self.memory.risky_actions() if self.memory is not None else ())
        if env_beams is not None and self.policy.beams != env_beams:
            raise ValueError(
                f"policy_kwargs['beams'] must be the env's beams, {env_beams}, got {self.policy.beams!r} "
                "(a policy of other beams would read the env's windows as if they were of other lengths)"
            )
        self.policy = self.policy.to(self.device)
        if self.memory is None:
            self.memory = EventMemory(self.policy.event_size)
        elif self.memory.event_size != self.policy.event_size:
            raise ValueError(
                f"the memory holds events of {self.memory.event_size} values but the policy forms events of "
                f"{self.policy.event_size}"
            )
        self._speed_actions = has_speed_actions(self.action_space)
        # A loaded zip gives the speeds back as a JSON list.
        self.speed_schedule = _check_speed_schedule(self.speed_schedule)
        if isinstance(self.speed_schedule, tuple) and max(self.speed_schedule) > self._max_speed():
            raise ValueError(
                f"speed_schedule must hold speeds 1..{self._max_speed()} (the env's max_speed), "
                f"got {self.speed_schedule!r}"
            )
        # The default (True) schedules the speeds where the env has speed actions; only speeds asked for by name
        # are worth a warning where it has none. Said when the learner was built, not again at each load.
        if isinstance(self.speed_schedule, tuple) and not self._speed_actions and not _LOADING.get():
            warnings.warn(
                "speed_schedule needs the speed actions 3 faster and 4 slower (UavGridEnv(speed_control=True)); "
                "without them the learner only meets the speeds the env starts at",
                stacklevel=3,  # the line that built the learner (this runs in __init__)
            )
        self._cumulative_probs = np.cumsum(self.random_action_probs)
        self._reset_prediction_cache()
        if not hasattr(self, "_episodes"):  # a loaded model keeps its episodes (speed schedule, warm-up, window)
            self._episodes: np.ndarray | None = None

    def _build_policy(self, risky_actions: Iterable[int]) -> LstmCollisionPolicy:
        """A new policy of the model's spaces and ``policy_kwargs`` (on the CPU), its weights drawn from PyTorch's
        global generator."""
        try:
            return self.policy_class(
                self.observation_space,
                self.action_space,
                self.lr_schedule,
                random_action_probs=self.random_action_probs,
                risky_actions=tuple(risky_actions),
                **self.policy_kwargs,
            )
        except TypeError as error:
            if "unexpected keyword argument" not in str(error):
                raise
            given_by_learner = {"self", "kwargs", "observation_space", "action_space", "lr_schedule", "risky_actions"}
            given_by_learner.add("random_action_probs")
            known = sorted(set(inspect.signature(self.policy_class.__init__).parameters) - given_by_learner)
            raise ValueError(
                f"policy_kwargs: {str(error).split('argument ')[-1]} is not an argument of "
                f"{self.policy_class.__name__} ({', '.join(known)})"
            ) from None

    @property
    def risky_actions(self) -> list[int]:
        """Actions other than forward seen to collide (a mover can hit a UAV that rotates in place); the
        classifier models each one's collision probability from its first collision on."""
        return list(self.policy.risky_actions)

    def _env_config(self, env: GymEnv | None = None) -> Any:
        """The config of a ``UavGridEnv`` (``env``, else the model's; batched or wrapped; None for any other
        env, or without one)."""
        env = self.env if env is None else env
        try:
            if isinstance(env, VecEnv):
                return env.get_attr("config")[0]
            return getattr(env.unwrapped, "config", None)
        except (AttributeError, IndexError, TypeError):
            return None

    def _env_beams(self) -> int | None:
        """The beams of a ``UavGridEnv`` (batched or wrapped; None for any other env, or without one)."""
        beams = getattr(self._env_config(), "beams", None)
        return None if beams is None else int(beams)

    def _check_env_observation(self, env: GymEnv | None) -> None:
        """Refuse an env whose observation is not the readings then the speed in raw cells, which the learner
        would misread without an error: a goal-mode ``UavGridEnv``, observations normalised by ``VecNormalize``,
        or a wrapper's change of a ``UavGridEnv``'s observations."""
        if env is None:
            return
        config = self._env_config(env)
        if getattr(config, "goal_mode", False):
            raise ValueError(
                "env: the learner learns the collision task, whose observation is the readings then the speed; "
                "a goal-mode UavGridEnv (goal=...) appends the goal's bearing and distance, which it would read as "
                "readings and speed. Train it on UavGridEnv without goal; GoalSeeker, BugSeeker and MapSeeker "
                "then fly it in goal mode"
            )
        normalize = unwrap_vec_wrapper(env, VecNormalize) if isinstance(env, VecEnv) else None
        if normalize is not None and normalize.norm_obs:
            raise ValueError(
                "env: VecNormalize(norm_obs=True) rescales the observations, and the learner's memory keys "
                "events by their raw cells; use VecNormalize(norm_obs=False) or no VecNormalize"
            )
        own = getattr(config, "observation_space", None)
        if isinstance(own, spaces.Box) and env.observation_space != own:
            raise ValueError(
                f"env: a wrapper changes the UavGridEnv's observations {own} into {env.observation_space}; the "
                "learner reads them as raw readings and the speed (a rescaled, normalised or stacked observation "
                "would be misread), so learn on the env's own observations (UavGridEnv(window=...) gives more "
                "readings)"
            )

    def _excluded_save_params(self) -> list[str]:
        return [
            *super()._excluded_save_params(),
            "_verdicts",
            "_risks",
            "_classify",
            "_classify_actions",
            "_logs_pending",
            "_logged_in_call",
            "_trainings_since_dump",
            "_cumulative_probs",
            "_speed_actions",
            "_snapshot_of",
        ]

    def set_random_seed(self, seed: int | None = None) -> None:
        """SB3's ``set_random_seed`` (Python, NumPy, PyTorch, the action space, the env), and the learner's own
        generator of movements, so that ``set_random_seed(s)`` then ``learn`` repeats a model built with
        ``seed=s`` from the same weights. ``None`` changes nothing, as in SB3.

        It leaves every generator where building the model with ``seed=s`` leaves it, PyTorch's global one too:
        on a built model it draws, and drops, the initial weights of a new policy, as building one drew them
        before learning. So the two stay alike among movers as well, where the head that models a rotation or
        speed change first seen to collide (``add_risky_action``) draws its initial weights from that generator
        mid-learning."""
        super().set_random_seed(seed)
        if seed is None:
            return
        self._rng = np.random.default_rng(seed)
        if getattr(self, "policy", None) is not None:  # else the model is being built (or loaded) right now
            self._build_policy(())

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        # The optimizer too, as in SB3's algorithms, so that Adam's moments survive save and load.
        return ["policy", "policy.optimizer"], []

    def set_parameters(
        self,
        load_path_or_dict: str | dict[str, dict],
        exact_match: bool = True,
        device: th.device | str = "auto",
    ) -> None:
        """SB3's ``set_parameters``; while ``load`` restores a zip saved before the optimizer state was saved (it
        has the policy alone), the optimizer starts afresh, with a warning, instead of the zip being refused.

        The parameters may come from a model of the same kwargs that modelled other actions than forward (its
        heads grow as rotations are seen to collide): the policy takes its heads and ``risky_actions`` with
        them, and predicts as that model does. The memory is not a parameter and stays; ``learn`` models again
        every action it saw collide."""
        legacy = isinstance(load_path_or_dict, dict) and set(load_path_or_dict) == {"policy"}
        if _LOADING.get() and exact_match and legacy:
            warnings.warn(
                "this model was saved without its optimizer state (before it was saved with the model): "
                "the optimizer starts afresh; save the model again to keep it",
                stacklevel=2,
            )
            self.policy.load_state_dict(load_path_or_dict["policy"])  # still strict about the network
        else:
            super().set_parameters(load_path_or_dict, exact_match, device)
        # The cached verdicts and the NumPy snapshot belong to the weights just replaced (in load, to the
        # freshly initialised ones), so they are taken again from the new weights.
        self._reset_prediction_cache()

    def __getstate__(self) -> dict[str, Any]:
        # The NumPy snapshots are closures, which pickle cannot store; a copy takes them again from its weights,
        # the same weights, so its cached verdicts still hold.
        return {k: v for k, v in self.__dict__.items() if k not in ("_classify", "_classify_actions")}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        if "policy" in state:
            self._take_snapshots()

    def _take_snapshots(self) -> None:
        """NumPy copies of the classifier, for one event at a time while flying."""
        self._classify = self.policy.numpy_classifier()
        self._classify_actions = self.policy.numpy_classifier(all_actions=True) if self.risky_actions else None
        self._snapshot_of = self._weights()

    def _weights(self) -> dict[str, th.Tensor]:
        """A copy of the policy's weights, so that ``learn`` can tell the snapshots no longer hold when they were
        changed outside training (``policy.load_state_dict``, ``vector_to_parameters``, another policy set)."""
        return {name: tensor.detach().clone() for name, tensor in self.policy.state_dict().items()}

    def _snapshots_hold(self) -> bool:
        now, then = self.policy.state_dict(), self._snapshot_of
        return now.keys() == then.keys() and all(th.equal(now[name], then[name]) for name in now)

    def _reset_prediction_cache(self) -> None:
        # The classifier only changes in training, so each event's verdict is computed once per phase.
        self._take_snapshots()
        self._verdicts: dict[tuple[int, ...], bool] = {}
        #: Every action's collision probability per event, once some action besides forward is modelled.
        self._risks: dict[tuple[int, ...], np.ndarray] = {}
        if len(self.memory) and self.num_collision_events > 0:
            self._add_verdicts([tuple(event) for event in self.memory.events.tolist()])

    def _add_verdicts(self, keys: list[tuple[int, ...]]) -> None:
        if self._classify_actions is None:
            danger = self._classify(np.asarray(keys)) >= self.threshold
        else:
            risks = self._classify_actions(np.asarray(keys))
            self._risks.update(zip(keys, risks))
            danger = risks[:, FORWARD] >= self.threshold
        self._verdicts.update(zip(keys, danger.tolist()))

    def _escape(self, key: tuple[int, ...]) -> int:
        """The thesis's random rotation away from a predicted collision; once other actions are modelled, the
        action of lowest predicted risk, the drawn rotation winning ties.

        Between two rotations predicted safe this takes the safer one, which can hold a UAV facing walls among
        movers for most of its steps (dynamic.py b3 seed 3's learner flew forward on 3,260 of 50,000). The
        drawn one, as a deterministic policy flies (``escape_actions(steady=True)``), was tried and not adopted:
        on seed 0's maps it crashed 46 % (1 beam) and 97 % (3 beams) more while learning, for 0.9 and 1.1
        held-out collisions per 1000 steps against 1.0 and 0.6; on seeds 1-5 with one beam 181 training crashes
        against 143, and 6.90 held-out collisions against 1.70 (``results/dynamic_steady_escape_b1/``)."""
        left = self._rng.random() < 0.5
        if self._classify_actions is None:
            return LEFT if left else RIGHT
        # A rotation (forward only where both are riskier): the speed is the schedule's while learning.
        risks = self._risks[key][None, : RIGHT + 1]
        return int(escape_actions(risks, np.array([left]), self.threshold, steady=False)[0])

    @property
    def threshold(self) -> float:
        return self.policy.threshold

    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """SB3's ``predict``: forward unless a collision is predicted, then a rotation (see the policy); an
        observation of another shape than the env's is a ValueError naming ``observation``."""
        check_bool(deterministic, "deterministic")
        try:
            return super().predict(observation, state, episode_start, deterministic)
        except ValueError as error:
            if "observation shape" not in str(error):
                raise
            shape = self.observation_space.shape
            raise ValueError(
                f"observation must have shape {shape} or (n_envs, {', '.join(map(str, shape))}), got "
                f"{np.shape(observation)}"
            ) from None

    def predict_collision(self, events: np.ndarray) -> np.ndarray:
        """Collision probabilities of an int array ``(N, window + 1)`` of events in raw cells."""
        return self.policy.predict_collision(events)

    @property
    def movements_per_event(self) -> np.ndarray:
        """Env steps between consecutive collision events (the thesis's Fig. 15)."""
        return np.diff(np.asarray([0, *self.collision_event_timesteps]))

    # -- data gathering -----------------------------------------------------------------------------------
    def _begin_episodes(self, envs: np.ndarray) -> None:
        """Start a new run in ``envs``: a full rotation, then the next speed of the schedule."""
        self._warmup[envs] = self.initial_rotation_steps
        self._episodes[envs] += 1
        self._event_state_reset[envs] = True

    def _target_speeds(self) -> np.ndarray:
        """Each env's speed for this run: 1, 2, ..., max_speed, 1, ... by episode, or the given speeds in turn."""
        if isinstance(self.speed_schedule, tuple):
            return np.asarray(self.speed_schedule)[(self._episodes - 1) % len(self.speed_schedule)]
        return (self._episodes - 1) % self._max_speed() + 1

    def _max_speed(self) -> int:
        return int(self.observation_space.high[self.policy.speed_index])

    def _random_movement(self) -> int:
        u = self._rng.random()
        probs = self._cumulative_probs
        return FORWARD if u < probs[0] else (LEFT if u < probs[1] else RIGHT)

    def _choose_actions(
        self, obs: np.ndarray, events: np.ndarray, event_keys: list[tuple[int, ...]]
    ) -> tuple[np.ndarray, list[tuple[int, tuple, bool]]]:
        """Algorithm 3 for every env (``event_keys``: each env's event as a memory key); returns the actions and
        the events being flown forward."""
        actions = np.empty(len(obs), dtype=np.int64)
        warmup = self._warmup > 0
        actions[warmup] = RIGHT
        self._warmup[warmup] -= 1
        busy = warmup
        if self.speed_schedule and self._speed_actions:
            speed, target = events[:, self.policy.window].astype(np.int64), self._target_speeds()
            adjust = ~warmup & (speed != target)
            actions[adjust] = np.where(speed[adjust] < target[adjust], FASTER, SLOWER)
            busy = warmup | adjust
        active = np.flatnonzero(~busy).tolist()
        keys = [event_keys[i] for i in active]
        known = [key in self.memory for key in keys]
        cautious = self.test_predicted_collisions < 1.0
        trained = self.num_collision_events > 0  # an untrained classifier has no opinion yet
        risk_aware = self._classify_actions is not None
        if trained:
            # One batched call for every verdict this step needs (known events, and unknown ones when cautious).
            needed = [is_known or cautious or risk_aware for is_known in known]
            missing = [k for k, need in zip(keys, needed) if need and k not in self._verdicts]
            if missing:
                self._add_verdicts(list(dict.fromkeys(missing)))
        # Once some pair had both outcomes, a known event's label is one sample of a chance: it is tested again
        # like an unknown one. In a world that is a function of the event this never happens.
        retest = self.memory.mixed_outcomes
        flown: list[tuple[int, tuple, bool]] = []  # (env, event, whether it tests a predicted collision)
        for i, key, is_known in zip(active, keys, known):
            danger = trained and (is_known or cautious) and self._verdicts[key]
            if not is_known and not (danger and self._rng.random() >= self.test_probability):
                actions[i] = FORWARD
                flown.append((i, key, danger))
            elif danger and retest and self._rng.random() < self.test_probability:
                actions[i] = FORWARD
                flown.append((i, key, True))
            elif danger:
                actions[i] = self._escape(key)
            else:
                actions[i] = self._random_movement()
                if risk_aware and self._risks[key][actions[i]] >= self.threshold:
                    actions[i] = self._escape(key)  # the random movement would be hit: take the safest action
        return actions, flown

    def collect_events(self, env: VecEnv, callback: BaseCallback, total_timesteps: int) -> int | None:
        """One data-gathering phase: step until a new collision event is found or the budget is spent.

        :return: the number of new collision events, or None when a callback stopped learning.
        """
        callback.on_rollout_start()
        if self._logs_pending:
            self.dump_logs()
        key = self.collision_info_key
        try:
            return self._gather(env, callback, total_timesteps)
        except KeyError as error:
            if error.args != (key,):
                raise
            raise ValueError(
                f"collision_info_key: the env's info has no key {key!r} (the env must say in info[{key!r}] whether "
                "a step collided; UavGridEnv's key is 'collision')"
            ) from None

    def _gather(self, env: VecEnv, callback: BaseCallback, total_timesteps: int) -> int | None:
        """The steps of ``collect_events``, from its first to ``on_rollout_end``."""
        new_collisions = 0
        key = self.collision_info_key
        while new_collisions == 0 and self.num_timesteps < total_timesteps:
            obs = self._last_obs
            events, self._event_state = self.policy.events_from_observations(
                obs, self._event_state, self._event_state_reset
            )
            self._event_state_reset[:] = False
            event_keys = [tuple(event) for event in events.astype(np.int64).tolist()]
            actions, flown = self._choose_actions(obs, events, event_keys)
            new_obs, rewards, dones, infos = env.step(actions)
            self.num_timesteps += env.num_envs
            self.total_movements += env.num_envs
            # Any action can crash once movers fly (one is hit in place); in a static world only forward does.
            collided = [bool(info[key]) for info in infos]
            # Counted before the callbacks, so that what they see (an audit's crashes) includes this step.
            self.num_crashes += sum(collided)
            callback.update_locals(locals())
            if not callback.on_step():
                # As SB3's algorithms drop the step from their buffers, its outcome does not reach the memory (so a
                # stop on collision events stays exact); the learner keeps in step with the env, so that learning
                # again goes on from the env's current observation.
                self._end_step(new_obs, dones, infos)
                return None
            tested_now = set()
            for i, event, tested in flown:
                if tested and event not in tested_now:  # one outcome per event, when several envs flew it
                    tested_now.add(event)
                    confirmed = self.test_probability * self.test_decay
                    self.test_probability = confirmed if collided[i] else self.test_predicted_collisions
            # Every action of every env counts in the memory: a pair's first collision is a new collision event.
            for event, action, hit in zip(event_keys, actions.tolist(), collided):
                if self.memory.record(event, action, hit):
                    new_collisions += 1
                    self.num_collision_events += 1
                    self.collision_event_timesteps.append(self.total_movements)
                    if action != FORWARD:
                        self.policy.add_risky_action(action)
            self._end_step(new_obs, dones, infos)
        callback.on_rollout_end()
        return new_collisions

    def _end_step(self, new_obs: np.ndarray, dones: np.ndarray, infos: list[dict[str, Any]]) -> None:
        """Finished episodes begin again (warm-up, speed schedule), and the next step starts from ``new_obs``."""
        done = np.flatnonzero(dones)
        if len(done):
            self._update_info_buffer([infos[i] for i in done], dones[done])
            self._episode_num += len(done)
            self._begin_episodes(done)
        self._last_obs = new_obs
        self._last_episode_starts = dones

    def _check_rate(self, progress_remaining: float) -> None:
        """A schedule's learning rate must be a number > 0 (torch's own error does not name the argument)."""
        rate = self.lr_schedule(progress_remaining)
        if not (isinstance(rate, (int, float, np.number)) and np.isfinite(rate) and rate > 0):
            raise ValueError(
                f"learning_rate: the schedule gave {rate!r} at progress_remaining {progress_remaining:.3f}; it must "
                "give a number > 0"
            )

    # -- training -----------------------------------------------------------------------------------------
    def train(self) -> None:
        """Full-batch optimisation of the classifier on the whole memory for ``train_epochs`` steps."""
        start = time.perf_counter()
        self.policy.set_training_mode(True)
        self._check_rate(self._current_progress_remaining)
        self._update_learning_rate(self.policy.optimizer)
        pair_events, pair_actions, flown, collided = self.memory.pairs()
        # Each distinct pair once, with its observed collision rate as the target (0 or 1 in a static world).
        rows = np.isin(pair_actions, [FORWARD, *self.risky_actions])
        events = th.as_tensor(pair_events[rows], device=self.device)
        labels = th.as_tensor(collided[rows] / flown[rows], dtype=th.float32, device=self.device)
        columns = th.as_tensor(pair_actions[rows], device=self.device)
        # Examples per pair: one, or one per flight (the likelihood of every flight's outcome).
        counts = th.as_tensor(
            flown[rows] if self.pair_weight == "flight" else np.ones(int(rows.sum())),
            dtype=th.float32,
            device=self.device,
        )
        n_collisions = float((labels * counts).sum())
        pos_weight = None
        if not self.risky_actions:
            weight = self._collision_weight(labels, counts)
            pos_weight = None if weight is None else th.tensor(weight, device=self.device)
        elif self.class_weight is not None:
            # Counted per action: rotations are hit far less often than forward moves.
            weights = th.ones(int(self.action_space.n), device=self.device)
            for action in [FORWARD, *self.risky_actions]:
                mine = columns == action
                weight = self._collision_weight(labels[mine], counts[mine])
                if weight is not None:
                    weights[action] = weight
            pos_weight = weights[columns]
        example_weight = None if self.pair_weight == "pair" else counts / counts.mean()

        # The forward beam's own term is also fitted as a classifier of forward moves by itself: under the
        # noisy-OR a crash the side beams' terms already explain teaches it nothing, and a reading at the speed
        # with clear diagonals was then called safe (dynamic.py's b3 seed 3 in the README).
        term_rows = columns == FORWARD if self.forward_term_weight and self.policy.terms > 1 else None

        def loss_of(logits: th.Tensor, rows: th.Tensor | slice) -> th.Tensor:
            def pick(t: th.Tensor | None) -> th.Tensor | None:
                return t if t is None or t.dim() == 0 else t[rows]

            return F.binary_cross_entropy_with_logits(
                logits, labels[rows], weight=pick(example_weight), pos_weight=pick(pos_weight)
            )

        distinct = self.policy.distinct_sequences(events)
        for _ in range(self.train_epochs):
            # Each pair's own action's logit: with forward alone (a static world) the thesis's classifier.
            action_logits, forward_term = self.policy.logits_and_forward_term(events, distinct)
            loss = loss_of(action_logits.gather(1, columns[:, None]).squeeze(1), slice(None))
            if term_rows is not None:
                loss = loss + self.forward_term_weight * loss_of(forward_term[term_rows], term_rows)
            self.policy.optimizer.zero_grad()
            loss.backward()
            self.policy.optimizer.step()
        self._n_updates += self.train_epochs
        self.policy.set_training_mode(False)
        self.policy.fit_backoff(pair_events, pair_actions, flown, collided)
        self._reset_prediction_cache()
        self.train_seconds += time.perf_counter() - start
        previous = self.collision_event_timesteps[-2] if len(self.collision_event_timesteps) > 1 else 0
        self.logger.record("train/loss", loss.item())
        self.logger.record("train/dataset_size", len(self.memory))
        self.logger.record("train/dataset_pairs", int(rows.sum()))
        self.logger.record("train/dataset_collisions", int(n_collisions))
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("rollout/movements_per_event", self.total_movements - previous)

    def _collision_weight(self, labels: th.Tensor, counts: th.Tensor) -> float | None:
        """The loss weight of collisions among pairs of collision rates ``labels``, each counted ``counts``
        times, by ``class_weight``; None for no weight, or where only one class is present."""
        n_collisions, n = float((labels * counts).sum()), float(counts.sum())
        if self.class_weight is None or not 0 < n_collisions < n:
            return None
        ratio = (n - n_collisions) / n_collisions
        return ratio if self.class_weight == "balanced" else ratio**0.5

    def dump_logs(self) -> None:
        """Write the log: SB3's rollout and time keys beside the thesis's."""
        time_elapsed = max((time.time_ns() - self.start_time) / 1e9, sys.float_info.epsilon)
        fps = int((self.num_timesteps - self._num_timesteps_at_start) / time_elapsed)
        if self.ep_info_buffer:
            self.logger.record("rollout/ep_rew_mean", safe_mean([info["r"] for info in self.ep_info_buffer]))
            self.logger.record("rollout/ep_len_mean", safe_mean([info["l"] for info in self.ep_info_buffer]))
        # The counts as they stand at the write (a phase's dump comes before any further step).
        self.logger.record("rollout/collision_events", self.num_collision_events)
        self.logger.record("rollout/total_movements", self.total_movements)
        self.logger.record("rollout/crashes", self.num_crashes)
        self.logger.record("time/fps", fps)
        self.logger.record("time/time_elapsed", int(time_elapsed), exclude="tensorboard")
        self.logger.record("time/total_timesteps", self.num_timesteps, exclude="tensorboard")
        self.logger.dump(step=self.num_timesteps)
        self._logs_pending = False
        self._trainings_since_dump = 0
        self._logged_in_call = True

    def learn(
        self: SelfAdverseEventLearner,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 1,
        tb_log_name: str = "AdverseEventLearner",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfAdverseEventLearner:
        """
        Gather events and train on every new collision event until ``total_timesteps`` env steps (or
        ``max_collision_events``, or a callback says stop).

        :param total_timesteps: env steps to take (summed over envs).
        :param callback: callback(s) called at every step, SB3's or this package's.
        :param log_interval: write the log after every ``log_interval`` training phases (counted since the
            last write, like SB3's off-policy algorithms count episodes; one phase may learn several collision
            events when several envs collide in the same step), and at the end of ``learn`` when a phase is not
            yet written: ``ceil(phases / log_interval)`` writes in all, or one at the end of a call that took
            steps and learned no event (once the classifier is right, events are rare).
        :param tb_log_name: the name of the run for TensorBoard logging.
        :param reset_num_timesteps: whether to reset the current timestep number (used in logging). With
            False the learner goes on where it stopped: ``learn(a)`` then ``learn(b, reset_num_timesteps=False)``
            is ``learn(a + b)`` exactly (with a constant learning rate, and ``a`` a multiple of the number of
            envs), also across ``save`` and ``load(path, env=the same env, force_reset=False)``, since the zip
            holds the episode state of the learner; the env's own state is not in the zip, so a new env (or
            ``force_reset``) starts new episodes. "The same env" is the VecEnv ``model.get_env()`` gave (or one
            wrapped in ``Monitor`` already): a bare Gymnasium env is wrapped anew in SB3's ``Monitor``, which must
            be reset before it steps, as with any SB3 algorithm. A callback that stops learning stops it before
            that step's outcome reaches the memory, as SB3's algorithms drop it from their buffers; the learner
            stays in step with the env. A schedule's progress is measured over each call, as in SB3.
        :param progress_bar: display a progress bar using tqdm and rich.
        """
        integral = isinstance(total_timesteps, (float, np.floating)) and np.isfinite(total_timesteps)
        if not (is_integer(total_timesteps) or (integral and total_timesteps == int(total_timesteps))):
            raise ValueError(f"total_timesteps must be an integer >= 0 (env steps), got {total_timesteps!r}")
        if total_timesteps < 0:
            raise ValueError(f"total_timesteps must be an integer >= 0 (env steps), got {total_timesteps!r}")
        check_integer(log_interval, "log_interval", 1)
        if not isinstance(tb_log_name, str):
            raise ValueError(f"tb_log_name must be a string, got {tb_log_name!r}")
        check_bool(reset_num_timesteps, "reset_num_timesteps")
        check_bool(progress_bar, "progress_bar")
        if self.env is None:  # SB3 asserts it, with no message
            raise RuntimeError("learn: the model has no env (loaded without one); call set_env(env) first")
        if self._last_obs is not None and len(self._last_obs) != self.env.num_envs:
            self._last_obs = None  # another number of envs (loaded with force_reset=False): new episodes
        # A new env episode (the env is reset when the model has no last observation) starts the learner's too.
        env_reset = reset_num_timesteps or self._last_obs is None
        total_timesteps, callback = self._setup_learn(
            total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar
        )
        self.training_world = world_of(self._env_config())
        # The policy models every action its memory saw collide (parameters set from a model that had not met
        # them may have dropped their heads); a no-op otherwise.
        for action in self.memory.risky_actions():
            self.policy.add_risky_action(action)
        if not self._snapshots_hold():  # weights set outside training (model.policy.load_state_dict, ...)
            self._reset_prediction_cache()
        n_envs = self.env.num_envs
        if self._episodes is None or env_reset or len(self._episodes) != n_envs:
            self._episodes = np.zeros(n_envs, dtype=np.int64)
            self._warmup = np.zeros(n_envs, dtype=np.int64)
            self._event_state_reset = np.ones(n_envs, dtype=bool)
            self._event_state = None
            self._begin_episodes(np.arange(n_envs))
        self._logs_pending = False
        self._trainings_since_dump = 0
        self._logged_in_call = False
        callback.on_training_start(locals(), globals())
        while self.num_timesteps < total_timesteps and not self._reached_max_events():
            new_collisions = self.collect_events(self.env, callback, total_timesteps)
            if new_collisions is None:
                break
            if new_collisions > 0:
                # As SB3's algorithms do before each training phase, so that a learning-rate schedule advances.
                self._update_current_progress_remaining(self.num_timesteps, total_timesteps)
                self.train()
                self._trainings_since_dump += 1
                self._logs_pending = self._trainings_since_dump >= log_interval
        callback.on_training_end()
        # A call that learned no event writes once too, so that its run shows the episodes it flew.
        stepped = self.num_timesteps > self._num_timesteps_at_start  # SB3's _setup_learn set it
        if self._trainings_since_dump > 0 or (not self._logged_in_call and stepped):
            self.dump_logs()
        return self

    def _reached_max_events(self) -> bool:
        return self.max_collision_events is not None and self.num_collision_events >= self.max_collision_events

    # -- persistence --------------------------------------------------------------------------------------
    def save(
        self,
        path: str | pathlib.Path | io.BufferedIOBase,
        exclude: Iterable[str] | None = None,
        include: Iterable[str] | None = None,
        overwrite: bool = True,
    ) -> None:
        """Save as SB3 does, but atomically: the zip is written next to ``path`` and then moved onto it, so an
        interrupted save leaves any earlier file at ``path`` intact. A file it replaces keeps its mode; a new one
        gets the mode the umask gives new files (as ``open`` would), not the temporary file's 0600.

        :param overwrite: False: never replace a file at ``path``, even one that another process created while
            this model was learning; the save then raises ``FileExistsError`` and the file is left as it was.
            True replaces a file the user may write to, but never a read-only one (no write permission for this
            user, or no write bit at all, which holds root back too): that is the user saying "do not replace",
            which ``os.replace`` would ignore, so the save raises ``PermissionError`` naming ``path`` and leaves
            the file as it was.
        """
        check_bool(overwrite, "overwrite")
        if isinstance(path, io.BufferedIOBase):
            return super().save(path, exclude, include)
        if not isinstance(path, (str, os.PathLike)):
            raise ValueError(f"path must be a file path or a binary file object, got {path!r}")
        path = pathlib.Path(path)
        if path.suffix == "":
            path = path.with_suffix(".zip")
        if path.is_dir():
            raise IsADirectoryError(f"path: {path} is a directory; name the zip to write, e.g. {path / 'model.zip'}")
        above = file_in_the_way(path.parents)
        if above is not None:
            raise NotADirectoryError(f"path: {path} lies in {above}, which is a file, not a folder")

        def write(tmp: str) -> None:
            with open(tmp, "wb") as file:
                super(AdverseEventLearner, self).save(file, exclude, include)

        try:
            write_new(path, write, overwrite)
        except FileExistsError:
            raise FileExistsError(f"path: {path} exists; it was not replaced") from None
        except PermissionError:
            raise PermissionError(f"path: {path} is read-only; it was not replaced (make it writable first)") from None

    def set_env(self, env: GymEnv, force_reset: bool = True) -> None:
        """SB3's ``set_env``, with errors that name the argument: an env of other spaces, or of another number of
        envs, is a ValueError; so is one whose observation the learner would misread (a goal-mode UavGridEnv,
        ``VecNormalize`` of the observations)."""
        if not isinstance(env, (gym.Env, VecEnv)):
            raise ValueError(f"env must be a Gymnasium env or an SB3 VecEnv, got {env!r}")
        self._check_env_observation(env)
        try:
            super().set_env(env, force_reset)
        except AssertionError as error:  # SB3 asserts the number of envs
            raise ValueError(f"env: {error}") from error
        except ValueError as error:
            raise ValueError(f"env: its spaces differ from those the model was trained on: {error}") from error

    @classmethod
    def _check_load_arguments(cls, values: dict[str, Any]) -> dict[str, Any]:
        """The constructor's checks of the arguments ``load`` is given (as ``kwargs`` or ``custom_objects``),
        which SB3 sets on the model unchecked: a bad one is named here, before the zip is read, instead of failing
        later or being blamed on the file. Returns ``values`` with the seed and a constant learning rate as the
        Python numbers the constructor makes of them (SB3 refuses NumPy's)."""
        own = set(inspect.signature(cls.__init__).parameters) - {"self", "policy", "env", "device", "_init_setup_model"}
        checked = {name: value for name, value in values.items() if name in own}
        if not checked:
            return values
        # Quiet and on the CPU: this learner is never used, so it must not say which device it would take.
        check_integer(checked.get("verbose", 0), "verbose", 0)
        built = cls("LstmCollisionPolicy", None, _init_setup_model=False, **{**checked, "verbose": 0, "device": "cpu"})
        return values | {name: getattr(built, name) for name in ("seed", "learning_rate") if name in checked}

    @classmethod
    def load(  # type: ignore[override]
        cls: type[SelfAdverseEventLearner],
        path: str | pathlib.Path | io.BufferedIOBase,
        env: GymEnv | None = None,
        device: th.device | str = "auto",
        custom_objects: dict[str, Any] | None = None,
        print_system_info: bool = False,
        force_reset: bool = True,
        **kwargs: Any,
    ) -> SelfAdverseEventLearner:
        """SB3's ``load``, with errors that say which argument is wrong: ``path`` (missing, not a zip, not a
        saved model) or ``env`` (spaces other than those the model was trained on)."""
        if isinstance(path, (str, os.PathLike)):
            given = pathlib.Path(path)
            if not given.is_file() and not pathlib.Path(f"{given}.zip").is_file():  # SB3 tries "<path>.zip" too
                if given.is_dir():
                    raise IsADirectoryError(f"path: {path} is a directory; name the saved model's zip file")
                raise FileNotFoundError(f"path: {path} does not exist")
        elif not isinstance(path, io.BufferedIOBase):
            raise ValueError(f"path must be a file path or a binary file object, got {path!r}")
        check_device(device)  # else the failure below would blame the file
        if custom_objects:
            custom_objects = cls._check_load_arguments(custom_objects)
        kwargs = cls._check_load_arguments(kwargs)
        token = _LOADING.set(True)
        not_a_model = f"path: {path} is not a saved {cls.__name__} model"
        try:
            return super().load(path, env, device, custom_objects, print_system_info, force_reset, **kwargs)
        except FileNotFoundError:
            raise
        except (zipfile.BadZipFile, KeyError, AssertionError, EOFError) as error:
            raise ValueError(f"{not_a_model} ({error})") from error
        except json.JSONDecodeError as error:  # its "data" is not the JSON SB3 wrote
            raise ValueError(f"{not_a_model} (corrupt data: {error})") from error
        except (TypeError, RuntimeError, pickle.UnpicklingError) as error:  # another algorithm's, or corrupt tensors
            first = (str(error).splitlines() or [type(error).__name__])[0].split(". ")[0]
            raise ValueError(f"{not_a_model} ({first})") from error
        except ValueError as error:
            message = str(error)
            if "spaces do not match" in message:
                raise ValueError(f"env: its spaces differ from those the model was trained on: {message}") from error
            if "zip-file" in message:
                raise ValueError(f"{not_a_model} (not a zip file)") from error
            if message.startswith("policy must be"):  # the zip's policy is another algorithm's
                raise ValueError(f"{not_a_model} (it holds another algorithm's policy)") from error
            raise
        finally:
            _LOADING.reset(token)
