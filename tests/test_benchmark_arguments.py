"""Every benchmark refuses a count, seed or probability out of range as a usage error naming the option (exit 2),
before it claims its --out or runs anything."""

import subprocess
import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).parent.parent / "benchmarks"
#: step_speed_ab.py times the envs of other checkouts, each imported in a process of its own: it must not import
#: this checkout's envs (where the checked types live) first, so its options are left to the env's own checks.
SCRIPTS = sorted(p for p in BENCHMARKS.glob("*.py") if p.stem not in ("common", "step_speed_ab"))


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.stem)
def test_every_number_option_is_checked_before_the_run(script, benchmark_module, capsys):
    parser = benchmark_module(script).parser
    numbers = [a for a in parser._actions if a.option_strings and a.type is not None and not a.choices]
    assert [a.dest for a in numbers if a.type in (int, float)] == []  # each has a checked type, with its bounds
    for action in (a for a in numbers if a.type.__name__ in ("integer", "number")):
        option = action.option_strings[0]
        required = ["--roots", "x"] if any(a.dest == "roots" for a in parser._actions) else []
        for bad in ("-2", "nan", "x"):
            with pytest.raises(SystemExit) as stopped:
                parser.parse_args([*required, option, bad])
            assert stopped.value.code == 2
            assert f"argument {option}: must be" in capsys.readouterr().err


def test_bad_learner_hyperparams_values_are_a_usage_error_before_any_run(tmp_path):
    out = tmp_path / "out"
    command = [sys.executable, str(BENCHMARKS / "dynamic.py"), "--quick", "--methods", "adverse", "--out", str(out)]
    result = subprocess.run([*command, "--learner-hyperparams", "learning_rate:-1"], capture_output=True, text=True)
    assert result.returncode == 2
    assert "argument --learner-hyperparams: learning_rate must be a number > 0" in result.stderr
    assert not out.exists()


def test_dynamic_refuses_runs_from_its_own_out(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "runs.csv").write_text("earlier")
    command = [sys.executable, str(BENCHMARKS / "dynamic.py"), "--quick", "--out", str(out), "--overwrite"]
    result = subprocess.run([*command, "--runs-from", str(out)], capture_output=True, text=True)
    assert result.returncode == 1 and "--runs-from: " in result.stderr and "is --out too" in result.stderr
    assert sorted(p.name for p in out.iterdir()) == ["runs.csv"] and (out / "runs.csv").read_text() == "earlier"
