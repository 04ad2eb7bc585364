"""Goal reaching with the learned classifier alone: today's GoalSeeker against BugSeeker (the way out at the
collision moment and boundary following out of local minima) and MapSeeker (the shortest way through an
occupancy memory of its own readings), on random maps and on every ``envs.GOAL_MAPS`` map, with one beam and
with three.

    python benchmarks/goal_seeker.py                      # learner seeds 2 3 4, episodes 200_000+: the report
    python benchmarks/goal_seeker.py --seeds 0 1 --episode-seed 100000 --out /tmp/tune   # the tuning set
    python benchmarks/goal_seeker.py --quick --out /tmp/smoke                            # smoke run, seconds
    python benchmarks/goal_seeker.py --movers 4 --out results/goal_seeker_movers         # among 4 movers
    python benchmarks/goal_seeker.py --sensor-noise 0.05 --out results/goal_seeker_noise  # behind sensor noise
    python benchmarks/goal_seeker.py --movers 4 --beams 3 --per-beam-learner --jobs 2 --out results/goal_seeker_per_beam

Per learner seed: ``AdverseEventLearner("LstmCollisionPolicy", UavGridEnv(grid=DEFAULT_MAP, speed_control=True),
seed=s).learn(--learner-steps)``; then, for each ``--beams`` (the learner, trained with one beam, judges the
forward event ``obs[:window + 1]``; BugSeeker judges the other beams' windows as if facing them, MapSeeker marks
what every beam reads in its memory), each agent flies

- ``random``: ``--episodes`` episodes of ``UavGridEnv(goal="random", randomize_map=True, speed_control=True,
  max_episode_steps=--max-steps)``, episode ``i`` from ``reset(seed=--episode-seed + i)``;
- every ``GOAL_MAPS`` map: ``--map-starts`` random starts at least 10 cells from the goal with random headings,
  from ``np.random.default_rng(--episode-seed + s)``.

Path ratio: the flown path length over the shortest path (Dijkstra on the true free cells, 8-connected, diagonal
sqrt(2): ``envs.goals.shortest_path_length``, computed here, never by the agents), for successful episodes;
the summary gives its median. Tune on learner seeds 0-1 and episode seeds 100_000+, report on 2-4 and 200_000+.

MapSeeker flies with ``presume_gap=--presume-gap`` and, among movers, ``forget_after=--forget-after`` and
``mover_cost=--mover-cost`` (30 and 10 were chosen on the tuning set, learner seeds 0-1 among 4 movers: forget
after 3, 10, 30 steps, then a mover cost of 0, 3, 10, 30) and ``mover_clearance=--mover-clearance`` (8: 4 was
chosen on the same set after those, from 0, 2, 4, 8 steps of following what it saw move; 8 since tracks turn back at
walls) and
``mover_lookahead=--mover-lookahead`` (2, chosen on the same learners with 7 beams, episodes 100,000-104,999:
keeping clear of the tracks for one step or two) and ``mover_suspect=--mover-suspect`` (2 with 3 beams or more, 0
with one: the same learners, 2,000 episodes each from 101,000, 103,000, 105,000 and 107,000 with 7 beams, among 0,
1, 2, 3 cells, then guessing only about what is seen alone, and from 101,000 and 103,000 with 1 and 3 beams:
README, "What is first seen near") and ``mover_turn_unseen`` (with 3 beams or more: the same sets, README,
"Out of sight"), and among movers behind noise ``free_margin=1`` (``common.AMONG_MOVERS_BEHIND_NOISE``: the
same learners retrained in that world, README, "Among movers and behind noise at once").

``--movers K`` and ``--sensor-noise p`` put the learner's training env and every flight in that world (the
learner then explores with dynamic.py's forward-biased random movements, ``common.MOVING_LEARNER``); among
movers ``bug_seeker_shield`` (``BugSeeker(shield=True)``) flies too, and behind noise ``bug_seeker_confirm``
and ``map_seeker_confirm`` (``BugSeeker(confirm=True)``, ``MapSeeker(confirm=True)``). Each crash
into a mover is also checked, from the flight's true map and movers (evaluation only), for whether any beam
showed the mover that hit in the ``window`` observations before it: one the observation could not show is
*unseen*.

``--per-beam-learner`` also trains, per seed, the same learner on the default map with 3 beams (a new learner of
several beams: ``beam_model="per_beam"``), and where the flying env has 3 beams ``bug_seeker_per_beam``
(``BugSeeker`` with it) and ``map_seeker_per_beam`` fly too: BugSeeker judges each diagonal by the learner's
forward term and the way ahead by every beam, where the one-beam learner sees the forward beam alone.

``--learner-hyperparams KEY:VALUE ...`` (as dynamic.py's) sets more of the learners' constructor arguments, over
those defaults, e.g. ``policy_kwargs:{'optimizer_kwargs':{'weight_decay':1e-4}}``; the summary names them.

Writes to ``--out``: ``summary.md``, ``episodes.csv`` (one row per episode), ``escape.png`` (every agent from the
``u_shape`` map's start, first seed, one beam and three), and TensorBoard scalars per agent, beams, map set and
seed (``tensorboard --logdir <out>/tensorboard``).
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
from common import (
    FEW_BEAMS,
    GUESS_MIN_BEAMS,
    MAP_SEEKER_AMONG_MOVERS,
    SIGHTINGS,
    add_learner_hyperparams,
    add_quarter_look,
    claim_results_dir,
    describe_goal_learner,
    hitter,
    learn_goal_learner,
    map_seeker_settings,
    parse_args,
    path_ratios,
    release_results_dir,
    run_grid,
    sighting,
    write_csv,
    write_scalars,
    write_summary,
)

from envs.checks import integer, number

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("--seeds", type=integer(0), nargs="+", default=[2, 3, 4], help="learner seeds (tuning used 0 1)")
parser.add_argument("--episode-seed", type=integer(0), default=200_000, help="first episode seed (tuning used 100000)")
parser.add_argument("--learner-steps", type=integer(1), default=50_000, help="env steps the learner learns for")
parser.add_argument("--episodes", type=integer(1), default=200, help="random-map episodes per agent")
parser.add_argument("--map-starts", type=integer(1), default=50, help="random starts per GOAL_MAPS map")
parser.add_argument("--max-steps", type=integer(1), default=300, help="steps per episode")
parser.add_argument(
    "--beams", type=int, choices=(1, 3, 5, 7), nargs="+", default=[1, 3], help="beams of the flying env"
)
parser.add_argument(
    "--reverse-after", type=integer(1), default=120, help="BugSeeker: forward moves before turning back"
)
parser.add_argument("--leave-margin", type=number(0), default=1.0, help="BugSeeker: progress needed to leave")
add_quarter_look(parser)
parser.add_argument("--presume-gap", type=integer(0), default=0, help="MapSeeker: cells of a wall gap presumed closed")
parser.add_argument(
    "--forget-after",
    type=integer(1),
    default=MAP_SEEKER_AMONG_MOVERS["forget_after"],
    help="MapSeeker among movers: steps a cell seen blocked is remembered",
)
parser.add_argument(
    "--mover-cost",
    type=number(0),
    default=MAP_SEEKER_AMONG_MOVERS["mover_cost"],
    help="MapSeeker among movers: extra cost of passing near a change",
)
parser.add_argument(
    "--mover-clearance",
    type=integer(0),
    default=MAP_SEEKER_AMONG_MOVERS["mover_clearance"],
    help="MapSeeker among movers: steps it follows what it saw move",
)
parser.add_argument(
    "--mover-lookahead",
    type=int,
    choices=(1, 2),
    default=MAP_SEEKER_AMONG_MOVERS["mover_lookahead"],
    help="MapSeeker among movers: steps ahead it keeps out of the way of what it saw move",
)
parser.add_argument(
    "--mover-suspect",
    type=integer(0),
    default=None,
    help="MapSeeker among movers: cells from the UAV within which what it first sees alone may be moving "
    f"(default: {MAP_SEEKER_AMONG_MOVERS['mover_suspect']} with {GUESS_MIN_BEAMS} beams or more, 0 with fewer)",
)
parser.add_argument("--movers", type=integer(0), default=0, help="moving obstacles, while learning and while flying")
parser.add_argument("--sensor-noise", type=number(0, 1), default=0.0, help="sensor noise, while learning and flying")
parser.add_argument(
    "--per-beam-learner",
    action="store_true",
    help="also learn on 3 beams (beam_model='per_beam') and fly BugSeeker with it where the env has 3 beams",
)
add_learner_hyperparams(parser)
parser.add_argument("--jobs", type=integer(1), default=1, help="learner seeds run at once, in worker processes")
parser.add_argument(
    "--quick",
    action="store_true",
    help="smoke run: 1 seed, 2,000 learner steps, few episodes; options given keep theirs",
)
#: --quick's smoke-run values (options given on the command line keep theirs).
QUICK = {"seeds": lambda seeds: seeds[:1], "learner_steps": 2_000, "episodes": 4, "map_starts": 2}
parser.add_argument("--out", type=Path, default=Path("results/goal_seeker"))
parser.add_argument("--overwrite", action="store_true", help="replace the results of an earlier run in --out")

EARLIER = ("summary.md", "episodes.csv", "escape.png", "tensorboard")


def episode_scalars(records: list[dict[str, Any]]) -> list[tuple[str, float | None, int]]:
    """Per agent, beams, map set and learner seed (the step): success rate, crashes per episode and the median
    path ratio of the arrivals, as TensorBoard scalars ``eval/<agent>_<beams>beams/<set>/<figure>``."""
    groups: dict[tuple, list[dict[str, Any]]] = {}
    for r in records:
        groups.setdefault((r["agent"], r["beams"], r["set"], r["seed"]), []).append(r)
    scalars = []
    for (agent, beams, name, seed), rows in groups.items():
        ratios = path_ratios(rows)
        tag = f"eval/{agent}_{beams}beams/{name}"
        scalars += [
            (f"{tag}/success_rate", float(np.mean([r["success"] for r in rows])), seed),
            (f"{tag}/crashes_per_episode", float(np.mean([r["crashes"] for r in rows])), seed),
            (f"{tag}/median_path_ratio", float(np.median(ratios)) if len(ratios) else None, seed),
        ]
    return scalars


def fly_set(agent: Any, env: Any, episodes: int, seed: int, options: list | None) -> list[dict[str, Any]]:
    from envs.goals import shortest_path_length
    from sb3_adverse import fly_to_goals

    stats = fly_to_goals(agent, env, episodes, seed=seed, options=options, keep_flights=True)
    config = env.unwrapped.config
    rows = []
    for i, flight in enumerate(stats.flights):
        hits = [step for step, cause in zip(flight.collisions, flight.causes) if cause == "mover"]
        hitters = [hitter(flight, s, config.max_speed) for s in hits]
        view = (config.beams, config.max_range, config.window)
        seen = [sighting(flight, s, h, *view) for s, h in zip(hits, hitters)]
        unseen = [s for s in seen if s != SIGHTINGS[0]]
        never_seen = [s for s in seen if s == SIGHTINGS[2]]
        in_place = [s for s in hits if tuple(flight.positions[s]) == tuple(flight.positions[s - 1])]
        shortest = shortest_path_length(flight.grid, tuple(flight.positions[0]), tuple(flight.goal))
        ratio = flight.path_length / shortest if flight.success and shortest > 0 else math.nan
        rows.append(
            {
                "episode": i,
                "success": int(flight.success),
                "crashes": len(flight.collisions),
                "mover_crashes": len(hits),
                "unseen_mover_crashes": len(unseen),
                "never_seen_mover_crashes": len(never_seen),
                "in_place_mover_crashes": len(in_place),
                "truncated": int(flight.truncated),
                "steps": flight.steps,
                "path_length": round(flight.path_length, 3),
                "shortest": round(shortest, 3),
                "path_ratio": round(ratio, 4),
            }
        )
    return rows


def map_starts(env: Any, seed: int, n: int) -> list[dict[str, Any]]:
    """``n`` episode options for ``env`` (a ``GOAL_MAPS`` map): random starts at least 10 cells from its goal,
    with random headings, from ``np.random.default_rng(seed)``."""
    from envs.goals import random_reachable_cell
    from envs.physics import N_HEADINGS

    goal, cells = env.reset()[1]["goal"], env.unwrapped.grid
    rng = np.random.default_rng(seed)
    return [
        {"start": random_reachable_cell(rng, cells, goal, 10), "heading": int(rng.integers(N_HEADINGS))}
        for _ in range(n)
    ]


def map_seeker_memory(config: dict[str, Any], beams: int) -> dict[str, Any]:
    """MapSeeker's keyword arguments flown with ``beams`` beams: ``common.map_seeker_settings``'s (its guesses
    about movers only with ``GUESS_MIN_BEAMS`` beams or more), but for what the command line sets: the mover
    settings, and ``--mover-suspect`` where given, for every number of beams. Behind noise alone none of the
    world's settings: ``confirm`` (``MAP_SEEKER_BEHIND_NOISE``) flies as an agent of its own."""
    memory = {"presume_gap": config["presume_gap"]}
    if config["movers"]:
        memory |= map_seeker_settings(config["movers"], config.get("sensor_noise", 0.0), beams)
        memory |= {k: config[k] for k in MAP_SEEKER_AMONG_MOVERS if config.get(k) is not None}
    return memory


def run_seed(seed: int, config: dict[str, Any]) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    import torch as th

    import envs
    from sb3_adverse import BugSeeker, GoalSeeker, MapSeeker
    from sb3_adverse.flights import fly

    th.set_num_threads(1)
    world = {"movers": config["movers"], "sensor_noise": config["sensor_noise"]}
    learn = {"quick": config["quick"], "hyperparams": config["learner_hyperparams"], **world}
    learner = learn_goal_learner(seed, config["learner_steps"], **learn)
    bug = {k: config[k] for k in ("reverse_after", "leave_margin", "quarter_look")}
    beam_learner = None
    if config["per_beam_learner"]:  # a learner of the 3 beams it flies with
        beam_learner = learn_goal_learner(seed, config["learner_steps"], beams=3, **learn)
    records, pictures = [], {}
    for beams in config["beams"]:
        memory = map_seeker_memory(config, beams)
        agents = {
            "goal_seeker": GoalSeeker(learner),
            "bug_seeker": BugSeeker(learner, **bug),
            "map_seeker": MapSeeker(learner, **memory),
        }
        if config["movers"]:  # also behind the learner's veto of rotations and speed changes predicted to be hit
            agents["bug_seeker_shield"] = BugSeeker(learner, **bug, shield=True)
        if config["sensor_noise"]:  # also looking again before a move a misread cell would forbid
            agents["bug_seeker_confirm"] = BugSeeker(learner, **bug, confirm=True)
            agents["map_seeker_confirm"] = MapSeeker(learner, **memory, confirm=True)
        if beam_learner is not None and beams == 3:
            agents["bug_seeker_per_beam"] = BugSeeker(beam_learner, **bug)
            agents["map_seeker_per_beam"] = MapSeeker(beam_learner, **memory)
        for name, agent in agents.items():
            common = {"seed": seed, "beams": beams, "agent": name}
            env = envs.UavGridEnv(
                goal="random",
                randomize_map=True,
                speed_control=True,
                max_episode_steps=config["max_steps"],
                beams=beams,
                **world,
            )
            rows = fly_set(agent, env, config["episodes"], config["episode_seed"], None)
            records += [common | {"set": "random"} | r for r in rows]
            for map_name, grid in envs.GOAL_MAPS.items():
                env = envs.UavGridEnv(
                    grid=grid, speed_control=True, max_episode_steps=config["max_steps"], beams=beams, **world
                )
                starts = map_starts(env, config["episode_seed"] + seed, config["map_starts"])
                rows = fly_set(agent, env, len(starts), 0, starts)
                records += [common | {"set": map_name} | r for r in rows]
                if map_name == "u_shape":
                    pictures[f"{name}, {beams} beam{'s' if beams > 1 else ''}, u_shape"] = fly(agent, env)
    return records, pictures


def summarize(records: list[dict[str, Any]], args: argparse.Namespace, config: dict[str, Any]) -> list[str]:
    import envs

    sets = ["random", *envs.GOAL_MAPS, "concave (3 maps)"]
    world = f"{config['movers']} movers, sensor noise {config['sensor_noise']}"
    learner = describe_goal_learner(config["movers"], config["learner_hyperparams"])
    lines = [
        "# Goal reaching with the learned classifier: GoalSeeker, BugSeeker, MapSeeker "
        f"(learner seeds {args.seeds}; {world})",
        "",
        f"World, while learning and while flying: {world}. "
        f"Learner: {learner}, {config['learner_steps']:,} env steps on the default map, seeds {args.seeds}. "
        f"random: {config['episodes']} episodes of random map, start and goal from reset(seed={config['episode_seed']}"
        f" + i); maps: {config['map_starts']} random starts (>= 10 cells from the goal) per map from "
        f"default_rng({config['episode_seed']} + seed). Episodes of at most {config['max_steps']} steps. "
        "Tuning used learner seeds 0-1 and episode seeds 100,000+; "
        + (
            "this run is on the reporting seeds (learner 2-4, episodes 200,000+)."
            if args.seeds == [2, 3, 4] and config["episode_seed"] == 200_000
            else "this run is NOT the reporting set."
        )
        + f" BugSeeker: reverse_after={config['reverse_after']}, leave_margin={config['leave_margin']}, "
        f"quarter_look={config['quarter_look']}. "
        + f"MapSeeker: presume_gap={config['presume_gap']}"
        + ("".join(f", {k}={v}" for k, v in map_seeker_memory(config, GUESS_MIN_BEAMS).items() if k != "presume_gap"))
        + (
            f" ({' and '.join(f'{k}={v}' for k, v in FEW_BEAMS.items() if config.get(k) is None)} with fewer than"
            f" {GUESS_MIN_BEAMS} beams)"
            if config["movers"]
            else ""
        )
        + ". "
        + "Success and crashes pooled over seeds; path ratio = flown / shortest path (true map, benchmark only), "
        "median over successful episodes; steps: mean over successful episodes. mover crashes (unseen / never "
        "seen / in place): crashes into a mover, and of those the ones where no beam showed the mover that hit in "
        "the window of observations before, where none had shown it since the episode began, and where the UAV "
        "had not moved in that step (it turned, changed speed or its forward move was blocked) (the true map and "
        "movers, benchmark only).",
        "",
        "| beams | agent | set | episodes | success | crashes | mover crashes (unseen / never seen / in place) | "
        "truncated | median path ratio | mean steps to goal |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for beams in config["beams"]:
        for agent in dict.fromkeys(r["agent"] for r in records):
            for s in sets:
                names = envs.CONCAVE_GOAL_MAPS if s.startswith("concave") else (s,)
                rows = [r for r in records if r["beams"] == beams and r["agent"] == agent and r["set"] in names]
                if not rows:
                    continue
                ok = [r for r in rows if r["success"]]
                ratio = np.median([r["path_ratio"] for r in ok]) if ok else math.nan
                steps = np.mean([r["steps"] for r in ok]) if ok else math.nan
                kinds = " / ".join(
                    str(sum(r[f"{kind}_mover_crashes"] for r in rows)) for kind in ("unseen", "never_seen", "in_place")
                )
                lines.append(
                    f"| {beams} | {agent} | {s} | {len(rows)} | {len(ok) / len(rows):.3f} | "
                    f"{sum(r['crashes'] for r in rows)} | {sum(r['mover_crashes'] for r in rows)} "
                    f"({kinds}) | {sum(r['truncated'] for r in rows)} | "
                    f"{ratio:.2f} | {steps:.1f} |"
                )
    return lines


def main() -> None:
    args = parse_args(parser, QUICK)
    claim_results_dir(args.out, args.overwrite, EARLIER)
    config = {
        "learner_steps": args.learner_steps,
        "episodes": args.episodes,
        "map_starts": args.map_starts,
        "max_steps": args.max_steps,
        "beams": args.beams,
        "episode_seed": args.episode_seed,
        "reverse_after": args.reverse_after,
        "leave_margin": args.leave_margin,
        "quarter_look": args.quarter_look,
        "presume_gap": args.presume_gap,
        "forget_after": args.forget_after,
        "mover_cost": args.mover_cost,
        "mover_clearance": args.mover_clearance,
        "mover_lookahead": args.mover_lookahead,
        "mover_suspect": args.mover_suspect,
        "movers": args.movers,
        "sensor_noise": args.sensor_noise,
        "per_beam_learner": args.per_beam_learner,
        "learner_hyperparams": args.learner_hyperparams,
        "quick": args.quick,
    }
    start = time.perf_counter()
    try:
        from sb3_adverse.plotting import save_flights

        def report(result: tuple[list[dict[str, Any]], dict[str, Any]]) -> None:
            print(f"seed {result[0][0]['seed']}: {time.perf_counter() - start:.0f} s", flush=True)

        per_seed = run_grid(run_seed, [(seed,) for seed in args.seeds], config, args.jobs, None, on_result=report)
        records = [r for seed_records, _ in per_seed for r in seed_records]
        pictures = per_seed[0][1]  # the first seed's
        write_csv(args.out / "episodes.csv", records)
        write_scalars(args.out, episode_scalars(records))
        save_flights(pictures, args.out / "escape.png", columns=2)
        lines = summarize(records, args, config)
        lines += ["", f"Wall time {time.perf_counter() - start:.0f} s."]
        write_summary(args.out, lines)
    finally:
        release_results_dir(args.out)


if __name__ == "__main__":
    main()
