"""The collision classifier of the thesis as an SB3 policy: a many-to-one LSTM over the event."""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterable, Mapping
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from torch import nn
from torch.nn import functional as F

from envs.checks import check_bool, check_integer, check_number, check_probabilities
from envs.config import FORWARD, LEFT, RIGHT


def beam_windows(events, window: int, beams: int) -> list:
    """Each beam's window of readings in an event or observation (torch or NumPy, beams last axis): the
    forward one at the head, then the other beams' after the speed, left to right (``UavGridEnv``'s layout)."""
    return [events[..., :window]] + [
        events[..., window + 1 + j * window : window + 1 + (j + 1) * window] for j in range(beams - 1)
    ]


def encode_thesis(events: th.Tensor, beams: int = 1) -> th.Tensor:
    """Section 4.3: ``window + 1`` scalar time steps ``(x1, ..., x_window, xs)`` (one beam only)."""
    return events[..., None]


def encode_channels(events: th.Tensor, beams: int = 1) -> th.Tensor:
    """The thesis's ``window + 1`` time steps with readings and speed in separate input channels, so the LSTM
    need not tell a reading from a speed by its position in time (one beam only)."""
    x = th.zeros((*events.shape, 2), dtype=events.dtype, device=events.device)
    x[..., :-1, 0] = events[..., :-1]
    x[..., -1, 1] = events[..., -1]
    return x


def encode_pair(events: th.Tensor, beams: int = 1) -> th.Tensor:
    """``window`` time steps, each ``(reading, speed)``: the speed goes with every reading. With several beams
    an event is ``UavGridEnv``'s observation (the forward window, the speed, then the other beams' windows left
    to right) and each time step is ``(forward reading, speed, the other beams' readings at that step)``."""
    window = (events.shape[-1] - 1) // beams
    forward, *others = beam_windows(events, window, beams)
    speed = events[..., window : window + 1]
    return th.stack([forward, speed.expand_as(forward), *others], dim=-1)


def encode_pair_delta(events: th.Tensor, beams: int = 1) -> th.Tensor:
    """:func:`encode_pair` with each beam's change of reading since the previous time step beside it (0 at
    the first): ``(forward reading, its change, speed, then each other beam's reading and change)``. The
    change is the observation's own time derivative, the LSTM's cue for approaching or receding (section
    4.3); it involves no speed, so it says nothing of where a collision begins."""
    window = (events.shape[-1] - 1) // beams
    speed = events[..., window : window + 1]
    steps = []
    for j, readings in enumerate(beam_windows(events, window, beams)):
        change = th.zeros_like(readings)
        change[..., 1:] = readings[..., 1:] - readings[..., :-1]
        steps += [readings, change]
        if j == 0:
            steps.append(speed.expand_as(readings))
    return th.stack(steps, dim=-1)


#: Input encodings by name: each maps raw events ``(batch, event_size)`` to LSTM input ``(batch, time, features)``
#: in cells, linearly (``LstmCollisionPolicy.numpy_classifier`` relies on it; a test checks it). The policy
#: multiplies the result by ``input_scale``. Only ``"pair"`` and ``"pair_delta"`` read several beams.
ENCODINGS: dict[str, Callable[..., th.Tensor]] = {
    "thesis": encode_thesis,
    "channels": encode_channels,
    "pair": encode_pair,
    "pair_delta": encode_pair_delta,
}


#: How several beams reach the classifier: ``"joint"``, one LSTM over every beam's readings at once (each time
#: step holds all of them); ``"per_beam"``, the same LSTM over each beam's window with the speed on its own, a
#: collision term per beam (its own output layer) and a noisy-OR over the terms, so that what the forward beam
#: taught about a reading holds whatever the other beams read.
BEAM_MODELS = ("joint", "per_beam")


def noisy_or_logit(logits: th.Tensor) -> th.Tensor:
    """The logit of ``1 - prod(1 - sigmoid(logits))`` over the last dimension: the probability that at least one
    of independent terms collides. Clamped where every term is almost surely safe (all logits below about -69),
    so that the logarithm stays finite."""
    log_safe = F.logsigmoid(-logits).sum(dim=-1).clamp(max=-1e-30)
    return th.log(-th.expm1(log_safe)) - log_safe


def _features(encoding: str, beams: int) -> int:
    return {"thesis": 1, "channels": 2, "pair": beams + 1, "pair_delta": 2 * beams + 1}[encoding]


def escape_actions(
    risks: np.ndarray, left_on_tie: np.ndarray, threshold: float = 0.5, steady: bool = True
) -> np.ndarray:
    """Where flying forward is predicted to collide: the action to take instead, for rows of collision
    probabilities ``risks`` ``(n, n_actions)``. A rotation predicted safe (below ``threshold``) first; then the
    speed change predicted safest, if any is predicted safe; where every action is predicted to collide, the
    one of lowest risk. With no risk model but forward's (every other action's risk 0) this is the thesis's
    rotation, the drawn one (left where ``left_on_tie``, else right).

    :param steady: between two rotations predicted safe, the drawn one, even when the other is a little
        safer: a fixed rotation (a deterministic policy's) then sweeps every heading, where comparing two small
        risks of being hit in place would turn the UAV left, right, left again in front of a wall. False takes
        the safer of the two (the drawn one on a tie), for a caller that draws the rotation at random anyway.
    """
    n_actions = risks.shape[1]
    # Candidates in the order ties go: the rotation the caller drew, the other, the speed changes, forward.
    order = np.empty((len(risks), n_actions), dtype=np.int64)
    order[:, 0] = np.where(left_on_tie, LEFT, RIGHT)
    order[:, 1] = np.where(left_on_tie, RIGHT, LEFT)
    order[:, 2:] = [*range(RIGHT + 1, n_actions), FORWARD]
    ranked = np.take_along_axis(risks, order, axis=1).astype(np.float64)
    # Scores: a safe rotation (below 1), a safe speed change (2 + its risk), then everything predicted to
    # collide, forward included (4 + its risk); argmin takes the first of equal scores.
    safe = ranked < threshold
    score = 4.0 + ranked
    rotations = np.array([0.0, 0.5]) if steady else ranked[:, :2]
    score[:, :2] = np.where(safe[:, :2], rotations, score[:, :2])
    score[:, 2:-1] = np.where(safe[:, 2:-1], 2.0 + ranked[:, 2:-1], score[:, 2:-1])
    return order[np.arange(len(risks)), np.argmin(score, axis=1)]


def deterministic_actions(risks: np.ndarray, threshold: float = 0.5) -> np.ndarray:
    """A deterministic policy's actions for rows of collision probabilities ``risks`` ``(n, n_actions)``:
    forward while its probability is below ``threshold``, else :func:`escape_actions` with the right rotation
    drawn and ``steady=True``, so that a UAV facing a wall sweeps every heading one way."""
    escape = escape_actions(risks, np.zeros(len(risks), dtype=bool), threshold, steady=True)
    return np.where(risks[:, FORWARD] < threshold, FORWARD, escape)


def _shape_of(value: Any) -> str:
    """What a value is, in a few words: a tuple's shapes, an array's shape, else its repr."""
    if isinstance(value, tuple):
        return f"a tuple of {len(value)}: " + ", ".join(f"shape {np.shape(v)}" for v in value)
    if isinstance(value, np.ndarray):
        return f"an array of shape {value.shape}"
    return repr(value)


class LstmCollisionPolicy(BasePolicy):
    """
    The collision classifier of Han (2018), section 5.4: a many-to-one LSTM over an event
    ``(x1, ..., x_window, speed)``, whose last hidden state goes through a fully connected layer and a sigmoid
    to the probability that flying forward collides. As a policy it flies forward unless that probability is at
    least ``threshold``, and then rotates.

    Beyond the thesis: with ``beams > 1`` the event also holds the other beams' windows (``UavGridEnv(beams=B)``'s
    observation), and once the learner has seen another action collide (a mover can hit a UAV that rotates in
    place) a second fully connected layer over the same hidden state gives that action's collision probability
    (``risky_actions``). Where forward is predicted to collide the policy then takes the action of lowest
    predicted risk (:func:`escape_actions`); actions never seen to collide have risk 0.

    Events are raw cells. With ``event_window=None`` the observation is the event (``UavGridEnv`` with
    ``observation="window"``); with ``event_window=k`` the observation is ``(reading, speed)`` and the policy
    keeps the last ``k`` readings itself, in the ``state`` of ``predict``, reset on ``episode_start``.

    :param observation_space: a 1D ``Box``: the forward beam's readings, the speed, then the other beams'
        readings (none with one beam).
    :param action_space: ``Discrete(n)`` with ``n >= 3``: 0 forward, 1 rotate left, 2 rotate right.
    :param lr_schedule: learning rate schedule of the optimizer.
    :param hidden_size: LSTM hidden units (10 in the thesis).
    :param input_encoding: one of :data:`ENCODINGS` (``"thesis"`` is section 4.3's scalar time steps).
    :param input_scale: the encoded cells are multiplied by this (1.0 in the thesis: raw cells).
    :param threshold: collision probability from which the event counts as a collision (0.5 in the thesis).
    :param event_window: readings per event when the observation is a single reading; ``None`` when the
        observation already is the event.
    :param beams: sensor beams in the observation (odd; ``UavGridEnv(beams=...)``); more than one needs
        ``event_window=None``, and with ``beam_model="joint"`` the ``"pair"`` or ``"pair_delta"`` encoding.
    :param beam_model: how several beams reach the classifier, one of :data:`BEAM_MODELS`: ``"joint"``, one LSTM
        over all beams' readings at each time step; ``"per_beam"``, a collision term per beam from the same
        LSTM run over each beam's window and the speed, combined by a noisy-OR (:func:`noisy_or_logit`). No
        effect with one beam.
    :param risky_actions: actions other than forward whose collision probability is modelled (the learner adds
        each when it first sees it collide).
    :param optimizer_class: the optimizer (Adam in the thesis).
    :param optimizer_kwargs: extra arguments of the optimizer, for example ``weight_decay``.
    :param random_action_probs: probabilities of forward, left and right in the random movement of a safe event
        when not deterministic (uniform by default; ``AdverseEventLearner`` passes its own).
    :param backoff: also judge a forward move by the coarser event of the forward beam's latest reading and
        the speed, its window-1 view: the forward move's collision probability is the larger of the LSTM's and
        that coarse event's collision frequency in the learner's own forward flights (``collided / (flown + 1)``,
        set by :meth:`fit_backoff` after each training from the memory). A back-off of the kind n-gram models
        use, toward caution: a rare history of a coarse event that mostly collided is not called safe on the
        strength of the LSTM's extrapolation alone. Training fits the LSTM alone.
    :param backoff_min_collisions: with ``backoff``, a coarse event backs off only once it has collided at least
        this many times in the learner's forward flights (1: from its first collision); below that its risk is
        the LSTM's alone, so that the first flights into a coarse event's dangers still reach the memory. A value
        other than 1 without ``backoff`` is a ValueError.
    """

    def __init__(
        self,
        observation_space: spaces.Box,
        action_space: spaces.Discrete,
        lr_schedule: Schedule,
        hidden_size: int = 10,
        input_encoding: str = "pair",
        input_scale: float = 2.0,
        threshold: float = 0.5,
        event_window: int | None = None,
        beams: int = 1,
        beam_model: str = "joint",
        risky_actions: Iterable[int] = (),
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        random_action_probs: Iterable[float] = (1 / 3, 1 / 3, 1 / 3),
        backoff: bool = False,
        backoff_min_collisions: int = 1,
    ) -> None:
        check_integer(hidden_size, "hidden_size", 1)
        check_bool(backoff, "backoff")
        check_integer(backoff_min_collisions, "backoff_min_collisions", 1)
        if backoff_min_collisions != 1 and not backoff:
            # Silently inert otherwise: the threshold only applies to a back-off that exists.
            raise ValueError(
                f"backoff_min_collisions={backoff_min_collisions!r} needs backoff=True (without a back-off only the "
                "default, 1, is allowed)"
            )
        check_number(input_scale, "input_scale")
        if input_scale <= 0:
            raise ValueError(f"input_scale must be a number > 0, got {input_scale!r}")
        check_number(threshold, "threshold")
        check_integer(event_window, "event_window", 1, none=True)
        check_integer(beams, "beams", 1)
        if optimizer_kwargs is not None and not isinstance(optimizer_kwargs, dict):
            raise ValueError(f"optimizer_kwargs must be a dict or None, got {optimizer_kwargs!r}")
        super().__init__(
            observation_space, action_space, optimizer_class=optimizer_class, optimizer_kwargs=optimizer_kwargs
        )
        if not isinstance(observation_space, spaces.Box) or len(observation_space.shape) != 1:
            raise ValueError(f"observation_space must be a 1D Box of readings and speed, got {observation_space}")
        bounds = np.concatenate([observation_space.low, observation_space.high])
        if (
            observation_space.shape[0] < 2
            or not np.isfinite(bounds).all()
            or (bounds < 1).any()
            or (bounds != np.round(bounds)).any()
        ):
            # The memory keys events by their cells: a rescaled, normalised or unbounded observation would be
            # misread, not refused, further on.
            raise ValueError(
                "observation_space must be a 1D Box of at least one reading and the speed in whole cells, with "
                f"finite bounds >= 1 (UavGridEnv's raw observations), got {observation_space}"
            )
        if not isinstance(action_space, spaces.Discrete) or action_space.n < 3:
            raise ValueError(f"action_space must be Discrete(n >= 3) (0 forward, 1 left, 2 right), got {action_space}")
        if input_encoding not in ENCODINGS:
            raise ValueError(f"input_encoding must be one of {sorted(ENCODINGS)}, got {input_encoding!r}")
        if beam_model not in BEAM_MODELS:
            raise ValueError(f"beam_model must be one of {list(BEAM_MODELS)}, got {beam_model!r}")
        if not 0.0 < threshold < 1.0:
            raise ValueError(f"threshold must be in (0, 1), got {threshold}")
        probs = check_probabilities(random_action_probs, "random_action_probs", 3, "forward, left, right")
        obs_size = observation_space.shape[0]
        if event_window is not None and (obs_size != 2 or event_window < 1):
            raise ValueError(
                f"event_window={event_window} needs (reading, speed) observations of shape (2,); got {obs_size}"
            )
        if beams > 1:
            if beams % 2 == 0 or (obs_size - 1) % beams or event_window is not None:
                raise ValueError(
                    f"beams={beams} needs an odd number of beams and observations of beams x window readings "
                    f"and the speed (UavGridEnv(beams={beams}, observation='window')); got shape ({obs_size},)"
                    + (" with event_window" if event_window is not None else "")
                )
            if beam_model == "joint" and input_encoding not in ("pair", "pair_delta"):
                raise ValueError(
                    f"beams={beams} with beam_model='joint' needs input_encoding='pair' or 'pair_delta', "
                    f"got {input_encoding!r}"
                )
        n_actions = int(action_space.n)
        risky = tuple(sorted({int(a) for a in risky_actions}))
        if any(a <= FORWARD or a >= n_actions for a in risky):
            raise ValueError(f"risky_actions must be actions 1..{n_actions - 1} (not forward), got {risky_actions!r}")
        self.hidden_size = hidden_size
        self.input_encoding = input_encoding
        self.input_scale = float(input_scale)
        self.threshold = threshold
        self.event_window = event_window
        self.beams = beams
        self.beam_model = beam_model
        #: Collision terms per action: one per beam with ``"per_beam"``, else one.
        self.terms = beams if beam_model == "per_beam" else 1
        self.random_action_probs = tuple(float(p) for p in probs)
        self.window = event_window if event_window is not None else (obs_size - 1) // beams
        self.event_size = self.window + 1 if event_window is not None else obs_size
        #: Where the speed is in an observation: after the forward window (other beams' windows follow it), or
        #: second in a ``(reading, speed)`` observation. An event has it at ``window`` either way.
        self.speed_index = 1 if event_window is not None else self.window
        lstm_beams = 1 if self.terms > 1 else beams  # per beam, the LSTM reads one beam's event at a time
        self._encode = functools.partial(ENCODINGS[input_encoding], beams=lstm_beams)
        self.lstm = nn.LSTM(_features(input_encoding, lstm_beams), hidden_size, batch_first=True)
        self.head = nn.Linear(hidden_size, self.terms)
        self.optimizer = self.optimizer_class(self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs)
        #: The other actions' heads, made when the first of them is seen to collide (None until then).
        self.action_head: nn.Linear | None = None
        self.risky_actions: tuple[int, ...] = ()
        # The actions modelled, in the state dict too, so that parameters set on another model of the same
        # kwargs (get_parameters / set_parameters) predict as the model they came from.
        self.register_buffer("risky_mask", th.zeros(n_actions, dtype=th.bool))
        for action in risky:
            self.add_risky_action(action)
        self.backoff = backoff
        self.backoff_min_collisions = backoff_min_collisions
        if backoff:
            high = observation_space.high
            top = (high[self.window - 1] if event_window is None else high[0], high[self.speed_index])
            if not all(np.isfinite(v) and 1 <= v <= 10_000 for v in top):
                raise ValueError(
                    "backoff needs an observation space whose readings and speed are bounded cells (at most "
                    f"10,000), got highs {top[0]} and {top[1]}"
                )
            #: Per (latest forward reading, speed): its collision frequency in the forward flights, as fitted.
            self.register_buffer("backoff_risk", th.zeros(int(top[0]) + 1, int(top[1]) + 1))

    def add_risky_action(self, action: int) -> None:
        """Model ``action``'s collision probability from now on. The first call makes the heads of every
        action but forward and gives the optimizer their parameters as a new group, so that a policy built
        with the same ``risky_actions`` has the same parameters and optimizer groups (``load`` relies on it)."""
        if action in self.risky_actions:
            return
        if self.action_head is None:
            self._make_action_head()
        self.risky_mask[int(action)] = True
        self.risky_actions = tuple(sorted({*self.risky_actions, int(action)}))

    def _make_action_head(self) -> None:
        n_out = (int(self.action_space.n) - 1) * self.terms
        self.action_head = nn.Linear(self.hidden_size, n_out).to(self.device)
        lr = self.optimizer.param_groups[0]["lr"]
        self.optimizer.add_param_group({"params": list(self.action_head.parameters()), "lr": lr})

    def load_state_dict(self, state_dict: Mapping[str, Any], strict: bool = True, assign: bool = False):
        """PyTorch's ``load_state_dict``, first giving the policy the other actions' heads (and their optimizer
        group) where ``state_dict`` has them and it has not, or dropping its own where ``state_dict`` has none
        (``strict``, or not but with a ``risky_mask``, which says so): a policy grows them when it first sees a
        rotation collide, so two models of the same kwargs may differ in them. A state dict saved before
        ``risky_mask`` was keeps the policy's."""
        state_dict = dict(state_dict)
        if "action_head.weight" in state_dict and self.action_head is None:
            with th.random.fork_rng(devices=[]):  # its initial weights are replaced at once: draw none
                self._make_action_head()
        elif (
            "action_head.weight" not in state_dict
            and self.action_head is not None
            and (
                strict or "risky_mask" in state_dict  # a partial state that says it models no other action
            )
        ):
            head = {id(parameter) for parameter in self.action_head.parameters()}
            groups = self.optimizer.param_groups
            self.optimizer.param_groups = [g for g in groups if not any(id(q) in head for q in g["params"])]
            for parameter in self.action_head.parameters():
                self.optimizer.state.pop(parameter, None)
            self.action_head = None
        state_dict.setdefault("risky_mask", self.risky_mask.clone())
        result = super().load_state_dict(state_dict, strict=strict, assign=assign)
        self.risky_actions = tuple(int(a) for a in th.nonzero(self.risky_mask.cpu()).flatten().tolist())
        if self.risky_actions and self.action_head is None:
            raise ValueError(
                f"state_dict: models the risky actions {list(self.risky_actions)} but has no heads of them "
                "(action_head.weight, action_head.bias)"
            )
        return result

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        # Events are cells, not images: the constructor takes no normalize_images, so that policy.save/load works.
        data.pop("normalize_images", None)
        data.update(
            hidden_size=self.hidden_size,
            input_encoding=self.input_encoding,
            input_scale=self.input_scale,
            threshold=self.threshold,
            event_window=self.event_window,
            beams=self.beams,
            beam_model=self.beam_model,
            risky_actions=self.risky_actions,
            lr_schedule=self._dummy_schedule,
            optimizer_class=self.optimizer_class,
            optimizer_kwargs=self.optimizer_kwargs,
            random_action_probs=self.random_action_probs,
            backoff=self.backoff,
            backoff_min_collisions=self.backoff_min_collisions,
        )
        return data

    def fit_backoff(self, events: np.ndarray, actions: np.ndarray, flown: np.ndarray, collided: np.ndarray) -> None:
        """Set the back-off's risks from the memory's pairs (``EventMemory.pairs()``): per latest forward reading
        and speed, the forward flights' collisions over the flights + 1, where they collided at least
        ``backoff_min_collisions`` times (else 0). No effect without ``backoff``."""
        if not self.backoff:
            return
        forward = np.asarray(actions) == FORWARD
        keys = self._backoff_keys(np.asarray(events)[forward])
        n = np.zeros(tuple(self.backoff_risk.shape))
        c = np.zeros_like(n)
        np.add.at(n, keys, np.asarray(flown)[forward])
        np.add.at(c, keys, np.asarray(collided)[forward])
        self.backoff_risk.copy_(th.as_tensor(np.where(c >= self.backoff_min_collisions, c / (n + 1), 0.0)))

    def _backoff_keys(self, events: np.ndarray | th.Tensor) -> tuple:
        """Each event's coarse event, the back-off table's row and column: (latest forward reading, speed)."""
        if isinstance(events, th.Tensor):
            events = events.long()
        else:
            events = np.asarray(events).astype(np.int64)
        return events[:, self.window - 1], events[:, self.window]

    def _with_backoff(self, forward_logits: th.Tensor, events: th.Tensor) -> th.Tensor:
        """The forward logits raised to the back-off's (the larger probability), with ``backoff``."""
        if not self.backoff:
            return forward_logits
        risk = self.backoff_risk[self._backoff_keys(events)]
        return th.maximum(forward_logits, th.logit(risk.to(forward_logits.dtype)))

    def beam_events(self, events: th.Tensor) -> th.Tensor:
        """Each beam's one-beam event ``(window readings, speed)``: ``(batch, beams, window + 1)``, the forward
        beam first, then the others in observation order."""
        speed = events[:, self.window : self.window + 1]
        windows = beam_windows(events, self.window, self.beams)
        return th.stack([th.cat([readings, speed], dim=1) for readings in windows], dim=1)

    def _sequences(self, events: th.Tensor) -> th.Tensor:
        """What the LSTM reads, one sequence per row: the event, or per beam each beam's one-beam event
        ``(batch * beams, window + 1)``."""
        if self.terms == 1:
            return events
        return self.beam_events(events).reshape(len(events) * self.beams, self.window + 1)

    def distinct_sequences(self, events: th.Tensor) -> tuple[th.Tensor, th.Tensor] | None:
        """The distinct sequences the LSTM reads in ``events`` and, for each of its sequences in order, the row
        of its distinct one; None where every sequence is distinct.

        For the ``distinct`` argument of :meth:`forward` and :meth:`logits_and_forward_term`: the same function
        of ``events``, with the LSTM run once per distinct sequence. Training passes it, because the memory's
        rows share most sequences (the pairs of one event, a beam's window seen beside many others), which made
        the LSTM most of a retraining's cost. The loss and its gradient are the same sums, added in another
        order, so a run's last bits differ from one without it; where nothing repeats (one beam, forward moves
        alone: the static world) the computation is the one without it."""
        sequences = self._sequences(events)
        unique, inverse = th.unique(sequences, dim=0, return_inverse=True)
        return None if len(unique) == len(sequences) else (unique, inverse)

    def _hidden(self, events: th.Tensor, distinct: tuple[th.Tensor, th.Tensor] | None = None) -> th.Tensor:
        """The LSTM's last hidden state: ``(batch, hidden)``, or per beam ``(batch, beams, hidden)``
        (``distinct``: :meth:`distinct_sequences` of ``events``)."""
        sequences, rows = (self._sequences(events), None) if distinct is None else distinct
        out, _ = self.lstm(self._encode(sequences.float()) * self.input_scale)
        hidden = out[:, -1] if rows is None else out[rows, -1]
        return hidden if self.terms == 1 else hidden.reshape(len(events), self.beams, self.hidden_size)

    def _terms(self, layer: nn.Linear, hidden: th.Tensor) -> th.Tensor:
        """Per beam, each beam's term through its own rows of ``layer``: ``(batch, outputs, beams)``."""
        out = layer(hidden)  # (batch, beams, outputs x beams): every beam through every beam's rows
        return out.reshape(len(hidden), self.beams, -1, self.beams).diagonal(dim1=1, dim2=3)

    def _term_logits(self, layer: nn.Linear, hidden: th.Tensor) -> th.Tensor:
        """``layer``'s logits ``(batch, outputs)``; per beam, the terms combined by :func:`noisy_or_logit`."""
        if self.terms == 1:
            return layer(hidden)
        return noisy_or_logit(self._terms(layer, hidden))

    def forward(self, events: th.Tensor, distinct: tuple[th.Tensor, th.Tensor] | None = None) -> th.Tensor:
        """Collision logits ``(batch,)`` of a forward move from raw events ``(batch, event_size)``
        (``distinct``: optionally, :meth:`distinct_sequences` of ``events``), with the back-off if any."""
        return self._with_backoff(self._term_logits(self.head, self._hidden(events, distinct)).squeeze(-1), events)

    def action_logits(self, events: th.Tensor) -> th.Tensor:
        """Collision logits ``(batch, n_actions)`` of every action; ``-inf`` (probability 0) for an action
        that is not modelled (not forward, not in ``risky_actions``). Forward's has the back-off, if any."""
        logits = self.logits_and_forward_term(events)[0]
        logits[:, FORWARD] = self._with_backoff(logits[:, FORWARD], events)
        return logits

    def logits_and_forward_term(
        self, events: th.Tensor, distinct: tuple[th.Tensor, th.Tensor] | None = None
    ) -> tuple[th.Tensor, th.Tensor | None]:
        """:meth:`action_logits` and, with ``beam_model="per_beam"``, the forward beam's own term of a forward
        move ``(batch,)`` (what :meth:`numpy_classifier` gives with ``forward_term=True``), from one pass of
        the LSTM; None for the term with one set of terms (``distinct``: optionally, :meth:`distinct_sequences`
        of ``events``). The network's own logits, without the back-off: what training fits."""
        hidden = self._hidden(events, distinct)
        logits = th.full((len(events), int(self.action_space.n)), -th.inf, device=hidden.device)
        if self.terms == 1:
            logits[:, FORWARD], forward_term = self.head(hidden).squeeze(-1), None
        else:
            terms = self._terms(self.head, hidden)[:, 0]  # (batch, beams)
            logits[:, FORWARD], forward_term = noisy_or_logit(terms), terms[:, 0]
        if self.action_head is not None:
            others = self._term_logits(self.action_head, hidden)
            for action in self.risky_actions:
                logits[:, action] = others[:, action - 1]
        return logits, forward_term

    def predict_collision(self, events: np.ndarray, batch_size: int = 8192) -> np.ndarray:
        """Collision probabilities (float32) of a forward move from an int array ``(N, event_size)`` of events
        in raw cells."""
        return self._probabilities(events, self, (), batch_size)

    def predict_action_risks(self, events: np.ndarray, batch_size: int = 8192) -> np.ndarray:
        """Collision probabilities ``(N, n_actions)`` (float32) of every action from events ``(N, event_size)``;
        0 for an action never seen to collide."""
        return self._probabilities(events, self.action_logits, (int(self.action_space.n),), batch_size)

    def _probabilities(
        self, events: np.ndarray, logits: Callable[[th.Tensor], th.Tensor], shape: tuple[int, ...], batch_size: int
    ) -> np.ndarray:
        """``sigmoid(logits(events))`` in batches, without gradients, as float32 ``(N, *shape)``."""
        events = np.asarray(events)
        if events.ndim != 2 or events.shape[1] != self.event_size:
            raise ValueError(f"events must have shape (N, {self.event_size}), got {events.shape}")
        self.set_training_mode(False)
        out = np.empty((len(events), *shape), dtype=np.float32)
        with th.no_grad():
            for start in range(0, len(events), batch_size):
                chunk = th.as_tensor(events[start : start + batch_size], device=self.device)
                out[start : start + batch_size] = th.sigmoid(logits(chunk)).cpu().numpy()
        return out

    def numpy_classifier(
        self, all_actions: bool = False, forward_term: bool = False
    ) -> Callable[[np.ndarray], np.ndarray]:
        """A NumPy copy of the current classifier: ``f(events) -> probabilities``, the same function as
        :meth:`predict_collision` (or, with ``all_actions``, :meth:`predict_action_risks`) without torch's
        per-call cost, for one event at a time while flying. It is a snapshot: take a new one after each
        training.

        :param forward_term: with ``beam_model="per_beam"``, the forward beam's own term instead, on one-beam
            events ``(N, window + 1)`` (a beam's readings and the speed): the risk of flying forward that one
            beam's window shows, the others unseen. Any beam's window judged "as if the UAV were facing it".
        """
        if forward_term and self.terms == 1:
            raise ValueError(f"forward_term needs beam_model='per_beam' and several beams, got {self.beam_model!r}")

        def array(t: th.Tensor) -> np.ndarray:
            return t.detach().cpu().double().numpy()

        # Every encoding is linear in the event, so encoding and input weights fold into one matrix per step.
        # Per beam, the LSTM reads each beam's one-beam event (its window and the speed).
        lstm_event_size = self.window + 1 if self.terms > 1 else self.event_size
        basis = th.eye(lstm_event_size, dtype=th.float64)
        encoded = (self._encode(basis) * self.input_scale).numpy()  # (lstm_event_size, time, features)
        w_ih, w_hh = array(self.lstm.weight_ih_l0), array(self.lstm.weight_hh_l0)
        w_in = [encoded[:, t, :] @ w_ih.T for t in range(encoded.shape[1])]
        bias = array(self.lstm.bias_ih_l0 + self.lstm.bias_hh_l0)
        n, terms, beams, w = self.hidden_size, self.terms, self.beams, self.window
        w_hh_t = np.ascontiguousarray(w_hh.T)
        n_actions = int(self.action_space.n)
        # One output layer per modelled action and term, (hidden, actions, terms); zeros and a bias of -inf for
        # the actions without a model.
        columns = n_actions if all_actions else 1
        w_out = np.zeros((n, columns, terms))
        b_out = np.full((columns, terms), -np.inf)
        w_out[:, FORWARD, :], b_out[FORWARD] = array(self.head.weight).T, array(self.head.bias)
        if all_actions and self.action_head is not None:
            weights = array(self.action_head.weight).reshape(n_actions - 1, terms, n)
            biases = array(self.action_head.bias).reshape(n_actions - 1, terms)
            for action in self.risky_actions:
                w_out[:, action, :], b_out[action] = weights[action - 1].T, biases[action - 1]
        unmodelled = ~np.isfinite(b_out[:, 0])
        backoff = self.backoff_risk.cpu().double().numpy().copy() if self.backoff else None

        def lstm(inputs: np.ndarray) -> np.ndarray:
            h = np.zeros((len(inputs), n))
            c = np.zeros((len(inputs), n))
            for weights_t in w_in:
                gates = inputs @ weights_t + h @ w_hh_t + bias  # PyTorch's gate order: input, forget, cell, output
                sig = 1.0 / (1.0 + np.exp(-gates))
                c = sig[:, n : 2 * n] * c + sig[:, :n] * np.tanh(gates[:, 2 * n : 3 * n])
                h = sig[:, 3 * n :] * np.tanh(c)
            return h

        def classify(events: np.ndarray) -> np.ndarray:
            events = np.asarray(events, dtype=np.float64)
            if terms == 1 or forward_term:
                logits = lstm(events) @ w_out[:, :, 0] + b_out[:, 0]
            else:
                speed = events[:, w : w + 1]
                per_beam = beam_windows(events, w, beams)
                hidden = lstm(np.concatenate([np.hstack([r, speed]) for r in per_beam]))  # beam-major rows
                hidden = hidden.reshape(beams, len(events), n)
                # Term (a, b) reads beam b's hidden state only; the terms of an action combine by noisy-OR.
                terms_out = np.einsum("bkh,hab->kab", hidden, w_out) + b_out
                log_safe = np.minimum(-np.logaddexp(0.0, terms_out).sum(axis=-1), -1e-30)
                logits = np.log(-np.expm1(log_safe)) - log_safe
                logits[:, unmodelled] = -np.inf
            with np.errstate(over="ignore"):  # exp(inf) for the actions without a model: probability 0
                p = 1.0 / (1.0 + np.exp(-logits))
            if backoff is not None:
                p[:, FORWARD] = np.maximum(p[:, FORWARD], backoff[self._backoff_keys(events)])
            return p if all_actions else p[:, 0]

        return classify

    def actions_for(self, risks: th.Tensor, deterministic: bool) -> th.Tensor:
        """Actions for collision probabilities ``(batch, n_actions)``: forward while its probability is below
        ``threshold``, else the action of lowest risk (:func:`escape_actions`: a rotation in the thesis's
        world). Unless deterministic, as the thesis flies: a random rotation wins ties, and a safe event gets a
        random movement drawn with ``random_action_probs``, or, where that movement is predicted to be hit (a
        rotation, among movers), the action of lowest risk, as the learner explores."""
        if deterministic:
            return th.as_tensor(deterministic_actions(risks.cpu().numpy(), self.threshold), device=risks.device)
        danger = risks[:, FORWARD] >= self.threshold
        left = th.randint(LEFT, RIGHT + 1, danger.shape, device=danger.device) == LEFT
        escape = escape_actions(risks.cpu().numpy(), left.cpu().numpy(), self.threshold, steady=False)
        escape = th.as_tensor(escape, device=danger.device)
        probs = th.tensor(self.random_action_probs, device=danger.device)
        choice = th.multinomial(probs, danger.numel(), replacement=True).reshape(danger.shape)
        movement = th.tensor((FORWARD, LEFT, RIGHT), device=danger.device)[choice]
        # As the learner explores: a drawn movement predicted to be hit (a rotation, among movers) gives way.
        hit = risks.gather(1, movement[:, None])[:, 0] >= self.threshold
        return th.where(danger | hit, escape, movement)

    def _predict(self, observation: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        return self.actions_for(th.sigmoid(self.action_logits(observation)), deterministic)

    def events_from_observations(
        self, observation: np.ndarray, state: tuple[np.ndarray, ...] | None, episode_start: np.ndarray | None
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """The events ``(n_envs, event_size)`` behind observations ``(n_envs, obs_size)``, and the next state.

        With ``event_window`` the state holds each env's last readings; at an episode start (or without a
        state) the window is filled with the current reading, as ``UavGridEnv`` fills its own.
        """
        if self.event_window is None:
            return observation, state
        readings, speed = observation[:, 0], observation[:, 1]
        if state is None:
            windows = np.repeat(readings[:, None], self.window, axis=1)
        else:
            windows = np.concatenate([state[0][:, 1:], readings[:, None]], axis=1)
            if episode_start is not None:
                starts = np.asarray(episode_start, dtype=bool)
                windows[starts] = readings[starts, None]
        return np.concatenate([windows, speed[:, None]], axis=1), (windows,)

    def _check_values(self, observation: Any) -> None:
        """Refuse an observation of the right shape whose values no env gives: a NaN reading would pass every
        threshold as safe (NaN >= threshold is False), and a reading beyond the space is no event."""
        try:
            values = np.asarray(observation, dtype=np.float64)
        except (TypeError, ValueError):
            return  # not numbers: the shape check names it
        space = self.observation_space
        if values.shape[-1:] != space.shape or values.ndim > 2:
            return
        if not np.isfinite(values).all():
            raise ValueError(f"observation must be finite (readings and speed in cells), got {observation!r}")
        outside = (values < space.low) | (values > space.high)
        if outside.any():
            index = int(np.flatnonzero(outside.reshape(-1, space.shape[0]).any(axis=0))[0])
            raise ValueError(
                f"observation[..., {index}] must lie in the observation space's {space.low[index]:g}.."
                f"{space.high[index]:g}, got {values.reshape(-1, space.shape[0])[:, index].tolist()}"
            )
        fractional = values != np.round(values)
        if fractional.any():  # no sensor reads part of a cell, and the memory keys events by whole cells
            index = int(np.flatnonzero(fractional.reshape(-1, space.shape[0]).any(axis=0))[0])
            raise ValueError(
                f"observation[..., {index}] must be whole cells (readings and speed), got "
                f"{values.reshape(-1, space.shape[0])[:, index].tolist()}"
            )

    def predict(
        self,
        observation: np.ndarray,
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        self._check_values(observation)
        if self.event_window is None:
            return super().predict(observation, state, episode_start, deterministic)
        observation = np.asarray(observation, dtype=np.float32)
        shape = self.observation_space.shape
        if observation.shape[-1:] != shape or observation.ndim > 2:
            raise ValueError(
                f"observation must have shape {shape} or (n_envs, {', '.join(map(str, shape))}), got "
                f"{observation.shape}"
            )
        vectorized = observation.ndim == 2
        n_envs = len(observation) if vectorized else 1
        windows = state[0] if isinstance(state, tuple) and len(state) == 1 else None
        if state is not None and np.shape(windows) != (n_envs, self.window):
            raise ValueError(
                f"state must be None or the state predict returned for these {n_envs} envs, a one-element tuple of "
                f"their last readings, shape ({n_envs}, {self.window}); got {_shape_of(state)}"
            )
        top = int(self.observation_space.high[0])
        if state is not None and not (np.isfinite(windows).all() and ((windows >= 1) & (windows <= top)).all()):
            raise ValueError(
                f"state must hold readings in 1..{top}, as the state predict returned does; got {np.asarray(windows)}"
            )
        if episode_start is not None and np.size(episode_start) != n_envs:
            raise ValueError(
                f"episode_start must be None or one flag per env ({n_envs}), got shape {np.shape(episode_start)}"
            )
        events, state = self.events_from_observations(observation.reshape(-1, 2), state, episode_start)
        self.set_training_mode(False)
        with th.no_grad():
            risks = th.as_tensor(self.predict_action_risks(events), device=self.device)
            actions = self.actions_for(risks, deterministic).cpu().numpy()
        return (actions if vectorized else actions.squeeze(axis=0)), state
