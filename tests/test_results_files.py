"""A benchmark's single results file: written whole, never replacing one without ``--overwrite``, keeping its mode."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).parent.parent / "benchmarks"
sys.path.insert(0, str(BENCHMARKS))
try:
    from common import refuse_earlier_file, write_results_file, write_scalars
finally:
    sys.path.remove(str(BENCHMARKS))


def test_a_results_file_is_refused_before_the_run_and_at_its_end(tmp_path):
    out = tmp_path / "sub" / "results.json"
    refuse_earlier_file(out, overwrite=False)  # nothing there yet
    write_results_file(out, "first", overwrite=False)
    assert out.read_text() == "first"
    with pytest.raises(SystemExit, match="--out: .*results.json exists; pass --overwrite"):
        refuse_earlier_file(out, overwrite=False)
    # A run that passed the first check while another wrote the file meanwhile: still not replaced.
    with pytest.raises(SystemExit, match="written meanwhile"):
        write_results_file(out, "second", overwrite=False)
    assert out.read_text() == "first"
    refuse_earlier_file(out, overwrite=True)
    os.chmod(out, 0o640)
    write_results_file(out, "second", overwrite=True)
    assert out.read_text() == "second" and out.stat().st_mode & 0o777 == 0o640
    os.chmod(out, 0o444)
    with pytest.raises(SystemExit, match="read-only"):
        write_results_file(out, "third", overwrite=True)
    assert out.read_text() == "second"
    assert sorted(p.name for p in out.parent.iterdir()) == ["results.json"]  # no temporary file left behind
    with pytest.raises(SystemExit, match="--out: .*sub is a directory; name the results file"):
        refuse_earlier_file(out.parent, overwrite=True)
    # Before the run, not after it: a read-only file is not replaced even with --overwrite.
    with pytest.raises(SystemExit, match="--out: .*results.json is read-only; it is not replaced, even with"):
        refuse_earlier_file(out, overwrite=True)
    with pytest.raises(SystemExit, match="--out: .*results.json/x.json lies in .*results.json, which is a file"):
        refuse_earlier_file(out / "x.json", overwrite=True)


def test_tensorboard_scalars_leave_out_what_was_not_measured_and_keep_an_infinite_median(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    write_scalars(tmp_path, [("eval/inf", float("inf"), 0), ("eval/nan", float("nan"), 0), ("eval/none", None, 1)])
    write_scalars(tmp_path, [("eval/ratio", 1.5, 2)])
    found = {}
    for events in (tmp_path / "tensorboard").glob("events.out.tfevents.*"):
        accumulator = EventAccumulator(str(events))
        accumulator.Reload()
        found |= {tag: [(e.step, e.value) for e in accumulator.Scalars(tag)] for tag in accumulator.Tags()["scalars"]}
    assert found == {"eval/inf": [(0, float("inf"))], "eval/ratio": [(2, 1.5)]}


def test_env_throughput_records_the_dynamic_rows_and_keeps_an_earlier_file(tmp_path):
    out = tmp_path / "throughput.json"
    command = [
        sys.executable,
        str(BENCHMARKS / "env_throughput.py"),
        *("--steps", "50", "--batched-steps", "40", "--sizes", "1", "--dynamic-sizes", "4", "--repeats", "1"),
        *("--memory-sizes", "2", "8"),
        *("--cpu", "-1", "--out", str(out)),
    ]
    subprocess.run(command, check=True, capture_output=True)
    results = json.loads(out.read_text())
    assert set(results["batched_dynamic_steps_per_s"]) == {"4 movers, N = 4", "4 movers, 3 beams, noise 0.1, N = 4"}
    assert all(rate > 0 for rate in results["batched_dynamic_steps_per_s"].values())
    assert set(results["batched_dynamic_steps_per_s_reading_infos"]) == set(results["batched_dynamic_steps_per_s"])
    memory = results["batched_megabytes"]
    assert list(memory) == [f"movers=4, beams=7, sensor_noise=0.05, N = {n}" for n in (2, 8)]
    assert (
        0
        < memory["movers=4, beams=7, sensor_noise=0.05, N = 2"]["held"]
        < memory["movers=4, beams=7, sensor_noise=0.05, N = 8"]["held"]
    )
    assert all(0 < record["held"] <= record["peak"] for record in memory.values())
    assert results["measured_on"].startswith("Measured on: ")
    before = out.read_text()
    again = subprocess.run(command, capture_output=True, text=True)
    assert again.returncode != 0 and "pass --overwrite" in again.stderr and out.read_text() == before


def test_reproduce_thesis_redraws_from_its_csv_only_with_overwrite(tmp_path, assert_claimed):
    committed = BENCHMARKS.parent / "results" / "thesis"
    out = tmp_path / "thesis"
    out.mkdir()
    for name in ("per_event.csv", "table4.md"):
        (out / name).write_bytes((committed / name).read_bytes())
    command = [sys.executable, str(BENCHMARKS / "reproduce_thesis.py"), "--from-csv", "--cpu", "-1", "--out", str(out)]
    refused = subprocess.run(command, capture_output=True, text=True)
    assert refused.returncode != 0 and "holds an earlier run (table4.md); pass --overwrite" in refused.stderr
    assert sorted(p.name for p in out.iterdir()) == ["per_event.csv", "table4.md"]
    subprocess.run([*command, "--overwrite"], check=True, capture_output=True)
    assert (out / "table4.md").read_text() == (committed / "table4.md").read_text()  # the redraw is the table
    assert len(list(out.glob("fig1*.png"))) == 4
    assert_claimed(out, BENCHMARKS / "reproduce_thesis.py")
    # A run that measured names its machine at the table's foot, and a redraw names that machine, not its own.
    (out / "measured_on.txt").write_text("Measured on: the machine that measured.\n")
    subprocess.run([*command, "--overwrite"], check=True, capture_output=True)
    assert (out / "table4.md").read_text() == (committed / "table4.md").read_text() + (
        "\nMeasured on: the machine that measured.\n"
    )
    assert (out / "measured_on.txt").read_text() == "Measured on: the machine that measured.\n"
    (out / "table4.md").chmod(0o444)
    locked = subprocess.run([*command, "--overwrite"], capture_output=True, text=True)
    assert locked.returncode != 0 and "table4.md is read-only" in locked.stderr
    (out / "per_event.csv").unlink()
    missing = subprocess.run([*command, "--overwrite"], capture_output=True, text=True)
    assert missing.returncode != 0 and "--from-csv: " in missing.stderr and "does not exist" in missing.stderr


def test_learner_accuracy_refuses_an_unknown_setting_before_any_seed_runs(tmp_path):
    out = tmp_path / "accuracy.json"
    command = [sys.executable, str(BENCHMARKS / "learner_accuracy.py"), "--settings", "default", "bogus"]
    refused = subprocess.run([*command, "--seeds", "0", "--out", str(out)], capture_output=True, text=True)
    assert refused.returncode == 2 and "argument --settings: 'bogus' is not one of ['default'," in refused.stderr
    assert refused.stdout == "" and not out.exists()  # no seed was flown


def test_learner_accuracy_names_its_machine_and_no_nan_for_a_perfect_cube_never_reached(tmp_path):
    out = tmp_path / "accuracy.json"
    command = [sys.executable, str(BENCHMARKS / "learner_accuracy.py"), "--settings", "default", "--seeds", "0"]
    command += ["--timesteps", "300", "--audit-every", "300", "--cpu", "-1", "--out", str(out)]
    result = subprocess.run([*command, "--tensorboard-log", str(tmp_path / "tb")], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert json.loads(out.read_text())["measured_on"].startswith("Measured on: ")
    # 300 steps do not make the cube perfect: the line says on how many seeds, with no mean over none.
    assert "0 misclassified reached on 0 of 1 seeds; 0 misclassified at the end on 0 of 1;" in result.stdout
    assert "nan" not in result.stdout
