"""MapSeeker: goal reaching with the learned classifier and an occupancy memory of the UAV's own readings."""

from __future__ import annotations

import numpy as np

from envs.checks import check_bool, check_integer, check_number, is_integer
from envs.config import FASTER, FORWARD, LEFT, RIGHT, SLOWER
from envs.physics import HEADINGS, N_HEADINGS, beam_offsets
from sb3_adverse.adverse_event import AdverseEventLearner
from sb3_adverse.agents import _setup_confirm, _setup_seeker, _shaky, _veto, check_state_size, goal_beams
from sb3_adverse.occupancy import NEVER, STEP_COST, Distances, Frame, OccupancyMemory

#: Path lengths that differ by less than this are the same length (sums of 1 and sqrt(2)).
SAME_LENGTH = 1e-9


class MapSeeker:
    """Fly to the goal along the shortest way through what the UAV has sensed, every move gated by the learner.

    The other way out of local minima that issue 11 names ("an occupancy memory built only from its own
    readings"), beside :class:`BugSeeker`'s boundary following. Its memory (:class:`OccupancyMemory`) holds
    nothing but the observations and the actions flown: the position and heading dead-reckoned from the
    actions, the cells each beam's latest reading showed free (before it) and blocked (at it, unless the
    reading is the sensor's range), the cells the learner predicted a move into to collide, and the goal's cell
    fitted to the bearing and distance the observation gives. No true map, no position from the env.

    Each step, per env: mark the readings; where the learner predicts forward at speed 1 to collide, keep out of the
    cell ahead (the learner's verdict stands over the readings: it is what decides a move; the goal's cell stays
    passable, so a move onto it vetoed twice is barred instead, and the way goes in from another side, but with
    ``confirm``, where a veto may be a misreading, it looks again); find the shortest way to the goal over the cells
    not known blocked, unknown cells counting as free (the optimism of D* and of frontier exploration: an unseen
    wall is found on the way, and the way is found again); turn toward its first cell by the shorter way (a tie of
    lengths goes to the fewer rotations), and fly forward when facing it, only where the learner predicts the move
    safe. With speed control it cruises at half the goal's distance (1..max_speed) where the way runs straight that
    far and the learner predicts the faster move safe, as :class:`BugSeeker` does, and slows down where it predicts
    a collision at the current speed. Where no way is known (a misread cell or a learner's false alarm closing the
    last one) it forgets what it saw blocked and plans again. Among movers (``forget_after``, ``mover_cost``,
    ``mover_clearance``) what was seen blocked fades, the way keeps clear of cells where something was seen to move,
    and the seeker keeps out of the way of what it follows moving.

    Why both: the memory needs the actions to be flown as returned (a wrapper that replaces them breaks the
    dead reckoning; the memory then notices the goal's distance contradicting it and begins again from there,
    counted in ``restarts``), and it trusts readings, so behind sensor noise a misread cell misleads it where
    the learner does not veto (``confirm`` looks again before the moves one misread cell decides). Boundary
    following needs neither.

    ``predict`` has SB3's signature; the state is a one-element tuple, an object array of each env's
    :class:`OccupancyMemory` (pass it back; ``evaluate_policy`` does), begun again where ``episode_start`` is
    True. The memories passed in are not changed.

    :param learner: the trained :class:`AdverseEventLearner` (``observation="window"``): of one beam, or of the
        env's beams with ``beam_model="per_beam"``.
    :param rotation: the rotation when the two ways are equally short and equally far round: 1 (left) or 2
        (right).
    :param speed_control: change speed (cruise, slow down) when the env has the actions faster and slower
        (``None``: when the learner's env had them; a seeker sees observations only, not the env it flies, so
        pass False for an env without them, which would refuse faster and slower).
    :param shield: also veto the rotations and speed changes the learner predicts to be hit (among movers; the
        shield's rule, as :class:`BugSeeker`'s): turn the other way, or wait.
    :param forget_after: steps after which a cell seen blocked after it was seen free (something came there),
        or vetoed by the learner, counts as unknown again unless seen so since (``None``: never). A cell never
        seen free (a wall, or a mover first seen there) stays blocked until a reading shows it free.
    :param presume_gap: presume a wall runs on over gaps of up to this many cells between cells seen blocked
        on one row, column or diagonal, unless seen free (:func:`~sb3_adverse.occupancy.presumed_walls`;
        planning without them where they close every way); 0 or 1: never. On the tuning episodes (learner seeds
        0-1, episodes 100,000+) 3 shortened the room's median path with three beams (2.13x -> 1.84x the
        shortest) but lengthened the ring's (1.11x -> 1.21x) and left one beam's as it was; 0 is the default.
    :param unknown_cost: what a move into an unknown cell costs the planner, per cell of length (1: the same as
        a known free one). On the tuning episodes 1.5 lengthened every concave map's median path but the U's.
    :param mover_cost: among movers, what a move into a cell next to one seen to change in the last
        ``MOVER_MEMORY`` steps (blocked after free, or free after blocked: something moving) costs the planner
        more, per cell of length (0: nothing). The rule knows that something that moved once may move again,
        not how movers move; the learner still judges every move.
    :param mover_clearance: among movers, for how many steps the seeker follows what it saw move and keeps
        out of its way (0: never). Its memory tracks each cell seen blocked after it was seen free along every
        course it may have come by, and what leaves a cell seen blocked along every course it may have taken;
        where one of those courses leads to a cell seen filled next, the others are dropped, and a track whose
        next cell is a wall turns back (:meth:`~sb3_adverse.occupancy.Frame.track`: it presumes what moves
        keeps its course, one cell a step, and turns back where it cannot go on, not where or when a move
        collides). Where the planned action ends the step
        in a cell a track moves into next, the seeker waits in place instead of flying forward, or flies
        forward instead of staying (only where the learner predicts that move safe), when the other is in the
        way of fewer tracks.
    :param mover_lookahead: among movers, how many steps ahead the seeker keeps out of the way of its tracks: 1
        (the step being chosen: waiting or flying forward) or 2, where it takes, of every action (forward only
        where the learner predicts it safe), the one in the way of the fewest tracks this step and then the
        step after: how many tracks move into the cell the UAV ends the second step in, at best (staying
        there, or flying on along the heading and at the speed the action leaves it with, through cells not
        known blocked nor held by a track), so that it does not wait facing a wall for what comes from behind
        but turns to where it can fly on. Ties keep the planned action. Only with ``mover_clearance``. Keeping
        clear flies forward only where the learner predicts the move safe and its cells are not known blocked.
    :param mover_suspect: among movers (with ``mover_clearance``), how many cells from the UAV what it first sees
        alone (in a cell never seen free, beside none last seen blocked, as a wall's next cell is) may be
        something moving toward it rather than a wall: followed along every course out of its cell for
        :data:`~sb3_adverse.occupancy.SUSPECT_LIFE` steps, until the next observation shows it stayed
        (:meth:`~sb3_adverse.occupancy.Frame.track`; 0: never). A mover first seen two cells off and coming is
        in the UAV's cell two steps later, and what the tracks of things seen to move tell comes a step too late
        for it. On the tuning set (learners 0-1, 2,000 episodes per learner from 101,000, 103,000, 105,000 and
        107,000; 0, 1, 2, 3 cells with 7 beams, then alone or not with 1, 3 and 7 beams) 2 cut the crashes with
        7 beams by 14 % and with 3 beams by 6 %, and added 2 % with one beam, which seldom looks at a guessed
        cell again; so the benchmarks fly 2 with 3 beams or more and 0 with one
        (``common.map_seeker_settings``; the README's "What is first seen near").
    :param mover_turn_unseen: among movers (with ``mover_clearance``), whether a track moving into a cell never
        seen goes on and is also guessed to turn back there (:meth:`~sb3_adverse.occupancy.Frame.track`), as it
        does at a cell known to be a wall: a fifth of the mover crashes on the tuning set came from movers
        followed out of sight that turned back unseen, most at the map's edge. On the tuning set (learners 0-1,
        2,000 episodes per learner; 8 sets with 7 beams, 4 with 3 and with one) it cut the crashes with 7
        beams by 6 % and with 3 beams by 14 %, and with one beam changed none but lengthened the flights; so
        the benchmarks fly it with 3 beams or more (the README's "Out of sight").
    :param free_margin: behind sensor noise, how many cells before the blocked cell each reading ends at are
        not marked free (0: none; :meth:`~sb3_adverse.occupancy.Frame.look`). A reading one cell too long shows
        the wall's own cell free; seen blocked again, it looks like something that came there, and among
        movers it is forgotten after ``forget_after`` steps, so walls open again. On the tuning set (learners
        0-1 retrained among 4 movers behind noise 0.05, 100 starts each in ``room_one_door``, 7 beams) 1 took
        the room from 0.44 and 0.33 of the goals to 0.92 and 0.87 (the README's "Among movers and behind noise
        at once"), so the benchmarks fly 1 among movers behind noise (``common.AMONG_MOVERS_BEHIND_NOISE``); without
        movers nothing seen blocked is forgotten, and behind noise alone it changed nothing there.
    :param confirm: behind sensor noise, before a forward move that the learner would call a collision were the
        latest reading one cell shorter, wait a step (slower, a no-op at speed 1) and look again, once per move
        (:class:`BugSeeker`'s ``confirm``), and fly on at the speed it slowed to; a move onto the goal the learner
        vetoes is tried again, not barred. Needs speed control (the wait).
    :param extent: cells the memory reaches from the start in each direction at first; it widens as the flight
        needs (:class:`~sb3_adverse.occupancy.OccupancyMemory`), so a map of any size can be flown, and a
        memory widened so plans as one that was wide all along (tested). Each step scans its frames whole:
        measured here, copying and updating the memory took 2.5 ms a step at 48 cells, 62 ms at 500.
    """

    def __init__(
        self,
        learner: AdverseEventLearner,
        rotation: int = RIGHT,
        speed_control: bool | None = None,
        shield: bool = False,
        forget_after: int | None = None,
        presume_gap: int = 0,
        unknown_cost: float = 1.0,
        mover_cost: float = 0.0,
        mover_clearance: int = 0,
        mover_lookahead: int = 1,
        mover_suspect: int = 0,
        mover_turn_unseen: bool = False,
        free_margin: int = 0,
        confirm: bool = False,
        extent: int = 48,
    ) -> None:
        _setup_seeker(self, learner, rotation, speed_control, shield)
        self.forget_after = check_integer(forget_after, "forget_after", 1, none=True, what="steps remembered")
        self.presume_gap = int(check_integer(presume_gap, "presume_gap", 0, what="cells between wall cells"))
        self.unknown_cost = float(check_number(unknown_cost, "unknown_cost", 1.0))
        self.mover_cost = float(check_number(mover_cost, "mover_cost", 0.0))
        self.mover_clearance = int(
            check_integer(mover_clearance, "mover_clearance", 0, what="steps a track is followed")
        )
        if not (is_integer(mover_lookahead) and mover_lookahead in (1, 2)):
            raise ValueError(
                f"mover_lookahead must be 1 or 2 (steps kept clear of the tracks), got {mover_lookahead!r}"
            )
        self.mover_lookahead = int(mover_lookahead)
        self.mover_suspect = int(check_integer(mover_suspect, "mover_suspect", 0, what="cells from the UAV"))
        self.mover_turn_unseen = check_bool(mover_turn_unseen, "mover_turn_unseen")
        self.free_margin = int(
            check_integer(free_margin, "free_margin", 0, what="cells before a reading's end not marked free")
        )
        _setup_confirm(self, confirm)
        self.extent = int(check_integer(extent, "extent", 1, what="cells the memory reaches from the start at first"))
        self.max_range = int(self.model.event_space.high[0])

    def predict(
        self,
        observation: np.ndarray,
        state: tuple[np.ndarray] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, tuple[np.ndarray]]:
        """Actions for goal-mode observations (any number of beams) and the next state; ``deterministic`` is
        accepted for SB3's signature, the rules have no randomness."""
        observation = np.asarray(observation, dtype=np.float64)
        vectorized = observation.ndim == 2
        obs = observation.reshape(-1, observation.shape[-1])
        beams = goal_beams(self.model, obs.shape[1])
        n = len(obs)
        memories = np.empty(n, dtype=object)
        check_state_size(state, n, "memory")
        if state is not None:
            memories[:] = list(state[0])
        if episode_start is not None:
            memories[np.asarray(episode_start, dtype=bool).reshape(-1)] = None
        window = self.model.window
        offsets = beam_offsets(beams).tolist()
        last = [window - 1] + [self.model.beam_event_size + (j + 1) * window - 1 for j in range(beams - 1)]
        danger = self.model.beam_danger(obs, beams)
        shaky = _shaky(self, obs, beams, danger)
        danger = danger[:, 0, :]  # the forward beam's, (n, speed 1..max_speed)
        actions = np.empty(n, dtype=np.int64)
        for i in range(n):
            memory = (
                OccupancyMemory(
                    self.extent,
                    self.max_range,
                    track_horizon=self.mover_clearance,
                    suspect_range=self.mover_suspect,
                    turn_unseen=self.mover_turn_unseen,
                    free_margin=self.free_margin,
                    max_speed=self.model.max_speed,
                )
                if memories[i] is None
                else memories[i].copy()
            )
            if memory.last_action is not None:
                memory.fly(memory.last_action, memory.last_speed)
            memory.observe(offsets, obs[i, last].astype(np.int64).tolist(), int(obs[i, -2]), float(obs[i, -1]))
            actions[i] = self._act(memory, obs[i], danger[i])
            speed = int(obs[i, window])
            at = min(speed, self.model.max_speed) - 1  # the column of this speed in danger and shaky
            safe_forward = not danger[i][at]
            waited, memory.waited = memory.waited, False
            if actions[i] == FORWARD and shaky[i, at] and not waited:
                actions[i], memory.waited = SLOWER, True  # look again before a move one misread cell decides
            elif waited and actions[i] == FASTER and safe_forward:
                # Fly at the speed it slowed to to look again: speeding up first would bring the doubt back and
                # slow down again, and again, for good.
                actions[i] = FORWARD
            if self.mover_clearance:
                wait = SLOWER if self.speed_control else self.rotation
                actions[i] = self._keep_clear(memory, int(actions[i]), speed, safe_forward, wait)
            memories[i] = memory
        actions = _veto(self, obs, actions)
        for i in range(n):
            memories[i].last_action, memories[i].last_speed = int(actions[i]), int(obs[i, window])
        return (actions if vectorized else actions.squeeze(axis=0)), (memories,)

    def _act(self, memory: OccupancyMemory, o: np.ndarray, danger: np.ndarray) -> int:
        max_speed = self.model.max_speed
        speed, distance = int(o[self.model.window]), float(o[-1])

        def safe(at: int) -> bool:
            return not danger[int(np.clip(at, 1, max_speed)) - 1]

        bar = not self.confirm  # behind noise a veto may be a misreading: look again rather than go round
        if not safe(1):
            for frame in memory.frames:
                frame.veto(memory.heading(frame), memory.step, bar)
        frame, heading = memory.frame, memory.heading(memory.frame)
        plan = frame.distances(memory.step, self.forget_after, self.presume_gap, self.unknown_cost, self.mover_cost)
        if self.presume_gap > 1 and not np.isfinite(_ways(plan, frame.position)).any():  # a presumed wall closed it
            plan = frame.distances(memory.step, self.forget_after, 0, self.unknown_cost, self.mover_cost)
        if not np.isfinite(_ways(plan, frame.position)).any():  # no way known: forget what blocks
            frame.seen_blocked[:] = frame.vetoed[:] = NEVER
            frame.barred = frame.barred[:0]
            if not safe(1):
                frame.veto(heading, memory.step, bar)
            plan = frame.distances(memory.step, self.forget_after, 0, self.unknown_cost, self.mover_cost)
        ways = _ways(plan, frame.position)
        if not np.isfinite(ways).any():
            return self.rotation
        turns = (np.arange(N_HEADINGS) - heading + 3) % N_HEADINGS - 3  # -3..4, right positive
        prefer = 1 if self.rotation == RIGHT else -1
        shortest = ways.min()
        tied = np.flatnonzero(ways <= shortest + SAME_LENGTH)
        best = min(tied, key=lambda h: (abs(turns[h]), turns[h] * prefer < 0))
        if best != heading:
            return RIGHT if turns[best] > 0 or (turns[best] == 4 and prefer > 0) else LEFT
        if self.speed_control:
            cruise = int(np.clip(distance // 2, 1, max_speed))
            want = int(np.clip(min(_straight_run(plan, frame.position, heading, max_speed), cruise), 1, max_speed))
            if speed > want and safe(speed - 1):
                return SLOWER
            if speed < want and safe(speed + 1):
                return FASTER
        if safe(speed):
            return FORWARD
        if self.speed_control and speed > 1:
            return SLOWER
        return self.rotation

    def _keep_clear(self, memory: OccupancyMemory, action: int, speed: int, safe_forward: bool, wait: int) -> int:
        """``action``, or the other of waiting and flying forward where a track of something seen moving
        (:meth:`~sb3_adverse.occupancy.Frame.track`) moves into the cell where ``action`` ends the step and
        fewer tracks move into the other's; two steps ahead, :meth:`_keep_clear_two_steps`."""
        if self.mover_lookahead > 1:
            return self._keep_clear_two_steps(memory, action, speed, safe_forward, wait)
        frame = memory.frame
        here, heading = frame.position, memory.heading(frame)
        ahead = here + speed * HEADINGS[heading]
        stay, go = frame.threats(np.stack([here, ahead]))
        if action == FORWARD:
            return wait if go > stay else action
        clear = _clear(frame, frame.blocked(memory.step, self.forget_after), _forward_cells(here, heading, speed))
        return FORWARD if safe_forward and clear and stay > go else action

    def _keep_clear_two_steps(
        self, memory: OccupancyMemory, action: int, speed: int, safe_forward: bool, wait: int
    ) -> int:
        """Of every action (forward only where the learner predicts it safe), the one in the way of the fewest
        tracks this step, then the step after (:func:`_escape`); ties go to ``action``, then to waiting, the
        rotations, the speed changes and forward, in that order."""
        frame = memory.frame
        here, heading = frame.position, memory.heading(frame)
        blocked = frame.blocked(memory.step, self.forget_after)

        def in_the_way(a: int) -> tuple[int, int]:
            if a == FORWARD:
                cell, after = here + speed * HEADINGS[heading], (heading, speed)
            else:
                cell, after = here, self._after(a, heading, speed)
            return int(frame.threats(cell[None])[0]), _escape(frame, blocked, cell, *after)

        options = [action, wait, LEFT, RIGHT] + ([FASTER, SLOWER] if self.speed_control else [])
        options += [FORWARD] if safe_forward and _clear(frame, blocked, _forward_cells(here, heading, speed)) else []
        return min(dict.fromkeys(options), key=in_the_way)  # min keeps the first of equals

    def _after(self, action: int, heading: int, speed: int) -> tuple[int, int]:
        """The heading and speed an action in place leaves the UAV with."""
        if action in (LEFT, RIGHT):
            return (heading + (1 if action == RIGHT else -1)) % N_HEADINGS, speed
        if action == FASTER:
            return heading, min(speed + 1, self.model.max_speed)
        return heading, max(speed - 1, 1) if action == SLOWER else speed


def _escape(frame: Frame, blocked: np.ndarray, cell: np.ndarray, heading: int, speed: int) -> int:
    """The fewest tracks moving into the UAV's cell two steps from now, where it is at ``cell`` after the first:
    staying there, or flying on along ``heading`` at ``speed`` (only through cells inside the memory, not known
    blocked and not held by a track after its next step)."""
    path = _forward_cells(cell, heading, speed)
    stay, go = frame.threats(np.stack([cell, path[-1]]), steps=2)
    if not _clear(frame, blocked, path) or frame.threats(path).any():
        return int(stay)
    return int(min(stay, go))


def _forward_cells(here: np.ndarray, heading: int, speed: int) -> np.ndarray:
    """The cells a forward move at ``speed`` from ``here`` passes, in order, ``(speed, 2)``."""
    return here + np.arange(1, speed + 1)[:, None] * HEADINGS[heading]


def _clear(frame: Frame, blocked: np.ndarray, path: np.ndarray) -> bool:
    """Whether ``path`` stays inside the memory and off every cell known blocked: keeping clear of a track flies
    forward only there, where the learner's verdict is not the only guard."""
    return bool(frame.inside(path).all() and not blocked[path[:, 0], path[:, 1]].any())


def _ways(plan: Distances, position: np.ndarray) -> np.ndarray:
    """Per heading, the cost of the cheapest way to the goal from ``position`` (in the frame) that begins with one
    move along it; ``inf`` where that move is barred or leads nowhere known."""
    here = np.asarray(position) - plan.low
    cells = here + HEADINGS
    inside = np.all((cells >= 0) & (cells < plan.field.shape), axis=1)
    ways = np.full(N_HEADINGS, np.inf)
    rows, cols = cells[inside, 0], cells[inside, 1]
    ways[inside] = STEP_COST[inside] * plan.weight[rows, cols] + plan.field[rows, cols]
    if np.all((here >= 0) & (here < plan.field.shape)):
        ways[plan.bars[:, here[0], here[1]]] = np.inf
    return ways


def _straight_run(plan: Distances, position: np.ndarray, heading: int, most: int) -> int:
    """How many cells along ``heading`` a cheapest way runs straight from ``position`` (at most ``most``)."""
    run, cell = 0, np.asarray(position).copy()
    while run < most:
        ways = _ways(plan, cell)
        if not np.isfinite(ways[heading]) or ways[heading] > ways.min() + SAME_LENGTH:
            break
        run, cell = run + 1, cell + HEADINGS[heading]
        if plan.field[tuple(cell - plan.low)] == 0:  # the goal: a move over it stops there
            break
    return run
