"""How far BugSeeker's concave-map paths could shorten if it chose the better side at its first collision moment.

    python benchmarks/first_side_bound.py                       # goal_seeker.py's reporting learners and starts
    python benchmarks/first_side_bound.py --seeds 0 1 --episode-seed 100000 --out /tmp/fsb   # the tuning set
    python benchmarks/first_side_bound.py --quick --out /tmp/fsb  # smoke run, seconds

Issue 11 asks for paths within 1.5x of the shortest on the median episode. On ``goal_seeker.py``'s starts in the
room with one door BugSeeker's median sits near 1.6x. At the first collision moment BugSeeker turns toward the
free diagonal nearest the goal's bearing (with one beam it looks at both by rotating); head-on against a wall
neither diagonal is free, and it turns ``rotation`` (right). From then on it follows that boundary on one side.
This script asks how much of the room's median that one choice holds. Each start of ``goal_seeker.py`` (same
learner, same starts) is flown three times:

- ``seeker``: BugSeeker as goal_seeker.py flies it (it reproduces that run's paths);
- ``first_left`` / ``first_right``: the same, but its first collision moment of the episode turns left / right,
  whatever the beams show. With one beam this flies without the look both ways (``look_both_ways=False``): that
  look only rotates in place, so the path after it is the forced side's, 3-5 steps sooner;
- ``best_of_two`` (computed, not flown): per start, the shorter of the two forced paths (a failure counts as
  infinitely long).

``best_of_two`` is an evaluation tool: it knows which side was shorter by flying both over the true map. No
seeker could have it. It bounds every rule that changes only the first choice of side; later collision moments
keep BugSeeker's own rule. The shortest path is ``envs.goals.shortest_path_length`` on the true map, as in
goal_seeker.py.

Per learner seed: ``goal_seeker.py``'s learner (``common.learn_goal_learner``: 50,000 env steps on the default
map), then per ``--beams`` and ``--maps`` map the ``--map-starts`` starts of ``goal_seeker.map_starts`` (from
``default_rng(--episode-seed + seed)``), at most ``--max-steps`` steps. Tune on learner seeds 0-1 and episodes
100,000+; the defaults are goal_seeker.py's reporting set (2-4, 200,000+).

Writes to ``--out``: ``episodes.csv`` (one row per start, beams and mode), ``summary.md`` and TensorBoard
scalars (``tensorboard --logdir <out>/tensorboard``).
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
from envs.checks import integer, number

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("--seeds", type=integer(0), nargs="+", default=[2, 3, 4], help="learner seeds (tuning used 0 1)")
parser.add_argument("--episode-seed", type=integer(0), default=200_000, help="first episode seed (tuning used 100000)")
parser.add_argument("--map-starts", type=integer(1), default=50, help="random starts per map (goal_seeker.py's)")
parser.add_argument("--maps", nargs="+", choices=sorted(envs.GOAL_MAPS), default=list(envs.CONCAVE_GOAL_MAPS))
parser.add_argument(
    "--beams", type=int, choices=(1, 3, 5, 7), nargs="+", default=[1, 3], help="beams of the flying env"
)
parser.add_argument("--max-steps", type=integer(1), default=300, help="steps per episode")
parser.add_argument("--learner-steps", type=integer(1), default=50_000, help="env steps the learner learns for")
parser.add_argument(
    "--reverse-after", type=integer(1), default=120, help="BugSeeker: forward moves before turning back"
)
parser.add_argument("--leave-margin", type=number(0), default=1.0, help="BugSeeker: progress needed to leave")
add_quarter_look(parser)
parser.add_argument(
    "--jobs", type=integer(1), default=os.cpu_count() or 1, help="parallel worker processes (one per seed)"
)
parser.add_argument(
    "--quick",
    action="store_true",
    help="smoke run: 1 seed, 2,000 learner steps, 3 starts; options given keep theirs",
)
#: --quick's smoke-run values (options given on the command line keep theirs).
QUICK = {"seeds": lambda seeds: seeds[:1], "map_starts": 3, "learner_steps": 2_000}
parser.add_argument("--out", type=Path, default=Path("results/first_side_bound"))
parser.add_argument("--overwrite", action="store_true", help="replace the results of an earlier run in --out")

EARLIER = ("episodes.csv", "summary.md", "tensorboard")
FLOWN = ("seeker", "first_left", "first_right")


def forced_first_side(learner: Any, rotation: int | None, **kwargs: Any) -> Any:
    """Evaluation only: a ``BugSeeker`` whose first collision moment of each episode turns ``rotation``
    (``envs.LEFT`` or ``envs.RIGHT``) instead of where its beams point; ``None``: BugSeeker itself."""
    from sb3_adverse import BugSeeker

    if rotation is None:
        return BugSeeker(learner, **kwargs)

    class FirstSideForced(BugSeeker):
        def _act(self, o, beam, verdicts, readings, shaky, state, i):
            # BugSeeker's state holds the hit distance (its third entry), infinite until the first collision
            # moment of the episode: the one way out to force.
            self._first = not np.isfinite(state[2][i])
            return super()._act(o, beam, verdicts, readings, shaky, state, i)

        def _way_out(self, bearing, beam, safe, readings, speed):
            if self._first:
                return rotation
            return super()._way_out(bearing, beam, safe, readings, speed)

    return FirstSideForced(learner, look_both_ways=False, **kwargs)


def run_seed(seed: int, settings: dict[str, Any]) -> list[dict[str, Any]]:
    """One learner seed's flights: every map, beams and mode."""
    import torch as th
    from goal_seeker import fly_set, map_starts

    th.set_num_threads(1)
    learner = learn_goal_learner(seed, settings["learner_steps"], quick=settings["quick"])
    bug = {k: settings[k] for k in ("reverse_after", "leave_margin", "quarter_look")}
    rotations = {"seeker": None, "first_left": envs.LEFT, "first_right": envs.RIGHT}
    rows = []
    for beams in settings["beams"]:
        for map_name in settings["maps"]:
            env = envs.UavGridEnv(
                grid=envs.GOAL_MAPS[map_name], speed_control=True, max_episode_steps=settings["max_steps"], beams=beams
            )
            starts = map_starts(env, settings["episode_seed"] + seed, settings["map_starts"])
            for mode in FLOWN:
                agent = forced_first_side(learner, rotations[mode], **bug)
                for start, flight in zip(starts, fly_set(agent, env, len(starts), 0, starts)):
                    rows.append(
                        {
                            "seed": seed,
                            "beams": beams,
                            "map": map_name,
                            "start": f"{start['start'][0]} {start['start'][1]}",
                            "heading": start["heading"],
                            "mode": mode,
                        }
                        | {
                            k: flight[k]
                            for k in ("episode", "success", "crashes", "steps", "path_length", "shortest", "path_ratio")
                        }
                    )
    return rows


def ratios(rows: list[dict[str, Any]], mode: str) -> np.ndarray:
    """Path ratio per start in ``rows`` (one seed, beams and map, in start order) for ``mode``; a failure is
    infinitely long. ``best_of_two`` is the shorter of the two forced sides."""
    if mode == "best_of_two":
        return np.minimum(ratios(rows, "first_left"), ratios(rows, "first_right"))
    return path_ratios(sorted((r for r in rows if r["mode"] == mode), key=lambda r: r["episode"]))


MODES = (*FLOWN, "best_of_two")


def ratios_by_part(rows: list[dict[str, Any]]) -> dict[tuple, dict[str, np.ndarray]]:
    """Per (seed, beams, map): :func:`ratios` of every mode."""
    parts: dict[tuple, list[dict[str, Any]]] = {}
    for r in rows:
        parts.setdefault((r["seed"], r["beams"], r["map"]), []).append(r)
    return {key: {mode: ratios(part, mode) for mode in MODES} for key, part in parts.items()}


def summarise(by_part: dict[tuple, dict[str, np.ndarray]], args: argparse.Namespace, wall: float) -> list[str]:
    lines = [
        "# BugSeeker's concave-map paths with the better side at its first collision moment",
        "",
        f"goal_seeker.py's learner (seeds {args.seeds}, {args.learner_steps:,} env steps on the default map) and "
        f"starts ({args.map_starts} per map and seed from default_rng({args.episode_seed} + seed), at most "
        f"{args.max_steps} steps). BugSeeker: reverse_after={args.reverse_after}, leave_margin={args.leave_margin}, "
        f"quarter_look={args.quarter_look}. "
        "first_left / first_right: its first collision moment turns that way (one beam: without the look both "
        "ways). best_of_two: per start the shorter of the two (evaluation only: it flew both over the true map). "
        "Path ratio: flown / shortest (true map); a failure counts as infinitely long in the median, pooled over "
        "seeds.",
        "",
        "| beams | map | starts | median path ratio: seeker | first_left | first_right | best_of_two | "
        f"starts within {PATH_TARGET}x: seeker | best_of_two | success: seeker | best_of_two |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for beams in args.beams:
        for map_name in args.maps:
            pooled = {mode: np.concatenate([by_part[s, beams, map_name][mode] for s in args.seeds]) for mode in MODES}
            medians = " | ".join(f"{np.median(pooled[m]):.2f}" for m in MODES)
            within = " | ".join(f"{int((pooled[m] <= PATH_TARGET).sum())}" for m in ("seeker", "best_of_two"))
            success = " | ".join(f"{np.isfinite(pooled[m]).mean():.3f}" for m in ("seeker", "best_of_two"))
            lines.append(f"| {beams} | {map_name} | {len(pooled['seeker'])} | {medians} | {within} | {success} |")
    return [*lines, "", f"Wall time {wall:.0f} s."]


def main() -> None:
    args = parse_args(parser, QUICK)
    if args.map_starts < 1:
        raise SystemExit(f"--map-starts must be >= 1, got {args.map_starts}")
    claim_results_dir(args.out, args.overwrite, EARLIER)
    start = time.perf_counter()
    try:
        settings = {
            "map_starts": args.map_starts,
            "episode_seed": args.episode_seed,
            "maps": args.maps,
            "beams": args.beams,
            "max_steps": args.max_steps,
            "learner_steps": args.learner_steps,
            "reverse_after": args.reverse_after,
            "leave_margin": args.leave_margin,
            "quarter_look": args.quarter_look,
            "quick": args.quick,
        }
        jobs = max(1, min(args.jobs, len(args.seeds)))
        rows = [r for part in run_grid(run_seed, [(s,) for s in args.seeds], settings, jobs, None) for r in part]
        write_csv(args.out / "episodes.csv", rows)
        by_part = ratios_by_part(rows)
        write_scalars(
            args.out,
            (
                (f"eval/{beams}_beams/{map_name}/{mode}/median_path_ratio", float(np.median(values)), seed)
                for (seed, beams, map_name), per_mode in by_part.items()
                for mode, values in per_mode.items()
            ),
        )
        write_summary(args.out, summarise(by_part, args, time.perf_counter() - start))
    finally:
        release_results_dir(args.out)


if __name__ == "__main__":
    main()
