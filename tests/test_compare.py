"""The comparison benchmark's smoke run (slow: about 45 s), and the same grid on a local Ray instance."""

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

SCRIPT = Path(__file__).parent.parent / "benchmarks" / "compare.py"
# The benchmarks' helpers, imported once from their folder; each test then imports the names it uses.
sys.path.insert(0, str(SCRIPT.parent))
try:
    import common  # noqa: F401
    import compare  # noqa: F401
finally:
    sys.path.remove(str(SCRIPT.parent))
METHODS = [
    "AdverseEventLearner",
    "AdverseEventLearner-thesis",
    "DQN",
    "PPO",
    "RecurrentPPO",
    "QR-DQN",
    "oracle",
    "random",
]


@pytest.mark.slow
def test_quick_run_of_every_method(tmp_path, assert_claimed):
    command = [sys.executable, str(SCRIPT), "--quick", "--jobs", "2", "--out", str(tmp_path)]
    subprocess.run(command, check=True)
    assert_claimed(tmp_path, SCRIPT)
    with open(tmp_path / "summary.csv") as file:
        rows = list(csv.DictReader(file))
    assert [row["method"] for row in rows] == METHODS
    summary = (tmp_path / "summary.md").read_text()
    assert "| oracle | 0.0 +- 0.0 | 0.000 +- 0.000 |" in summary  # the ceiling never crashes
    for name in ("evaluations.csv", "runs.csv", "train_crashes.png", "collisions_per_1000_steps.png"):
        assert (tmp_path / name).stat().st_size > 0
    # The dashboard: one run per method (one colour each), no run named "." beside them; every seed's run apart.
    assert sorted(p.name for p in (tmp_path / "tensorboard").iterdir()) == sorted(m for m in METHODS if m != "random")
    assert not list((tmp_path / "tensorboard").glob("events.*"))
    assert sorted(p.name for p in (tmp_path / "tensorboard_seeds").iterdir()) == sorted(f"{m}_seed0" for m in METHODS)
    assert not (tmp_path / ".run-in-progress").exists()
    again = subprocess.run(command, capture_output=True, text=True)
    assert again.returncode != 0 and "holds an earlier run (summary.md" in again.stderr


def test_a_results_folder_is_claimed_exclusively(tmp_path):
    from common import claim_results_dir, release_results_dir

    out = tmp_path / "out"
    claim_results_dir(out, overwrite=False)
    with pytest.raises(SystemExit, match="being written by another run"):
        claim_results_dir(out, overwrite=True)  # a run started at the same time, even with --overwrite
    (out / "summary.md").write_text("earlier")
    release_results_dir(out)
    with pytest.raises(SystemExit, match="holds an earlier run"):
        claim_results_dir(out, overwrite=False)
    assert (out / "summary.md").read_text() == "earlier" and not (out / ".run-in-progress").exists()
    claim_results_dir(out, overwrite=True)
    assert not (out / "summary.md").exists() and (out / ".earlier-run" / "summary.md").read_text() == "earlier"


def test_overwrite_keeps_the_earlier_run_until_the_new_one_finishes_and_never_replaces_a_read_only_file(tmp_path):
    from common import EARLIER_RUN, claim_results_dir, release_results_dir

    out = tmp_path / "out"
    out.mkdir()
    (out / "summary.md").write_text("first")
    (out / "summary.md").chmod(0o640)
    (out / "PLAN.md").write_text("the user's")  # not a result: never moved
    # A run that fails (or is stopped) leaves the earlier results aside, and the next run asks for them back.
    with pytest.raises(RuntimeError, match="failed"):
        claim_results_dir(out, overwrite=True)
        try:
            (out / "summary.md").write_text("half")
            raise RuntimeError("failed")
        finally:
            release_results_dir(out)
    assert (out / EARLIER_RUN / "summary.md").read_text() == "first"
    with pytest.raises(SystemExit, match="holds the results a run that did not finish was to replace"):
        claim_results_dir(out, overwrite=True)
    (out / EARLIER_RUN / "summary.md").replace(out / "summary.md")
    (out / EARLIER_RUN).rmdir()
    # A run that finishes replaces them, and the file keeps the user's mode.
    claim_results_dir(out, overwrite=True)
    try:
        (out / "summary.md").write_text("second")
    finally:
        release_results_dir(out)
    assert (out / "summary.md").read_text() == "second" and (out / "summary.md").stat().st_mode & 0o777 == 0o640
    assert sorted(p.name for p in out.iterdir()) == ["PLAN.md", "summary.md"]
    # A read-only result is never replaced, even with --overwrite: refused before anything moves. A read-only
    # file of the user's, which the run does not write, refuses nothing.
    (out / "PLAN.md").chmod(0o444)
    claim_results_dir(out, overwrite=True)
    release_results_dir(out)
    (out / "tensorboard" / "run").mkdir(parents=True)
    (out / "tensorboard" / "run" / "events").write_text("earlier")
    (out / "tensorboard" / "run" / "events").chmod(0o444)
    with pytest.raises(
        SystemExit, match=r"events is read-only; the earlier run is not replaced, even with --overwrite"
    ):
        claim_results_dir(out, overwrite=True)
    (out / "tensorboard" / "run" / "events").chmod(0o644)
    (out / "tensorboard" / "run").chmod(0o555)  # its entries could not be removed at the end
    with pytest.raises(SystemExit, match=r"run is read-only; the earlier run is not replaced, even with --overwrite"):
        claim_results_dir(out, overwrite=True)
    (out / "tensorboard" / "run").chmod(0o755)
    (out / "summary.md").write_text("third")
    (out / "summary.md").chmod(0o444)
    with pytest.raises(SystemExit, match=r"summary.md is read-only; the earlier run is not replaced"):
        claim_results_dir(out, overwrite=True)
    assert sorted(p.name for p in out.iterdir()) == ["PLAN.md", "summary.md", "tensorboard"]


def test_a_results_folder_that_is_a_file_is_named(tmp_path):
    from common import claim_results_dir

    (tmp_path / "afile").write_text("mine")
    with pytest.raises(SystemExit, match=r"--out: .*afile is a file; name the folder for the results"):
        claim_results_dir(tmp_path / "afile", overwrite=True)
    with pytest.raises(SystemExit, match=r"--out: .*afile/sub lies in .*afile, which is a file"):
        claim_results_dir(tmp_path / "afile" / "sub", overwrite=True)
    assert (tmp_path / "afile").read_text() == "mine"


def test_the_tables_are_written_with_their_header_and_the_summary_is_printed(tmp_path, capsys):
    from common import write_csv, write_summary

    write_csv(tmp_path / "a.csv", [{"seed": 1, "x": 0.5}, {"seed": 2, "x": 1.5}])
    with open(tmp_path / "a.csv") as file:
        assert list(csv.DictReader(file)) == [{"seed": "1", "x": "0.5"}, {"seed": "2", "x": "1.5"}]
    write_csv(tmp_path / "none.csv", [], ["seed", "cause"])  # no crashes: the header alone
    assert (tmp_path / "none.csv").read_text().splitlines() == ["seed,cause"]
    write_summary(tmp_path, ["# Title", "", "| a |"])
    written = (tmp_path / "summary.md").read_text()
    assert capsys.readouterr().out == written
    *table, blank, where, end = written.split("\n")
    assert table == ["# Title", "", "| a |"] and blank == end == ""
    # Where it was measured: the libraries' versions, as installed.
    from importlib.metadata import version

    assert where.startswith("Measured on: ") and f"torch {version('torch')}, numpy {np.__version__}" in where
    import torch as th

    assert f"torch's {th.backends.cpu.get_cpu_capability()} kernels" in where


def test_a_quick_run_shrinks_every_method_and_a_full_one_keeps_its_settings():
    from common import BASELINE_HYPERPARAMS, QUICK_TRAIN_EPOCHS, learn_goal_learner, make_model

    import envs

    env = envs.UavGridEnv(grid=envs.DEFAULT_MAP, speed_control=True)
    quick = make_model("recurrent_ppo", env, 0, BASELINE_HYPERPARAMS["recurrent_ppo"], quick=True)
    full = make_model("recurrent_ppo", env, 0, BASELINE_HYPERPARAMS["recurrent_ppo"], quick=False)
    assert (quick.n_steps, quick.n_epochs) == (128, 1) and (full.n_steps, full.n_epochs) == (1024, 10)
    assert make_model("dqn", env, 0, BASELINE_HYPERPARAMS["dqn"], quick=True).learning_starts == 200
    thesis = make_model("adverse_thesis", env, 0, {"preset": "THESIS_HYPERPARAMS"}, quick=True)
    assert thesis.train_epochs == QUICK_TRAIN_EPOCHS
    assert make_model("adverse", env, 0, {}, quick=False).train_epochs == 200
    # The goal benchmarks' learner (goal_seeker.py, mover_crashes.py; shielded_navigation.py builds its own).
    assert learn_goal_learner(0, 1, movers=2, quick=True).train_epochs == QUICK_TRAIN_EPOCHS
    assert learn_goal_learner(0, 1, quick=False).train_epochs == 200
    # --learner-hyperparams of goal_seeker.py and shielded_navigation.py: over the defaults, among movers too.
    decayed = {"forward_term_weight": 0.5, "policy_kwargs": {"optimizer_kwargs": {"weight_decay": 1e-4}}}
    among_movers = learn_goal_learner(0, 1, movers=2, quick=True, hyperparams=decayed)
    assert among_movers.forward_term_weight == 0.5 and among_movers.random_action_probs == (0.8, 0.1, 0.1)
    assert among_movers.policy.optimizer.param_groups[0]["weight_decay"] == 1e-4
    assert learn_goal_learner(0, 1, quick=True).policy.optimizer.param_groups[0]["weight_decay"] == 0


@pytest.mark.slow
def test_the_grid_runs_as_ray_tasks(tmp_path):
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False)
    try:
        address = ray.get_runtime_context().gcs_address
        subprocess.run(
            [
                sys.executable,
                str(SCRIPT),
                "--quick",
                "--methods",
                "oracle",
                "random",
                "--ray",
                address,
                "--out",
                str(tmp_path),
            ],
            check=True,
        )
        assert "| random |" in (tmp_path / "summary.md").read_text()
    finally:
        ray.shutdown()


def test_counts_below_their_minimum_are_refused_by_argparse_before_any_work():
    import argparse

    from envs.checks import integer

    assert integer(1)("3") == 3 and integer(0)("0") == 0
    for text in ("0", "-5", "1.5", "x"):
        with pytest.raises(argparse.ArgumentTypeError, match=f"must be an integer >= 1, got '{text}'"):
            integer(1)(text)
    bad = subprocess.run([sys.executable, str(SCRIPT), "--eval-every", "0"], capture_output=True, text=True)
    assert bad.returncode == 2 and "argument --eval-every: must be an integer >= 1, got '0'" in bad.stderr


def test_quick_shrinks_only_the_options_the_command_line_does_not_give():
    import argparse

    from common import given_options, parse_args

    parser = argparse.ArgumentParser()
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    parser.add_argument("--steps", type=int, default=50_000)
    parser.add_argument("--states", type=int, default=9)
    parser.add_argument("--quick", action="store_true")
    quick = {"seeds": lambda seeds: seeds[:1], "steps": 600, "states": 200}
    full = {"seeds": [1, 2, 3], "steps": 7, "states": 9, "quick": False}
    assert vars(parse_args(parser, quick, ["--steps", "7"])) == full
    assert vars(parse_args(parser, quick, ["--quick"])) == {"seeds": [1], "steps": 600, "states": 200, "quick": True}
    # Given, even at its default value, an option keeps what it was given.
    given = parse_args(parser, quick, ["--quick", "--steps=50000", "--seeds", "4", "5"])
    assert vars(given) == {"seeds": [4, 5], "steps": 50_000, "states": 200, "quick": True}
    assert given_options(parser, ["--quick", "--steps=3"]) == {"quick", "steps"}
    with pytest.raises(ValueError, match="quick: 'stepz' is not an option of this parser"):
        parse_args(parser, {"stepz": 1}, ["--quick"])


@pytest.mark.parametrize(
    "script",
    [
        "band_causes",
        "compare",
        "dynamic",
        "event_policy_bound",
        "first_side_bound",
        "goal_seeker",
        "mover_crashes",
        "mover_foresight_bound",
        "retraining_cost",
        "seen_mover_bound",
        "shielded_navigation",
        "side_tie",
        "thesis_protocols",
        "training_crash_bound",
        "training_crashes",
    ],
)
def test_every_scripts_quick_names_its_own_options_and_keeps_a_given_one(script, benchmark_module):
    from common import parse_args

    module = benchmark_module(SCRIPT.parent / f"{script}.py")
    defaults = vars(module.parser.parse_args([]))
    quick = vars(parse_args(module.parser, module.QUICK, ["--quick"]))
    for dest, value in module.QUICK.items():
        assert quick[dest] == (value(defaults[dest]) if callable(value) else value)
        assert quick[dest] != defaults[dest] or dest == "seeds" and len(defaults[dest]) == 1, dest
    dest = next(d for d in module.QUICK if d not in ("seeds", "configs", "thresholds"))
    option = "--" + dest.replace("_", "-")
    value = 7 if defaults[dest] is None else defaults[dest]  # thesis_protocols' --events: None, each its own
    assert vars(parse_args(module.parser, module.QUICK, ["--quick", option, str(value)]))[dest] == value


def test_a_table_cell_without_a_value_is_a_dash_and_a_time_to_safety_never_reached_is_never():
    from common import mean_std

    assert mean_std([1.0, 3.0]) == "2.0 +- 1.0"
    assert mean_std([1.0, None, float("nan")], 2) == "1.00 +- 0.00 (1 of 3 seeds)"
    assert mean_std([None, float("nan")]) == "-"  # not measured: dynamic.py's excess without the oracle's runs
    assert mean_std([None], missing="never") == "never"


def test_any_result_of_an_earlier_run_is_refused_without_overwrite_not_only_its_summary(tmp_path):
    from common import claim_results_dir
    from compare import EARLIER

    out = tmp_path / "out"
    out.mkdir()
    (out / "runs.csv").write_text("an earlier run's, its summary.md removed")
    (out / "flight.gif").write_text("the user's render")
    with pytest.raises(SystemExit, match=r"holds an earlier run \(runs.csv\); pass --overwrite"):
        claim_results_dir(out, overwrite=False, earlier=EARLIER)
    claim_results_dir(out, overwrite=True, earlier=EARLIER)
    assert sorted(p.name for p in out.iterdir()) == [".earlier-run", ".run-in-progress", "flight.gif"]
