"""Why BugSeeker still crashes among movers: for every crash of ``BugSeeker`` with a per-beam learner of 3 beams
(``goal_seeker.py --per-beam-learner``'s ``bug_seeker_per_beam``), whether the learner foresaw it and whether
another action would have been safe.

    python benchmarks/mover_crashes.py                       # learner seeds 0 1, episodes 100_000+ (tuning set)
    python benchmarks/mover_crashes.py --quick --out /tmp/mc  # smoke run, seconds

Per learner seed: the learner of ``goal_seeker.py --movers 4 --beams 3 --per-beam-learner`` (50,000 env steps on
the default map with 3 beams and 4 movers, ``common.MOVING_LEARNER``), then ``--episodes`` random-map goal episodes
of ``BugSeeker(learner)``, episode ``i`` from ``reset(seed=--episode-seed + i)``. Before each step the oracle
(``envs.action_outcomes``, evaluation only: it steps copies of the env) says which actions would collide; the
agent never sees it. Each crash is *foreseen* when the learner's risk of the action taken was at or above its
threshold (the shield, ``BugSeeker(shield=True)``, could then have vetoed it), and *avoidable* when some other
action was safe.

Writes to ``--out``: ``crashes.csv`` (one row per crash: the action, the learner's risk of every action, which
were safe, the observation) and ``summary.md``.
"""

from __future__ import annotations

import argparse
import copy
import time
from pathlib import Path
from typing import Any

import numpy as np
from common import claim_results_dir, learn_goal_learner, release_results_dir, write_csv, write_summary

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1], help="learner seeds (goal_seeker's tuning set)")
parser.add_argument("--episode-seed", type=int, default=100_000, help="first episode seed (the tuning episodes)")
parser.add_argument("--learner-steps", type=int, default=50_000, help="env steps the learner learns for")
parser.add_argument("--episodes", type=int, default=200, help="random-map episodes per learner")
parser.add_argument("--max-steps", type=int, default=300, help="steps per episode")
parser.add_argument("--movers", type=int, default=4, help="moving obstacles, while learning and while flying")
parser.add_argument("--quick", action="store_true", help="smoke run: 1 seed, 2,000 learner steps, 3 episodes")
parser.add_argument("--out", type=Path, default=Path("results/mover_crashes"))
parser.add_argument("--overwrite", action="store_true", help="replace the results of an earlier run in --out")

EARLIER = ("crashes.csv", "summary.md")
ACTION_NAMES = ("forward", "left", "right", "faster", "slower")


def run_seed(seed: int, config: dict[str, Any]) -> tuple[list[dict[str, Any]], int, int]:
    """The crashes of one learner seed's BugSeeker, its episodes' successes and its episodes."""
    import torch as th

    import envs
    from sb3_adverse import BugSeeker

    th.set_num_threads(1)
    world = {"movers": config["movers"], "beams": 3}
    agent = BugSeeker(learn_goal_learner(seed, config["learner_steps"], quick=config["quick"], **world))
    env = envs.UavGridEnv(
        goal="random", randomize_map=True, speed_control=True, max_episode_steps=config["max_steps"], **world
    )
    rows, successes = [], 0
    for i in range(config["episodes"]):
        obs, _ = env.reset(seed=config["episode_seed"] + i)
        state, start = None, np.ones(1, dtype=bool)
        for step in range(config["max_steps"]):
            before = copy.deepcopy(env)  # the oracle asks it only where the step collides (evaluation only)
            action, state = agent.predict(obs[None], state=state, episode_start=start)
            action = int(np.asarray(action).reshape(-1)[0])
            seen = obs
            obs, _, terminated, truncated, info = env.step(action)
            start = np.zeros(1, dtype=bool)
            if info["collision"]:
                collides = envs.action_outcomes(before)
                risks = agent.model.risks(seen[None].astype(np.float64))[0]
                rows.append(
                    {
                        "seed": seed,
                        "episode": i,
                        "step": step,
                        "cause": info["collision_cause"],
                        "action": ACTION_NAMES[action],
                        "foreseen": int(risks[action] >= agent.model.threshold),
                        "avoidable": int(not collides.all()),
                        "risk_of_action": round(float(risks[action]), 4),
                        "risks": " ".join(f"{r:.4f}" for r in risks),
                        "safe_actions": " ".join(ACTION_NAMES[a] for a in np.flatnonzero(~collides)),
                        "observation": " ".join(str(int(v)) for v in seen),
                    }
                )
            if terminated or truncated:
                successes += bool(info.get("is_success", False))
                break
    return rows, successes, config["episodes"]


def main() -> None:
    args = parser.parse_args()
    claim_results_dir(args.out, args.overwrite, EARLIER)
    config = {
        "learner_steps": args.learner_steps,
        "episodes": args.episodes,
        "max_steps": args.max_steps,
        "episode_seed": args.episode_seed,
        "movers": args.movers,
        "quick": args.quick,
    }
    if args.quick:
        args.seeds = args.seeds[:1]
        config.update(learner_steps=2_000, episodes=3)
    start = time.perf_counter()
    try:
        crashes, successes, episodes = [], 0, 0
        for seed in args.seeds:
            rows, won, flown = run_seed(seed, config)
            crashes, successes, episodes = crashes + rows, successes + won, episodes + flown
            print(f"seed {seed}: {len(rows)} crashes, {time.perf_counter() - start:.0f} s", flush=True)
        fields = ["seed", "episode", "step", "cause", "action", "foreseen", "avoidable", "risk_of_action", "risks"]
        write_csv(args.out / "crashes.csv", crashes, [*fields, "safe_actions", "observation"])
        risks = np.array([row["risk_of_action"] for row in crashes])
        n = len(crashes)
        lines = [
            f"# BugSeeker's crashes with a per-beam learner of 3 beams among {args.movers} movers (learner seeds "
            f"{args.seeds})",
            "",
            f"Learner: goal_seeker.py's per-beam learner, {config['learner_steps']:,} env steps on the default map. "
            f"{episodes} random-map episodes (seeds {config['episode_seed']}+, at most {config['max_steps']} steps). "
            "Foreseen: the learner's risk of the action taken was at or above its threshold. Avoidable: another "
            "action was safe (the oracle, evaluation only).",
            "",
            "| episodes | success | crashes | into movers | avoidable | foreseen | median risk of the action taken |",
            "|---|---|---|---|---|---|---|",
            f"| {episodes} | {successes / max(episodes, 1):.3f} | {n} | {sum(r['cause'] == 'mover' for r in crashes)} "
            "| "
            f"{sum(r['avoidable'] for r in crashes)} | {sum(r['foreseen'] for r in crashes)} | "
            f"{np.median(risks) if n else float('nan'):.4f} |",
            "",
            "Crashes by action taken: "
            + ", ".join(f"{a} {sum(r['action'] == a for r in crashes)}" for a in ACTION_NAMES)
            + f". Wall time {time.perf_counter() - start:.0f} s.",
        ]
        write_summary(args.out, lines)
    finally:
        release_results_dir(args.out)


if __name__ == "__main__":
    main()
