"""BugSeeker's two ways of breaking a tie between sides at a collision moment, on the drawn maps and on maps
drawn after the choice.

    python benchmarks/side_tie.py                                   # reporting learners 2-4, episodes 200,000+
    python benchmarks/side_tie.py --seeds 0 1 --episode-seed 100000 --map-starts 150 --out /tmp/tie  # tuning
    python benchmarks/side_tie.py --quick --out /tmp/tie            # smoke run, seconds

At a collision moment BugSeeker turns toward the safe side beam nearest the goal's bearing. Head-on against a
wall two beams are equally near it: the two diagonals, or, with 5 or 7 beams where both diagonals are blocked,
the two beams a quarter turn away, which look along the wall. ``side_tie="longer"`` (the default) turns toward
the longer free reading, the open side; ``"shorter"`` toward the shorter, the nearer obstacle across the way.
``"shorter"`` was chosen on ``goal_seeker.py``'s tuning set (learners 0-1, episodes 100,000+, 150 starts per
map) for the concave maps of ``envs.GOAL_MAPS``, whose room has its door in the middle of the wall away from
the goal. So this script also flies maps drawn afterwards and never tuned on (``HELD_OUT_MAPS``): the room
with its door moved to the left or to a side wall, the U with one arm cut short, and the U opening east. They
say whether the rule holds beyond the geometry it was chosen on.

Per learner seed: ``goal_seeker.py``'s learner (``common.learn_goal_learner``: 50,000 env steps on the default
map); then per ``--beams``, BugSeeker with each ``side_tie`` flies ``--episodes`` random-map episodes
(``reset(seed=--episode-seed + i)``, as goal_seeker.py), ``--map-starts`` starts on each concave map
(``goal_seeker.map_starts`` from ``default_rng(--episode-seed + seed)``: goal_seeker.py's starts) and
``--held-out-starts`` on each held-out map (from ``default_rng(--held-out-seed + seed)``). Path ratio: the flown
path over the shortest (``envs.goals.shortest_path_length`` on the true map, computed here, never by the agent);
a failure counts as infinitely long in the medians.

Writes to ``--out``: ``episodes.csv`` (one row per episode), ``summary.md`` and TensorBoard scalars
(``tensorboard --logdir <out>/tensorboard``).
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
from common import (
    PATH_TARGET,
    add_quarter_look,
    claim_results_dir,
    learn_goal_learner,
    parse_args,
    path_ratios,
    release_results_dir,
    run_grid,
    write_csv,
    write_scalars,
    write_summary,
)

import envs
from envs.checks import integer

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("--seeds", type=integer(0), nargs="+", default=[2, 3, 4], help="learner seeds (tuning used 0 1)")
parser.add_argument("--episode-seed", type=integer(0), default=200_000, help="first episode seed (tuning used 100000)")
parser.add_argument("--episodes", type=integer(1), default=200, help="random-map episodes per learner, beams and tie")
parser.add_argument("--map-starts", type=integer(1), default=50, help="starts per concave map (goal_seeker.py's)")
parser.add_argument("--held-out-starts", type=integer(1), default=100, help="starts per held-out map")
parser.add_argument("--held-out-seed", type=integer(0), default=300_000, help="seed of the held-out maps' starts")
parser.add_argument("--beams", type=int, choices=(1, 3, 5, 7), nargs="+", default=[7], help="beams of the flying env")
parser.add_argument("--max-steps", type=integer(1), default=300, help="steps per episode")
parser.add_argument("--learner-steps", type=integer(1), default=50_000, help="env steps the learner learns for")
add_quarter_look(parser)
parser.add_argument(
    "--jobs", type=integer(1), default=os.cpu_count() or 1, help="parallel worker processes (one per seed)"
)
parser.add_argument(
    "--quick",
    action="store_true",
    help="smoke run: 1 seed, 2,000 learner steps, 3 episodes; options given keep theirs",
)
#: --quick's smoke-run values (options given on the command line keep theirs).
QUICK = {"seeds": lambda seeds: seeds[:1], "learner_steps": 2_000, "episodes": 3, "map_starts": 3, "held_out_starts": 3}
parser.add_argument("--out", type=Path, default=Path("results/side_tie"))
parser.add_argument("--overwrite", action="store_true", help="replace the results of an earlier run in --out")

EARLIER = ("episodes.csv", "summary.md", "tensorboard")


def _edited(name: str, cells: dict[tuple[int, int], str]) -> str:
    """``envs.GOAL_MAPS[name]`` with the given cells set to the given characters."""
    rows = [list(row) for row in envs.GOAL_MAPS[name].strip("\n").split("\n")]
    for (r, c), char in cells.items():
        rows[r][c] = char
    return "\n" + "\n".join("".join(row) for row in rows) + "\n"


def _held_out_maps() -> dict[str, str]:
    bottom_door = {(21, c): "#" for c in (11, 12, 13)}  # the room's door, closed
    u_east = {(r, c): "." for r in range(7, 18) for c in range(5, 20)}  # the U, cleared ...
    u_east |= {(r, c): "#" for r in (7, 8, 16, 17) for c in range(5, 20)}  # ... then drawn opening east
    u_east |= {(r, c): "#" for r in range(7, 18) for c in (5, 6)}
    return {
        "room_door_left": _edited("room_one_door", bottom_door | {(21, c): "." for c in (5, 6, 7)}),
        "room_door_side": _edited("room_one_door", bottom_door | {(r, 21): "." for r in (12, 13, 14)}),
        "u_short_arm": _edited("u_shape", {(r, c): "." for r in range(13, 18) for c in (18, 19)}),
        "u_east": _edited("u_shape", u_east),
    }


#: Concave maps drawn after ``side_tie="shorter"`` was chosen, never tuned on: the room's door moved to the
#: left of its wall or to a side wall, the U's right arm ending 5 rows higher, and the U opening east (the goal
#: north of it, as in the U).
HELD_OUT_MAPS: dict[str, str] = _held_out_maps()


def map_sets(settings: dict[str, Any], seed: int) -> list[tuple[str, str, str, int, int]]:
    """``(set, kind, map, starts, seed of the starts)`` per map flown: the concave ``GOAL_MAPS`` and the held-out
    maps (the random maps are flown apart)."""
    drawn = [
        (name, "drawn", envs.GOAL_MAPS[name], settings["map_starts"], settings["episode_seed"] + seed)
        for name in envs.CONCAVE_GOAL_MAPS
    ]
    held_out = [
        (name, "held_out", grid, settings["held_out_starts"], settings["held_out_seed"] + seed)
        for name, grid in HELD_OUT_MAPS.items()
    ]
    return drawn + held_out


def run_seed(seed: int, settings: dict[str, Any]) -> list[dict[str, Any]]:
    """One learner seed's flights: every beams, tie and set."""
    import torch as th
    from goal_seeker import fly_set, map_starts

    from sb3_adverse import BugSeeker
    from sb3_adverse.agents import SIDE_TIES

    th.set_num_threads(1)
    learner = learn_goal_learner(seed, settings["learner_steps"], quick=settings["quick"])
    rows = []
    for beams in settings["beams"]:
        flying = {"speed_control": True, "max_episode_steps": settings["max_steps"], "beams": beams}
        for side_tie in SIDE_TIES:
            agent = BugSeeker(learner, side_tie=side_tie, quarter_look=settings["quarter_look"])
            common = {"seed": seed, "beams": beams, "side_tie": side_tie}
            env = envs.UavGridEnv(goal="random", randomize_map=True, **flying)
            for flight in fly_set(agent, env, settings["episodes"], settings["episode_seed"], None):
                rows.append(common | {"set": "random", "kind": "random"} | flight)
            for name, kind, grid, n, starts_seed in map_sets(settings, seed):
                env = envs.UavGridEnv(grid=grid, **flying)
                starts = map_starts(env, starts_seed, n)
                for flight in fly_set(agent, env, len(starts), 0, starts):
                    rows.append(common | {"set": name, "kind": kind} | flight)
    return rows


def summarise(rows: list[dict[str, Any]], args: argparse.Namespace, wall: float) -> list[str]:
    from sb3_adverse.agents import SIDE_TIES

    lines = [
        "# BugSeeker's tie between sides at a collision moment: the longer or the shorter reading",
        "",
        f"goal_seeker.py's learner (seeds {args.seeds}, {args.learner_steps:,} env steps on the default map) and "
        f"episodes: {args.episodes} random maps from seed {args.episode_seed}, {args.map_starts} starts per drawn "
        f"concave map from default_rng({args.episode_seed} + seed) (goal_seeker.py's), {args.held_out_starts} per "
        f"held-out map from default_rng({args.held_out_seed} + seed); at most {args.max_steps} steps. Path ratio: "
        "flown / shortest (true map), pooled over seeds; a failure counts as infinitely long in the median. "
        "Held-out maps were drawn after side_tie='shorter' was chosen and were never tuned on. "
        f"BugSeeker: quarter_look={args.quarter_look}.",
        "",
        f"| beams | set | kind | episodes | side_tie | success | crashes | median path ratio | mean (arrivals) | "
        f"within {PATH_TARGET}x |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    sets = list(dict.fromkeys((r["set"], r["kind"]) for r in rows))
    for beams in args.beams:
        for name, kind in [*sets, ("all held-out", "held_out")]:
            for side_tie in SIDE_TIES:
                mine = [
                    r
                    for r in rows
                    if r["beams"] == beams
                    and r["side_tie"] == side_tie
                    and (r["set"] == name or (name == "all held-out" and r["kind"] == "held_out"))
                ]
                if not mine:
                    continue
                ratio = path_ratios(mine)
                arrived = ratio[np.isfinite(ratio)]
                mean = f"{arrived.mean():.3f}" if len(arrived) else "-"
                lines.append(
                    f"| {beams} | {name} | {kind} | {len(mine)} | {side_tie} | "
                    f"{np.mean([r['success'] for r in mine]):.3f} | {sum(r['crashes'] for r in mine)} | "
                    f"{np.median(ratio):.4f} | {mean} | {int((ratio <= PATH_TARGET).sum())} |"
                )
    return [*lines, "", f"Wall time {wall:.0f} s."]


def main() -> None:
    args = parse_args(parser, QUICK)
    for name in ("episodes", "map_starts", "held_out_starts"):
        if getattr(args, name) < 1:
            raise SystemExit(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    claim_results_dir(args.out, args.overwrite, EARLIER)
    start = time.perf_counter()
    try:
        settings = {
            k: getattr(args, k)
            for k in (
                "episodes",
                "map_starts",
                "held_out_starts",
                "episode_seed",
                "held_out_seed",
                "beams",
                "max_steps",
                "learner_steps",
                "quarter_look",
                "quick",
            )
        }
        jobs = max(1, min(args.jobs, len(args.seeds)))
        rows = [r for part in run_grid(run_seed, [(s,) for s in args.seeds], settings, jobs, None) for r in part]
        write_csv(args.out / "episodes.csv", rows)
        parts: dict[tuple, list[dict[str, Any]]] = {}
        for r in rows:
            parts.setdefault((r["beams"], r["set"], r["side_tie"], r["seed"]), []).append(r)
        write_scalars(
            args.out,
            (
                (f"eval/{beams}_beams/{name}/{side_tie}/{tag}", value, seed)
                for (beams, name, side_tie, seed), part in parts.items()
                for tag, value in (
                    ("median_path_ratio", np.median(path_ratios(part))),
                    ("success_rate", np.mean([r["success"] for r in part])),
                )
            ),
        )
        lines = summarise(rows, args, time.perf_counter() - start)
        write_summary(args.out, lines)
    finally:
        release_results_dir(args.out)


if __name__ == "__main__":
    main()
