"""MapSeeker and its occupancy memory: the memory against the true map it never reads, the planner against
Dijkstra on the true map, the flights, the state, and bad input."""

import copy

import numpy as np
import pytest
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor

import envs
from envs import FORWARD, LEFT, RIGHT
from envs.goals import shortest_path_length
from envs.physics import HEADINGS
from sb3_adverse import MapSeeker, fly_to_goals
from sb3_adverse.flights import fly
from sb3_adverse.occupancy import Frame, presumed_walls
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


@pytest.mark.parametrize("beams", [1, 3])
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
    field, _, low = frame.distances(step=1, forget_after=None)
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
@pytest.mark.parametrize("beams", [1, 3])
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


def test_map_seeker_works_with_evaluate_policy_and_movers(trained_learner):
    env = Monitor(envs.UavGridEnv(grid=envs.GOAL_MAPS["u_shape"], speed_control=True, max_episode_steps=300))
    rewards, _ = evaluate_policy(MapSeeker(trained_learner), env, n_eval_episodes=3, return_episode_rewards=True)
    assert len(rewards) == 3 and all(r > 10 for r in rewards)  # each arrival earns the bonus of 10
    movers = envs.UavGridEnv(goal="random", randomize_map=True, speed_control=True, max_episode_steps=100, movers=4)
    stats = fly_to_goals(MapSeeker(trained_learner, forget_after=5), movers, 3, seed=1)
    assert stats.episodes == 3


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
    with pytest.raises(ValueError, match="extent must be an integer >= 1"):
        MapSeeker(trained_learner, extent=0)
    with pytest.raises(ValueError, match="rotation"):
        MapSeeker(trained_learner, rotation=FORWARD)
    env = envs.UavGridEnv(goal="random", randomize_map=True, speed_control=True, max_episode_steps=300)
    with pytest.raises(ValueError, match="raise extent"):
        fly(MapSeeker(trained_learner, extent=3), env, seed=0)
    seeker = MapSeeker(trained_learner)
    obs = np.stack([env.reset(seed=s)[0] for s in (0, 1)])
    _, state = seeker.predict(obs)
    with pytest.raises(ValueError, match=r"state must hold one memory per observation \(1\)"):
        seeker.predict(obs[:1], state)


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
    _, calm, low = frame.distances(step=4, forget_after=None)
    _, wary, low = frame.distances(step=4, forget_after=None, mover_cost=5.0)
    near = [(row, col) for row in (6, 7, 8) for col in (9, 10, 11)]
    for row, col in near:
        assert wary[row - low[0], col - low[1]] == calm[row - low[0], col - low[1]] + 5.0
    assert wary[4 - low[0], 10 - low[1]] == calm[4 - low[0], 10 - low[1]]  # two cells off: as before
    _, later, low = frame.distances(step=4 + 3 + 1, forget_after=None, mover_cost=5.0)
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
