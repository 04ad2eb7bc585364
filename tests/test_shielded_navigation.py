"""The goal-reaching benchmark's smoke run (slow: about 15 s)."""

import csv
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).parent.parent / "benchmarks" / "shielded_navigation.py"


@pytest.mark.slow
def test_quick_run(tmp_path, assert_claimed):
    command = [sys.executable, str(SCRIPT), "--quick", "--out", str(tmp_path)]
    subprocess.run(command, check=True)
    assert_claimed(tmp_path, SCRIPT)
    with open(tmp_path / "runs.csv") as file:
        rows = list(csv.DictReader(file))
    methods = [row["method"] for row in rows]
    assert methods[:4] == ["ppo", "shielded_ppo", "ppo_shield_at_test", "goal_seeker"]
    assert {f"goal_seeker_{name}" for name in ("pillars", "wall", "two_blocks")} <= set(methods)
    map_seekers = {f"map_seeker{beams}" for beams in ("", "_3beams", "_7beams")}
    assert {f"{seeker}_{name}" for seeker in map_seekers for name in ("u_shape", "ring")} <= set(methods)
    by_method = {row["method"]: row for row in rows}
    # The learner's crashes are counted in wherever the learner is used, and only there.
    assert by_method["ppo"]["learner_crashes"] == "0"
    assert int(by_method["shielded_ppo"]["train_crashes"]) >= int(by_method["shielded_ppo"]["learner_crashes"]) > 0
    summary = (tmp_path / "summary.md").read_text()
    assert "Target: shielded PPO's training crashes" in summary and "MapSeeker: defaults" in summary
    assert "bug_seeker_per_beam" not in by_method  # only with --per-beam-learner
    assert not {"ppo_7beams", "shielded_ppo_7beams"} & set(by_method)  # only with --wide-ppo
    assert (tmp_path / "paths.png").stat().st_size > 0
    assert any((tmp_path / "tensorboard").iterdir())
    again = subprocess.run(command, capture_output=True, text=True)
    assert again.returncode != 0 and "holds an earlier run (summary.md" in again.stderr


@pytest.mark.slow
def test_quick_run_among_movers(tmp_path):
    command = [sys.executable, str(SCRIPT), "--quick", "--movers", "4", "--per-beam-learner", "--wide-ppo", "7"]
    command += ["--learner-hyperparams", "forward_term_weight:0.5", "--out", str(tmp_path)]
    subprocess.run(command, check=True)
    with open(tmp_path / "runs.csv") as file:
        rows = list(csv.DictReader(file))
    for row in rows:  # --quick: 5 held-out episodes per agent, 2 starts per goal map
        episodes = 2 if row["method"].endswith(("pillars", "wall", "blocks", "shape", "door", "ring")) else 5
        assert float(row["crashes_per_episode"]) == pytest.approx(int(row["eval_crashes"]) / episodes)
    by_method = {row["method"]: row for row in rows}
    # The per-beam seeker flies the goal maps too, and counts its own learner's crashes, not the 1-beam one's.
    assert {f"bug_seeker_per_beam_{name}" for name in ("u_shape", "room_one_door", "ring")} <= set(by_method)
    per_beam, one_beam = by_method["bug_seeker_per_beam"], by_method["bug_seeker"]
    assert (
        per_beam["train_crashes"]
        == per_beam["learner_crashes"]
        == by_method["bug_seeker_per_beam_ring"]["train_crashes"]
    )
    assert one_beam["learner_crashes"] == by_method["shielded_ppo"]["learner_crashes"]
    assert any("adverse_per_beam_seed2" in path.name for path in (tmp_path / "tensorboard").iterdir())
    summary = (tmp_path / "summary.md").read_text()
    assert "4 movers, sensor noise 0.0" in summary and "Among movers, bug_seeker_3beams: success" in summary
    assert 'as dynamic.py), with `--learner-hyperparams` {"forward_term_weight": 0.5}, 2,000 env steps' in summary
    assert "Among movers, bug_seeker_per_beam: success" in summary and "beam_model='per_beam'" in summary
    assert (
        "Among movers, map_seeker_3beams: success" in summary
        and "'mover_lookahead': 2, 'mover_suspect': 2, 'mover_turn_unseen': True}, but mover_suspect 0 and "
        "mover_turn_unseen False with fewer than 3 beams"
        in summary
    )
    assert "Among movers, map_seeker_7beams: success" in summary
    # PPO seeing 7 beams trains and flies beside the one-beam PPO, its shielded run counting the learner's crashes.
    assert {"ppo_7beams", "shielded_ppo_7beams"} <= set(by_method)
    assert by_method["ppo_7beams"]["learner_crashes"] == "0"
    assert by_method["shielded_ppo_7beams"]["learner_crashes"] == by_method["shielded_ppo"]["learner_crashes"]
    assert any("shielded_ppo_7beams_seed2" in path.name for path in (tmp_path / "tensorboard").iterdir())
    assert "x shielded_ppo_7beams's" in summary and "shielded_ppo_7beams see 7 beams" in summary
