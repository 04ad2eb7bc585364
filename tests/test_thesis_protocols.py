"""The thesis-protocol benchmark's smoke run (slow: about 10 s)."""

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).parent.parent / "benchmarks" / "thesis_protocols.py"


@pytest.mark.slow
def test_quick_run(tmp_path, assert_claimed, tensorboard_tags):
    command = [sys.executable, str(SCRIPT), "--quick", "--out", str(tmp_path)]
    subprocess.run(command, check=True)
    assert_claimed(tmp_path, SCRIPT)
    assert {"eval/thesis_seed0/accuracy", "eval/epochs200_seed0/misclassified"} <= tensorboard_tags(
        tmp_path / "tensorboard"
    )
    runs = {run["protocol"]: run for run in json.loads((tmp_path / "runs.json").read_text())["runs"]}
    assert set(runs) == {"thesis", "run_per_speed", "block10", "epochs200", "epochs500", "epochs1000"}
    for run in runs.values():
        assert [row["collision_events"] for row in run["history"]] == list(range(1, 7))
    # A fixed speed per run: runs of 2 events at speed 1, 2, 3 (--quick), memory carried from run to run.
    history = runs["run_per_speed"]["history"]
    assert [row["run_speed"] for row in history] == [1, 1, 2, 2, 3, 3]
    memory = [row["memory"] for row in history]
    assert memory == sorted(memory) and runs["run_per_speed"]["hyperparams"]["speed_schedule"] is False
    assert runs["epochs200"]["hyperparams"]["train_epochs"] == 3
    with open(tmp_path / "summary.csv") as file:
        assert len(list(csv.DictReader(file))) == 6
    assert "Table IV" in (tmp_path / "summary.md").read_text()
    machine = json.loads((tmp_path / "runs.json").read_text())["measured_on"]
    assert machine.startswith("Measured on: ") and (tmp_path / "summary.md").read_text().endswith(f"\n{machine}\n")
    again = subprocess.run(command, capture_output=True, text=True)
    assert again.returncode != 0 and "holds an earlier run (summary.md" in again.stderr
    # A folder another run is writing is refused before any learning, even when it holds no summary yet.
    busy = tmp_path / "busy"
    busy.mkdir()
    sys.path.insert(0, str(SCRIPT.parent))
    from common import CLAIM

    (busy / CLAIM).write_text("pid 1\n")
    taken = subprocess.run([*command[:-1], str(busy)], capture_output=True, text=True)
    assert taken.returncode != 0 and "is being written by another run" in taken.stderr
    assert sorted(p.name for p in busy.iterdir()) == [CLAIM]
