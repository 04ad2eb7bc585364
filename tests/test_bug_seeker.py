"""BugSeeker: the way out at the collision moment, boundary following out of local minima, its state, and
that it flies from the observation alone."""

from pathlib import Path

import numpy as np
import pytest
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor

import envs
from envs import FASTER, FORWARD, LEFT, RIGHT, SLOWER
from envs.goals import shortest_path_length
from sb3_adverse import BugSeeker, GoalSeeker, fly_to_goals
from sb3_adverse.agents import FOLLOW, FROM_FREE, GO, NOT_LOOKED
from sb3_adverse.flights import fly


def obs3(ahead, left, right, speed, bearing, distance):
    """A goal-mode observation of beams=3: ahead's window, speed, left's window, right's window, goal."""
    return np.array([[*ahead, speed, *left, *right, bearing, distance]], dtype=np.float32)


@pytest.mark.parametrize(
    ("observation", "action"),
    [
        (obs3((1, 1, 1), (9, 9, 9), (1, 1, 1), 1, 0, 10), LEFT),  # only the left diagonal is free
        (obs3((1, 1, 1), (1, 1, 1), (9, 9, 9), 1, 0, 10), RIGHT),  # only the right one
        (obs3((1, 1, 1), (4, 4, 4), (9, 9, 9), 1, 0, 10), RIGHT),  # both: the longer reading
        (obs3((1, 1, 1), (9, 9, 9), (4, 4, 4), 1, 0, 10), LEFT),
        (obs3((1, 1, 1), (1, 1, 1), (1, 1, 1), 1, 0, 10), RIGHT),  # neither: `rotation`
        (obs3((9, 9, 9), (9, 9, 9), (9, 9, 9), 1, 0, 10), FORWARD),  # no collision moment
    ],
)
def test_the_way_out_is_the_free_side(trained_learner, observation, action):
    seeker = BugSeeker(trained_learner, speed_control=False)
    actions, state = seeker.predict(observation)
    assert actions.tolist() == [action]
    assert state[0].tolist() == ([GO] if action == FORWARD else [FOLLOW])


def obs5(ahead, quarter_left, left, right, quarter_right, speed, bearing, distance):
    """A goal-mode observation of beams=5: ahead's window, speed, then the other beams' left to right, goal."""
    windows = [*quarter_left, *left, *right, *quarter_right]
    return np.array([[*ahead, speed, *windows, bearing, distance]], dtype=np.float32)


@pytest.mark.parametrize(
    ("observation", "longer", "shorter"),
    [
        (obs3((1, 1, 1), (4, 4, 4), (9, 9, 9), 1, 0, 10), RIGHT, LEFT),  # both diagonals free
        (obs3((1, 1, 1), (9, 9, 9), (4, 4, 4), 1, 0, 10), LEFT, RIGHT),
        (obs3((1, 1, 1), (9, 9, 9), (1, 1, 1), 1, 0, 10), LEFT, LEFT),  # one free side: no tie to break
        # head-on with both diagonals blocked, the beams a quarter turn away look along the wall
        (obs5((1, 1, 1), (9, 9, 9), (1, 1, 1), (1, 1, 1), (4, 4, 4), 1, 0, 10), LEFT, RIGHT),
        (obs5((1, 1, 1), (4, 4, 4), (1, 1, 1), (1, 1, 1), (9, 9, 9), 1, 0, 10), RIGHT, LEFT),
        # a free diagonal is nearer the goal's bearing than any quarter-turn beam, whatever the readings
        (obs5((1, 1, 1), (9, 9, 9), (4, 4, 4), (1, 1, 1), (2, 2, 2), 1, 0, 10), LEFT, LEFT),
    ],
)
def test_side_tie_breaks_a_tie_between_sides_by_the_longer_or_the_shorter_reading(
    trained_learner, observation, longer, shorter
):
    for side_tie, action in (("longer", longer), ("shorter", shorter)):
        seeker = BugSeeker(trained_learner, speed_control=False, side_tie=side_tie)
        actions, state = seeker.predict(observation)
        assert actions.tolist() == [action], side_tie
        assert state[0].tolist() == [FOLLOW] and state[1].tolist() == [LEFT if action == RIGHT else RIGHT]


@pytest.mark.parametrize(
    ("side_tie", "right_reading", "left_reading", "side"),
    [
        ("longer", 9, 4, "right"),
        ("shorter", 9, 4, "left"),
        ("longer", 4, 9, "left"),
        ("shorter", 4, 9, "right"),
        ("shorter", 1, 4, "left"),  # the right diagonal is not free (a move of speed 1 hits at 1): never taken
    ],
)
def test_with_one_beam_the_look_both_ways_breaks_the_tie_the_same_way(
    trained_learner, side_tie, right_reading, left_reading, side
):
    seeker = BugSeeker(trained_learner, speed_control=False, side_tie=side_tie)
    one = lambda reading: np.array([[reading, reading, reading, 1, 0, 10]], dtype=np.float32)  # noqa: E731
    action, state = seeker.predict(one(1))  # the collision moment: look right first
    actions = [int(action[0])]
    for reading in (right_reading, 1, left_reading, 1, right_reading):
        action, state = seeker.predict(one(reading), state)
        if state[0][0] == FOLLOW:  # decided: it follows on from the diagonal it faces
            break
        actions.append(int(action[0]))
    # right, left (ahead again), left (the left diagonal); then on from there, or right twice back to the right
    expected = [RIGHT, LEFT, LEFT] if side == "left" else [RIGHT, LEFT, LEFT, RIGHT, RIGHT]
    assert actions == expected
    assert state[0].tolist() == [FOLLOW] and state[1].tolist() == [RIGHT if side == "left" else LEFT]


def test_the_way_out_is_judged_at_the_current_speed(trained_learner):
    # Left reads 3, right 2: at speed 2 only the left diagonal is free (a move of 2 cells hits at 2).
    seeker = BugSeeker(trained_learner)
    assert seeker.predict(obs3((1, 1, 1), (3, 3, 3), (2, 2, 2), 2, 0, 10))[0].tolist() == [LEFT]


def test_one_beam_rotates_right_then_follows_with_the_obstacle_on_the_left(trained_learner):
    seeker = BugSeeker(trained_learner, speed_control=False, look_both_ways=False)
    one = lambda readings, bearing, distance: np.array([[*readings, 1, bearing, distance]], dtype=np.float32)  # noqa: E731
    action, state = seeker.predict(one((1, 1, 1), 0, 10))
    assert action.tolist() == [RIGHT] and state[0].tolist() == [FOLLOW] and state[1].tolist() == [LEFT]
    action, state = seeker.predict(one((1, 1, 9), -2, 10.5), state)  # forward is free: fly on
    assert action.tolist() == [FORWARD]
    action, state = seeker.predict(one((9, 9, 9), -2, 10.5), state)  # look toward the obstacle
    assert action.tolist() == [LEFT]
    action, state = seeker.predict(one((9, 9, 1), -1, 10.5), state)  # blocked there: back away
    assert action.tolist() == [RIGHT]
    # closer than at the hit by more than leave_margin: back to the goal
    action, state = seeker.predict(one((9, 9, 9), -1, 8.0), state)
    assert action.tolist() == [LEFT] and state[0].tolist() == [GO]
    # a new episode forgets it all
    _, fresh = seeker.predict(one((9, 9, 9), -1, 8.0), state, episode_start=np.array([True]))
    assert fresh[0].tolist() == [GO]


def test_following_slows_to_speed_one(trained_learner):
    seeker = BugSeeker(trained_learner)
    action, state = seeker.predict(obs3((1, 1, 1), (9, 9, 9), (1, 1, 1), 3, 0, 10))
    assert action.tolist() == [LEFT]
    assert seeker.predict(obs3((9, 9, 9), (9, 9, 9), (9, 9, 9), 3, -1, 10.5), state)[0].tolist() == [SLOWER]


def test_state_is_per_env(trained_learner):
    seeker = BugSeeker(trained_learner, speed_control=False)
    both = np.concatenate(
        [obs3((1, 1, 1), (9, 9, 9), (1, 1, 1), 1, 0, 10), obs3((9,) * 3, (9,) * 3, (9,) * 3, 1, 0, 10)]
    )
    actions, state = seeker.predict(both)
    assert actions.tolist() == [LEFT, FORWARD] and state[0].tolist() == [FOLLOW, GO]
    assert all(len(s) == 2 for s in state)


@pytest.mark.parametrize("beams", [1, 3])
def test_bug_seeker_escapes_the_u_where_goal_seeker_loops(trained_learner, beams):
    env = envs.UavGridEnv(grid=envs.GOAL_MAPS["u_shape"], speed_control=True, max_episode_steps=300, beams=beams)
    looping = fly(GoalSeeker(trained_learner), env)  # from the map's S, into the U
    assert looping.truncated and not looping.success and not looping.collisions
    escape = fly(BugSeeker(trained_learner), env)
    assert escape.success and not escape.collisions
    shortest = shortest_path_length(escape.grid, escape.positions[0], escape.goal)
    assert escape.path_length < 3 * shortest


@pytest.mark.parametrize("name", envs.CONCAVE_GOAL_MAPS)
def test_bug_seeker_leaves_the_concave_maps_from_their_start(trained_learner, name):
    env = envs.UavGridEnv(grid=envs.GOAL_MAPS[name], speed_control=True, max_episode_steps=300)
    flight = fly(BugSeeker(trained_learner), env)
    assert flight.success and not flight.collisions


def test_bug_seeker_works_with_evaluate_policy(trained_learner):
    env = Monitor(envs.UavGridEnv(grid=envs.GOAL_MAPS["u_shape"], speed_control=True, max_episode_steps=300))
    rewards, _ = evaluate_policy(BugSeeker(trained_learner), env, n_eval_episodes=3, return_episode_rewards=True)
    assert len(rewards) == 3 and all(r > 10 for r in rewards)  # each arrival earns the bonus of 10


def test_bug_seeker_flies_from_the_observation_alone(trained_learner, assert_replays):
    """Replaying a flight's observations to a new BugSeeker, with no env at all, gives the same actions."""
    env = envs.UavGridEnv(goal="random", randomize_map=True, speed_control=True, max_episode_steps=300, beams=3)
    assert_replays(lambda: BugSeeker(trained_learner), env, seed=7)
    import sb3_adverse.agents as agents

    source = open(agents.__file__).read()
    assert "envs.maps" not in source and "envs.goals" not in source and ".grid" not in source


def test_bug_seeker_reaches_its_goals_among_movers(trained_learner, assert_reached_among_movers):
    env = envs.UavGridEnv(goal="random", randomize_map=True, speed_control=True, max_episode_steps=100, movers=4)
    stats = fly_to_goals(BugSeeker(trained_learner), env, 3, seed=1, keep_flights=True)
    assert_reached_among_movers(stats, 3)


def test_bad_bug_seeker_inputs_are_named(trained_learner):
    with pytest.raises(ValueError, match="observation must be a goal-mode observation of 6 values"):
        BugSeeker(trained_learner).predict(np.ones((1, 7), dtype=np.float32))
    with pytest.raises(ValueError, match="leave_margin must be >= 0"):
        BugSeeker(trained_learner, leave_margin=-1)
    with pytest.raises(ValueError, match="reverse_after must be >= 1"):
        BugSeeker(trained_learner, reverse_after=0)
    with pytest.raises(ValueError, match="follow_speed must be in 1..3"):
        BugSeeker(trained_learner, follow_speed=4)
    with pytest.raises(ValueError, match=r"side_tie must be one of \['longer', 'shorter'\], got 'nearer'"):
        BugSeeker(trained_learner, side_tie="nearer")


def test_shortest_path_counts_diagonals_and_walls():
    grid = np.zeros((5, 5), dtype=bool)
    assert shortest_path_length(grid, (0, 0), (2, 2)) == pytest.approx(2 * np.sqrt(2))
    grid[1, :4] = True
    # along row 0, round the end, back along row 2
    assert shortest_path_length(grid, (0, 0), (2, 0)) == pytest.approx(3 + 2 * np.sqrt(2) + 3)
    grid[1, 4] = True
    assert shortest_path_length(grid, (0, 0), (2, 0)) == np.inf


@pytest.mark.parametrize("agent", [GoalSeeker, BugSeeker])
def test_in_the_static_world_the_shield_vetoes_nothing(trained_learner, agent):
    # Only forward has a risk model there, and the seekers fly forward only where it is predicted safe.
    env = envs.UavGridEnv(goal="random", randomize_map=True, speed_control=True, max_episode_steps=100)
    flights = {}
    for shield in (False, True):
        seeker = agent(trained_learner, shield=shield)
        stats = fly_to_goals(seeker, env, 10, seed=3, keep_flights=True)
        assert seeker.interventions == 0 and stats.interventions == 0 and stats.episodes == 10
        flights[shield] = [(f.positions, f.headings) for f in stats.flights]
    assert flights[True] == flights[False]
    with pytest.raises(ValueError, match="shield must be True or False"):
        agent(trained_learner, shield="yes")


def one_beam(readings, bearing, distance, speed=1):
    return np.array([[*readings, speed, bearing, distance]], dtype=np.float32)


def following(side, hit, moves, budget):
    """A BugSeeker state: following with the obstacle on ``side``, ``moves`` of ``budget`` forward moves made."""
    state = BugSeeker.initial_state(1)
    mode, sides, hits, looked, since, made, budgets = state[:7]
    mode[:], sides[:], hits[:], made[:], budgets[:], looked[:] = FOLLOW, side, hit, moves, budget, 1
    return state


def test_turning_back_is_an_about_face_that_puts_the_obstacle_on_the_new_side(trained_learner):
    seeker = BugSeeker(trained_learner, speed_control=False)
    state = following(LEFT, hit=10.0, moves=40, budget=40)  # the budget this way is used up
    actions = []
    for _ in range(4):
        action, state = seeker.predict(one_beam((9, 9, 9), 4, 12.0), state)
        actions.append(int(action[0]))
        assert state[1].tolist() == [RIGHT] and state[6].tolist() == [80] and state[5].tolist() == [0]
    assert actions == [RIGHT] * 4 and state[7].tolist() == [0]
    # Then it follows again: the look toward the obstacle (now on the right), from a free forward.
    action, state = seeker.predict(one_beam((9, 9, 9), 4, 12.0), state)
    assert action.tolist() == [RIGHT] and state[3].tolist() == [FROM_FREE]


def test_a_goal_next_to_the_boundary_is_left_for(trained_learner):
    # Hit 2 cells from the goal: leave_margin=1 would need it nearer than 1 cell, so a neighbouring goal counts.
    seeker = BugSeeker(trained_learner, speed_control=False)
    action, state = seeker.predict(one_beam((9, 9, 9), -2, 1.0), following(LEFT, hit=2.0, moves=3, budget=120))
    assert state[0].tolist() == [GO] and action.tolist() == [LEFT]
    action, state = seeker.predict(one_beam((9, 9, 9), -2, 1.5), following(LEFT, hit=2.0, moves=3, budget=120))
    assert state[0].tolist() == [FOLLOW]  # 1.5 cells is not a neighbour, nor 1 cell nearer than the hit


def test_confirm_looks_again_before_a_move_a_reading_one_cell_off_would_forbid(trained_learner):
    seeker = BugSeeker(trained_learner, confirm=True)
    near = one_beam((9, 9, 2), 0, 1.0)  # safe at speed 1, but a reading of 1 would collide
    action, state = seeker.predict(near)
    assert action.tolist() == [SLOWER] and state[8].tolist() == [1]  # wait (a no-op at speed 1), look again
    action, state = seeker.predict(near, state)
    assert action.tolist() == [FORWARD] and state[8].tolist() == [0]  # read 2 again: fly
    assert seeker.predict(one_beam((9, 9, 9), 0, 1.0))[0].tolist() == [FORWARD]  # far: no doubt, no wait
    assert BugSeeker(trained_learner).predict(near)[0].tolist() == [FORWARD]  # off by default
    with pytest.raises(ValueError, match="confirm=True needs speed control"):
        BugSeeker(trained_learner, confirm=True, speed_control=False)


@pytest.mark.parametrize(
    ("right", "left", "turns", "side"),
    [
        (4, 9, [RIGHT, LEFT, LEFT], RIGHT),  # the left diagonal reads farther: follow from there
        (9, 4, [RIGHT, LEFT, LEFT, RIGHT, RIGHT], LEFT),  # the right one: turn back to it
        (1, 1, [RIGHT, LEFT, LEFT, RIGHT, RIGHT], LEFT),  # neither free: `rotation` (right)
    ],
)
def test_one_beam_looks_both_ways_at_the_collision_moment(trained_learner, right, left, turns, side):
    from sb3_adverse.agents import SCAN

    seeker = BugSeeker(trained_learner, speed_control=False)
    ahead, diagonal = (1, 1, 1), {RIGHT: (9, 9, right), LEFT: (9, 9, left)}
    # What the beam reads after each of the turns: the right diagonal, ahead, the left one, ahead, the right.
    seen = [ahead, diagonal[RIGHT], ahead, diagonal[LEFT], ahead, diagonal[RIGHT]]
    actions, state = [], None
    for readings in seen[: len(turns)]:
        action, state = seeker.predict(one_beam(readings, 0, 10.0), state)
        actions.append(int(action[0]))
        assert state[0].tolist() == [SCAN]
    assert actions == turns
    action, state = seeker.predict(one_beam(seen[len(turns)], 0, 10.0), state)
    assert state[0].tolist() == [FOLLOW] and state[1].tolist() == [side]
    free = (left if side == RIGHT else right) > 1
    assert action.tolist() == ([FORWARD] if free else [RIGHT if side == LEFT else LEFT])


def test_confirm_flies_on_at_the_speed_it_slowed_to_look_again(trained_learner):
    """Behind noise, right after a wait to look again BugSeeker never speeds up: that once brought the doubt
    back, and it slowed down and sped up in place until the episode ran out."""
    env = envs.UavGridEnv(
        goal="random", randomize_map=True, speed_control=True, max_episode_steps=300, sensor_noise=0.2
    )
    seeker = BugSeeker(trained_learner, confirm=True)
    waits = 0
    for seed in range(6):
        obs, _ = env.reset(seed=seed)
        state = None
        for _ in range(150):
            waiting = state is not None and bool(state[8][0])
            action, state = seeker.predict(obs[None], state)
            assert not (waiting and action[0] == FASTER)
            waits += waiting
            obs, _, terminated, truncated, _ = env.step(int(action[0]))
            if terminated or truncated:
                break
    assert waits >= 3


def test_a_state_made_for_another_number_of_envs_is_refused(trained_learner):
    from sb3_adverse import GoalSeeker

    env = envs.UavGridEnv(goal="random", randomize_map=True, speed_control=True, beams=3)
    obs = env.reset(seed=0)[0]
    for seeker in (BugSeeker(trained_learner), GoalSeeker(trained_learner)):
        _, three = seeker.predict(np.stack([obs] * 3))
        with pytest.raises(ValueError, match=r"state must hold one row per observation \(2\), got 3$"):
            seeker.predict(np.stack([obs] * 2), three)


MAP_SEEKER_SPEED = Path(__file__).parent.parent / "benchmarks" / "map_seeker_speed.py"


def maze_env(benchmark_module, size, beams):
    """A perfect maze (one-cell corridors, every turn 90 degrees) from its start corner to the opposite one."""
    grid = benchmark_module(MAP_SEEKER_SPEED).maze(size, np.random.default_rng(size))
    return envs.UavGridEnv(grid=grid, start=(1, 1), goal=(size - 2, size - 2), max_episode_steps=3_000, beams=beams)


def cells_in_order(flight):
    """The cells a flight entered, in order (a turn in place repeats none)."""
    return [p for k, p in enumerate(flight.positions) if k == 0 or p != flight.positions[k - 1]]


@pytest.mark.parametrize("beams", [1, 3, 7])
def test_boundary_following_alone_threads_a_maze_turning_a_quarter_toward_the_wall(
    trained_learner, benchmark_module, beams
):
    # Never leaving the boundary nor turning back: following one wall of a perfect maze reaches every cell. At a
    # corridor's turn toward the wall the diagonal is blocked, so the look toward it must go on a quarter turn.
    env = maze_env(benchmark_module, 15, beams)
    follow_only = {"leave_margin": 1e9, "reverse_after": 10**9, "speed_control": False}
    flight = fly(BugSeeker(trained_learner, **follow_only), env, seed=0)
    assert flight.success and not flight.collisions
    # The same cells in the same order with every sensor: the rule is the same, only the looks differ.
    reference = fly(BugSeeker(trained_learner, **follow_only), maze_env(benchmark_module, 15, 1), seed=0)
    assert cells_in_order(flight) == cells_in_order(reference)
    # The 45-degree look alone turns back at such turns, and flies to and fro among fewer cells for good.
    stuck = fly(BugSeeker(trained_learner, **follow_only, quarter_look=False), env, seed=0)
    assert stuck.truncated and not stuck.success and not stuck.collisions
    assert len(set(stuck.positions)) < len(set(flight.positions))


def following_now(side, flank=False):
    """Following with the obstacle on ``side``, just after a forward move (nothing looked at yet), ``flank``
    where the diagonal toward the obstacle was blocked before that move (a wall beside)."""
    state = following(side, hit=10.0, moves=3, budget=120)
    state[3][:], state[11][:] = NOT_LOOKED, flank
    return state


def fly_steps(seeker, observations, state):
    actions = []
    for observation in observations:
        action, state = seeker.predict(observation, state)
        actions.append(int(action[0]))
    return actions


@pytest.mark.parametrize(("flank", "actions"), [(True, [RIGHT, RIGHT, FORWARD]), (False, [RIGHT, FORWARD])])
def test_with_beams_in_view_it_turns_on_toward_the_obstacle_beside_a_wall_through_90_degrees_at_most(
    trained_learner, flank, actions
):
    # Beside a wall the way may turn through two free diagonals (a corridor's turn); in the open a second turn
    # would circle on four cells.
    free_all_round = obs3((9, 9, 9), (9, 9, 9), (9, 9, 9), 1, 2, 10.5)  # not nearer than at the hit: no leave
    seeker = BugSeeker(trained_learner, speed_control=False)
    assert fly_steps(seeker, [free_all_round] * 3, following_now(RIGHT, flank))[: len(actions)] == actions
    old = BugSeeker(trained_learner, speed_control=False, quarter_look=False)
    assert fly_steps(old, [free_all_round] * 2, following_now(RIGHT, flank)) == [RIGHT, FORWARD]  # 45 degrees


def test_with_five_beams_a_free_quarter_turn_is_taken_where_ahead_and_the_diagonal_are_blocked(trained_learner):
    # Ahead and the right diagonal blocked, the quarter turn right free: beside a wall a corridor turning right,
    # else a wall met head-on, to be followed with the wall on the right, the other way.
    corner = obs5((1, 1, 1), (1, 1, 1), (1, 1, 1), (1, 1, 1), (9, 9, 9), 1, 2, 10.5)
    seeker = BugSeeker(trained_learner, speed_control=False)
    assert seeker.predict(corner, following_now(RIGHT, flank=True))[0].tolist() == [RIGHT]
    assert seeker.predict(corner, following_now(RIGHT, flank=False))[0].tolist() == [LEFT]
    old = BugSeeker(trained_learner, speed_control=False, quarter_look=False)
    assert old.predict(corner, following_now(RIGHT, flank=True))[0].tolist() == [LEFT]  # back the way it came


@pytest.mark.parametrize(
    ("flank", "seen", "actions"),
    [
        # beside a wall, ahead free, the diagonal free, the quarter turn blocked: back to the diagonal and on
        (True, [(9, 9, 9), (9, 9, 9), (9, 9, 1), (9, 9, 9)], [RIGHT, RIGHT, LEFT, FORWARD]),
        # the same in the open: no look on
        (False, [(9, 9, 9), (9, 9, 9)], [RIGHT, FORWARD]),
        # a corner beside a wall: ahead blocked, the diagonal blocked, the quarter turn free
        (True, [(9, 9, 1), (9, 9, 1), (9, 9, 9)], [RIGHT, RIGHT, FORWARD]),
        # the same with no wall beside (a wall met head-on): back and away
        (False, [(9, 9, 1), (9, 9, 1), (9, 9, 1), (9, 9, 9)], [RIGHT, LEFT, LEFT, FORWARD]),
        # ahead blocked, the diagonal free, beside a wall: look on past it
        (True, [(9, 9, 1), (9, 9, 9), (9, 9, 9)], [RIGHT, RIGHT, FORWARD]),
        # a straight wall: ahead free, the diagonal blocked: back and on, no quarter look
        (True, [(9, 9, 9), (9, 9, 1), (9, 9, 9)], [RIGHT, LEFT, FORWARD]),
    ],
)
def test_with_one_beam_the_look_toward_the_obstacle_goes_on_a_quarter_turn_where_it_may_lead(
    trained_learner, flank, seen, actions
):
    seeker = BugSeeker(trained_learner, speed_control=False)
    state = following_now(RIGHT, flank)
    assert fly_steps(seeker, [one_beam(readings, 2, 10.5) for readings in seen], state) == actions
