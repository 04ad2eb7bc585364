"""The comparison benchmark's smoke run (slow: about 45 s), and the same grid on a local Ray instance."""

import csv
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).parent.parent / "benchmarks" / "compare.py"
METHODS = ["adverse", "adverse_thesis", "adverse_decay", "dqn", "ppo", "recurrent_ppo", "qrdqn", "oracle", "random"]


@pytest.mark.slow
def test_quick_run_of_every_method(tmp_path):
    command = [sys.executable, str(SCRIPT), "--quick", "--jobs", "2", "--out", str(tmp_path)]
    subprocess.run(command, check=True)
    with open(tmp_path / "summary.csv") as file:
        rows = list(csv.DictReader(file))
    assert [row["method"] for row in rows] == METHODS
    summary = (tmp_path / "summary.md").read_text()
    assert "| oracle | 0.00 +- 0.00 |" in summary  # the ceiling never crashes
    for name in ("evaluations.csv", "train_crashes.png", "collisions_per_1000_steps.png", "unsafe_forward.png"):
        assert (tmp_path / name).stat().st_size > 0
    assert len(list((tmp_path / "tensorboard").iterdir())) >= len(METHODS)
    again = subprocess.run(command, capture_output=True, text=True)
    assert again.returncode != 0 and "holds an earlier run; pass --overwrite" in again.stderr


@pytest.mark.slow
def test_the_grid_runs_as_ray_tasks(tmp_path):
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False)
    try:
        address = ray.get_runtime_context().gcs_address
        result = subprocess.run(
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
        assert result.returncode == 0
        assert "| random |" in (tmp_path / "summary.md").read_text()
    finally:
        ray.shutdown()
