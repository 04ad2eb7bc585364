"""What MapSeeker's planning costs per step as mazes grow, beside BugSeeker, which plans nothing.

    python benchmarks/map_seeker_speed.py                          # mazes of 25, 41, 61 and 101 cells a side
    python benchmarks/map_seeker_speed.py --quick --out /tmp/mss   # smoke run, seconds

MapSeeker replans over the box of cells it has seen at every step that changed what it knows
(``Frame.distances``: a shortest-way field to the goal relaxed over the whole box, one sweep per cell of the
longest way). In a maze the ways are long and wind, so the sweeps are many, and the box grows with the maze:
the case where that planning is the slowest. Each ``--sizes`` maze is a perfect maze (one way between any two
cells, corridors one cell wide) carved by a depth-first walk from ``default_rng(--maze-seed + size)``; the UAV
starts in the top-left cell heading north and its goal is the bottom-right cell.

Per size, one learner (``common.learn_goal_learner``: ``--learner-steps`` env steps on the default map, seed
``--learner-seed``) flies ``MapSeeker`` and ``BugSeeker`` through the maze once, at most ``--max-steps`` steps
(``UavGridEnv(grid=maze, speed_control=True)``, no movers, no noise). Timed: the flight's wall time per step,
and, for MapSeeker, the share spent in ``Frame.distances`` (wrapped with a timer, in this script only). Path
ratio: the flown path over the shortest path (``envs.goals.shortest_path_length`` on the true maze; benchmark
only). Every figure is one flight on this machine; timings vary with the machine and its load (the summary
names the machine).

Writes to ``--out``: ``flights.csv`` (one row per size and agent), ``summary.md`` and TensorBoard scalars
(``tensorboard --logdir <out>/tensorboard``).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import numpy as np
from common import (
    add_quarter_look,
    claim_results_dir,
    learn_goal_learner,
    parse_args,
    release_results_dir,
    write_csv,
    write_scalars,
    write_summary,
)

import envs
from envs.checks import integer

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("--sizes", type=integer(5), nargs="+", default=[25, 41, 61, 101], help="maze sides in cells (odd)")
parser.add_argument("--maze-seed", type=integer(0), default=0, help="maze of side n from default_rng(this + n)")
parser.add_argument("--learner-seed", type=integer(0), default=2, help="the learner's seed")
parser.add_argument("--learner-steps", type=integer(1), default=50_000, help="env steps the learner learns for")
parser.add_argument("--max-steps", type=integer(1), default=20_000, help="steps per flight")
parser.add_argument("--quick", action="store_true", help="smoke run: one maze of 15 cells; options given keep theirs")
#: --quick's smoke-run values (options given on the command line keep theirs).
QUICK = {"sizes": [15], "learner_steps": 2_000, "max_steps": 1_000}
add_quarter_look(parser)
parser.add_argument("--out", type=Path, default=Path("results/map_seeker_speed"))
parser.add_argument("--overwrite", action="store_true", help="replace the results of an earlier run in --out")

EARLIER = ("flights.csv", "summary.md", "tensorboard")
AGENTS = ("map_seeker", "bug_seeker")


def maze(size: int, rng: np.random.Generator) -> np.ndarray:
    """A perfect maze of ``size`` x ``size`` cells (odd), True where blocked: a depth-first walk over the cells
    of odd row and column from ``(1, 1)`` opens the wall between each cell and the next it visits."""
    if size % 2 == 0:
        raise ValueError(f"size must be odd (walls and cells alternate), got {size}")
    grid = np.ones((size, size), dtype=bool)
    grid[1, 1] = False
    path = [(1, 1)]
    while path:
        row, col = path[-1]
        steps = [
            (d_row, d_col)
            for d_row, d_col in ((2, 0), (-2, 0), (0, 2), (0, -2))
            if 0 < row + d_row < size - 1 and 0 < col + d_col < size - 1 and grid[row + d_row, col + d_col]
        ]
        if not steps:
            path.pop()
            continue
        d_row, d_col = steps[rng.integers(len(steps))]
        grid[row + d_row // 2, col + d_col // 2] = grid[row + d_row, col + d_col] = False
        path.append((row + d_row, col + d_col))
    return grid


class PlanningTimer:
    """Times every ``Frame.distances`` call while it is entered (evaluation instrumentation, this script only)."""

    def __init__(self) -> None:
        from sb3_adverse.occupancy import Frame

        self.frame, self.seconds, self.calls = Frame, 0.0, 0

    def __enter__(self) -> PlanningTimer:
        plan = self.original = self.frame.distances

        def timed(frame: Any, *args: Any, **kwargs: Any) -> Any:
            start = time.perf_counter()
            try:
                return plan(frame, *args, **kwargs)
            finally:
                self.seconds += time.perf_counter() - start
                self.calls += 1

        self.frame.distances = timed
        return self

    def __exit__(self, *exc: Any) -> None:
        self.frame.distances = self.original


def fly_maze(agent_name: str, learner: Any, size: int, args: argparse.Namespace) -> dict[str, Any]:
    from envs.goals import shortest_path_length
    from sb3_adverse import BugSeeker, MapSeeker
    from sb3_adverse.flights import fly

    grid = maze(size, np.random.default_rng(args.maze_seed + size))
    start, goal = (1, 1), (size - 2, size - 2)
    env = envs.UavGridEnv(grid=grid, start=start, goal=goal, speed_control=True, max_episode_steps=args.max_steps)
    agent = MapSeeker(learner) if agent_name == "map_seeker" else BugSeeker(learner, quarter_look=args.quarter_look)
    with PlanningTimer() as planning:
        began = time.perf_counter()
        flight = fly(agent, env, seed=0)
        wall = time.perf_counter() - began
    shortest = shortest_path_length(grid, start, goal)
    steps = max(flight.steps, 1)
    return {
        "size": size,
        "agent": agent_name,
        "free_cells": int((~grid).sum()),
        "success": flight.success,
        "crashes": len(flight.collisions),
        "steps": flight.steps,
        "path_ratio": flight.path_length / shortest if flight.success else float("inf"),
        "wall_s": wall,
        "ms_per_step": 1000 * wall / steps,
        "planning_calls": planning.calls,
        "planning_share": planning.seconds / wall if wall else 0.0,
    }


def summarise(rows: list[dict[str, Any]], args: argparse.Namespace, wall: float) -> list[str]:
    lines = [
        "# MapSeeker's planning cost per step in mazes, beside BugSeeker",
        "",
        f"Perfect mazes from default_rng({args.maze_seed} + side), start (1, 1) heading north, goal in the "
        f"opposite corner; one flight per maze and agent, at most {args.max_steps:,} steps. Learner: seed "
        f"{args.learner_seed}, {args.learner_steps:,} env steps on the default map. planning: the share of the "
        "flight's wall time in Frame.distances, and its calls. Path ratio: flown / shortest (true maze, "
        f"benchmark only). BugSeeker: quarter_look={args.quarter_look}.",
        "",
        "| side | free cells | agent | reached | crashes | steps | path ratio | ms per step | planning share | "
        "planning calls |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['size']} | {r['free_cells']} | {r['agent']} | {r['success']} | {r['crashes']} | {r['steps']} | "
            f"{r['path_ratio']:.2f} | {r['ms_per_step']:.2f} | {r['planning_share']:.2f} | {r['planning_calls']} |"
        )
    return [*lines, "", f"Wall time {wall:.0f} s."]


def main() -> None:
    args = parse_args(parser, QUICK)
    even = [size for size in args.sizes if size % 2 == 0]
    if even:
        parser.error(f"argument --sizes: a maze's side must be odd, got {even[0]}")
    claim_results_dir(args.out, args.overwrite, EARLIER)
    began = time.perf_counter()
    try:
        learner = learn_goal_learner(args.learner_seed, args.learner_steps, quick=args.quick)
        rows = [fly_maze(agent, learner, size, args) for size in args.sizes for agent in AGENTS]
        write_csv(args.out / "flights.csv", rows)
        write_scalars(
            args.out,
            (
                (f"eval/{r['agent']}/{key}", float(r[key]), r["size"])
                for r in rows
                for key in ("ms_per_step", "planning_share", "steps", "path_ratio")
            ),
        )
        write_summary(args.out, summarise(rows, args, time.perf_counter() - began))
    finally:
        release_results_dir(args.out)


if __name__ == "__main__":
    main()
