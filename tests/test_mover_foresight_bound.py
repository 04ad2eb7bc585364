"""mover_foresight_bound.py's evaluation tools (the oracle veto, the AUC, the reference's input) and its smoke run."""

import csv
import itertools
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

SCRIPT = Path(__file__).parent.parent / "benchmarks" / "mover_foresight_bound.py"
sys.path.insert(0, str(SCRIPT.parent))

from mover_foresight_bound import OracleVeto, auc, encode  # noqa: E402

import envs  # noqa: E402
from envs import FORWARD, LEFT, RIGHT, SLOWER  # noqa: E402


class Always:
    """An agent that always asks for ``action``."""

    def __init__(self, action: int) -> None:
        self.action = action

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return np.array([self.action]), state


def facing_a_wall():
    # The UAV on the map's top row heading north (heading 0), out of the map: forward collides, rotations do not.
    env = envs.UavGridEnv(grid=envs.DEFAULT_MAP, start=(0, 12))
    env.reset(seed=0)
    return env


def test_the_oracle_veto_replaces_only_an_action_that_collides_by_the_first_safe_one():
    env = facing_a_wall()
    assert envs.action_outcomes(env).tolist() == [True, False, False]
    veto = OracleVeto(Always(FORWARD), env)
    action, _ = veto.predict(np.zeros((1, 4)))
    assert action.tolist() == [LEFT] and (veto.vetoes, veto.unavoidable) == (1, 0)
    keep = OracleVeto(Always(RIGHT), env)
    assert keep.predict(np.zeros((1, 4)))[0].tolist() == [RIGHT] and keep.vetoes == 0
    # The oracle steps copies: flying the veto's answer does not collide, and the env was not moved by asking.
    _, _, terminated, _, info = env.step(LEFT)
    assert not info["collision"] and not terminated


def test_the_oracle_veto_counts_the_steps_where_every_action_collides():
    # Facing out of the map among 8 movers, waiting in place (slower at speed 1): at step 7 of this seed a mover
    # is about to enter the UAV's cell, whatever it does (found by simulation).
    env = envs.UavGridEnv(grid=envs.DEFAULT_MAP, start=(0, 12), movers=8, speed_control=True)
    env.reset(seed=5)
    for _ in range(7):
        assert not envs.action_outcomes(env).all()
        env.step(SLOWER)
    assert envs.action_outcomes(env).all()
    veto = OracleVeto(Always(FORWARD), env)
    assert veto.predict(np.zeros((1, 4)))[0].tolist() == [FORWARD] and (veto.vetoes, veto.unavoidable) == (0, 1)


def test_auc_is_the_share_of_positive_negative_pairs_ranked_right_ties_half():
    rng = np.random.default_rng(0)
    scores = rng.integers(0, 5, size=40).astype(float)  # many ties
    positive = rng.random(40) < 0.3
    pairs = [
        1.0 if p > n else 0.5 if p == n else 0.0 for p, n in itertools.product(scores[positive], scores[~positive])
    ]
    assert auc(scores, positive) == pytest.approx(np.mean(pairs))
    assert auc(scores, np.zeros(40, dtype=bool)) != auc(scores, np.zeros(40, dtype=bool))  # NaN: one class


def test_the_reference_sees_the_cells_and_whether_each_is_near():
    x = encode(np.array([[1, 5, 4, 2]]))
    assert x.shape == (1, 20)
    assert x[0, :4].tolist() == pytest.approx([0.1, 0.5, 0.4, 0.2])
    # Per cell, indicators of 1, 2, 3, 4.
    assert x[0, 4:].reshape(4, 4).tolist() == [[1, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 1], [0, 1, 0, 0]]


@pytest.mark.slow
def test_quick_run_writes_its_tables(tmp_path):
    command = [sys.executable, str(SCRIPT), "--quick", "--jobs", "1", "--out", str(tmp_path)]
    subprocess.run(command, check=True)
    with open(tmp_path / "flights.csv") as file:
        flights = list(csv.DictReader(file))
    assert [r["mode"] for r in flights] == ["seeker", "shield", "oracle_veto"]
    assert all(int(r["episodes"]) == 4 and 0 <= float(r["success_rate"]) <= 1 for r in flights)
    with open(tmp_path / "classifier.csv") as file:
        assert len(list(csv.DictReader(file))) == 2  # two kinds of action, one threshold
    assert (tmp_path / "reference.pt").is_file() and (tmp_path / "tensorboard").is_dir()
    assert "read the truth" in (tmp_path / "summary.md").read_text()
    assert not (tmp_path / ".run-in-progress").exists()
    again = subprocess.run(command, capture_output=True, text=True)
    assert again.returncode != 0 and "holds an earlier run" in again.stderr
