"""retraining_cost.py: the two ways of retraining are timed from one state, which the timing leaves as it was."""

import csv
import subprocess
import sys
from pathlib import Path

import pytest
import torch as th

SCRIPT = Path(__file__).parent.parent / "benchmarks" / "retraining_cost.py"


@pytest.fixture(scope="module")
def retraining_cost():
    sys.path.insert(0, str(SCRIPT.parent))  # as test_dynamic.py: the script imports its neighbours when it runs
    import retraining_cost

    return retraining_cost


def test_timing_restores_the_model_and_both_ways_train_alike(retraining_cost):
    from common import learn_goal_learner

    model = learn_goal_learner(0, 1_000, beams=3, movers=4, quick=True)
    policy = model.policy
    before = {k: v.clone() for k, v in policy.state_dict().items()}
    moments = [s["exp_avg"].clone() for s in policy.optimizer.state.values()]
    _, once = retraining_cost.timed_retraining(model, None, 2)
    _, again = retraining_cost.timed_retraining(model, None, 1)
    _, every = retraining_cost.timed_retraining(model, retraining_cost.every_row, 1)
    assert "distinct_sequences" not in policy.__dict__  # the policy's own method is back
    assert all(th.equal(v, policy.state_dict()[k]) for k, v in before.items())
    assert all(th.equal(m, s["exp_avg"]) for m, s in zip(moments, policy.optimizer.state.values()))
    assert all(th.equal(v, again[k]) for k, v in once.items())  # from one state, one result
    assert not all(th.equal(v, before[k]) for k, v in once.items())  # and it did train
    rows = th.as_tensor(model.memory.pairs()[0])
    weight_gap, risk_gap, flips = retraining_cost.differences(model, rows, once, every)
    assert flips == 0 and risk_gap < 1e-4 and weight_gap < 1e-4  # a few epochs: rounding only
    policy.load_state_dict(before)


@pytest.mark.slow
def test_quick_run(tmp_path, assert_claimed):
    command = [sys.executable, str(SCRIPT), "--quick", "--cpu", "-1", "--out", str(tmp_path)]
    subprocess.run(command, check=True, capture_output=True, text=True)
    assert_claimed(tmp_path, SCRIPT)
    with open(tmp_path / "runs.csv") as file:
        runs = list(csv.DictReader(file))
    assert [r["world"] for r in runs] == ["b1", "b3", "b3_noise"]
    assert all(int(r["lstm_sequences_distinct"]) < int(r["lstm_sequences_every_row"]) for r in runs)
    assert all(int(r["verdicts_differing"]) == 0 for r in runs)
    assert "LSTM sequences per epoch" in (tmp_path / "summary.md").read_text()
    assert (tmp_path / "tensorboard").is_dir()
