"""How far MapSeeker's crashes among movers could fall with perfect foresight of what its beams showed it.

    python benchmarks/seen_mover_bound.py                       # goal_seeker.py's reporting learners and episodes
    python benchmarks/seen_mover_bound.py --seeds 0 1 --episode-seed 100000 --out /tmp/smb   # the tuning set
    python benchmarks/seen_mover_bound.py --quick --out /tmp/smb  # smoke run, seconds

Issue 11 asks, among 4 movers, for crashes per episode at most 1/5 of PPO behind the shield's. MapSeeker (7
beams, ``goal_seeker.py --movers 4 --beams 7``) crashes about twice that often, a little above the one-step
ceiling of ``mover_foresight_bound.py`` (every action that collides now replaced by one that does not), while a
veto of two steps over the true world would meet the target many times over. That veto knows every mover, seen
or not. This script asks how much of the gap is the sensor's: each flight of MapSeeker is flown again on the
same episodes with an oracle veto of ``--depth`` steps (``mover_foresight_bound.OracleVeto``: an action kept
where some choice of the next ones survives that many steps, else the first that does) that plans over a copy
of the world holding only some of the movers, each where it truly is and on its true heading:

- ``seeker``: no veto (MapSeeker as goal_seeker.py flies it; it reproduces that run's crashes);
- ``veto_all``: every mover (the veto of ``mover_foresight_bound.py``, around MapSeeker);
- ``veto_seen_ever``: only the movers some beam has shown since the episode began (the first thing a beam saw,
  ``common.first_seen``): perfect tracking of everything the UAV ever saw, and of how it moves;
- ``veto_seen_K`` for each K of ``--within``: only the movers a beam showed in the last K observations (3 is
  the learner's window, what its event holds; longer is a memory of sightings, as MapSeeker's tracks are).

These are evaluation tools: they read the true map and movers and never reach the learner. The copies without
the unseen movers let the seen ones move as if the others were not there (they reverse on each other), so a
veto may now and then be wrong about a seen mover that an unseen one would have turned. Where the veto replaces
an action, MapSeeker's memory is told the action flown (its dead reckoning follows the actions).

Per learner seed: ``goal_seeker.py``'s learner among movers (``common.learn_goal_learner``: 50,000 env steps on
the default map with 4 movers), then ``--episodes`` random-map goal episodes of ``--beams`` beams per mode,
episode ``i`` from ``reset(seed=--episode-seed + i)``, at most ``--max-steps`` steps. Tune on learner seeds 0-1
and episodes 100,000+; the defaults are goal_seeker.py's reporting set (2-4, 200,000+).

Writes to ``--out``: ``runs.csv`` (one row per seed and mode), ``summary.md`` and TensorBoard scalars
(``tensorboard --logdir <out>/tensorboard``).
"""

from __future__ import annotations

import argparse
import copy
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
from common import (
    claim_results_dir,
    first_seen,
    learn_goal_learner,
    map_seeker_settings,
    mean_std,
    parse_args,
    release_results_dir,
    run_grid,
    write_csv,
    write_scalars,
    write_summary,
)

from envs.checks import integer

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("--seeds", type=integer(0), nargs="+", default=[2, 3, 4], help="learner seeds (tuning used 0 1)")
parser.add_argument("--episode-seed", type=integer(0), default=200_000, help="first episode seed (tuning used 100000)")
parser.add_argument("--episodes", type=integer(1), default=1_000, help="random-map episodes per learner and mode")
parser.add_argument("--max-steps", type=integer(1), default=300, help="steps per episode")
parser.add_argument("--beams", type=int, choices=(3, 5, 7), default=7, help="beams of the flying env")
parser.add_argument("--movers", type=integer(0), default=4, help="moving obstacles, while learning and while flying")
parser.add_argument("--learner-steps", type=integer(1), default=50_000, help="env steps the learner learns for")
parser.add_argument("--depth", type=integer(1), default=2, help="steps the oracle veto looks ahead")
parser.add_argument(
    "--within", type=integer(1), nargs="+", default=[3, 6, 12], help="observations of the veto's memories of sightings"
)
parser.add_argument(
    "--ppo-runs",
    type=Path,
    default=Path("results/shielded_navigation_movers_groups/runs.csv"),
    help="shielded_navigation.py's runs.csv among the same movers (PPO behind the shield: the target's figure)",
)
parser.add_argument(
    "--jobs", type=integer(1), default=os.cpu_count() or 1, help="parallel worker processes (one per seed)"
)
parser.add_argument(
    "--quick",
    action="store_true",
    help="smoke run: 1 seed, 2,000 learner steps, 3 episodes; options given keep theirs",
)
#: --quick's smoke-run values (options given on the command line keep theirs).
QUICK = {"seeds": lambda seeds: seeds[:1], "episodes": 3, "learner_steps": 2_000}
parser.add_argument("--out", type=Path, default=Path("results/seen_mover_bound"))
parser.add_argument("--overwrite", action="store_true", help="replace the results of an earlier run in --out")

EARLIER = ("runs.csv", "summary.md", "tensorboard")


def modes(within: list[int]) -> list[str]:
    """The flights of one learner: the seeker alone, then vetoed knowing every mover, every one seen, and those
    seen in the last K observations for each K of ``within``."""
    return ["seeker", "veto_all", "veto_seen_ever", *(f"veto_seen_{k}" for k in within)]


def world_seeing(env: Any, movers: list[int]) -> Any:
    """Evaluation only: a copy of ``env`` (a ``UavGridEnv``) holding only the movers of index ``movers``, each
    where it is and on its heading, in their order of moving."""
    world = copy.deepcopy(env.unwrapped)
    keep = np.sort(np.asarray(list(movers), dtype=np.int64))
    world._cells = world._cells[keep].reshape(-1, 1)
    world._mover_headings = world._mover_headings[keep].reshape(-1, 1)
    return world


class SeenVeto:
    """Evaluation only: MapSeeker's action, vetoed by an oracle of ``depth`` steps
    (``mover_foresight_bound.OracleVeto``) that plans over :func:`world_seeing` of the movers it is allowed to
    know: ``"all"``, those a beam showed since the episode began (``"ever"``) or in the last ``seeing``
    observations (an int). ``env`` is the env being flown; ``vetoes`` counts the replacements."""

    def __init__(self, agent: Any, env: Any, depth: int, seeing: str | int) -> None:
        self.agent, self.env, self.depth, self.seeing = agent, env, depth, seeing
        self.vetoes = 0
        self.last_seen: dict[int, int] = {}
        self.step = 0

    def _known(self) -> list[int]:
        base = self.env.unwrapped
        config = base.config
        movers = base.movers
        if self.seeing == "all":
            return list(range(len(movers)))
        offsets = base._offsets.tolist()
        shown = first_seen(base.grid, movers, base._row, base._col, base._heading, offsets, config.max_range)
        for k in shown.values():
            if k is not None:
                self.last_seen[k] = self.step
        since = 0 if self.seeing == "ever" else self.step - int(self.seeing) + 1
        return sorted(k for k, step in self.last_seen.items() if step >= since)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        from mover_foresight_bound import OracleVeto

        if episode_start is not None and np.asarray(episode_start).any():
            self.last_seen, self.step = {}, 0
        world = world_seeing(self.env, self._known())
        veto = OracleVeto(self.agent, world, self.depth)
        actions, state = veto.predict(observation, state, episode_start, deterministic)
        if veto.vetoes:
            self.vetoes += 1
            if state is not None:  # tell MapSeeker's memory what is flown: it dead-reckons from the actions
                state[0][0].last_action = int(np.asarray(actions).reshape(-1)[0])
        self.step += 1
        return actions, state


def run_seed(seed: int, settings: dict[str, Any]) -> list[dict[str, Any]]:
    """One learner seed's flights in every mode."""
    import torch as th
    from goal_seeker import fly_set

    import envs
    from sb3_adverse import MapSeeker

    th.set_num_threads(1)
    learner = learn_goal_learner(seed, settings["learner_steps"], movers=settings["movers"], quick=settings["quick"])
    rows = []
    for mode in modes(settings["within"]):
        start = time.perf_counter()
        env = envs.UavGridEnv(
            goal="random",
            randomize_map=True,
            speed_control=True,
            max_episode_steps=settings["max_steps"],
            beams=settings["beams"],
            movers=settings["movers"],
        )
        agent = MapSeeker(learner, **map_seeker_settings(settings["movers"], 0.0, settings["beams"]))
        seeing = mode.removeprefix("veto_seen_").removeprefix("veto_")
        seeing = int(seeing) if seeing.isdigit() else seeing
        flown = agent if mode == "seeker" else SeenVeto(agent, env, settings["depth"], seeing)
        flights = fly_set(flown, env, settings["episodes"], settings["episode_seed"], None)
        n = len(flights)
        rows.append(
            {
                "seed": seed,
                "mode": mode,
                "episodes": n,
                "success_rate": sum(f["success"] for f in flights) / n,
                "crashes": sum(f["crashes"] for f in flights),
                "crashes_per_episode": sum(f["crashes"] for f in flights) / n,
                "mover_crashes": sum(f["mover_crashes"] for f in flights),
                "never_seen_mover_crashes": sum(f["never_seen_mover_crashes"] for f in flights),
                "in_place_mover_crashes": sum(f["in_place_mover_crashes"] for f in flights),
                "truncated": sum(f["truncated"] for f in flights),
                "mean_steps": float(np.mean([f["steps"] for f in flights])),
                "vetoes": getattr(flown, "vetoes", 0),
                "wall_s": round(time.perf_counter() - start, 1),
            }
        )
    return rows


def summarise(rows: list[dict[str, Any]], target: float | None, args: argparse.Namespace, wall: float) -> list[str]:
    lines = [
        f"# MapSeeker among {args.movers} movers with perfect foresight of what its beams showed ({args.beams} beams)",
        "",
        f"Evaluation tools that read the truth. goal_seeker.py's learner among movers (seeds {args.seeds}, "
        f"{args.learner_steps:,} env steps), MapSeeker as goal_seeker.py flies it, {args.episodes} random-map goal "
        f"episodes per seed and mode (seeds {args.episode_seed}+, at most {args.max_steps} steps). The oracle veto "
        f"of {args.depth} steps keeps an action only where some choice of the next ones survives {args.depth} "
        "steps in a copy of the world holding the movers it may know (each where it is, on its heading), else "
        "takes the first that does.",
        "",
        "| mode | movers the veto knows | success | crashes per episode (mean +- std over seeds) | crashes | by movers "
        "(never seen) | in place | vetoes | mean steps |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    known = {
        "seeker": "- (no veto)",
        "veto_all": "every mover",
        "veto_seen_ever": "those a beam showed since the episode began",
    } | {f"veto_seen_{k}": f"those a beam showed in the last {k} observations" for k in args.within}
    per_mode = {}
    for mode in modes(args.within):
        mine = [r for r in rows if r["mode"] == mode]
        n = sum(r["episodes"] for r in mine)
        crashes = sum(r["crashes"] for r in mine)
        per_mode[mode] = crashes / n
        lines.append(
            f"| {mode} | {known[mode]} | {sum(r['success_rate'] * r['episodes'] for r in mine) / n:.3f} | "
            f"{crashes / n:.4f} ({mean_std([r['crashes_per_episode'] for r in mine], 4)}) | {crashes} | "
            f"{sum(r['mover_crashes'] for r in mine)} ({sum(r['never_seen_mover_crashes'] for r in mine)}) | "
            f"{sum(r['in_place_mover_crashes'] for r in mine)} | {sum(r['vetoes'] for r in mine)} | "
            f"{np.mean([r['mean_steps'] for r in mine]):.1f} |"
        )
    lines.append("")
    if target is not None:
        lines.append(
            f"Target: crashes per episode <= 1/5 of PPO behind the shield's {target:.4f} ({args.ppo_runs}), so <= "
            f"{target / 5:.4f}. "
            + "; ".join(f"{m} {per_mode[m]:.4f} ({per_mode[m] / (target / 5):.2f}x the target)" for m in per_mode)
            + "."
        )
        lines.append("")
    return [*lines, f"Wall time {wall:.0f} s."]


def main() -> None:
    args = parse_args(parser, QUICK)
    if args.depth < 1:
        raise SystemExit(f"--depth must be >= 1 (steps the veto looks ahead), got {args.depth}")
    if args.episodes < 1:
        raise SystemExit(f"--episodes must be >= 1, got {args.episodes}")
    if min(args.within) < 1:
        raise SystemExit(f"--within: observations must be >= 1, got {args.within}")
    claim_results_dir(args.out, args.overwrite, EARLIER)
    start = time.perf_counter()
    try:
        from mover_foresight_bound import ppo_shielded_crashes

        settings = {
            "episodes": args.episodes,
            "episode_seed": args.episode_seed,
            "max_steps": args.max_steps,
            "beams": args.beams,
            "movers": args.movers,
            "learner_steps": args.learner_steps,
            "depth": args.depth,
            "within": args.within,
            "quick": args.quick,
        }
        jobs = max(1, min(args.jobs, len(args.seeds)))
        rows = [r for part in run_grid(run_seed, [(s,) for s in args.seeds], settings, jobs, None) for r in part]
        write_csv(args.out / "runs.csv", rows)
        write_scalars(
            args.out,
            (
                (f"eval/{r['mode']}/{key}", r[key], r["seed"])
                for r in rows
                for key in ("success_rate", "crashes_per_episode")
            ),
        )
        target = None if args.quick else ppo_shielded_crashes(args.ppo_runs)
        write_summary(args.out, summarise(rows, target, args, time.perf_counter() - start))
    finally:
        release_results_dir(args.out)


if __name__ == "__main__":
    main()
