"""training_crash_bound.py (an evaluation tool built from the oracle's labels) and dynamic.py's flight of the
training map it shares with the oracle and random flight."""

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

SCRIPT = Path(__file__).parent.parent / "benchmarks" / "training_crash_bound.py"
sys.path.insert(0, str(SCRIPT.parent))

from dynamic import fly_training_map  # noqa: E402


class Always:
    def __init__(self, action: int) -> None:
        self.action = action

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return np.full(len(obs), self.action), state


def test_the_training_flight_counts_the_crashes_a_single_env_meets_on_the_same_map():
    # Always forward in the static world: each episode flies straight from the map's start into a wall. The same
    # flight, step by step, in a single UavGridEnv of the same map and seed is the independent count.
    import envs

    world = {"speed_control": True}
    crashes, movers, forward, agent = fly_training_map(lambda vec: Always(0), 3, 400, world)
    env = envs.UavGridEnv(map_seed=3, max_episode_steps=1000, **world)
    env.reset(seed=3)
    expected = 0
    for _ in range(400):
        _, _, terminated, truncated, info = env.step(0)
        expected += bool(info["collision"])
        if terminated or truncated:
            env.reset()
    assert crashes == expected > 0 and movers == 0 and forward == 400 and isinstance(agent, Always)
    # Rotating in place never meets a wall and never flies forward.
    assert fly_training_map(lambda vec: Always(2), 3, 400, world)[:3] == (0, 0, 0)


def test_the_training_flight_tells_the_movers_hits_from_the_obstacles():
    # Among movers, a UAV that only rotates in place is hit by movers alone; counted against a single env's causes.
    import envs

    world = {"speed_control": True, "movers": 4}
    flight = fly_training_map(lambda vec: Always(1), 2, 3_000, world)
    env = envs.UavGridEnv(map_seed=2, max_episode_steps=1000, **world)
    env.reset(seed=2)
    causes = []
    for _ in range(3_000):
        _, _, terminated, truncated, info = env.step(1)
        if info["collision"]:
            causes.append(info["collision_cause"])
        if terminated or truncated:
            env.reset()
    assert flight.crashes == flight.mover_crashes == len(causes) > 0 and set(causes) == {"mover"}


def test_the_states_are_sampled_on_the_training_map():
    # The bound fits its policy on sample_states(n_maps=1, map_seed=seed): that must be the map the training
    # flight (and dynamic.py's learners) fly, UavGridVecEnv(1, map_seed=seed).
    import envs
    from sb3_adverse.flights import held_out_maps

    world = {"speed_control": True, "movers": 4}
    for seed in (1, 5):
        training = envs.UavGridVecEnv(1, map_seed=seed, max_episode_steps=1000, **world)
        training.seed(seed)
        training.reset()
        sampled, _ = held_out_maps(1, seed, np.random.default_rng(0), world)
        assert np.array_equal(training.get_attr("grid")[0], sampled.get_attr("grid")[0])


@pytest.mark.slow
def test_quick_run_writes_its_bounds(tmp_path, assert_claimed):
    command = [sys.executable, str(SCRIPT), "--quick", "--jobs", "1", "--out", str(tmp_path)]
    subprocess.run(command, check=True)
    assert_claimed(tmp_path, SCRIPT)
    with open(tmp_path / "bounds.csv") as file:
        rows = list(csv.DictReader(file))
    assert [float(r["threshold"]) for r in rows] == [0.5, 0.2, 0.1, 0.05, 0.02]
    assert all(r["policy"] == "table" and int(r["states"]) == 3_000 for r in rows)
    assert all(
        0 <= float(r["forward_fraction"]) <= 1 and 0 <= int(r["mover_crashes"]) <= int(r["train_crashes"]) for r in rows
    )
    assert "an evaluation tool" in (tmp_path / "summary.md").read_text()
    assert len(list((tmp_path / "tensorboard").iterdir())) == 1 and not (tmp_path / ".run-in-progress").exists()
    again = subprocess.run(command, capture_output=True, text=True)
    assert again.returncode != 0 and "holds an earlier run" in again.stderr


@pytest.mark.parametrize(
    "script, option, value",
    [
        ("training_crash_bound.py", "--movers", "2"),
        ("training_crash_bound.py", "--steps", "600"),
        ("event_policy_bound.py", "--movers", "2"),
        ("event_policy_bound.py", "--eval-maps", "3"),
    ],
)
def test_a_bound_beside_dynamic_runs_of_another_setting_is_refused_before_any_work(tmp_path, script, option, value):
    runs = SCRIPT.parent.parent / "results" / "dynamic" / "runs.csv"  # 4 movers, 50,000 steps, 10 maps x 1000
    out = tmp_path / "out"
    command = [sys.executable, str(SCRIPT.parent / script), "--runs", str(runs), option, value, "--out", str(out)]
    refused = subprocess.run(command, capture_output=True, text=True)
    assert refused.returncode != 0
    assert f"{option}: --runs {runs} holds runs made with {option} " in refused.stderr
    assert f"this run has {value}; give the same {option}" in refused.stderr
    assert not out.exists()
