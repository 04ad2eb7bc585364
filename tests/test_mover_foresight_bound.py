"""mover_foresight_bound.py's evaluation tools (the oracle veto, the AUC, the reference's input) and its smoke run."""

import copy
import csv
import itertools
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

SCRIPT = Path(__file__).parent.parent / "benchmarks" / "mover_foresight_bound.py"
sys.path.insert(0, str(SCRIPT.parent))

from mover_foresight_bound import OracleVeto, auc, encode, read_reference, survives  # noqa: E402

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


def test_a_deeper_veto_turns_away_before_the_uav_is_cornered():
    # The same state two steps earlier (step 5 of waiting): every action survives this step and the next, but
    # after a speed change (a wait) no action survives the step after, so only a rotation survives three steps.
    env = envs.UavGridEnv(grid=envs.DEFAULT_MAP, start=(0, 12), movers=8, speed_control=True)
    env.reset(seed=5)
    for _ in range(5):
        env.step(SLOWER)
    before = copy.deepcopy(env)
    assert [survives(env, a, 1) for a in range(5)] == [False, True, True, True, True]
    assert [survives(env, a, 2) for a in range(5)] == [False, True, True, True, True]
    assert [survives(env, a, 3) for a in range(5)] == [False, True, True, False, False]
    deep = OracleVeto(Always(SLOWER), env, depth=3)
    assert deep.predict(np.zeros((1, 4)))[0].tolist() == [LEFT] and (deep.vetoes, deep.cornered) == (1, 0)
    shallow = OracleVeto(Always(SLOWER), env, depth=2)
    assert shallow.predict(np.zeros((1, 4)))[0].tolist() == [SLOWER] and shallow.vetoes == 0
    # Asking moved nothing: the env steps on as its copy taken before does.
    assert all(np.array_equal(a, b) for a, b in zip(env.step(SLOWER)[:2], before.step(SLOWER)[:2]))
    # One wait later the UAV is cornered: no action survives two steps, so the veto keeps what survives one.
    cornered = OracleVeto(Always(SLOWER), env, depth=2)
    assert cornered.predict(np.zeros((1, 4)))[0].tolist() == [SLOWER]
    assert (cornered.vetoes, cornered.cornered, cornered.unavoidable) == (0, 1, 0)
    with pytest.raises(ValueError, match="depth must be >= 1"):
        OracleVeto(Always(SLOWER), env, depth=0)


def test_a_reference_of_another_beam_count_is_refused_by_name(tmp_path):
    import torch as th
    from mover_foresight_bound import network

    th.save({"full": network(10, 5).state_dict(), "beam": network(4, 1).state_dict()}, tmp_path / "reference.pt")
    assert read_reference(tmp_path / "reference.pt", 3)["full"][0].in_features == 5 * 10
    with pytest.raises(SystemExit, match="--reference: .* with --beams 5"):
        read_reference(tmp_path / "reference.pt", 5)
    with pytest.raises(SystemExit, match="--reference: .* does not exist"):
        read_reference(tmp_path / "nope.pt", 3)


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
def test_quick_run_writes_its_tables(tmp_path, assert_claimed):
    command = [sys.executable, str(SCRIPT), "--quick", "--jobs", "1", "--out", str(tmp_path)]
    subprocess.run(command, check=True)
    assert_claimed(tmp_path, SCRIPT)
    with open(tmp_path / "flights.csv") as file:
        flights = list(csv.DictReader(file))
    assert [(r["mode"], r["lookahead"]) for r in flights] == [
        ("seeker", "0"),
        ("shield", "0"),
        ("oracle_veto", "1"),
        ("oracle_veto", "2"),
    ]
    for r in flights:  # whole episodes: a success or crash count over 4 episodes, and a crash ends its episode
        successes = float(r["success_rate"]) * 4
        assert (
            int(r["episodes"]) == 4
            and successes == round(successes)
            and float(r["crashes_per_episode"]) * 4 == int(r["crashes"])
        )
        assert successes + int(r["crashes"]) <= 4
    with open(tmp_path / "classifier.csv") as file:
        assert len(list(csv.DictReader(file))) == 2  # two kinds of action, one threshold
    assert (tmp_path / "reference.pt").is_file() and (tmp_path / "tensorboard").is_dir()
    assert "read the truth" in (tmp_path / "summary.md").read_text()
    assert not (tmp_path / ".run-in-progress").exists()
    again = subprocess.run(command, capture_output=True, text=True)
    assert again.returncode != 0 and "holds an earlier run" in again.stderr
    # An earlier run's reference flies again without a fitting sample; its own folder's file survives --overwrite.
    refly = [*command, "--reference", str(tmp_path / "reference.pt"), "--lookahead", "3", "--overwrite"]
    subprocess.run(refly, check=True)
    with open(tmp_path / "flights.csv") as file:
        assert [r["lookahead"] for r in csv.DictReader(file)] == ["0", "0", "3"]
    assert "an earlier run's sample" in (tmp_path / "summary.md").read_text()


def test_the_samples_hold_the_states_asked_for_whatever_the_jobs():
    from mover_foresight_bound import SAMPLE_PARTS, sample

    settings = {"movers": 4, "beams": 3, "fit_states": 11, "test_states": 7, "map_seed": 20_000, "sample_maps": 2}
    for kind, total in (("fit", 11), ("test", 7)):
        by_jobs = [[sample(kind, j, settings | {"jobs": jobs}) for j in range(SAMPLE_PARTS)] for jobs in (1, 3)]
        assert sum(len(part["events"]) for part in by_jobs[0]) == total  # 11 = 6 + 5: no state lost to rounding
        for one, three in zip(*by_jobs):
            np.testing.assert_array_equal(one["events"], three["events"])
            np.testing.assert_array_equal(one["outcomes"], three["outcomes"])


def test_the_fit_runs_on_its_own_thread_count_whatever_the_jobs_and_restores_the_callers():
    import torch as th
    from mover_foresight_bound import FIT_THREADS, fit

    rng = np.random.default_rng(0)
    events = rng.integers(1, 11, size=(2_000, 10))
    labels = rng.random((2_000, 5)) < 0.2
    callers = th.get_num_threads()
    weights = []
    try:
        for threads in (1, 3):
            th.set_num_threads(threads)
            net = fit(events, labels, epochs=1)
            assert th.get_num_threads() == threads
            weights.append([p.detach().clone() for p in net.parameters()])
    finally:
        th.set_num_threads(callers)
    assert FIT_THREADS == 2  # the recorded runs' count: another would not reproduce their reference.pt
    for one, three in zip(*weights):
        assert th.equal(one, three)
