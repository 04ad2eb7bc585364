"""training_crashes.py: the sorting of a learner's training crashes reads the learner without steering it."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

SCRIPT = Path(__file__).parent.parent / "benchmarks" / "training_crashes.py"


@pytest.fixture(scope="module")
def training_crashes():
    sys.path.insert(0, str(SCRIPT.parent))  # as test_dynamic.py: the script imports its neighbours when it runs
    import training_crashes

    return training_crashes


def test_every_crash_is_sorted_and_the_oracle_does_not_steer_the_learner(training_crashes, tmp_path):
    from common import make_model
    from dynamic import method_hyperparams, world
    from stable_baselines3.common.monitor import Monitor

    import envs

    settings = {"steps": 1_000, "movers": 4, "quick": True, "out": str(tmp_path), "learner_hyperparams": {}}
    model, rows = training_crashes.learn_sorted("b1", 0, settings)
    assert len(rows) == model.num_crashes > 0
    assert {r["kind"] for r in rows} <= set(training_crashes.KINDS)
    assert all((r["action"] != 0) == (r["kind"] == "in_place") for r in rows)
    assert all(r["cause"] == "mover" for r in rows if r["kind"] == "in_place")  # in place, only a mover hits
    # The same learner as dynamic.py's, without the evaluation wrapper: the same crashes and weights.
    env = Monitor(envs.UavGridEnv(map_seed=0, max_episode_steps=1000, **world("adverse", "b1", 4)))
    plain = make_model("adverse", env, 0, method_hyperparams("adverse", settings), quick=True).learn(1_000)
    assert plain.num_crashes == model.num_crashes and plain.num_collision_events == model.num_collision_events
    for name, value in plain.get_parameters()["policy"].items():
        np.testing.assert_array_equal(value.numpy(), model.get_parameters()["policy"][name].numpy())


def test_an_unknown_world_names_the_option(tmp_path):
    command = [sys.executable, str(SCRIPT), "--configs", "b2", "--out", str(tmp_path / "out")]
    result = subprocess.run(command, capture_output=True, text=True)
    assert result.returncode != 0 and "--configs: invalid choice: 'b2' (choose from " in result.stderr
    # argparse lists dynamic.CONFIGS (quoted or not, by Python version)
    assert all(name in result.stderr.rsplit("choose from", 1)[1] for name in ("b1", "b1_noise", "b3", "b3_noise"))
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_quick_run(tmp_path, assert_claimed):
    import csv

    command = [
        sys.executable,
        str(SCRIPT),
        "--quick",
        "--learner-hyperparams",
        "test_decay:0.5",
        "--out",
        str(tmp_path),
    ]
    subprocess.run(command, check=True, capture_output=True)
    assert_claimed(tmp_path, SCRIPT)
    with open(tmp_path / "runs.csv") as file:
        (run,) = list(csv.DictReader(file))
    with open(tmp_path / "crashes.csv") as file:
        crashes = list(csv.DictReader(file))
    assert (
        int(run["crashes"])
        == len(crashes)
        == sum(int(run[kind]) for kind in ("first_flight", "test_predicted", "retest", "predicted_safe", "in_place"))
    )
    assert int(run["mover"]) == sum(row["cause"] == "mover" for row in crashes)
    summary = (tmp_path / "summary.md").read_text()
    assert "| b1 | " in summary and '`--learner-hyperparams` {"test_decay": 0.5}' in summary
    assert any((tmp_path / "tensorboard").iterdir())


def test_a_run_without_crashes_writes_a_crash_table_of_its_header_alone(tmp_path):
    out = tmp_path / "out"
    command = [sys.executable, str(SCRIPT), "--quick", "--steps", "3", "--out", str(out)]
    subprocess.run(command, check=True, capture_output=True)
    assert (out / "crashes.csv").read_text().splitlines() == ["config,seed,timestep,kind,cause,action,avoidable,event"]
