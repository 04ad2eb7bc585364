"""MapSeeker and its occupancy memory: the memory against the true map it never reads, the planner against
Dijkstra on the true map, the flights, the state, and bad input."""

import copy

import numpy as np
import pytest
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor

import envs
from envs import FASTER, FORWARD, LEFT, RIGHT, SLOWER
from envs.goals import shortest_path_length
from envs.physics import HEADINGS
from sb3_adverse import MapSeeker, fly_to_goals
from sb3_adverse.flights import fly
from sb3_adverse.map_seeker import _ways
from sb3_adverse.occupancy import NEVER, SUSPECT_LIFE, Frame, OccupancyMemory, presumed_walls
from sb3_adverse.shield import CollisionModel


def quarter_turns(cell: np.ndarray, turns: int) -> np.ndarray:
    """``cell`` (a row-col offset) turned clockwise by ``turns`` quarter turns, as the headings turn."""
    for _ in range(turns % 4):
        cell = np.array([cell[1], -cell[0]])
    return cell


def fly_keeping_memory(seeker, env, seed):
    """One episode, with the memory and the env's true position and heading at every step."""
    obs, info = env.reset(seed=seed)
    start, start_heading = np.array(info["position"]), info["heading"]
    state, steps = None, []
    for _ in range(300):
        action, state = seeker.predict(obs[None], state)
        steps.append((state[0][0], np.array(info["position"]), info["heading"]))
        obs, _, terminated, truncated, info = env.step(int(action[0]))
        if terminated or truncated:
            break
    return start, start_heading, steps, info


@pytest.mark.parametrize("beams", [1, 3, 7])
def test_the_memory_is_the_true_map_seen_from_the_start(trained_learner, beams):
    """Dead-reckoned from the actions alone, the memory's frame is the true map turned about the start by whole
    quarter turns: its position, heading, free and blocked cells and goal are the env's, cell for cell."""
    env = envs.UavGridEnv(goal="random", randomize_map=True, speed_control=True, max_episode_steps=300, beams=beams)
    seeker = MapSeeker(trained_learner)
    for seed in range(4):
        start, start_heading, steps, info = fly_keeping_memory(seeker, env, seed)
        assert info["is_success"] and not info["collision"]
        grid = env.unwrapped.grid
        for memory, position, heading in steps:
            assert len(memory.frames) >= 1 and memory.restarts == 0
            frame = memory.frame
            offset = (heading - memory.heading(frame)) % 8
            if len(memory.frames) == 2:
                continue  # the parity is not known yet
            assert offset % 2 == 0, "the frame kept must be the one of the starting heading's parity"
            turns = offset // 2
            centre = np.array([frame.extent, frame.extent])
            assert np.array_equal(start + quarter_turns(frame.position - centre, turns), position)
            goals = [tuple(start + quarter_turns(g - centre, turns)) for g in frame.goals]
            assert tuple(env.unwrapped.goal) in goals
            for cells, blocked in ((np.argwhere(frame.seen_blocked > frame.seen_free), True),
                                   (np.argwhere(frame.seen_free > frame.seen_blocked), False)):  # fmt: skip
                for cell in cells:
                    row, col = start + quarter_turns(cell - centre, turns)
                    inside = 0 <= row < grid.shape[0] and 0 <= col < grid.shape[1]
                    assert (grid[row, col] if inside else True) == blocked
        assert len(steps[-1][0].frames) == 1 and len(steps[-1][0].frame.goals) == 1


def test_the_planner_is_dijkstra_on_the_cells_it_knows():
    """With every cell of a map known, the memory's distances are ``shortest_path_length`` on the true map."""
    grid = envs.maps.parse_grid(envs.GOAL_MAPS["u_shape"])[0]
    frame = Frame(0, extent=30)
    corner = np.array([frame.extent - 12, frame.extent - 12])
    size = 2 * frame.extent + 1
    frame.seen_blocked[:] = 1  # everything outside the map is a wall
    frame.seen_free[:] = 0
    frame.seen_blocked[corner[0] : corner[0] + 25, corner[1] : corner[1] + 25] = np.where(grid, 1, -1)
    frame.seen_free[corner[0] : corner[0] + 25, corner[1] : corner[1] + 25] = np.where(grid, 0, 1)
    frame.low, frame.high = corner - 1, np.minimum(corner + 25, size - 1)
    goal = (3, 12)
    frame.goals = np.array([corner + goal])
    field, _, low, _ = frame.distances(step=1, forget_after=None)
    rng = np.random.default_rng(0)
    free = np.argwhere(~grid)
    for row, col in free[rng.choice(len(free), 40, replace=False)]:
        expected = shortest_path_length(grid, (row, col), goal)
        assert field[tuple(corner + (row, col) - low)] == pytest.approx(expected)
    for row, col in np.argwhere(grid)[:10]:
        assert field[tuple(corner + (row, col) - low)] == np.inf  # a blocked cell is no way


def test_walls_are_presumed_between_wall_cells_but_never_over_a_free_one():
    blocked = np.zeros((5, 7), dtype=bool)
    blocked[1, 1] = blocked[1, 4] = True  # three cells apart on a row
    free = np.zeros_like(blocked)
    assert np.argwhere(presumed_walls(blocked, free, 3)).tolist() == [[1, 2], [1, 3]]
    assert not presumed_walls(blocked, free, 2).any()  # too far apart for gap 2
    free[1, 3] = True
    assert not presumed_walls(blocked, free, 3).any()  # a free cell between: no wall runs there
    diagonal = np.zeros((5, 5), dtype=bool)
    diagonal[0, 4] = diagonal[2, 2] = True
    assert np.argwhere(presumed_walls(diagonal, np.zeros_like(diagonal), 2)).tolist() == [[1, 3]]


@pytest.mark.parametrize("name", envs.CONCAVE_GOAL_MAPS)
@pytest.mark.parametrize("beams", [1, 3, 7])
def test_map_seeker_leaves_the_concave_maps_from_their_start(trained_learner, name, beams):
    env = envs.UavGridEnv(grid=envs.GOAL_MAPS[name], speed_control=True, max_episode_steps=300, beams=beams)
    flight = fly(MapSeeker(trained_learner), env)
    assert flight.success and not flight.collisions


def test_every_forward_move_is_one_the_learner_predicts_safe(trained_learner):
    env = envs.UavGridEnv(goal="random", randomize_map=True, speed_control=True, max_episode_steps=300, beams=3)
    seeker, model = MapSeeker(trained_learner), CollisionModel(trained_learner)
    forward = 0
    for seed in range(5):
        obs, _ = env.reset(seed=seed)
        state = None
        for _ in range(300):
            action, state = seeker.predict(obs[None], state)
            if action[0] == FORWARD:
                forward += 1
                assert not model.danger(obs[None])[0]
            obs, _, terminated, truncated, _ = env.step(int(action[0]))
            if terminated or truncated:
                break
    assert forward > 20


def test_state_is_per_env_and_the_state_passed_in_is_kept(trained_learner):
    env = envs.UavGridEnv(goal="random", randomize_map=True, speed_control=True, beams=3)
    observations = np.stack([env.reset(seed=seed)[0] for seed in (1, 2)])
    seeker = MapSeeker(trained_learner)
    both, state = seeker.predict(observations)
    alone = [seeker.predict(o)[0] for o in observations]
    assert both.tolist() == [int(a) for a in alone]
    before = copy.deepcopy(state)
    seeker.predict(observations, state)
    for kept, copied in zip(state[0], before[0]):
        assert kept.step == copied.step and kept.last_action == copied.last_action
        assert np.array_equal(kept.frame.seen_free, copied.frame.seen_free)
    _, restarted = seeker.predict(observations, state, episode_start=np.array([True, False]))
    assert restarted[0][0].step == 1 and restarted[0][1].step == 2


def test_map_seeker_flies_from_the_observation_alone(trained_learner, assert_replays):
    """Replaying a flight's observations to a new MapSeeker, with no env at all, gives the same actions."""
    env = envs.UavGridEnv(goal="random", randomize_map=True, speed_control=True, max_episode_steps=300, beams=3)
    assert_replays(lambda: MapSeeker(trained_learner), env, seed=7)
    import sb3_adverse.map_seeker as map_seeker
    import sb3_adverse.occupancy as occupancy

    for module in (map_seeker, occupancy):
        source = open(module.__file__).read()
        assert "envs.maps" not in source and ".grid" not in source and "shortest_path" not in source


def test_map_seeker_works_with_evaluate_policy_and_movers(trained_learner, assert_reached_among_movers):
    env = Monitor(envs.UavGridEnv(grid=envs.GOAL_MAPS["u_shape"], speed_control=True, max_episode_steps=300))
    rewards, _ = evaluate_policy(MapSeeker(trained_learner), env, n_eval_episodes=3, return_episode_rewards=True)
    assert len(rewards) == 3 and all(r > 10 for r in rewards)  # each arrival earns the bonus of 10
    movers = envs.UavGridEnv(goal="random", randomize_map=True, speed_control=True, max_episode_steps=100, movers=4)
    stats = fly_to_goals(MapSeeker(trained_learner, forget_after=5), movers, 3, seed=1, keep_flights=True)
    assert_reached_among_movers(stats, 3)


def test_a_memory_contradicted_by_what_was_flown_begins_again(trained_learner):
    """An action the env did not fly as returned (here: the opposite rotation) breaks the dead reckoning; the
    goal's distance gives it away, and the memory begins again where the UAV is."""
    env = envs.UavGridEnv(goal="random", randomize_map=True, speed_control=True, max_episode_steps=300)
    seeker = MapSeeker(trained_learner)
    obs, _ = env.reset(seed=3)
    state, restarts = None, 0
    for step in range(300):
        action, state = seeker.predict(obs[None], state)
        flown = {LEFT: RIGHT, RIGHT: LEFT}.get(int(action[0]), int(action[0])) if step % 7 == 3 else int(action[0])
        obs, _, terminated, truncated, _ = env.step(flown)
        restarts = state[0][0].restarts
        if terminated or truncated:
            break
    assert restarts >= 1


def test_bad_map_seeker_inputs_are_named(trained_learner):
    with pytest.raises(ValueError, match="observation must be a goal-mode observation of 6 values"):
        MapSeeker(trained_learner).predict(np.ones((1, 7), dtype=np.float32))
    with pytest.raises(ValueError, match="forget_after must be an integer >= 1 or None"):
        MapSeeker(trained_learner, forget_after=0)
    with pytest.raises(ValueError, match="presume_gap must be an integer >= 0"):
        MapSeeker(trained_learner, presume_gap=-1)
    with pytest.raises(ValueError, match="unknown_cost must be"):
        MapSeeker(trained_learner, unknown_cost=0.5)
    with pytest.raises(ValueError, match="mover_cost must be a finite number >= 0"):
        MapSeeker(trained_learner, mover_cost=-1)
    with pytest.raises(ValueError, match="mover_clearance must be an integer >= 0"):
        MapSeeker(trained_learner, mover_clearance=-1)
    with pytest.raises(ValueError, match="mover_turn_unseen must be"):
        MapSeeker(trained_learner, mover_turn_unseen=1)
    for margin in (-1, 0.5, True):
        with pytest.raises(ValueError, match="free_margin must be an integer >= 0 \\(cells before a reading's end"):
            MapSeeker(trained_learner, free_margin=margin)
    for suspect in (-1, 1.5, "2", True):
        with pytest.raises(ValueError, match="mover_suspect must be an integer >= 0 \\(cells from the UAV\\)"):
            MapSeeker(trained_learner, mover_suspect=suspect)
    for lookahead in (3, 2.0, True, np.True_):
        with pytest.raises(ValueError, match="mover_lookahead must be 1 or 2"):
            MapSeeker(trained_learner, mover_lookahead=lookahead)
    with pytest.raises(ValueError, match="extent must be an integer >= 1"):
        MapSeeker(trained_learner, extent=0)
    with pytest.raises(ValueError, match="confirm=True needs speed control"):
        MapSeeker(trained_learner, speed_control=False, confirm=True)
    with pytest.raises(ValueError, match="rotation"):
        MapSeeker(trained_learner, rotation=FORWARD)
    env = envs.UavGridEnv(goal="random", randomize_map=True, speed_control=True, max_episode_steps=300)
    seeker = MapSeeker(trained_learner)
    obs = np.stack([env.reset(seed=s)[0] for s in (0, 1)])
    _, state = seeker.predict(obs)
    with pytest.raises(ValueError, match=r"state must hold one memory per observation \(1\)"):
        seeker.predict(obs[:1], state)


def extents_flown(seeker, env, seed):
    """One episode: the trajectory, and the extent of the memory's frame after every step."""
    obs, info = env.reset(seed=seed)
    state, flown, extents = None, [(info["position"], info["heading"])], []
    for _ in range(300):
        action, state = seeker.predict(obs[None], state)
        extents.append(state[0][0].frame.extent)
        obs, _, terminated, truncated, info = env.step(int(action[0]))
        flown.append((info["position"], info["heading"], info["collision"]))
        if terminated or truncated:
            break
    return flown, extents


@pytest.mark.parametrize(
    "settings,world",
    [
        ({}, {}),
        ({"mover_clearance": 3, "mover_suspect": 2, "mover_turn_unseen": True, "forget_after": 30}, {"movers": 4}),
        ({"mover_clearance": 3, "mover_lookahead": 2, "presume_gap": 2}, {"movers": 4, "beams": 7}),
    ],
)
def test_a_frame_widened_as_the_flight_goes_plans_as_one_wide_all_along(trained_learner, monkeypatch, settings, world):
    """A memory that begins 3 cells wide and widens by one cell at a time, step after step, as the UAV flies,
    looks and follows tracks (what it holds moved each time) flies exactly as the default 48, which never
    widens on these maps."""
    import sb3_adverse.occupancy

    world = {"beams": 3} | world
    env = envs.UavGridEnv(goal="random", randomize_map=True, speed_control=True, max_episode_steps=300, **world)
    widened_later = 0
    for seed in range(4):
        wide, wide_extents = extents_flown(MapSeeker(trained_learner, **settings), env, seed)
        with monkeypatch.context() as patch:
            patch.setattr(sb3_adverse.occupancy, "WIDEN_BY", 1)
            narrow, narrow_extents = extents_flown(MapSeeker(trained_learner, extent=3, **settings), env, seed)
        assert narrow == wide
        assert set(wide_extents) == {48}
        widened_later += len(set(narrow_extents[1:]) - {narrow_extents[0]})
    assert widened_later >= 4  # widened mid-flight, not only at the first look


def test_widening_a_frame_moves_what_it_holds_and_plans_the_same_way(trained_learner):
    """Mid-flight among movers (tracks, suspects, goal cells), a frame widened by ``ensure`` holds the same
    cells, moved by the cells added before them, and its planner gives the same field, moved likewise."""
    seeker = MapSeeker(trained_learner, mover_clearance=3, mover_suspect=2, forget_after=30)
    env = envs.UavGridEnv(goal="random", randomize_map=True, speed_control=True, max_episode_steps=40, movers=4)
    _, _, steps, _ = fly_keeping_memory(seeker, env, seed=1)
    memory = steps[-1][0]
    frame = memory.frame
    assert len(frame.tracks) and len(frame.goals)
    row, col = frame.position
    # A suspect and a barred move too, were the flight to have none (row, col first, as the frame keeps them).
    frame.suspects = np.concatenate([frame.suspects, [[row - 2, col + 1, memory.step, 99]]])
    frame.barred = np.concatenate([frame.barred, [[row, col, 2, memory.step]]])
    before = frame.copy()
    plan = before.distances(memory.step, 30, mover_cost=0.5)
    frame.ensure(frame.position, frame.extent + 5)  # 5 cells short on every side: widened by WIDEN_BY
    pad = frame.extent - before.extent
    assert pad == 16
    inner = (slice(pad, -pad), slice(pad, -pad))
    for name in ("seen_free", "seen_blocked", "vetoed", "moved", "first_blocked"):
        widened = getattr(frame, name)
        assert np.array_equal(widened[inner], getattr(before, name)), name
        widened = widened.copy()
        widened[inner] = NEVER
        assert (widened == NEVER).all(), name
    for name in ("position", "low", "high", "goals"):
        assert np.array_equal(getattr(frame, name), getattr(before, name) + pad), name
    for name in ("tracks", "suspects", "barred"):
        shifted = getattr(before, name).copy()
        shifted[:, :2] += pad
        assert np.array_equal(getattr(frame, name), shifted), name
    again = frame.distances(memory.step, 30, mover_cost=0.5)
    assert np.array_equal(again.field, plan.field) and np.array_equal(again.weight, plan.weight)
    assert np.array_equal(np.array(again.low), np.array(plan.low) + pad)
    frame.ensure(frame.position, 3)  # already inside: nothing changes
    assert frame.extent == before.extent + pad


def test_a_frame_holds_two_forward_moves_at_the_top_speed_beyond_a_beams_reach(monkeypatch):
    """Keeping clear of a track looks two forward moves ahead: with a short beam and a high top speed the frames
    keep those cells inside too, as a frame wide all along has them."""
    import sb3_adverse.occupancy

    monkeypatch.setattr(sb3_adverse.occupancy, "WIDEN_BY", 1)  # widened by what is needed, no more
    for max_speed, holds in ((7, True), (0, False)):  # 0: the beam's reach alone, 8 cells
        memory = OccupancyMemory(extent=1, max_range=8, max_speed=max_speed)
        memory.observe([0], [8], 0, 5.0)
        frame = memory.frame
        assert frame.inside(frame.position + 2 * 7 * HEADINGS).all() == holds
        assert frame.inside(frame.position + 12 * HEADINGS).all()


def test_a_map_wider_than_the_memory_is_flown_to_its_goal(trained_learner):
    """A 70 x 70 room, the goal 69 rows and 60 columns from the start: the memory, begun 20 cells wide, widens
    at the first look to hold every cell the goal may be in, with the planner's margin, and again as the UAV
    flies on beyond its beams' reach of the edge, and the UAV flies to the goal."""
    grid = "\n".join(["S" + "." * 69, *["." * 70] * 68, "." * 60 + "G" + "." * 9])
    env = envs.UavGridEnv(grid=grid, speed_control=True, max_episode_steps=400)
    seeker = MapSeeker(trained_learner, extent=20)
    obs, _ = env.reset(seed=0)
    state, extents = None, []
    for _ in range(400):
        action, state = seeker.predict(obs[None], state)
        extents.append(state[0][0].frame.extent)
        obs, _, terminated, truncated, info = env.step(int(action[0]))
        if terminated or truncated:
            break
    assert info["is_success"] and not info["collision"]
    assert extents[0] >= 69 + 3 and extents == sorted(extents) and extents[-1] > extents[0]


def test_headings_turn_clockwise_by_quarter_turns():
    """The test's own helper agrees with the env's headings (two heading steps are a quarter turn)."""
    for h in range(8):
        assert np.array_equal(quarter_turns(HEADINGS[h], 1), HEADINGS[(h + 2) % 8])


def test_a_cell_seen_to_change_marks_something_moving_and_costs_more_to_pass_near():
    frame = Frame(0, extent=10)
    frame.goals = np.array([[2, 10]])
    frame.look(0, 5, max_range=20, step=1)  # north: 4 free cells, the 5th blocked
    frame.look(0, 5, max_range=20, step=2)  # the same again: a wall, nothing moved
    assert (frame.moved == -1).all()
    frame.look(0, 3, max_range=20, step=3)  # now the 3rd cell is blocked: something moved in
    frame.look(0, 5, max_range=20, step=4)  # and it is free again: it moved off
    moved = np.argwhere(frame.moved != -1).tolist()
    assert moved == [[7, 10]] and frame.moved[7, 10] == 4
    _, calm, low, _ = frame.distances(step=4, forget_after=None)
    _, wary, low, _ = frame.distances(step=4, forget_after=None, mover_cost=5.0)
    near = [(row, col) for row in (6, 7, 8) for col in (9, 10, 11)]
    for row, col in near:
        assert wary[row - low[0], col - low[1]] == calm[row - low[0], col - low[1]] + 5.0
    assert wary[4 - low[0], 10 - low[1]] == calm[4 - low[0], 10 - low[1]]  # two cells off: as before
    _, later, low, _ = frame.distances(step=4 + 3 + 1, forget_after=None, mover_cost=5.0)
    assert np.array_equal(later, calm)  # remembered for MOVER_MEMORY = 3 steps only


def test_forgetting_lets_go_of_what_came_and_keeps_the_walls():
    frame = Frame(0, extent=10)
    frame.look(0, 5, max_range=20, step=1)  # a wall 5 cells north, never seen free
    frame.look(2, 4, max_range=20, step=1)  # east: 3 free cells, then blocked
    frame.look(2, 2, max_range=20, step=2)  # the 2nd cell east, free a step ago, now blocked: something came
    frame.veto(4, step=2)  # the learner forbids the cell south
    wall, came, vetoed = (5, 10), (10, 12), (11, 10)
    for step, forgotten in ((2 + 5, False), (2 + 6, True)):
        blocked = frame.blocked(step, forget_after=5)
        assert blocked[wall]
        assert blocked[came] != forgotten and blocked[vetoed] != forgotten
        assert frame.blocked(step, forget_after=None)[came]  # without forget_after nothing is forgotten


def test_a_free_margin_keeps_a_wall_misread_one_cell_too_long_from_being_forgotten():
    frame = Frame(0, extent=10)  # the start at (10, 10), heading 0 is north
    frame.look(0, 5, max_range=20, step=1, free_margin=1)
    assert frame.seen_free[7:10, 10].tolist() == [1, 1, 1] and frame.seen_free[6, 10] == NEVER  # the last: unmarked
    assert frame.seen_blocked[5, 10] == 1
    frame.look(2, 20, max_range=20, step=1, free_margin=1)  # east: nothing within range, nothing to doubt
    assert (frame.seen_free[10, 11:21] == 1).all()
    wall = (5, 10)
    for margin, forgotten in ((0, True), (1, False)):
        frame = Frame(0, extent=10)
        frame.look(0, 6, max_range=20, step=1, free_margin=margin)  # the wall 5 cells north read one cell too long
        frame.look(0, 5, max_range=20, step=2, free_margin=margin)  # and then right
        assert frame.blocked(2 + 5, forget_after=5)[wall]
        assert frame.blocked(2 + 6, forget_after=5)[wall] != forgotten  # as what came there, or as a wall


def test_map_seeker_marks_its_readings_with_its_free_margin(trained_learner):
    env = envs.UavGridEnv(grid=envs.GOAL_MAPS["room_one_door"], speed_control=True)
    obs, _ = env.reset(seed=0)
    for margin in (0, 1):
        _, (memories,) = MapSeeker(trained_learner, free_margin=margin).predict(obs)
        memory = memories[0]
        assert memory.free_margin == margin
        reading = int(obs[trained_learner.policy.window - 1])  # the forward beam's latest, to a wall of the room
        assert 1 < reading < env.unwrapped.config.max_range
        frame = memory.frame
        ahead = frame.position + (reading - 1) * HEADINGS[memory.heading(frame)]
        assert (frame.seen_free[ahead[0], ahead[1]] == NEVER) == (margin == 1)


def test_a_track_follows_what_came_along_each_course_it_may_have_come_by():
    frame = Frame(0, extent=10)  # the start at (10, 10), heading 0 is north

    def look(reading: int, step: int) -> None:
        before = frame.seen_free.copy()
        frame.look(0, reading, max_range=20, step=step)
        frame.track(step, before, horizon=3)

    look(6, step=1)  # 5 free cells north, the 6th blocked: a wall (never seen free), nothing moving
    assert len(frame.tracks) == 0
    look(3, step=2)  # the 3rd cell, free a step ago, now blocked: something came into (7, 10)
    # ... from a neighbour not seen free at step 1 and not blocked now: not from the ray's cells north and
    # south of it, so along every course but north and south
    assert {tuple(cell) for cell in frame.tracks[:, :2].tolist()} == {(7, 10)}
    assert sorted(map(tuple, frame.tracks[:, 2:4].tolist())) == sorted(tuple(HEADINGS[h]) for h in (1, 2, 3, 5, 6, 7))
    look(3, step=3)  # still there: it turned back, or waits; any course out of it
    came, stayed = frame.tracks[frame.tracks[:, 4] == 2], frame.tracks[frame.tracks[:, 4] == 3]
    assert np.array_equal(came[:, :2], np.array([7, 10]) + came[:, 2:4])  # moved on by their course
    assert len(stayed) == 8 and (stayed[:, :2] == (7, 10)).all()
    assert frame.threats(np.array([[8, 10], [7, 12], [3, 3]])).tolist() == [1, 1, 0]
    look(6, step=4)  # it left: the ray is free again up to the wall
    assert not np.any((frame.tracks[:, 1] == 10) & (frame.tracks[:, 0] >= 5) & (frame.tracks[:, 0] <= 9))
    assert len(frame.tracks[frame.tracks[:, 4] == 3]) == 6  # the two that went along the ray are dropped
    look(6, step=5)
    assert (frame.tracks[:, 4] == 3).all() and len(frame.tracks) == 6  # those begun at step 2: 3 steps old


def test_a_track_found_where_it_led_drops_the_other_courses_guessed_with_it():
    frame = Frame(0, extent=10)  # the start at (10, 10), heading 0 is north, heading 1 north-east

    def look(north: int, north_east: int, step: int) -> None:
        before = frame.seen_free.copy()
        frame.look(0, north, max_range=20, step=step)
        frame.look(1, north_east, max_range=20, step=step)
        frame.track(step, before, horizon=3)

    look(6, 6, step=1)
    look(2, 6, step=2)  # something came into (8, 10), from one of the 5 neighbours neither beam saw free
    assert (frame.tracks[:, :2] == (8, 10)).all() and len(frame.tracks) == 5
    assert len(set(frame.tracks[:, 5].tolist())) == 1  # one thing's guesses: one group
    guessed = sorted(frame.tracks[:, 2:4].tolist())
    assert guessed == sorted([[1, 1], [1, -1], [0, 1], [0, -1], [-1, 1]])
    look(6, 1, step=3)  # it is in (9, 11), which the north-east beam saw free: it came south-east
    assert frame.tracks[:, :4].tolist() == [[9, 11, 1, 1]] * 2  # followed on, and begun again on that course
    assert frame.threats(np.array([[10, 12], [8, 8], [8, 11]])).tolist() == [2, 0, 0]  # no guess is left


def test_a_track_that_meets_a_wall_turns_back_and_one_receding_along_a_beam_goes_on():
    frame = Frame(0, extent=10)  # the start at (10, 10), heading 0 is north
    frame.look(1, 5, max_range=20, step=1)  # north-east: (5, 15) blocked, never seen free: a wall
    frame.tracks = np.array([[6, 14, -1, 1, 1, 0]])  # something at (6, 14) heading for it, off every beam
    frame.track(2, frame.seen_free.copy(), horizon=3)
    assert frame.tracks[:, :5].tolist() == [[6, 14, 1, -1, 2]]  # turned back in its cell, begun again
    assert frame.tracks[0, 5] < 0  # a guess that finds nothing
    assert frame.threats(np.array([[7, 13], [4, 16]])).tolist() == [1, 0]  # not through the wall
    frame.track(3, frame.seen_free.copy(), horizon=3)
    assert frame.tracks[:, :4].tolist() == [[7, 13, 1, -1]]
    # Followed along the beam as it recedes: the cell it moves into is first seen blocked now, not a wall.
    frame = Frame(0, extent=10)
    frame.look(0, 4, max_range=20, step=1)
    frame.tracks = np.array([[6, 10, -1, 0, 1, 0]])
    before = frame.seen_free.copy()
    frame.look(0, 5, max_range=20, step=2)  # (6, 10) free now and (5, 10) blocked: it went on
    frame.track(2, before, horizon=3)
    assert [5, 10, -1, 0] in frame.tracks[:, :4].tolist() and (frame.tracks[:, 5] >= 0).all()


def test_with_turn_unseen_a_track_into_a_cell_never_seen_goes_on_and_is_guessed_to_turn_back_there_too():
    def moved_on(course_seen: bool, group: int, turn_unseen: bool = True) -> Frame:
        frame = Frame(0, extent=10)  # the start at (10, 10), heading 0 is north, heading 1 north-east
        frame.look(0, 20, max_range=20, step=1)  # north free as far as the sensor reaches
        if course_seen:
            frame.look(1, 20, max_range=20, step=1)  # and north-east: (5, 15) among the cells seen free
        frame.tracks = np.array([[6, 14, -1, 1, 1, group]])  # something at (6, 14) heading north-east
        frame.track(2, frame.seen_free.copy(), horizon=8, turn_unseen=turn_unseen)
        return frame

    assert moved_on(course_seen=False, group=0, turn_unseen=False).tracks[:, :5].tolist() == [[5, 15, -1, 1, 1]]
    frame = moved_on(course_seen=False, group=0)  # (5, 15) never seen: a wall may be there, as at the map's edge
    assert sorted(frame.tracks[:, :5].tolist()) == [[5, 15, -1, 1, 1], [6, 14, 1, -1, 2]]
    assert frame.tracks[frame.tracks[:, 4] == 1, 5].tolist() == [0]  # the track goes on as it was
    assert (frame.tracks[frame.tracks[:, 4] == 2, 5] < 0).all()  # the turned one: a guess that finds nothing
    assert frame.threats(np.array([[4, 16], [7, 13], [6, 14]])).tolist() == [1, 1, 0]
    for course_seen, group in ((True, 0), (False, -1)):  # a cell seen free holds no wall; a guess turns once
        assert moved_on(course_seen, group).tracks[:, :5].tolist() == [[5, 15, -1, 1, 1]]


def test_a_track_follows_what_was_first_seen_where_nothing_was_seen_free_once_it_leaves():
    def frame_after(came_from_free: bool, seen_there: tuple[int, int] | None) -> Frame:
        frame = Frame(0, extent=10)  # the start at (10, 10), heading 0 is north
        frame.look(0, 4, max_range=20, step=1)  # (6, 10) blocked, never seen free: a wall, or a mover
        frame.track(1, frame.seen_free.copy(), horizon=3)
        assert len(frame.tracks) == 0
        if came_from_free:
            frame.seen_free[6, 11] = 1  # another beam saw it free
        before = frame.seen_free.copy()
        frame.look(0, 6, max_range=20, step=2)  # (6, 10) free now: what was there went to a neighbour
        if seen_there is not None:  # as another beam would mark it
            if frame.seen_free[seen_there] != NEVER:  # something moved in
                frame.moved[seen_there] = 2
            frame.seen_blocked[seen_there] = 2
        frame.track(2, before, horizon=3)
        return frame

    courses = sorted(d for d in HEADINGS.tolist() if d[1] != 0)  # off the ray: along one of 6 courses
    for seen_there in (None, (6, 11)):  # a neighbour seen blocked now may be a wall: every course stays
        frame = frame_after(False, seen_there)
        assert sorted(frame.tracks[:, 2:4].tolist()) == courses
        assert (frame.tracks[:, :2] - frame.tracks[:, 2:4] == (6, 10)).all() and (frame.tracks[:, 4] == 2).all()
    frame = frame_after(True, (6, 11))  # that neighbour was seen free before: followed as what came there
    assert frame.tracks[:, :2].tolist() == [[6, 11]] * len(frame.tracks)
    assert frame.tracks[:, 2:4].tolist().count([0, 1]) == 1  # from (6, 10): once, not again as what left it


def test_what_is_first_seen_near_the_uav_may_be_coming_until_it_is_seen_to_stay():
    def first_sighting(suspect_range: int, beside: tuple[int, int] | None = None) -> Frame:
        frame = Frame(0, extent=10)  # the start at (10, 10), heading 0 is north
        if beside is not None:
            frame.seen_blocked[beside] = frame.first_blocked[beside] = 0
        frame.look(0, 2, max_range=20, step=1)  # (9, 10) free, (8, 10) blocked and never seen free
        frame.track(1, np.full_like(frame.seen_free, NEVER), horizon=8, suspect_range=suspect_range)
        return frame

    assert len(first_sighting(0).tracks) == 0 and len(first_sighting(1).tracks) == 0  # two cells off: a wall
    for beside in ((8, 11), (7, 9)):  # next to a cell seen blocked before: the next cell of a wall
        assert len(first_sighting(2, beside).tracks) == 0
    frame = first_sighting(2)  # within reach: it may be coming, along any of the 8 courses, one thing
    assert (frame.tracks[:, :2] == (8, 10)).all() and sorted(frame.tracks[:, 2:4].tolist()) == sorted(HEADINGS.tolist())
    assert len(set(frame.tracks[:, 5].tolist())) == 1
    assert frame.threats(np.array([[10, 10], [9, 10]]), steps=2).tolist() == [1, 0]  # at the UAV in two steps
    stays = frame.copy()
    before = stays.seen_free.copy()
    stays.look(0, 2, max_range=20, step=2)  # still there: a wall, or something not coming this step
    stays.track(2, before, horizon=8, suspect_range=2)
    assert len(stays.tracks) == 0
    comes = frame.copy()
    before = comes.seen_free.copy()
    comes.look(0, 1, max_range=20, step=2)  # in (9, 10) now, seen free a step ago: it is coming south
    comes.track(2, before, horizon=8, suspect_range=2)
    assert comes.tracks[:, :4].tolist() == [[9, 10, 1, 0]] * 2  # the guess that found it, and begun again
    unseen = frame.copy()
    for step in (2, 3):  # looking elsewhere: the guesses live SUSPECT_LIFE steps
        unseen.track(step, unseen.seen_free.copy(), horizon=8, suspect_range=2)
        assert len(unseen.tracks) == (8 if step - 1 < SUSPECT_LIFE else 0)


def test_keeping_clear_waits_or_flies_out_of_the_way_of_a_track(trained_learner):
    seeker = MapSeeker(trained_learner, mover_clearance=3)
    memory = OccupancyMemory(extent=10, max_range=10, track_horizon=3)
    memory.frames = memory.frames[:1]  # heading 0: north, from (10, 10)
    frame = memory.frame
    frame.tracks = np.array([[8, 9, 0, 1, 1, 0]])  # moves into (8, 10) next: two cells ahead
    assert seeker._keep_clear(memory, FORWARD, 2, True, SLOWER) == SLOWER  # wait, not into its way
    assert seeker._keep_clear(memory, FORWARD, 1, True, SLOWER) == FORWARD  # one cell ahead is clear
    frame.tracks = np.array([[10, 9, 0, 1, 1, 0]])  # moves into the UAV's cell next
    assert seeker._keep_clear(memory, RIGHT, 1, True, SLOWER) == FORWARD  # fly out of its way
    assert seeker._keep_clear(memory, RIGHT, 1, False, SLOWER) == RIGHT  # ... only where the learner lets it
    frame.tracks = np.array([[10, 9, 0, 1, 1, 0], [9, 11, 0, -1, 1, 1]])  # both cells in the way: as planned
    assert seeker._keep_clear(memory, RIGHT, 1, True, SLOWER) == RIGHT
    assert seeker._keep_clear(memory, FORWARD, 1, True, SLOWER) == FORWARD


def test_keeping_clear_flies_forward_only_off_what_it_saw_blocked(trained_learner):
    for lookahead in (1, 2):
        seeker = MapSeeker(trained_learner, mover_clearance=3, mover_lookahead=lookahead)
        memory = OccupancyMemory(extent=10, max_range=10, track_horizon=3)
        memory.frames = memory.frames[:1]  # heading 0: north, from (10, 10)
        frame = memory.frame
        frame.tracks = np.array([[10, 9, 0, 1, 1, 0]])  # moves into the UAV's cell next
        assert seeker._keep_clear(memory, RIGHT, 1, True, SLOWER) == FORWARD  # out of its way
        frame.seen_blocked[8, 10] = memory.step  # two cells north: in the way of a move at speed 2 only
        assert seeker._keep_clear(memory, RIGHT, 1, True, SLOWER) == FORWARD
        assert seeker._keep_clear(memory, RIGHT, 2, True, SLOWER) != FORWARD  # not into it, whatever the learner says


def test_looking_two_steps_ahead_leaves_before_a_track_corners_the_uav(trained_learner):
    memory = OccupancyMemory(extent=10, max_range=10, track_horizon=3)
    memory.frames = memory.frames[:1]  # heading 0: north, from (10, 10)
    frame = memory.frame
    one, two = (MapSeeker(trained_learner, mover_clearance=3, mover_lookahead=k) for k in (1, 2))
    for action in (FORWARD, LEFT, RIGHT, FASTER, SLOWER):  # no track: every action as planned
        assert two._keep_clear(memory, action, 1, True, SLOWER) == action
    frame.tracks = np.array([[10, 8, 0, 1, 1, 0]])  # two cells west, coming east: in the UAV's cell after two steps
    frame.seen_blocked[9, 11] = memory.step  # a wall north-east, where turning right would face
    assert one._keep_clear(memory, RIGHT, 1, True, SLOWER) == RIGHT  # nothing comes this step
    assert two._keep_clear(memory, RIGHT, 1, True, SLOWER) == SLOWER  # facing the wall it could not leave then
    assert two._keep_clear(memory, LEFT, 1, True, SLOWER) == LEFT  # facing north-west it can fly on next step
    frame.vetoed[9, 10] = memory.step  # the learner predicts the move north to collide (as _act marks it)
    assert two._keep_clear(memory, RIGHT, 1, False, SLOWER) == LEFT  # so it turns to where it can fly on
    frame.vetoed[9, 10] = NEVER
    frame.tracks = np.array([[10, 8, 0, 1, 1, 0], [7, 10, 1, 0, 1, 1]])  # and another comes south down the way ahead
    for action in (FORWARD, RIGHT):  # north and north-east it is hit or cornered: the way out is north-west
        assert two._keep_clear(memory, action, 1, True, SLOWER) == LEFT
    frame.seen_blocked[9, 9] = memory.step  # walled in there too: every action is hit after two steps
    for action in (FORWARD, RIGHT):
        assert two._keep_clear(memory, action, 1, True, SLOWER) == action  # as planned


def test_the_tracks_hold_the_true_course_of_every_mover_seen_to_come(trained_learner):
    """Among movers, wherever the memory sees a cell fill that it saw free a step before, a track there has
    the true mover's course (turned into the frame), but for at most one such cell in these flights: where two
    movers go side by side, a guess about one that lands where the other arrives is taken as found, and the
    other's course is not begun; wherever it sees a cell it saw blocked a step before empty as a mover left
    it, a track is where that mover went, on its course; and no track is on a cell seen free."""
    env = envs.UavGridEnv(
        goal="random", randomize_map=True, speed_control=True, max_episode_steps=300, beams=3, movers=4
    )
    seeker = MapSeeker(trained_learner, mover_clearance=3)
    checked = left = missed = 0
    for seed in range(10):
        obs, info = env.reset(seed=seed)
        start, state, previous = np.array(info["position"]), None, env.unwrapped.movers
        for _ in range(60):
            action, state = seeker.predict(obs[None], state)
            memory = state[0][0]
            frame = memory.frame
            if len(memory.frames) == 1 and memory.restarts == 0:
                turns = (info["heading"] - memory.heading(frame)) % 8 // 2
                centre = np.array([frame.extent, frame.extent])
                assert not (frame.seen_free[frame.tracks[:, 0], frame.tracks[:, 1]] == memory.step).any()
                movers = zip(env.unwrapped.movers, previous)
                steps = [
                    ((r, c), (r0, c0), (r - r0, c - c0)) for (r, c, _), (r0, c0, _) in movers if (r, c) != (r0, c0)
                ]
                moved = {after: course for after, _, course in steps}
                left_from = {before: course for _, before, course in steps}
                for cell in np.argwhere((frame.seen_blocked == memory.step) & (frame.moved == memory.step)):
                    true_cell = tuple(start + quarter_turns(cell - centre, turns))
                    if true_cell in moved:  # it moved in (not one that turned back in place)
                        course = quarter_turns(np.array(moved[true_cell]), -turns)
                        here = frame.tracks[(frame.tracks[:, :2] == cell).all(axis=1)]
                        missed += not (here[:, 2:4] == course).all(axis=1).any()
                        checked += 1
                # A cell seen blocked at the last observation and free now: what left it is followed too.
                for cell in np.argwhere((frame.seen_free == memory.step) & (frame.seen_blocked == memory.step - 1)):
                    true_cell = tuple(start + quarter_turns(cell - centre, turns))
                    if true_cell in left_from:
                        course = quarter_turns(np.array(left_from[true_cell]), -turns)
                        track = np.concatenate([cell + course, course])
                        assert (frame.tracks[:, :4] == track).all(axis=1).any()
                        left += 1
            previous = env.unwrapped.movers
            obs, _, terminated, truncated, info = env.step(int(action[0]))
            if terminated or truncated:
                break
    assert checked >= 5 and left >= 5
    assert missed <= 1  # 1 of 16 here (seed 9); before tracks turned back at walls, none


def test_confirm_looks_again_before_every_move_a_misread_cell_decides(trained_learner):
    """Behind noise, with ``confirm`` every forward move the learner would call a collision were the latest
    reading one cell shorter comes right after a wait (slower) to look again, and never a speed-up (which once
    brought the doubt back and slowed down again, for good); without it, some do not."""
    from sb3_adverse.agents import _shaky

    env = envs.UavGridEnv(
        goal="random", randomize_map=True, speed_control=True, max_episode_steps=300, sensor_noise=0.2
    )
    judge = MapSeeker(trained_learner, confirm=True)
    waits, unconfirmed = 0, 0
    for confirm in (True, False):
        seeker = MapSeeker(trained_learner, confirm=confirm)
        for seed in range(4):
            obs, _ = env.reset(seed=seed)
            state, previous = None, None
            for _ in range(150):
                waiting = state is not None and state[0][0].waited
                action, state = seeker.predict(obs[None], state)
                assert not (waiting and action[0] == FASTER)  # it flies on at the speed it slowed to
                speed = min(int(obs[judge.model.window]), judge.model.max_speed)
                shaky = _shaky(judge, obs[None], 1, judge.model.beam_danger(obs[None], 1))[0, speed - 1]
                if action[0] == FORWARD and shaky:
                    if confirm:
                        assert previous == SLOWER
                    elif previous != SLOWER:
                        unconfirmed += 1
                if state[0][0].waited:
                    assert confirm and action[0] == SLOWER
                    waits += 1
                previous = int(action[0])
                obs, _, terminated, truncated, _ = env.step(int(action[0]))
                if terminated or truncated:
                    break
    assert waits >= 3 and unconfirmed >= 1


def test_a_move_onto_the_goal_vetoed_twice_is_barred_and_the_way_goes_in_from_another_side():
    frame = Frame(0, extent=10)  # at (10, 10), every cell around known free, the goal north-east
    frame.seen_free[:] = 0
    frame.low, frame.high = np.array([5, 5]), np.array([15, 15])
    frame.goals = np.array([[9, 11]])
    direct = frame.distances(step=1, forget_after=None)
    assert direct[0][tuple(frame.position - direct[2])] == pytest.approx(np.sqrt(2))
    frame.veto(1, step=1)  # once: the learner's verdict may change as the UAV looks again
    assert frame.barred_moves(1, None).shape == (0, 3)
    frame.veto(1, step=2)
    assert frame.barred_moves(2, None).tolist() == [[10, 10, 1]]
    plan = frame.distances(step=2, forget_after=None)
    assert plan.field[tuple(frame.position - plan.low)] == pytest.approx(2.0)  # in by the north or the east cell
    assert plan.bars[:, 10 - plan.low[0], 10 - plan.low[1]].tolist() == [h == 1 for h in range(8)]
    ways = _ways(plan, frame.position)
    assert ways[1] == np.inf and ways.min() == pytest.approx(2.0)
    assert (frame.vetoed == -1).all()  # the goal's cell stays passable
    assert frame.barred_moves(5, forget_after=2).shape == (0, 3)  # forgotten with the vetoes
    frame.veto(0, step=3)  # a cell that is not the goal's is kept out of, as before
    assert frame.vetoed[9, 10] == 3


def test_a_barred_move_that_was_the_last_way_out_lets_the_seeker_forget_and_plan_again(trained_learner):
    """Every cell around blocked but the goal's, and the move onto it barred: no way is known, so the seeker
    forgets what blocks, as where a misreading closed the last way, instead of turning in place for good (the
    bars once applied only after that check)."""
    seeker = MapSeeker(trained_learner)
    memory = OccupancyMemory(extent=10, max_range=int(seeker.model.event_space.high[0]))
    frame = memory.frames[0]
    memory.frames = [frame]
    frame.seen_free[10, 10] = 0
    around = frame.position + HEADINGS
    frame.seen_blocked[around[:, 0], around[:, 1]] = 0
    frame.goals = np.array([[9, 11]])
    frame.seen_blocked[9, 11] = NEVER
    frame.veto(1, step=1)
    frame.veto(1, step=2)
    memory.step = 3
    assert not np.isfinite(_ways(frame.distances(3, None), frame.position)).any()
    o = np.zeros(seeker.model.window + 3)
    o[seeker.model.window], o[-1] = 1, np.sqrt(2)
    action = seeker._act(memory, o, np.zeros(seeker.model.max_speed, dtype=bool))
    assert action == RIGHT  # towards the goal, north-east of a UAV facing north
    assert len(frame.barred) == 0 and (frame.seen_blocked == NEVER).all()


def test_map_seeker_goes_round_to_a_goal_a_false_alarm_bars_from_one_side(trained_learner, monkeypatch):
    """A learner that calls every move at a reading of 2 a collision (a false alarm: the goal's cell is free,
    the wall is behind it) once kept the seeker turning back and forth in front of the goal until time ran out."""
    grid = "\n".join(["........."] * 4 + [".S..G#..."] + ["........."] * 4)
    env = envs.UavGridEnv(grid=grid, speed_control=True, max_episode_steps=60)
    seeker = MapSeeker(trained_learner)
    window, danger = seeker.model.window, seeker.model.beam_danger

    def alarmed(obs, beams):
        return danger(obs, beams) | (np.asarray(obs)[:, window - 1] <= 2)[:, None, None]

    monkeypatch.setattr(seeker.model, "beam_danger", alarmed)
    flight = fly(seeker, env, options={"heading": 2})
    assert flight.success and not flight.collisions
    # It came in from another side than the one straight from the start, where the wall stands behind the goal.
    assert flight.positions[-2] != (4, 3)
