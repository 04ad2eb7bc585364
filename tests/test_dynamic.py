"""The dynamic-world benchmark's smoke run (slow: about a minute): every method in every world, tiny budget."""

import csv
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).parent.parent / "benchmarks" / "dynamic.py"
METHODS = ["AdverseEventLearner", "AdverseEventLearner-window1", "PPO", "RecurrentPPO", "DQN", "oracle", "random"]
CONFIGS = ["b1", "b1_noise", "b3", "b3_noise"]


def test_a_later_runs_from_directory_replaces_the_same_run_of_an_earlier_one():
    sys.path.insert(0, str(SCRIPT.parent))
    from dynamic import merge_runs

    old = [
        {"method": "adverse", "config": "b3", "seed": 1, "x": 1},
        {"method": "ppo", "config": "b3", "seed": 1, "x": 2},
    ]
    new = [
        {"method": "adverse", "config": "b3", "seed": 1, "x": 3},
        {"method": "adverse", "config": "b1", "seed": 1, "x": 4},
    ]
    assert [r["x"] for r in merge_runs([old, new])] == [3, 2, 4]
    assert [r["x"] for r in merge_runs([new, old])] == [1, 4, 2]


@pytest.mark.slow
def test_quick_run_of_every_method_and_world(tmp_path, assert_claimed, tensorboard_tags):
    command = [sys.executable, str(SCRIPT), "--quick", "--jobs", "2", "--out", str(tmp_path)]
    subprocess.run(command, check=True)
    assert_claimed(tmp_path, SCRIPT)
    with open(tmp_path / "summary.csv") as file:
        rows = list(csv.DictReader(file))
    assert [(row["config"], row["method"]) for row in rows] == [(c, m) for c in CONFIGS for m in METHODS]
    with open(tmp_path / "runs.csv") as file:
        runs = list(csv.DictReader(file))
    for run in runs:
        if run["method"] == "oracle":
            assert float(run["excess_collisions_per_1000_steps"]) == 0.0  # the ceiling is its own reference
        if run["method"].startswith("AdverseEventLearner"):
            # The best classifier of the event, fitted on the very states scored, is no worse than the learner.
            assert float(run["all_best_balanced_error"]) <= float(run["all_balanced_error"]) + 1e-12
            assert run["flight_band_states"] != "" and "flight_band_cross_fitted_best" in run
    for name in ("summary.md", "excess_collisions.png", "band_error.png"):
        assert (tmp_path / name).stat().st_size > 0
    assert len(list((tmp_path / "tensorboard").iterdir())) == len(CONFIGS) * len(METHODS)
    assert not (tmp_path / ".run-in-progress").exists()
    again = subprocess.run(command, capture_output=True, text=True)
    assert again.returncode != 0 and "holds an earlier run (summary.md" in again.stderr
    # The band's references from the same states (--quick's 200 states on 2 maps); the script checks that its
    # redrawn in-sample figure is the one dynamic.py recorded, and stops if not.
    reference = SCRIPT.parent / "event_reference.py"
    out = tmp_path / "reference"
    check = [sys.executable, str(reference), "--runs", str(tmp_path / "runs.csv"), "--states", "200"]
    subprocess.run([*check, "--eval-maps", "2", "--out", str(out)], check=True)
    assert_claimed(out, reference)
    with open(out / "references.csv") as file:
        measured = {  # a quick run's 200 states may hold no band state: NaN, not logged
            f"eval/{r['config']}/{key}"
            for r in csv.DictReader(file)
            for key in ("in_sample_best", "cross_fitted_best", "learner_band_error")
            if r[key] not in ("", "nan")
        }
    assert tensorboard_tags(out / "tensorboard") == measured
    with open(out / "references.csv") as file:
        rows = list(csv.DictReader(file))
    assert sorted(row["config"] for row in rows) == sorted(CONFIGS)
    wrong = subprocess.run([*check, "--eval-maps", "3", "--out", str(tmp_path / "r2")], capture_output=True, text=True)
    assert wrong.returncode != 0 and "not the same states" in wrong.stderr


@pytest.mark.slow
def test_runs_from_an_earlier_run_are_summarised_and_not_run_again(tmp_path):
    first, second = tmp_path / "first", tmp_path / "second"
    base = [sys.executable, str(SCRIPT), "--quick", "--jobs", "1", "--configs", "b1"]
    subprocess.run([*base, "--methods", "oracle", "random", "--out", str(first)], check=True)
    with open(first / "runs.csv") as file:
        earlier = {row["method"]: row for row in csv.DictReader(file)}
    subprocess.run([*base, "--methods", "oracle", "dqn", "--out", str(second), "--runs-from", str(first)], check=True)
    with open(second / "runs.csv") as file:
        runs = {row["method"]: row for row in csv.DictReader(file)}
    assert sorted(runs) == ["DQN", "oracle", "random"]
    # The oracle's run was read, not flown again; the excess is computed over every run.
    assert runs["oracle"]["wall_s"] == earlier["oracle"]["wall_s"]
    assert float(runs["random"]["excess_collisions_per_1000_steps"]) == float(
        earlier["random"]["excess_collisions_per_1000_steps"]
    )
    assert "| b1 | DQN |" in (second / "summary.md").read_text()
    missing = subprocess.run(
        [*base, "--out", str(tmp_path / "third"), "--runs-from", str(tmp_path / "none")], capture_output=True, text=True
    )
    assert missing.returncode != 0 and "--runs-from" in missing.stderr


@pytest.mark.slow
def test_a_grid_stopped_half_way_keeps_the_runs_it_finished(tmp_path):
    import json
    import time

    stopped, resumed = tmp_path / "stopped", tmp_path / "resumed"
    base = [sys.executable, str(SCRIPT), "--quick", "--jobs", "1", "--configs", "b1", "--methods", "random", "dqn"]
    process = subprocess.Popen([*base, "--out", str(stopped)])
    partial = stopped / "runs.partial.jsonl"
    deadline = time.monotonic() + 120
    while not (partial.exists() and partial.read_text().count("\n") >= 1) and time.monotonic() < deadline:
        time.sleep(0.05)
    process.kill()  # as a session that is stopped mid-grid: no runs.csv, no summary
    process.wait()
    assert not (stopped / "runs.csv").exists()
    finished = [json.loads(line) for line in partial.read_text().splitlines()]
    assert [r["method"] for r in finished] == ["random"]
    (stopped / ".run-in-progress").unlink()  # the killed run's claim, as the error tells the user to do
    again = subprocess.run([*base, "--out", str(stopped)], capture_output=True, text=True)
    assert again.returncode != 0 and "runs.partial.jsonl); pass --overwrite" in again.stderr
    assert partial.read_text().count("\n") == 1  # what it measured is not replaced without --overwrite
    subprocess.run([*base, "--out", str(resumed), "--runs-from", str(stopped)], check=True)
    with open(resumed / "runs.csv") as file:
        runs = {row["method"]: row for row in csv.DictReader(file)}
    assert sorted(runs) == ["DQN", "random"]
    assert float(runs["random"]["wall_s"]) == finished[0]["wall_s"]  # read, not run again
    assert not (resumed / "runs.partial.jsonl").exists()  # a finished grid leaves runs.csv alone


def test_learner_hyperparams_reach_both_learners_and_only_them():
    sys.path.insert(0, str(SCRIPT.parent))
    from common import MOVING_LEARNER, make_model
    from dynamic import HYPERPARAMS, method_hyperparams, parser

    import envs

    pairs = ["forward_term_weight:1.0", "train_epochs:3", "policy_kwargs:{'beam_model': 'joint'}", "train_epochs:4"]
    extra = parser.parse_args(["--learner-hyperparams", *pairs]).learner_hyperparams
    assert extra == {"forward_term_weight": 1.0, "train_epochs": 4, "policy_kwargs": {"beam_model": "joint"}}
    assert parser.parse_args([]).learner_hyperparams == {}
    settings = {"learner_hyperparams": {"forward_term_weight": 0.5}}
    for method in ("adverse", "adverse_window1"):
        assert method_hyperparams(method, settings) == {**MOVING_LEARNER, "forward_term_weight": 0.5}
    assert method_hyperparams("ppo", settings) == HYPERPARAMS["ppo"]
    env = envs.UavGridEnv(beams=3, movers=1, speed_control=True)
    model = make_model("adverse", env, 0, method_hyperparams("adverse", settings), quick=False)
    assert model.forward_term_weight == 0.5 and model.random_action_probs == MOVING_LEARNER["random_action_probs"]


@pytest.mark.parametrize(
    "pair, message",
    [
        ("forward_term_weight=1", "'forward_term_weight=1' is not KEY:VALUE with KEY one of AdverseEventLearner's"),
        ("no_such_argument:1", "'no_such_argument:1' is not KEY:VALUE"),
        ("seed:3", "'seed:3' is not KEY:VALUE"),  # the benchmark's own
        ("forward_term_weight:one", "the value of 'forward_term_weight', 'one', is not a Python literal"),
    ],
)
def test_bad_learner_hyperparams_name_the_option(pair, message, capsys):
    sys.path.insert(0, str(SCRIPT.parent))
    from dynamic import parser

    with pytest.raises(SystemExit) as error:
        parser.parse_args(["--learner-hyperparams", "train_epochs:3", pair])
    assert error.value.code == 2  # argparse's usage error, before the script does anything
    stderr = capsys.readouterr().err
    assert f"argument --learner-hyperparams: {message}" in stderr
    if "KEY:VALUE" in message:
        assert "forward_term_weight, " in stderr and "seed," not in stderr  # the allowed keys are listed


@pytest.mark.parametrize("script", ["dynamic.py", "training_crashes.py", "goal_seeker.py", "shielded_navigation.py"])
def test_a_bad_learner_hyperparam_is_refused_before_the_results_dir_is_claimed(tmp_path, script):
    # Refused after the claim, it would leave the marker that makes every later run into --out refuse too.
    out = tmp_path / "out"
    run = [sys.executable, str(SCRIPT.parent / script), "--quick", "--learner-hyperparams", "seed:3", "--out", str(out)]
    refused = subprocess.run(run, capture_output=True, text=True)
    assert refused.returncode != 0
    assert "--learner-hyperparams: 'seed:3' is not KEY:VALUE" in refused.stderr
    assert not out.exists()


def test_a_summary_never_mixes_learner_runs_of_two_settings():
    sys.path.insert(0, str(SCRIPT.parent))
    from dynamic import check_one_setting, describe_hyperparams

    weighted = describe_hyperparams({"forward_term_weight": 1.0})
    before = [{"method": "adverse", "config": "b3", "seed": 1}, {"method": "ppo", "config": "b3", "seed": 1}]
    check_one_setting(before, "", [("adverse_window1", "b3", 1)])  # recorded before the option: no settings
    check_one_setting(before, weighted, [("dqn", "b3", 2)])  # no learner run added
    with pytest.raises(SystemExit, match=r"different settings \('\(none\)', '\{\"forward_term_weight\": 1.0\}'\)"):
        check_one_setting(before, weighted, [("adverse", "b3", 2)])
    mixed = [*before, {"method": "adverse_window1", "config": "b3", "seed": 1, "learner_hyperparams": weighted}]
    with pytest.raises(SystemExit, match="summarise each setting in its own --out"):
        check_one_setting(mixed, "", [])


@pytest.mark.slow
def test_learner_hyperparams_are_recorded_and_not_mixed_on_runs_from(tmp_path):
    first = tmp_path / "first"
    base = [sys.executable, str(SCRIPT), "--quick", "--jobs", "1", "--configs", "b3"]
    weighted = ["--learner-hyperparams", "forward_term_weight:1.0"]
    subprocess.run([*base, "--methods", "adverse", *weighted, "--out", str(first)], check=True)
    with open(first / "runs.csv") as file:
        (run,) = list(csv.DictReader(file))
    assert run["learner_hyperparams"] == '{"forward_term_weight": 1.0}'
    assert 'Learners with `--learner-hyperparams` {"forward_term_weight": 1.0}' in (first / "summary.md").read_text()
    mixed = [*base, "--methods", "adverse_window1", "--runs-from", str(first), "--out", str(tmp_path / "mixed")]
    refused = subprocess.run(mixed, capture_output=True, text=True)
    assert refused.returncode != 0 and "summarise each setting in its own --out" in refused.stderr
    assert not (tmp_path / "mixed" / "runs.partial.jsonl").exists()  # refused before any run


def test_a_summary_of_runs_without_their_references_says_so():
    sys.path.insert(0, str(SCRIPT.parent))
    from dynamic import summary_cells, target_check

    window1 = [
        {
            "method": "adverse_window1",
            "config": "b3",
            "seed": s,
            "train_crashes": c,
            "excess_collisions_per_1000_steps": None,
        }
        for s, c in ((1, 10), (2, 20))
    ]
    cells = summary_cells(window1)
    assert cells["train_crashes"] == "15.0 +- 5.0"
    assert cells["excess_collisions_per_1000_steps"] == "-"  # no oracle among the runs: no excess, not "never"
    assert target_check(window1, ["b3"]) == [
        "**b3**: no target can be checked from these runs (they compare the learner with the window-1 learner "
        "and the RL baselines, and the excess needs the oracle's runs; `--runs-from` adds earlier runs)."
    ]
    learner = [{**r, "method": "adverse", "excess_collisions_per_1000_steps": 1.0} for r in window1]
    ppo = [{**r, "method": "ppo", "train_crashes": 100, "excess_collisions_per_1000_steps": 2.0} for r in window1]
    assert target_check(learner + ppo, ["b3"]) == [
        "**b3**: excess collisions per 1000 steps 1.00 vs PPO's 2.00 (target <= 1/5); training crashes 15.0 vs "
        "PPO's 100.0 (target <= 1/5)."
    ]
    # A sample without band states (a --quick run's) has no band error: no "nan vs nan" line about it.
    no_band = {"band_balanced_error": float("nan"), "band_best_balanced_error": float("nan")}
    both = [{**r, **no_band} for r in learner] + [{**r, **no_band} for r in window1]
    assert target_check(both + ppo, ["b3"]) == target_check(learner + ppo, ["b3"])


def test_runs_of_another_budget_or_world_are_refused_by_the_option_that_differs(tmp_path):
    sys.path.insert(0, str(SCRIPT.parent))
    from dynamic import RUN_SETTINGS, check_same_settings, read_runs, recorded_settings, runs_in_csv

    # The reporting runs were recorded before each run kept its settings: their summary.md's heading gives them.
    recorded = SCRIPT.parent.parent / "results" / "dynamic"
    ours = {"movers": 4, "steps": 50_000, "eval_maps": 10, "eval_steps": 1000, "states": 50_000}
    assert recorded_settings(recorded) == ours
    runs = runs_in_csv(recorded / "runs.csv", "--runs")
    assert len(runs) == 140 and all({key: r[key] for key in RUN_SETTINGS} == ours for r in runs)
    check_same_settings(runs, ours, "--runs-from x")
    with pytest.raises(SystemExit, match=r"--eval-steps: --runs x holds runs made with --eval-steps 1,000, this run "):
        check_same_settings(runs, {**ours, "eval_steps": 50}, "--runs x")
    check_same_settings(runs, {**ours, "steps": 600}, "--runs x", keys=("movers", "eval_steps"))  # steps unchecked
    # A run that records its settings is checked by them; one that records none (a stopped run's old lines) is not.
    partial = tmp_path / "stopped"
    partial.mkdir()
    (partial / "runs.partial.jsonl").write_text('{"method": "random", "config": "b1", "seed": 1, "steps": 600}\n')
    assert recorded_settings(partial) == {}
    with pytest.raises(
        SystemExit, match="--steps: --runs-from .* holds runs made with --steps 600, this run has 50,000"
    ):
        check_same_settings(read_runs(partial), ours, f"--runs-from {partial}")
    check_same_settings([{"method": "random", "config": "b1", "seed": 1}], ours, "--runs-from y")
