"""Agents that fly with a trained collision model: the thesis's guided flight to a destination (section 5.5,
Fig. 20). They have SB3's ``predict``, so the flights of :mod:`sb3_adverse.flights` and ``evaluate_policy`` fly
them as they fly any SB3 model."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from envs.checks import check_bool, check_integer
from envs.config import FASTER, FORWARD, LEFT, RIGHT, SLOWER, has_speed_actions
from envs.physics import BEAMS, N_HEADINGS, beam_offsets
from sb3_adverse.adverse_event import AdverseEventLearner
from sb3_adverse.shield import CollisionModel, check_rotation

if TYPE_CHECKING:  # map_seeker imports this module
    from sb3_adverse.map_seeker import MapSeeker


def goal_beams(model: CollisionModel, size: int) -> int:
    """The number of beams of a goal-mode observation of ``size`` values: the event (``window`` forward
    readings and the speed), ``window`` readings per other beam, then the goal's bearing and distance.

    :raises ValueError: when no number of beams gives ``size``.
    """
    window, event_size = model.window, model.beam_event_size
    if model.beams > 1:
        if size != model.event_size + 2:
            raise ValueError(
                f"observation must be a goal-mode observation of the learner's {model.beams} beams, "
                f"{model.event_size + 2} values (UavGridEnv(goal=..., beams={model.beams})); got {size}"
            )
        return model.beams
    for beams in BEAMS:
        if size == event_size + (beams - 1) * window + 2:
            return beams
    raise ValueError(
        f"observation must be a goal-mode observation of {event_size + 2} values (the event, then the "
        f"goal's bearing and distance: UavGridEnv(goal=...)), or {window} more per extra beam "
        f"(UavGridEnv(goal=..., beams=3)); got {size}"
    )


def _setup_seeker(
    agent: GoalSeeker | BugSeeker | MapSeeker,
    learner: AdverseEventLearner,
    rotation: int,
    speed_control: bool | None,
    shield: bool,
) -> None:
    """What every seeker begins with: the learner's collision model (of one beam), the rotation, speed control
    (``None``: whenever the learner's env has the actions faster and slower), the shield and its counters."""
    check_bool(speed_control, "speed_control", none=True)
    agent.model = CollisionModel(learner)
    agent.model.check_one_beam("learner")
    agent.rotation = check_rotation(rotation)
    speed_actions = has_speed_actions(learner.action_space)
    if speed_control and not speed_actions:
        raise ValueError("speed_control=True needs a learner whose env has speed_control=True (5 actions)")
    agent.speed_control = speed_actions if speed_control is None else speed_control
    agent.shield = check_bool(shield, "shield")
    #: Actions the seeker's veto replaced so far (:func:`_veto`; only among movers), and where in the last call.
    agent.interventions = 0
    agent.intervened = np.zeros(0, dtype=bool)


def _setup_confirm(agent: BugSeeker | MapSeeker, confirm: bool) -> None:
    """``agent.confirm``, checked: it needs speed control (its wait is the action slower)."""
    agent.confirm = check_bool(confirm, "confirm")
    if confirm and not agent.speed_control:
        raise ValueError("confirm=True needs speed control (its wait is the action slower): speed_control=True")


def _shaky(agent: BugSeeker | MapSeeker, obs: np.ndarray, beams: int, danger: np.ndarray) -> np.ndarray:
    """With ``agent.confirm``, where the learner calls forward at each speed safe but would call it a collision
    were the latest forward reading one cell shorter, ``(n, max_speed)``: the moves a sensor off by one cell
    could have misjudged, which the seeker looks at again before it flies them."""
    if not agent.confirm:
        return np.zeros((len(obs), agent.model.max_speed), dtype=bool)
    shorter = obs.copy()
    shorter[:, agent.model.window - 1] = np.maximum(shorter[:, agent.model.window - 1] - 1, 1)
    return agent.model.beam_danger(shorter, beams)[:, 0, :] & ~danger[:, 0, :]  # the forward beam's


def _veto(agent: GoalSeeker | BugSeeker | MapSeeker, observations: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """With ``agent.shield``, the seeker's actions with each one the learner predicts to collide replaced by the
    action of lowest predicted risk (:meth:`CollisionModel.veto`, the shield's rule), a wait (slower, a no-op at
    speed 1) rather than faster where a speed change is chosen; records where on ``agent.intervened`` and counts
    it in ``agent.interventions``. Among movers a rotation or a speed change in place can be hit, and a learner
    that has seen it happen judges those too: the seeker then turns the other way, or waits. In the static world
    only forward has a risk model, and the seekers fly forward only where it is predicted safe, so nothing is
    replaced."""
    if not agent.shield:
        agent.intervened = np.zeros(len(actions), dtype=bool)
        return actions
    chosen, agent.intervened = agent.model.veto(observations, actions, agent.rotation)
    faster = np.flatnonzero(agent.intervened & (chosen == FASTER))
    if len(faster):
        waits = agent.model.risks(observations[faster])[:, SLOWER] < agent.model.threshold
        chosen[faster[waits]] = SLOWER
    agent.interventions += int(agent.intervened.sum())
    return chosen


class GoalSeeker:
    """Fly to the goal by the thesis's simple guidelines, with a trained learner to avoid collisions.

    "We assigned a destination point within given maps and provided simple guidelines on when to rotate left
    or right depending on the relative position and angle with the destination point" (Han, 2018, 5.5).
    Each step, per env:

    1. during a detour, or when the goal is ahead: if the learner predicts a collision, slow down when a
       lower speed is predicted safe (speed control only), else rotate ``rotation`` and begin a detour of
       ``detour_steps`` forward moves; otherwise fly forward. With speed control it first changes speed
       toward a cruise speed of half the goal's distance (1..max_speed), speeding up only where the learner
       predicts the faster move safe;
    2. otherwise turn toward the goal by the shorter way.

    The detour keeps it from turning straight back into the obstacle it has just turned away from. Like the
    thesis's test it has no map and no planner, so it can circle forever behind a concave obstacle (a local
    minimum); the maps of Fig. 19 have none. ``predict`` has SB3's signature; the detour counters are the
    state, so pass the returned state back (``evaluate_policy`` does).

    :param learner: the trained :class:`AdverseEventLearner` (``observation="window"``): of one beam, or of
        the env's beams with ``beam_model="per_beam"``.
    :param detour_steps: forward moves after an avoiding rotation before turning toward the goal again.
    :param rotation: the avoiding rotation: 1 (left) or 2 (right).
    :param speed_control: change speed as above when the env has the actions faster and slower (``None``:
        when the learner's env had them; a seeker sees observations only, not the env it flies, so pass False
        for an env without them, which would refuse faster and slower).
    :param shield: also veto the rotations and speed changes the learner predicts to be hit (among movers, once
        it has seen them hit; the shield's rule, :func:`_veto`): turn the other way, or wait. Off by default: on
        the tuning seeds (learner 1 among 4 movers, episodes 100,000+) it vetoed 1,370 actions in 200 episodes
        and cost 3.5 % of the goals reached (as :class:`BugSeeker`'s).
    """

    def __init__(
        self,
        learner: AdverseEventLearner,
        detour_steps: int = 1,
        rotation: int = RIGHT,
        speed_control: bool | None = None,
        shield: bool = False,
    ) -> None:
        check_integer(detour_steps, "detour_steps", 0, what="forward moves after an avoiding rotation")
        _setup_seeker(self, learner, rotation, speed_control, shield)
        self.detour_steps = detour_steps

    def predict(
        self,
        observation: np.ndarray,
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
        """Actions for goal-mode observations and the next state; ``deterministic`` is accepted for SB3's
        signature, the rules have no randomness."""
        observation = np.asarray(observation, dtype=np.float64)
        vectorized = observation.ndim == 2
        obs = observation.reshape(-1, observation.shape[-1])
        goal_beams(self.model, obs.shape[1])  # the other beams, if any, are not used
        check_state_size(state, len(obs))
        detour = np.zeros(len(obs), dtype=np.int64) if state is None else state[0].copy()
        if episode_start is not None:
            detour[np.asarray(episode_start, dtype=bool)] = 0
        bearing, distance, speed = obs[:, -2].astype(np.int64), obs[:, -1], obs[:, self.model.window]
        danger = self.model.danger(obs)
        actions = np.where(bearing < 0, LEFT, RIGHT)  # rule 2, overridden below where rule 1 applies
        go = (detour > 0) | (bearing == 0)
        actions[go & ~danger] = FORWARD
        avoid = go & danger
        if self.speed_control:
            # Fast in the open, slow near the goal: a fast UAV circles a goal its moves keep missing.
            cruise = np.clip(distance // 2, 1, self.model.max_speed)
            slower = go & (speed > 1) & ((speed > cruise) | danger)
            slower &= ~self.model.danger(obs, np.maximum(speed - 1, 1))
            faster = go & ~danger & (speed < cruise) & ~self.model.danger(obs, np.minimum(speed + 1, cruise))
            actions[slower] = SLOWER
            actions[faster] = FASTER
            avoid &= ~slower
        actions[avoid] = self.rotation
        detour[avoid] = self.detour_steps
        detour[go & ~danger & (actions == FORWARD) & (detour > 0)] -= 1
        actions = _veto(self, obs, actions)
        return (actions if vectorized else actions.squeeze(axis=0)), (detour,)


def check_state_size(state: tuple | None, n: int, row: str = "row") -> None:
    """Refuse a seeker's state made for another number of envs: its rows would be other envs' memories."""
    wrong = [len(s) for s in state if len(s) != n] if state is not None else []
    if wrong:
        raise ValueError(f"state must hold one {row} per observation ({n}), got {wrong[0]}")


#: Farther than any neighbouring cell (sqrt(2)), nearer than any other.
NEIGHBOUR = 1.5
#: The modes of :class:`BugSeeker`: steering to the goal, or following the boundary of an obstacle.
GO, FOLLOW = 0, 1
#: :class:`BugSeeker` with one beam at a collision moment: looking at both diagonals by rotating.
SCAN = 2


#: BugSeeker's ``looked`` while following, since the last forward move: nothing yet, looked (no more turns
#: toward the obstacle here), turned toward it once (beams in view); with one beam, turned toward it from a
#: blocked forward, from a free one, and on through a quarter turn; turned away from it.
NOT_LOOKED, LOOKED, TURNED_TOWARD, FROM_BLOCKED, FROM_FREE, ON_QUARTER, TURNED_AWAY = range(7)

#: BugSeeker's ways of breaking a tie between two sides at a collision moment (``side_tie``).
SIDE_TIES = ("longer", "shorter")


class BugSeeker:
    """Fly to the goal like :class:`GoalSeeker`, choosing the way out at each predicted collision and escaping
    local minima by following the obstacle's boundary (a Bug algorithm), with nothing but the observation and
    the learner's verdicts: no map, no position, no planner.

    Why boundary following and not an occupancy memory: the observation has the goal's bearing and distance
    but not the UAV's position, and the Bug algorithms need exactly those two (Lumelsky and Stepanov's
    leaving rule compares distances to the goal), while a memory of sensed cells would need the position
    dead-reckoned from the actions and a grid carried in the state, and a planner over it. Following the
    boundary is also what the learner can judge: "is the move toward the obstacle, or ahead, safe".

    Two modes, per env:

    - **go** (the guided flight of :class:`GoalSeeker`): turn toward the goal by the shorter way; when facing
      it fly forward, changing speed toward a cruise of half the goal's distance (speed control only), and
      slow down where a lower speed is predicted safe. When forward is predicted to collide at every speed
      tried (the collision moment) it chooses the way out and starts **follow**, noting the goal's distance
      there (the hit distance).
    - **follow**: slow to speed 1, then keep the obstacle on one side (the side it turned away from): after each
      forward move turn toward that side by 45 degrees where the learner predicts it safe, and by 45 more
      where that is safe too and a wall was beside the last cell (``quarter_look``), else fly forward where
      that is safe, else rotate away. It
      leaves for **go** when the goal is closer than ``leave_margin`` cells less than the hit distance, or is a
      neighbouring cell, and the goal's bearing is open: straight ahead and safe, a side beam judged safe, or
      on the side away from the obstacle. Each leave needs this progress, so it cannot
      circle one obstacle forever as :class:`GoalSeeker` does behind a concave one. A collision moment within
      ``keep_side`` forward moves after leaving keeps the side it followed (the goal's way was not open after
      all). After ``reverse_after`` forward moves one way (along the map's edge, perhaps, away from the goal)
      it turns about (four rotations toward the other side, which puts the obstacle there) and follows the
      other way for twice as long, and so on.

    The way out and the look toward the obstacle depend on the sensor:

    - with ``beams >= 3`` in the env the learner judges each diagonal beam's window "as if the UAV were facing
      it" (:meth:`CollisionModel.beam_danger`): a learner trained on the forward beam alone judges it as the
      forward one, a learner of those beams (``beam_model="per_beam"``) by its forward term, and it then judges
      the way ahead on every beam (a mover a diagonal shows counts). This is at the current speed at a
      collision moment and at speed 1 while following. At a collision moment it rotates toward the safe
      diagonal nearest the goal's bearing (a tie: the longer reading, then ``rotation``); if neither is safe,
      ``rotation``. While following it sees the cell toward the obstacle without turning, and with 5 or 7 beams
      the one a quarter turn toward it.
    - with one beam it looks by rotating at a collision moment (``look_both_ways``): right, then left, and
      follows from the diagonal with the longer free reading (a tie, or neither free: ``rotation``), turning
      back to the right one if need be: 3 to 5 rotations. While following it looks toward the obstacle by
      rotating after every forward move, on through a quarter turn beside a wall where the diagonal is free or
      where the diagonal and the forward before it are both blocked, then rotates back away from it until
      forward is safe.

    ``predict`` has SB3's signature; the state is ``(mode, side, hit distance, looked, moves since leaving,
    moves this way, moves before turning back, rotations of the about-face left, waited to look again, stage
    of the look both ways, the right diagonal's free reading, a wall beside)`` per env (pass it back;
    ``evaluate_policy`` does), reset where ``episode_start`` is True. Every forward move is one the learner
    predicts safe, with movers too (they are readings like any other); the rules know nothing about movers, and
    with ``shield=True`` also turn the other way or wait where the learner predicts a rotation or a speed change
    to be hit.

    :param learner: the trained :class:`AdverseEventLearner` (``observation="window"``): of one beam, or of
        the env's beams with ``beam_model="per_beam"``.
    :param rotation: the rotation at a collision moment when the beams do not decide: 1 (left) or 2 (right).
    :param leave_margin: cells by which the goal must be closer than at the hit before leaving the boundary.
    :param keep_side: a collision moment within this many forward moves after leaving keeps the followed side.
    :param reverse_after: forward moves along a boundary before turning back the other way (then twice as
        many, and so on). Chosen on the tuning episodes (seeds 100,000+) among 40, 60, 80, 120 and 200 once the
        turn back was an about-face: with one beam 120 reached every concave-map goal and 99.0 % of the
        random-map ones (60 and 80 lost 8 and 4 % in the room; before the about-face, 40 lost 4, 10 and 14 %
        on the U, the room and the ring).
    :param follow_speed: the speed of following (speed control only): 2 was tried and lost random-map goals
        circling small obstacles.
    :param speed_control: change speed (cruise in **go**, speed 1 in **follow**) when the env has the actions
        faster and slower (``None``: when the learner's env had them; a seeker sees observations only, not the
        env it flies, so pass False for an env without them, which would refuse faster and slower).
    :param shield: also veto the rotations and speed changes the learner predicts to be hit (among movers, once
        it has seen them hit; the shield's rule, :func:`_veto`): turn the other way, or wait. Off by default: on
        the tuning seeds (learners 0-1 among 4 movers, episodes 100,000+, one beam) it cost 2 and 18 % of the
        goals reached: learner 1's rotation risks raise false alarms in 17 % of steps, which break the boundary
        following.
    :param look_both_ways: with one beam, look at both diagonals at a collision moment (above); ``False``
        rotates ``rotation`` at once, as :class:`GoalSeeker`. On the tuning episodes (one beam) it changed no
        random-map outcome and shortened the room's median path from 1.65x to 1.52x the shortest (the U's grew
        from 1.52x to 1.60x); behind noise (with ``confirm``) it reached 94.0 % of random-map goals instead of
        91.5 %, among movers 85.0 % instead of 88.5 % but 74 % of the U's instead of 56 %.
    :param side_tie: at a collision moment, between side beams equally near the goal's bearing (head-on, the two
        diagonals; with 5 or 7 beams, where both diagonals are blocked, the two beams a quarter turn away, which
        look along the wall): ``"longer"`` turns toward the longer free reading, the open side; ``"shorter"`` toward
        the shorter one, the nearer obstacle across the way. With one beam it decides the look both ways the same
        way (on the tuning starts it then reached 98.5 % of the random-map goals, against 99.0 %, and left the
        room's median path as it was). Inside an enclosure the nearer wall is the shorter way round, and below the
        room of ``envs.GOAL_MAPS`` the open side leads in through the door: on ``goal_seeker.py``'s tuning starts
        (learners 0-1, 150 per map, 7 beams) ``"shorter"`` took the median path over the shortest from 1.54 / 1.56 /
        1.09 to 1.33 / 1.46 / 1.06 on the U, the room and the ring, leaving the random maps' median at 1.00 and
        taking their mean from 1.09 to 1.13 (``benchmarks/side_tie.py``, which also flies concave maps never tuned
        on; README, "The quarter-turn beams"). The default stays ``"longer"``, which every committed run before
        ``side_tie.py`` flew.
    :param confirm: before a forward move that the learner would call a collision were the latest reading one
        cell shorter, wait a step (slower, a no-op at speed 1) and look again: a sensor off by one cell at times
        (``UavGridEnv(sensor_noise=p)``) reads a wall 1 cell away as 2 cells, and the boundary following looks
        at walls that close after every move. It then flies on at the speed it slowed to. Needs speed control
        (the wait).
    :param quarter_look: while following, turn toward the obstacle through up to 90 degrees where a wall was
        beside the last cell (above), as a wall follower must where a one-cell corridor turns toward the wall
        it follows: there the diagonal is blocked, and a look of 45 degrees alone turns back (boundary
        following alone then threaded none of ``benchmarks/map_seeker_speed.py``'s mazes; with it, all). On
        ``goal_seeker.py``'s tuning set it changed no success and took the room's median path from 1.56x to
        1.53x (1 and 3 beams; README, "The quarter look"). ``False`` is the rule before it, which the runs
        committed before it flew.
    """

    def __init__(
        self,
        learner: AdverseEventLearner,
        rotation: int = RIGHT,
        leave_margin: float = 1.0,
        keep_side: int = 3,
        reverse_after: int = 120,
        follow_speed: int = 1,
        speed_control: bool | None = None,
        shield: bool = False,
        confirm: bool = False,
        look_both_ways: bool = True,
        side_tie: str = "longer",
        quarter_look: bool = True,
    ) -> None:
        if side_tie not in SIDE_TIES:
            raise ValueError(f"side_tie must be one of {list(SIDE_TIES)}, got {side_tie!r}")
        if leave_margin < 0:
            raise ValueError(f"leave_margin must be >= 0, got {leave_margin}")
        if keep_side < 0:
            raise ValueError(f"keep_side must be >= 0, got {keep_side}")
        _setup_seeker(self, learner, rotation, speed_control, shield)
        self.leave_margin = float(leave_margin)
        self.keep_side = int(keep_side)
        if reverse_after < 1:
            raise ValueError(f"reverse_after must be >= 1, got {reverse_after}")
        self.reverse_after = int(reverse_after)
        if not 1 <= follow_speed <= self.model.max_speed:
            raise ValueError(f"follow_speed must be in 1..{self.model.max_speed}, got {follow_speed}")
        self.follow_speed = int(follow_speed)
        _setup_confirm(self, confirm)
        self.look_both_ways = check_bool(look_both_ways, "look_both_ways")
        self.side_tie = side_tie
        self.quarter_look = check_bool(quarter_look, "quarter_look")

    @staticmethod
    def initial_state(n: int) -> tuple[np.ndarray, ...]:
        """The state at the start of ``n`` episodes: going to the goal, no side, no hit, never left."""
        big = np.iinfo(np.int64).max // 2
        return (
            np.full(n, GO, dtype=np.int64),
            np.full(n, RIGHT, dtype=np.int64),
            np.full(n, np.inf),
            np.zeros(n, dtype=np.int64),
            np.full(n, big, dtype=np.int64),
            np.zeros(n, dtype=np.int64),
            np.zeros(n, dtype=np.int64),
            np.zeros(n, dtype=np.int64),
            np.zeros(n, dtype=np.int64),
            np.zeros(n, dtype=np.int64),
            np.zeros(n),
            np.zeros(n, dtype=np.int64),
        )

    def predict(
        self,
        observation: np.ndarray,
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
        """Actions for goal-mode observations (any number of beams) and the next state; ``deterministic`` is
        accepted for SB3's signature, the rules have no randomness."""
        observation = np.asarray(observation, dtype=np.float64)
        vectorized = observation.ndim == 2
        obs = observation.reshape(-1, observation.shape[-1])
        beams = goal_beams(self.model, obs.shape[1])
        n = len(obs)
        check_state_size(state, n)
        fresh = self.initial_state(n)
        state = fresh if state is None else tuple(np.array(s, copy=True) for s in state)
        if episode_start is not None:
            start = np.asarray(episode_start, dtype=bool).reshape(-1)
            for s, f in zip(state, fresh):
                s[start] = f[start]
        danger = self.model.beam_danger(obs, beams)  # (n, beams, speed 1..max_speed)
        shaky = _shaky(self, obs, beams, danger)
        offsets = beam_offsets(beams).tolist()
        window = self.model.window
        last = [window - 1] + [self.model.beam_event_size + (j + 1) * window - 1 for j in range(beams - 1)]
        actions = np.empty(n, dtype=np.int64)
        beam = {offset: j for j, offset in enumerate(offsets)}
        for i in range(n):
            verdicts = danger[i]
            readings = {offset: obs[i, last[j]] for offset, j in beam.items()}
            actions[i] = self._act(obs[i], beam, verdicts, readings, shaky[i], state, i)
        actions = _veto(self, obs, actions)
        return (actions if vectorized else actions.squeeze(axis=0)), state

    def _act(
        self, o: np.ndarray, beam: dict, verdicts: np.ndarray, readings: dict, shaky: np.ndarray, state: tuple, i: int
    ) -> int:
        mode, side, hit, looked, since, moves, budget, turning, waited, scan, right_free = state[:11]
        flank = state[11]
        bearing, distance = int(o[-2]), float(o[-1])
        speed = int(o[self.model.window])
        max_speed = self.model.max_speed
        waited_before, waited[i] = waited[i], 0

        def safe(offset: int, at: int) -> bool:
            return not verdicts[beam[offset], int(np.clip(at, 1, max_speed)) - 1]

        def wait(at: int) -> bool:
            """Whether to look again before flying forward at ``at`` (``confirm``), once per move."""
            if self.confirm and not waited_before and shaky[int(np.clip(at, 1, max_speed)) - 1]:
                waited[i] = 1
                return True
            return False

        # The speed of following: at most follow_speed (with speed control; else whatever the speed is).
        slow = min(speed, self.follow_speed) if self.speed_control else speed
        if mode[i] == FOLLOW:
            toward = -1 if side[i] == LEFT else 1  # the obstacle's side, as a beam offset
            # The goal's way is closed where a beam sees it blocked; elsewhere go and look.
            closed = bearing in beam and not safe(bearing, slow)
            # Progress: closer than at the hit by leave_margin, or the goal a neighbouring cell (a hit within
            # leave_margin + 1 cells of the goal could otherwise never be left).
            progress = distance < hit[i] - self.leave_margin or distance < NEIGHBOUR
            if progress and not closed:
                mode[i], since[i] = GO, 0
            elif moves[i] >= budget[i]:
                # Followed long enough one way (maybe along the map's edge, away from the goal): turn back and
                # follow the other way, for twice as long (the hit distance is kept).
                side[i] = RIGHT if side[i] == LEFT else LEFT
                moves[i], budget[i], looked[i] = 0, 2 * budget[i], 0
                # About-face first, toward the new side: the obstacle, on the old side, ends up on the new one.
                # Without it the looks toward the new side, all free, would circle in open space for good.
                turning[i] = N_HEADINGS // 2
                flank[i] = 0
        if mode[i] == GO:
            turning[i] = 0
            if bearing != 0:
                return LEFT if bearing < 0 else RIGHT
            ahead_danger = not safe(0, speed)
            if self.speed_control:
                cruise = int(np.clip(distance // 2, 1, max_speed))
                if speed > 1 and (speed > cruise or ahead_danger) and safe(0, speed - 1):
                    return SLOWER
                # Not right after slowing to look again (``confirm``): that would bring the doubt back, for good.
                if not ahead_danger and speed < cruise and safe(0, min(speed + 1, cruise)) and not waited_before:
                    return FASTER
            if not ahead_danger:
                if wait(speed):
                    return SLOWER
                since[i] += 1
                return FORWARD
            # The collision moment: choose the way out, then follow the obstacle on the other side.
            if since[i] < self.keep_side:  # the same boundary again: keep its side and its reversal budget
                away = RIGHT if side[i] == LEFT else LEFT
            else:
                moves[i], budget[i] = 0, self.reverse_after
                if len(beam) == 1 and self.look_both_ways:  # look right, then left, before choosing
                    mode[i], hit[i], scan[i] = SCAN, distance, 1
                    return RIGHT
                away = self._way_out(bearing, beam, safe, readings, speed)
            mode[i], side[i], hit[i], looked[i] = FOLLOW, (LEFT if away == RIGHT else RIGHT), distance, 1
            return away
        if mode[i] == SCAN:
            # One beam, at a collision moment with the goal ahead: both diagonals are as near its bearing, so
            # ``side_tie`` decides between their free readings (a tie, or neither free: ``rotation``), as with
            # three beams.
            free = float(readings[0]) if safe(0, speed) else 0.0
            if scan[i] == 1:  # facing the right diagonal
                right_free[i], scan[i] = free, 2
                return LEFT
            if scan[i] == 2:  # ahead again
                scan[i] = 3
                return LEFT
            if scan[i] == 3:  # facing the left diagonal: choose as between two diagonals in view
                seen = {-1: free, 1: float(right_free[i])}  # 0: not free
                if self._way_out(0, seen, lambda offset, _: seen[offset] > 0, seen, speed) == LEFT:
                    mode[i], side[i], looked[i], scan[i] = FOLLOW, RIGHT, 1, 0  # on from here
                    flank[i] = 0
                else:
                    scan[i] = 4
                    return RIGHT
            elif scan[i] == 4:
                scan[i] = 5
                return RIGHT
            else:  # facing the right diagonal again
                mode[i], side[i], looked[i], scan[i] = FOLLOW, LEFT, 1, 0
                flank[i] = 0
        # Following, with the obstacle on side[i].
        toward_rotation = int(side[i])
        away = RIGHT if toward_rotation == LEFT else LEFT
        toward = -1 if toward_rotation == LEFT else 1
        if turning[i] > 0:
            turning[i] -= 1
            return toward_rotation
        if self.speed_control and speed > self.follow_speed:
            return SLOWER
        if not self.quarter_look:
            return self._follow_diagonal(beam, safe, wait, slow, toward, toward_rotation, away, looked, moves, i)

        def turn_toward(then: int) -> int:
            looked[i] = then
            return toward_rotation

        def turn_away() -> int:
            looked[i] = TURNED_AWAY
            return away

        def forward(flanked: bool) -> int:
            if wait(slow):
                return SLOWER
            # Flanked: blocked toward the obstacle, at the diagonal or a quarter turn, where it flew from: a wall
            # beside the way.
            looked[i], flank[i] = NOT_LOOKED, flanked
            moves[i] += 1
            return FORWARD

        # A second turn toward the obstacle (90 degrees in all) only where a wall was beside: in the open it would
        # circle on four cells, and before a wall met head-on a free quarter turn runs along the wall with the
        # wall on the wrong side.
        if toward in beam:  # the diagonal toward the obstacle is in view
            quarter = 2 * toward
            diagonal_free = safe(toward, slow)
            quarter_free = quarter in beam and safe(quarter, slow)
            # After one turn toward the obstacle a second (90 degrees in all) is the last.
            then = LOOKED if looked[i] == TURNED_TOWARD else TURNED_TOWARD
            turn_on = looked[i] == NOT_LOOKED or (looked[i] == TURNED_TOWARD and flank[i])
            if diagonal_free and turn_on:
                return turn_toward(then)
            if safe(0, slow):
                return forward(not diagonal_free or (quarter in beam and not quarter_free))
            # A corner: blocked ahead and at the diagonal, with the quarter turn toward the obstacle free in view.
            if looked[i] in (NOT_LOOKED, TURNED_TOWARD) and flank[i] and quarter_free:
                return turn_toward(then)
            return turn_away()
        # One beam: look toward the obstacle by turning, and where a wall was beside on through a quarter turn,
        # past a free diagonal or past a blocked one where the forward before it was blocked too (a corner).
        if looked[i] == NOT_LOOKED:
            return turn_toward(FROM_FREE if safe(0, slow) else FROM_BLOCKED)
        if looked[i] in (FROM_BLOCKED, FROM_FREE) and flank[i] and (safe(0, slow) or looked[i] == FROM_BLOCKED):
            return turn_toward(ON_QUARTER if safe(0, slow) else LOOKED)
        if safe(0, slow):
            return forward(looked[i] == TURNED_AWAY)
        return turn_away()

    @staticmethod
    def _follow_diagonal(
        beam: dict, safe, wait, slow: int, toward: int, toward_rotation: int, away: int, looked, moves, i: int
    ) -> int:
        """Following with ``quarter_look=False``: the look toward the obstacle goes 45 degrees, no further."""
        if toward in beam:  # the diagonal toward the obstacle is in view
            if not looked[i] and safe(toward, slow):
                looked[i] = 1
                return toward_rotation
            if safe(0, slow):
                if wait(slow):
                    return SLOWER
                looked[i] = 0
                moves[i] += 1
                return FORWARD
            looked[i] = 1
            return away
        if not looked[i]:  # one beam: look toward the obstacle by turning
            looked[i] = 1
            return toward_rotation
        if safe(0, slow):
            if wait(slow):
                return SLOWER
            looked[i] = 0
            moves[i] += 1
            return FORWARD
        return away

    def _way_out(self, bearing: int, beam: dict, safe, readings: dict, speed: int) -> int:
        """The rotation at a collision moment: toward the safe side beam nearest the goal's bearing."""
        free = [offset for offset in beam if offset != 0 and safe(offset, speed)]
        if not free:
            return self.rotation
        default = -1 if self.rotation == LEFT else 1
        sign = -1 if self.side_tie == "longer" else 1
        best = min(free, key=lambda offset: (abs(offset - bearing), sign * readings[offset], offset != default))
        return LEFT if best < 0 else RIGHT
