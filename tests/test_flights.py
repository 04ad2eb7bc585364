"""Flights: one episode step by step, goal-reaching episodes, and flights on held-out maps."""

import numpy as np
import pytest

import envs
from sb3_adverse import GoalSeeker, fly_to_goals
from sb3_adverse.flights import evaluate_flights, path_length


def flown_collisions(n_maps: int, steps: int, map_seed: int = 10_000, seed: int = 0) -> int:
    """Always forward, one single env per held-out map, as evaluate_flights documents its flights: map ``i``
    from seed ``map_seed + i``, a start drawn from ``default_rng(seed)`` (a free cell, a heading, a speed), and
    after a collision a new episode from the map's start."""
    singles = [envs.UavGridEnv() for _ in range(n_maps)]
    for i, env in enumerate(singles):
        env.reset(seed=map_seed + i)
    rng, collisions = np.random.default_rng(seed), 0
    starts = []
    for env in singles:
        row, col = np.argwhere(~env.grid)[rng.integers(int((~env.grid).sum()))]
        starts.append(
            {"start": (int(row), int(col)), "heading": int(rng.integers(8)), "speed": int(rng.integers(1, 4))}
        )
    for env, start in zip(singles, starts):
        env.reset(options=start)
        for _ in range(steps):
            _, _, terminated, truncated, info = env.step(envs.FORWARD)
            collisions += info["collision"]
            if terminated or truncated:
                env.reset()
    return collisions


def test_flights_count_collisions_and_forward_moves(constant_agent):
    spinning = evaluate_flights(constant_agent(1), n_maps=2, steps=100)
    assert (spinning.steps, spinning.collisions, spinning.forward, spinning.forward_fraction) == (200, 0, 0, 0.0)
    reckless = evaluate_flights(constant_agent(0), n_maps=2, steps=100)
    assert reckless.forward_fraction == 1.0 and reckless.collisions == flown_collisions(n_maps=2, steps=100) > 0
    assert reckless.collisions_per_1000_steps == 1000 * reckless.collisions / 200
    assert evaluate_flights(constant_agent(0), n_maps=2, steps=100) == reckless


def test_navigation_stats_rates_and_means_count_arrivals_only():
    from sb3_adverse import NavigationStats

    stats = NavigationStats(
        episodes=4, successes=2, crashes=1, steps=[10, 30, 5, 300], arrivals=[True, False, True, False],
        path_lengths=[8.0, 4.0], interventions=3,
    )  # fmt: skip
    assert (stats.success_rate, stats.mean_path_length, stats.mean_steps_to_goal) == (0.5, 6.0, 7.5)
    assert stats.as_dict() == {
        "episodes": 4, "successes": 2, "crashes": 1, "interventions": 3, "success_rate": 0.5,
        "mean_path_length": 6.0, "mean_steps_to_goal": 7.5,
    }  # fmt: skip
    nothing = NavigationStats(episodes=0, successes=0, crashes=0)
    assert nothing.success_rate == 0.0 and np.isnan(nothing.mean_path_length) and np.isnan(nothing.mean_steps_to_goal)


def test_path_length_counts_diagonals_as_sqrt2():
    assert path_length([(0, 0), (1, 1), (1, 3)]) == pytest.approx(np.sqrt(2) + 2)
    assert path_length([(4, 4)]) == 0.0


def test_goal_flights_need_an_env_in_goal_mode(trained_learner):
    with pytest.raises(ValueError, match="env must be in goal mode"):
        fly_to_goals(GoalSeeker(trained_learner), envs.UavGridEnv(), 1)


def test_flight_pictures_mark_the_start_title_and_revisits(tmp_path):
    import matplotlib.pyplot as plt

    from sb3_adverse.flights import Flight
    from sb3_adverse.plotting import draw_flight, flight_title, revisits, save_flight

    grid = np.zeros((5, 5), dtype=bool)
    loop = [(2, 2), (2, 2), (2, 3), (3, 3), (3, 2), (2, 2), (2, 3)]  # a loop back over the start
    flight = Flight(grid, loop, [0, 2, 4, 6, 0, 2, 2], (0, 0), [], [], False, True)
    assert revisits(flight) == {(2, 2): 2, (2, 3): 2}
    assert flight_title("bug_seeker", flight) == "bug_seeker: truncated after 6 steps, 5 cells"
    reached = Flight(grid, [(2, 2), (1, 1)], [7, 7], (1, 1), [], [], True, False)
    assert flight_title("goal_seeker", reached).startswith("goal_seeker: reached in 1 steps")
    fig, ax = plt.subplots()
    draw_flight(ax, flight, title=flight_title("bug_seeker", flight))
    assert ax.get_title() == "bug_seeker: truncated after 6 steps, 5 cells"
    assert "start" in [t.get_text() for t in ax.get_legend().get_texts()]
    assert sorted(t.get_text() for t in ax.texts) == ["2", "2"]
    plt.close(fig)
    assert save_flight(flight, tmp_path / "loop.png").stat().st_size > 0


@pytest.mark.parametrize("heading", range(8))
def test_the_heading_arrow_points_along_the_heading(heading):
    from sb3_adverse.plotting import heading_marker

    tip = heading_marker(heading).get_path().vertices[0]  # marker space: x right, y up on the page
    angle = np.deg2rad(45 * heading)  # clockwise from north
    np.testing.assert_allclose(tip, [np.sin(angle), np.cos(angle)], atol=1e-12)
