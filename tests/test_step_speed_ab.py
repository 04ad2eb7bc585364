"""The interleaved step-speed comparison of two checkouts: each process imports its own envs, every run is recorded."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).parent.parent
SCRIPT = REPO / "benchmarks" / "step_speed_ab.py"


def test_two_checkouts_are_timed_in_turn_and_recorded(tmp_path):
    other = tmp_path / "other"
    shutil.copytree(REPO / "envs", other / "envs")
    out = tmp_path / "ab.json"
    command = [sys.executable, str(SCRIPT), "--roots", str(REPO), str(other), "--num-envs", "8"]
    command += ["--steps", "5", "--runs", "3", "--rounds", "1", "--cpu", "-1", "--out", str(out)]
    printed = subprocess.run(command, check=True, capture_output=True, text=True).stdout
    record = json.loads(out.read_text())
    assert list(record["rates"]) == [str(REPO), str(other)]
    assert all(len(rounds) == 1 and all(len(runs) == 3 for runs in rounds) for rounds in record["rates"].values())
    assert printed.index(f"{REPO} ") < printed.index(str(other)) and printed.count("round 1") == 2
    again = subprocess.run(command, capture_output=True, text=True)
    assert again.returncode != 0 and "pass --overwrite" in again.stderr
    bad = subprocess.run([*command[:3], str(tmp_path), *command[5:], "--overwrite"], capture_output=True, text=True)
    assert bad.returncode != 0 and "is not a checkout of this project" in bad.stderr


def test_reading_every_info_is_timed_and_recorded(tmp_path):
    out = tmp_path / "ab.json"
    command = [sys.executable, str(SCRIPT), "--roots", str(REPO), "--num-envs", "4", "--movers", "2", "--read-infos"]
    command += ["--steps", "5", "--runs", "2", "--rounds", "1", "--cpu", "-1", "--out", str(out)]
    printed = subprocess.run(command, check=True, capture_output=True, text=True).stdout
    record = json.loads(out.read_text())
    assert record["settings"]["read_infos"] is True and "reading every info" in printed
    assert len(record["rates"][str(REPO)][0]) == 2


def test_a_worker_that_fails_says_why_and_a_core_out_of_reach_is_refused(tmp_path):
    out = tmp_path / "ab.json"
    command = [sys.executable, str(SCRIPT), "--roots", str(REPO), "--steps", "5", "--runs", "2", "--rounds", "1"]
    failed = subprocess.run(
        [*command, "--num-envs", "0", "--cpu", "-1", "--out", str(out)], capture_output=True, text=True
    )
    assert failed.returncode != 0 and not out.exists()
    assert f"the timing of {REPO} failed: ValueError: num_envs must be an integer >= 1, got 0" in failed.stderr
    far = subprocess.run([*command, "--cpu", "4096", "--out", str(out)], capture_output=True, text=True)
    assert far.returncode != 0 and "--cpu: core 4096 is not one this process may run on" in far.stderr
