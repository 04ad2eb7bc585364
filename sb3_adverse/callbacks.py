"""Callbacks for the adverse-event learner: the thesis's stopping rule, the cube audit during learning, held-out
flights during learning (for a model no cube can audit), and a progress bar that prints either audit."""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import DISABLED, KVWriter, Logger
from tqdm import tqdm

from envs.checks import check_integer
from sb3_adverse.adverse_event import LstmCollisionPolicy, check_learner
from sb3_adverse.flights import env_kwargs_for, evaluate_flights, held_out_maps
from sb3_adverse.scoring import cube_for, evaluate_event_classifier


def write_now(logger: Logger, values: dict[str, float], step: int) -> None:
    """Write ``values`` to every output of ``logger`` at ``step`` at once. An audit made in the middle of a
    gathering phase would otherwise wait for the learner's next dump, the next collision event (ever rarer as
    it learns), and a later audit would overwrite it; and this leaves what the learner recorded for its own
    dump, every ``log_interval`` training phases (SB3's ``EvalCallback`` dumps the whole log instead)."""
    if logger.level == DISABLED:
        return
    excluded = {key: Logger.to_tuple(None) for key in values}
    # stdout, CSV and JSON keep no step of their own: the row says it, as SB3's EvalCallback's does.
    values = {**values, "time/total_timesteps": step}
    excluded["time/total_timesteps"] = ("tensorboard",)
    for output in logger.output_formats:
        if isinstance(output, KVWriter):
            output.write(values, excluded, step)


def step_audit_due(callback: EventClassifierEvalCallback | FlightEvalCallback) -> bool:
    """The ``eval_freq`` schedule of both audits: True at the first step count at or past each new multiple of
    ``callback.eval_freq`` (which it then remembers in ``callback._last_mark``), so any number of envs works."""
    mark = callback.num_timesteps // callback.eval_freq
    if mark <= callback._last_mark:
        return False
    callback._last_mark = mark
    return True


class StopTrainingOnCollisionEvents(BaseCallback):
    """
    Stop learning once ``max_events`` collision events have been learned since this callback started (its first
    ``learn``), as SB3's ``StopTrainingOnMaxEpisodes`` counts episodes from its own start: after ``load``,
    ``learn(..., callback=StopTrainingOnCollisionEvents(10), reset_num_timesteps=False)`` learns 10 more.
    The learner's ``max_collision_events`` is instead the model's total (the thesis's ``s_max_iter``).

    :param max_events: collision events after whose training learning stops.
    :param verbose: 1 prints a message when it stops.
    """

    def __init__(self, max_events: int, verbose: int = 0) -> None:
        super().__init__(verbose=verbose)
        self.max_events = check_integer(max_events, "max_events", 1, what="collision events")
        #: The model's collision events when this callback started.
        self.events_at_start: int | None = None

    def _init_callback(self) -> None:
        check_learner(self.model, "model", type(self).__name__)  # when learn starts, not at a missing attribute
        # Set once: a callback given to several learn calls counts across them, as SB3's does.
        if self.events_at_start is None:
            self.events_at_start = self.model.num_collision_events

    def _on_step(self) -> bool:
        # Checked at the first step after a training phase, as SB3's StopTrainingOnMaxEpisodes does.
        learned = self.model.num_collision_events - self.events_at_start
        if learned < self.max_events:
            return True
        if self.verbose >= 1:
            print(f"Stopping training: {learned} collision events learned ({self.model.num_collision_events} in all)")
        return False


class EventClassifierEvalCallback(BaseCallback):
    """
    The cube audit during learning: precision, recall, accuracy and the number misclassified over all events,
    logged as ``eval/*`` (written at once, at the step of the audit) and kept in ``history`` for the thesis's
    Figs 17-18: one dict per audit, with the ``collision_events``, ``timesteps`` and ``crashes`` (the model's
    ``num_crashes``) it was made at.

    It is an evaluation tool: it reads the cube's true labels, which the learner never sees; it only watches, so
    any run may carry it. With ``stop_when_perfect`` it becomes an oracle: learning stops on the ground truth,
    which a real learner cannot know, so never use that in a run whose cost (crashes, steps) is reported.

    Audits come after every ``eval_every`` training phases, every ``eval_freq`` env steps, or both. A gathering
    phase starts right after each training phase, so the ``eval_every`` audit runs at ``on_rollout_start``
    whenever the number of learned collision events has moved on by ``eval_every`` (and once more at the end of
    learning, when it has moved on since). The ``eval_freq`` audit runs at the step at which the model's
    ``num_timesteps`` crosses a multiple of ``eval_freq``, so it works with any number of envs (with ``n`` envs
    the audit at a multiple ``k * eval_freq`` is made at the first step count ``>= k * eval_freq``); it makes no
    audit at the end of learning, as SB3's ``EvalCallback`` makes none.

    :param eval_every: audit after every this many collision events; ``None`` for none (then give ``eval_freq``).
    :param stop_when_perfect: stop learning as soon as nothing is misclassified (an oracle, see above).
    :param verbose: 1 prints each audit.
    :param eval_freq: audit every this many env steps (summed over envs); ``None`` (default) for none.
    """

    def __init__(
        self,
        eval_every: int | None = 1,
        stop_when_perfect: bool = False,
        verbose: int = 0,
        eval_freq: int | None = None,
    ) -> None:
        super().__init__(verbose=verbose)
        if eval_every is None and eval_freq is None:
            raise ValueError("eval_every and eval_freq are both None: give at least one of them")
        check_integer(eval_every, "eval_every", 1, none=True, what="collision events")
        check_integer(eval_freq, "eval_freq", 1, none=True, what="env steps")
        self.eval_every = eval_every
        self.eval_freq = eval_freq
        self.stop_when_perfect = stop_when_perfect
        self.history: list[dict[str, Any]] = []
        #: Wall time spent auditing, so that benchmarks can leave it out of the learner's time.
        self.audit_seconds = 0.0
        self._last_event = 0
        self._last_mark = 0
        self._continue = True
        self._cube = None

    def _init_callback(self) -> None:
        check_learner(self.model, "model", type(self).__name__)  # when learn starts, not at a missing attribute
        self._cube = cube_for(self.model)
        if self.eval_freq is not None:
            self._last_mark = self.model.num_timesteps // self.eval_freq

    def _audit_events(self, final: bool = False) -> None:
        if self.eval_every is None:
            return
        events = self.model.num_collision_events
        due = events - self._last_event >= self.eval_every or (final and events > self._last_event)
        if due:
            self._last_event = events
            self._audit()

    def _audit(self) -> None:
        events, timesteps = self.model.num_collision_events, self.model.num_timesteps
        if self.history and (self.history[-1]["collision_events"], self.history[-1]["timesteps"]) == (
            events,
            timesteps,
        ):
            return  # both schedules fell on the same moment: one audit
        start = time.perf_counter()
        metrics = evaluate_event_classifier(self.model, *self._cube)
        self.audit_seconds += time.perf_counter() - start
        row = {
            "collision_events": events,
            "timesteps": timesteps,
            "crashes": self.model.num_crashes,
            **metrics.as_dict(),
        }
        self.history.append(row)
        write_now(
            self.logger, {f"eval/{k}": row[k] for k in ("precision", "recall", "accuracy", "misclassified")}, timesteps
        )
        if self.verbose >= 1:
            print(
                f"event {events:4d} step {timesteps:7d}: precision {metrics.precision:.4f} "
                f"recall {metrics.recall:.4f} accuracy {metrics.accuracy:.4f} misclassified {metrics.misclassified}"
            )
        if self.stop_when_perfect and metrics.misclassified == 0:
            self._continue = False

    @staticmethod
    def describe(row: dict[str, Any]) -> str:
        """One audit of ``history`` as the progress bar prints it."""
        total = row["tp"] + row["fp"] + row["fn"] + row["tn"]
        return (
            f"precision {row['precision']:.4f} recall {row['recall']:.4f} accuracy {row['accuracy']:.4f} | "
            f"misclassified {row['misclassified']:5d} of {total}"
        )

    def _on_rollout_start(self) -> None:
        self._audit_events()

    def _on_step(self) -> bool:
        if self.eval_freq is not None and step_audit_due(self):
            self._audit()
        return self._continue

    def _on_training_end(self) -> None:
        self._audit_events(final=True)


class FlightEvalCallback(BaseCallback):
    """
    Held-out flights during learning, the audit of a model no cube can score (several beams): every ``eval_freq``
    env steps the model flies ``n_maps`` random maps it has not seen, ``steps`` steps each, from random starts
    (:func:`sb3_adverse.flights.evaluate_flights`, deterministic ``predict``), and the collisions per 1000 steps
    and the forward fraction are logged as ``eval/collisions_per_1000_steps`` and ``eval/forward_fraction``
    (written at once, at the step of the audit) and kept in ``history``: one dict per audit, with the
    ``collision_events``, ``timesteps`` and ``crashes`` it was made at (``collision_events`` and ``crashes``
    are ``None`` for a model that keeps no such counts). The flights run on envs of their own and draw from no
    generator the learner draws from, so a run with this callback learns exactly as one without it. The
    schedule is ``EventClassifierEvalCallback``'s ``eval_freq``: the audit at a multiple ``k * eval_freq`` is
    made at the first step count ``>= k * eval_freq``, and none at the end of learning.

    It reads no label: what it measures is what the flights met, as SB3's ``EvalCallback`` measures episodes.
    Any SB3 model can carry it (a DQN or PPO baseline beside the learner, with ``env_kwargs`` that give its
    spaces); the world is checked on the flights' own maps when ``learn`` starts (:meth:`flight_env_kwargs`).

    :param eval_freq: audit every this many env steps (summed over envs).
    :param n_maps: held-out maps flown at each audit; map ``i`` is drawn from seed ``map_seed + i``.
    :param map_seed: seed of the first held-out map.
    :param steps: steps per flight.
    :param seed: seed of the random starts (the same starts at every audit).
    :param env_kwargs: ``UavGridEnv`` arguments of the flights' world (``movers``, ``sensor_noise``...); they must
        give the model's spaces. For an :class:`~sb3_adverse.AdverseEventLearner` they are added to those that
        give its spaces (:func:`sb3_adverse.flights.env_kwargs_for`); ``None`` (default): those alone, a static
        world.
    :param verbose: 1 prints each audit.
    """

    def __init__(
        self,
        eval_freq: int = 2_000,
        n_maps: int = 5,
        map_seed: int = 10_000,
        steps: int = 500,
        seed: int = 0,
        env_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose=verbose)
        if env_kwargs is not None and not isinstance(env_kwargs, dict):
            raise ValueError(f"env_kwargs must be a dict of UavGridEnv arguments or None, got {env_kwargs!r}")
        # The seeds are integers, not None: every audit flies the same maps from the same starts, so audits compare.
        checked = (("eval_freq", eval_freq, 1), ("n_maps", n_maps, 1), ("steps", steps, 1), ("map_seed", map_seed, 0))
        for name, value, minimum in (*checked, ("seed", seed, 0)):
            check_integer(value, name, minimum)
        self.eval_freq = eval_freq
        self.n_maps = n_maps
        self.map_seed = map_seed
        self.steps = steps
        self.seed = seed
        self.env_kwargs = env_kwargs
        self.history: list[dict[str, Any]] = []
        #: Wall time spent flying the audits, so that benchmarks can leave it out of the learner's time.
        self.audit_seconds = 0.0
        self._last_mark = 0

    def _init_callback(self) -> None:
        self._last_mark = self.model.num_timesteps // self.eval_freq
        self._flight_kwargs = self.flight_env_kwargs(self.model)

    def flight_env_kwargs(self, model) -> dict[str, Any]:
        """The ``UavGridEnv`` arguments the audits fly ``model`` with, checked on the very maps they fly (drawn
        once here), so that a world they cannot fly is refused when ``learn`` starts, not at the first audit
        ``eval_freq`` steps later: a ValueError naming ``env_kwargs``."""
        own = env_kwargs_for(model) if isinstance(model.policy, LstmCollisionPolicy) else {}
        kwargs = own | (self.env_kwargs or {})
        try:
            vec, _ = held_out_maps(self.n_maps, self.map_seed, np.random.default_rng(self.seed), kwargs)
        except (TypeError, ValueError) as error:
            raise ValueError(f"env_kwargs: the held-out flights' maps: {error}") from None
        if vec.observation_space != model.observation_space or vec.action_space != model.action_space:
            raise ValueError(
                f"env_kwargs must give the model's spaces ({model.observation_space}, {model.action_space}); "
                f"{self.env_kwargs} gives {vec.observation_space}, {vec.action_space}"
            )
        return kwargs

    def _audit(self) -> None:
        start = time.perf_counter()
        flights = evaluate_flights(
            self.model, self.n_maps, self.map_seed, self.steps, self.seed, env_kwargs=self._flight_kwargs
        )
        self.audit_seconds += time.perf_counter() - start
        row = {
            "collision_events": getattr(self.model, "num_collision_events", None),
            "timesteps": self.model.num_timesteps,
            "crashes": getattr(self.model, "num_crashes", None),
            **flights.as_dict(),
        }
        self.history.append(row)
        write_now(
            self.logger,
            {f"eval/{k}": row[k] for k in ("collisions_per_1000_steps", "forward_fraction")},
            row["timesteps"],
        )
        if self.verbose >= 1:
            print(f"step {row['timesteps']:7d}: {self.describe(row)}")

    @staticmethod
    def describe(row: dict[str, Any]) -> str:
        """One audit of ``history`` as the progress bar prints it."""
        return (
            f"held-out collisions per 1000 steps {row['collisions_per_1000_steps']:.2f}, forward fraction "
            f"{row['forward_fraction']:.3f} ({row['flights']} maps x {row['steps'] // row['flights']} steps)"
        )

    def _on_step(self) -> bool:
        if step_audit_due(self):
            self._audit()
        return True


class LearningProgressBar(BaseCallback):
    """A progress bar over env steps, or over collision events when learning ends on a number of them, with one
    line per audit of ``audit`` (the cube's or held-out flights') printed above it. Without a terminal (a log file,
    CI) the bar is not drawn and only the audit lines are printed, so redraws do not run into them.

    :param audit: the audit whose rows to print.
    :param total_events: collision events learning ends on; ``None`` for a bar over env steps.
    """

    def __init__(
        self, audit: EventClassifierEvalCallback | FlightEvalCallback, total_events: int | None = None
    ) -> None:
        super().__init__()
        self.audit = audit
        self.total_events = total_events
        self.bar: tqdm | None = None
        self._printed = 0
        self._start = 0

    def _on_training_start(self) -> None:
        if self.total_events is not None and not hasattr(self.model, "num_collision_events"):
            raise ValueError(
                f"total_events: counts the learner's collision events, and {type(self.model).__name__} has none; "
                "leave it None for a bar over env steps"
            )
        # disable=None: tqdm draws only on a terminal.
        if self.total_events is not None:
            self.bar = tqdm(total=self.total_events, unit="event", desc="collision events", disable=None)
        else:
            self._start = self.model.num_timesteps
            total = self.locals["total_timesteps"] - self._start
            self.bar = tqdm(total=total, unit="step", desc="env steps", disable=None, dynamic_ncols=True)

    def _update(self) -> None:
        done = self.model.num_collision_events if self.total_events is not None else self.num_timesteps - self._start
        self.bar.update(done - self.bar.n)
        for row in self.audit.history[self._printed :]:
            counts = [f"steps {row['timesteps']:7d}"]
            # An SB3 algorithm's flight audit has no collision events or crashes to count (None).
            if row.get("collision_events") is not None:
                counts.append(f"events {row['collision_events']:3d}")
            if row.get("crashes") is not None:
                counts.append(f"crashes {row['crashes']:4d}")
            self.bar.write(" | ".join([*counts, self.audit.describe(row)]))
        self._printed = len(self.audit.history)

    def _on_rollout_start(self) -> None:
        self._update()

    def _on_step(self) -> bool:
        if self.total_events is None and self.n_calls % 256 == 0:
            self._update()
        return True

    def _on_training_end(self) -> None:
        self._update()
        self.bar.close()
