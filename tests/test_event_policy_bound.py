"""event_policy_bound.py's table policy (an evaluation tool built from the oracle's labels) and its smoke run."""

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

SCRIPT = Path(__file__).parent.parent / "benchmarks" / "event_policy_bound.py"
sys.path.insert(0, str(SCRIPT.parent))

from event_policy_bound import EventTablePolicy, ReferencePolicy  # noqa: E402


def test_the_table_flies_forward_below_the_threshold_else_the_least_colliding_action_and_falls_back():
    # Events (x1, x2, x3, speed); outcomes per action (forward, left, right).
    events = np.array([[5, 4, 3, 1], [5, 4, 3, 1], [9, 9, 2, 1], [9, 9, 2, 1]])
    outcomes = np.array([[1, 0, 1], [0, 0, 1], [1, 1, 0], [1, 1, 0]], dtype=bool)
    policy = EventTablePolicy(events, outcomes, window=3, threshold=0.6)
    # (5, 4, 3, 1): forward collided in 1 of 2 states, below 0.6; (9, 9, 2, 1): forward always, right never.
    actions, _ = policy.predict(np.array([[5, 4, 3, 1], [9, 9, 2, 1]]))
    assert actions.tolist() == [0, 2]
    policy.threshold = 0.5  # now forward's 0.5 is too much: the least colliding action, left (0.0, before right)
    assert policy.predict(np.array([[5, 4, 3, 1]]))[0].tolist() == [1]
    # Unmet event, met (latest reading, speed): judged by that table; neither met: forward.
    assert policy.predict(np.array([[7, 7, 2, 1], [7, 7, 6, 2]]))[0].tolist() == [2, 0]
    assert (policy.decisions, policy.fallbacks, policy.unknown) == (5, 2, 1)


def test_the_reference_flies_forward_below_the_threshold_else_as_the_learner_escapes():
    import torch as th

    # A stand-in for the fitted network: fixed logits per row (forward, left, right, faster, slower).
    risks = [
        [0.3, 0.1, 0.2, 0.1, 0.1],  # forward below 0.5: forward
        [0.7, 0.01, 0.02, 0.001, 0.001],  # a safe rotation, right, even where a speed change is a little safer
        [0.7, 0.6, 0.6, 0.4, 0.3],  # no safe rotation: the safest speed change predicted safe
        [0.9, 0.95, 0.99, 0.97, 0.96],  # everything predicted to collide: the lowest risk, forward
    ]
    logits = th.logit(th.tensor(risks, dtype=th.float32))
    policy = ReferencePolicy(lambda x: logits[: len(x)], threshold=0.5)
    actions, state = policy.predict(np.zeros((4, 10)), state="kept")
    assert actions.tolist() == [0, 2, 4, 0] and state == "kept"
    policy.threshold = 0.25
    assert policy.predict(np.zeros((1, 10)))[0].tolist() == [2]  # forward's 0.3 is now too much: right's 0.2


def test_in_the_static_world_the_table_of_the_flown_maps_never_collides():
    # There the latest reading and the speed decide a forward move, so a table that has met every event it is
    # asked about (or its (reading, speed)) never flies into a wall: a check of the table against the env's rule.
    from sb3_adverse import sample_states
    from sb3_adverse.flights import evaluate_flights

    world = {"speed_control": True}
    events, outcomes = sample_states(4_000, seed=1, n_maps=2, **world)
    policy = EventTablePolicy(events, outcomes, window=3, threshold=0.5)
    flights = evaluate_flights(policy, n_maps=2, steps=200, seed=1, env_kwargs=world)
    assert policy.unknown == 0 and policy.fallbacks > 0
    assert flights.collisions == 0 and flights.forward > 0


@pytest.mark.slow
def test_quick_run_writes_its_bounds(tmp_path, assert_claimed):
    command = [sys.executable, str(SCRIPT), "--quick", "--jobs", "1", "--out", str(tmp_path)]
    subprocess.run(command, check=True)
    assert_claimed(tmp_path, SCRIPT)
    with open(tmp_path / "bounds.csv") as file:
        rows = list(csv.DictReader(file))
    assert [float(r["threshold"]) for r in rows] == [0.5, 0.2, 0.1, 0.05, 0.02]
    assert all(0 <= float(r["forward_fraction"]) <= 1 and int(r["states"]) == 3_000 for r in rows)
    assert "an evaluation tool" in (tmp_path / "summary.md").read_text()
    assert len(list((tmp_path / "tensorboard").iterdir())) == 1 and not (tmp_path / ".run-in-progress").exists()
    again = subprocess.run(command, capture_output=True, text=True)
    assert again.returncode != 0 and "holds an earlier run" in again.stderr


@pytest.mark.slow
def test_quick_run_of_a_three_beam_world_flies_the_reference(tmp_path):
    command = [sys.executable, str(SCRIPT), "--quick", "--configs", "b3", "--jobs", "1", "--out", str(tmp_path)]
    subprocess.run(command, check=True)
    with open(tmp_path / "bounds.csv") as file:
        rows = list(csv.DictReader(file))
    assert {r["policy"] for r in rows} == {"reference"} and {r["config"] for r in rows} == {"b3"}
    assert all(float(r["fallback_fraction"]) == 0 for r in rows)
