"""The GoalSeeker/BugSeeker benchmark's smoke run (slow: about 15 s)."""

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))  # the benchmark scripts' modules, as they import them


@pytest.mark.slow
def test_goal_seeker_benchmark_quick(tmp_path, assert_claimed, tensorboard_tags):
    out = tmp_path / "gs"
    run = [sys.executable, str(ROOT / "benchmarks" / "goal_seeker.py"), "--quick", "--jobs", "2", "--out", str(out)]
    subprocess.run(run, check=True, cwd=ROOT, capture_output=True)
    assert_claimed(out, ROOT / "benchmarks" / "goal_seeker.py")
    tags = tensorboard_tags(out / "tensorboard")
    assert {"eval/bug_seeker_1beams/u_shape/success_rate", "eval/map_seeker_3beams/random/crashes_per_episode"} <= tags
    summary = (out / "summary.md").read_text()
    assert "bug_seeker" in summary and "map_seeker" in summary and "u_shape" in summary
    assert "median path ratio" in summary and "MapSeeker: presume_gap=0." in summary
    assert (out / "episodes.csv").exists() and (out / "escape.png").exists()
    refused = subprocess.run(run, cwd=ROOT, capture_output=True, text=True)
    assert refused.returncode != 0 and "--overwrite" in refused.stderr


@pytest.mark.slow
def test_goal_seeker_benchmark_quick_among_movers(tmp_path):
    out = tmp_path / "gs"
    run = [sys.executable, str(ROOT / "benchmarks" / "goal_seeker.py"), "--quick", "--movers", "4", "--out", str(out)]
    decayed = ["--learner-hyperparams", "policy_kwargs:{'optimizer_kwargs':{'weight_decay':1e-4}}"]
    subprocess.run(run + ["--per-beam-learner", *decayed], check=True, cwd=ROOT, capture_output=True)
    summary = (out / "summary.md").read_text()
    assert "4 movers, sensor noise 0.0" in summary and "mover crashes (unseen / never seen / in place)" in summary
    assert 'with `--learner-hyperparams` {"policy_kwargs": {"optimizer_kwargs": {"weight_decay": 0.0001}}}' in summary
    with open(out / "episodes.csv") as file:
        rows = list(csv.DictReader(file))
    for row in rows:
        assert int(row["unseen_mover_crashes"]) <= int(row["mover_crashes"]) <= int(row["crashes"])
        assert int(row["never_seen_mover_crashes"]) <= int(row["unseen_mover_crashes"])
        assert int(row["in_place_mover_crashes"]) <= int(row["mover_crashes"])
    # The learner of 3 beams flies only where the env has them.
    assert {r["beams"] for r in rows if r["agent"] == "bug_seeker_per_beam"} == {"3"}
    assert {r["beams"] for r in rows if r["agent"] == "map_seeker_per_beam"} == {"3"}
    assert (
        "forget_after=30, mover_cost=10.0, mover_clearance=8, mover_lookahead=2, mover_suspect=2, "
        "mover_turn_unseen=True (mover_suspect=0 and mover_turn_unseen=False with fewer than 3 beams)." in summary
    )


@pytest.mark.slow
def test_goal_seeker_benchmark_quick_behind_noise(tmp_path):
    out = tmp_path / "gs"
    run = [sys.executable, str(ROOT / "benchmarks" / "goal_seeker.py"), "--quick", "--sensor-noise", "0.05"]
    subprocess.run(run + ["--beams", "1", "--out", str(out)], check=True, cwd=ROOT, capture_output=True)
    summary = (out / "summary.md").read_text()
    assert "0 movers, sensor noise 0.05" in summary
    with open(out / "episodes.csv") as file:
        agents = {row["agent"] for row in csv.DictReader(file)}
    assert {"bug_seeker_confirm", "map_seeker_confirm", "map_seeker"} <= agents


def test_a_mover_is_in_view_when_a_beam_met_it_first():
    from common import mover_in_view

    from sb3_adverse.flights import Flight

    grid = np.zeros((7, 7), dtype=bool)
    grid[0, 3] = True  # an obstacle north of the UAV, behind the mover below
    # The UAV at (5, 3) facing north (0) for three observations; a mover at (2, 3) then (3, 3), collision at 3.
    movers = [[(2, 3, 4)], [(3, 3, 4)], [(4, 3, 4)], [(5, 3, 4)]]
    seen = Flight(grid, [(5, 3)] * 4, [0] * 4, None, [], [3], False, False, movers, ["mover"])
    assert mover_in_view(seen, 3, beams=1, max_range=20, window=3)
    # The same mover coming from the east while the UAV faces north: one beam misses it, three see it.
    side = [[(5, 6, 6)], [(5, 5, 6)], [(5, 4, 6)], [(5, 3, 6)]]
    unseen = Flight(grid, [(5, 3)] * 4, [0] * 4, None, [], [3], False, False, side, ["mover"])
    assert not mover_in_view(unseen, 3, beams=1, max_range=20, window=3)
    assert not mover_in_view(unseen, 3, beams=3, max_range=20, window=3)  # east is 90 degrees off
    assert mover_in_view(unseen, 3, beams=5, max_range=20, window=3)
    # Only the window before the step counts: an old sighting is forgotten.
    late = Flight(grid, [(5, 3)] * 5, [0] * 5, None, [], [4], False, False, [[(3, 3, 4)], *side], ["mover"])
    assert mover_in_view(late, 3, beams=1, max_range=20, window=3)
    assert not mover_in_view(late, 4, beams=1, max_range=20, window=3)


def test_the_crash_is_charged_to_the_mover_that_hit():
    from common import hitter, mover_in_view

    from sb3_adverse.flights import Flight

    grid = np.zeros((7, 7), dtype=bool)
    # The UAV waits at (5, 3) facing north; mover 0 ahead in the beam's view heads away, mover 1 comes from
    # the east (90 degrees off one beam) and enters the UAV's cell in the step that ends at 2.
    movers = [[(2, 3, 0), (5, 5, 6)], [(1, 3, 0), (5, 4, 6)], [(0, 3, 4), (5, 3, 6)]]
    flight = Flight(grid, [(5, 3)] * 3, [0] * 3, None, [], [2], False, False, movers, ["mover"])
    assert hitter(flight, 2, max_speed=3) == 1
    assert mover_in_view(flight, 2, beams=1, max_range=20, window=3)  # some mover was in view...
    assert mover_in_view(flight, 2, beams=1, max_range=20, window=3, mover=0)
    assert not mover_in_view(flight, 2, beams=1, max_range=20, window=3, mover=1)  # ...not the one that hit
    # A forward move at speed 2 into a mover two cells ahead (the UAV stays put): that mover, not one behind
    # a wall further on or beside the way.
    grid[1, 3] = True
    movers = [[(0, 3, 4), (3, 3, 2), (4, 4, 0)], [(0, 3, 4), (3, 4, 2), (3, 4, 0)]]
    into = Flight(grid, [(5, 3)] * 2, [0] * 2, None, [], [1], False, False, movers, ["mover"])
    assert hitter(into, 1, max_speed=3) == 1
    # No mover within the move's reach on its way: none is charged.
    away = Flight(grid, [(5, 3)] * 2, [0] * 2, None, [], [1], False, False, [[(0, 3, 4)]] * 2, ["mover"])
    assert hitter(away, 1, max_speed=3) is None


@pytest.mark.slow
@pytest.mark.parametrize("agent", ["bug_seeker", "map_seeker"])
def test_mover_crashes_quick(tmp_path, agent, assert_claimed, tensorboard_tags):
    out = tmp_path / "mc"
    script = str(ROOT / "benchmarks" / "mover_crashes.py")
    beams = "3" if agent == "bug_seeker" else "7"
    run = [sys.executable, script, "--quick", "--agent", agent, "--beams", beams, "--out", str(out)]
    subprocess.run(run, check=True, cwd=ROOT, capture_output=True)
    assert_claimed(out, ROOT / "benchmarks" / "mover_crashes.py")
    assert {"eval/success_rate", "eval/crashes_per_episode"} <= tensorboard_tags(out / "tensorboard")
    summary = (out / "summary.md").read_text()
    assert "| episodes | success | crashes |" in summary and "| action | learner calls forward |" in summary
    assert summary.startswith("# BugSeeker" if agent == "bug_seeker" else "# MapSeeker")
    assert f"random-map episodes of {beams} beams" in summary
    assert ("MapSeeker's tracks of what it saw move" in summary) == (agent == "map_seeker")
    with open(out / "crashes.csv") as file:
        reader = csv.DictReader(file)
        rows = list(reader)
    assert {"tracks_into_cell", "tracks_into_ahead"} <= set(reader.fieldnames)
    for row in rows:  # a crash the learner foresaw has its risk at or above the threshold (0.5 by default)
        assert (row["tracks_into_cell"] == "-") == (agent == "bug_seeker")
        assert (float(row["risk_of_action"]) >= 0.5) == bool(int(row["foreseen"]))
        assert row["action"] not in row["safe_actions"].split()  # it collided, so the oracle called it unsafe
        assert (row["hitter_seen"] == "-") == (row["cause"] != "mover")
    with open(out / "hazards.csv") as file:
        hazards = list(csv.DictReader(file))
    assert sum(int(h["crashes"]) for h in hazards) == len(rows)
    assert sum(int(h["steps"]) for h in hazards) > 0
    for h in hazards:
        assert int(h["mover_crashes"]) <= int(h["crashes"]) <= int(h["steps"])
        if h["action"] == "forward":  # the oracle steps a copy of the env: a forward move it says collides does
            assert int(h["crashes"]) == (int(h["steps"]) if h["forward_truly"] == "collides" else 0)


def test_every_mover_crash_of_real_flights_finds_its_hitter():
    from common import hitter

    import envs
    from sb3_adverse.flights import fly

    class Random:
        def __init__(self, seed: int) -> None:
            self.rng = np.random.default_rng(seed)

        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            return np.array([self.rng.choice(5, p=[0.6, 0.1, 0.1, 0.1, 0.1])]), None

    kinds = []
    for seed in range(40):
        env = envs.UavGridEnv(randomize_map=True, speed_control=True, movers=8, max_episode_steps=200)
        flight = fly(Random(seed), env, seed=seed)
        for step, cause in zip(flight.collisions, flight.causes):
            if cause == "mover":
                mover = hitter(flight, step, env.config.max_speed)
                assert mover is not None, (seed, step)
                entered = tuple(flight.movers[step][mover][:2]) == tuple(flight.positions[step])
                kinds.append("entered" if entered else "flown into")
    assert {"entered", "flown into"} <= set(kinds)  # both ways a mover hits were met


def test_map_seeker_guesses_about_movers_with_three_beams_or_more():
    from common import map_seeker_settings
    from goal_seeker import map_seeker_memory

    assert [map_seeker_settings(4, 0.0, beams)["mover_suspect"] for beams in (1, 3, 7)] == [0, 2, 2]
    assert [map_seeker_settings(4, 0.0, beams)["mover_turn_unseen"] for beams in (1, 3, 7)] == [False, True, True]
    assert "mover_suspect" not in map_seeker_settings(0, 0.05, 7)
    assert "mover_turn_unseen" not in map_seeker_settings(0, 0.05, 7)
    config = {"presume_gap": 0, "movers": 4, "forget_after": 30, "mover_cost": 10.0, "mover_clearance": 8}
    config |= {"mover_lookahead": 2, "mover_suspect": None}
    assert [map_seeker_memory(config, beams)["mover_suspect"] for beams in (1, 3, 7)] == [0, 2, 2]
    assert [map_seeker_memory(config, beams)["mover_turn_unseen"] for beams in (1, 3, 7)] == [False, True, True]
    config["mover_suspect"] = 1  # given: for every number of beams
    assert [map_seeker_memory(config, beams)["mover_suspect"] for beams in (1, 3, 7)] == [1, 1, 1]
    assert map_seeker_memory(config | {"movers": 0}, 7) == {"presume_gap": 0}
    # A reading's last free cell left unmarked among movers behind noise only, where it does not look again (it
    # looks again behind noise alone), and confirm left to its own agent in goal_seeker.py.
    assert map_seeker_settings(4, 0.05, 7)["free_margin"] == 1 and "confirm" not in map_seeker_settings(4, 0.05, 7)
    assert map_seeker_settings(0, 0.05, 7) == {"confirm": True}
    assert "free_margin" not in map_seeker_settings(4, 0.0, 7) and "free_margin" not in map_seeker_settings(0, 0.05)
    noisy = map_seeker_memory(config | {"sensor_noise": 0.05}, 7)
    assert noisy["free_margin"] == 1 and "confirm" not in noisy
    assert map_seeker_memory(config | {"movers": 0, "sensor_noise": 0.05}, 7) == {"presume_gap": 0}
