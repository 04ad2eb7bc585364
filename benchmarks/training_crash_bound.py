"""How few training crashes a one-step decision on the learner's event could meet, learning nothing: a bound.

    python benchmarks/training_crash_bound.py [--configs b1 b3] [--seeds 1 2 3 4 5] [--jobs 2]
    python benchmarks/training_crash_bound.py --quick --out /tmp/bound     # smoke run (the first world), seconds

dynamic.py asks the learner to crash at most 1/5 as often as the best RL baseline while it learns: ``--steps``
env steps on the training map of its seed. event_policy_bound.py measured what one-step decisions from the event
reach on the held-out flights, with risks no learner could have; this script asks the same of the training
flights. For each world and seed it samples ``--states`` oracle-labelled states (``sb3_adverse.sample_states``,
two thirds flown ``FORWARD_BIASED`` like the learner explores, one third uniformly) on *the training map itself*,
fits event_policy_bound.py's policy to them (one beam: the table of collision frequencies per event and action;
three beams: the reference, a classifier of the event fitted on the labels), and flies it on the training map for
the learner's budget as dynamic.py flies its oracle and random flight there (``dynamic.fly_training_map``:
episodes of at most 1000 steps, a collision ends one), at each of ``--thresholds``. Its crashes are those of a
decision that knows from the first step what the learner's event can tell, and spends nothing on learning it.
Everything here reads the truth (the oracle's labels on the map flown): an evaluation tool, nothing reaches a
learner, and its figure is a bound a learner would be lucky to reach, not a method. It is optimistic in what it
knows, not in how it flies: it flies deterministically, so on one map it can meet a mover's beat again and again
where a learner's random movements would not (in the first run the learner of one seed of five crashed less), and
it is a bound on the mean over seeds rather than on each seed.

The learner's, the RL baselines' and the oracle's training crashes are read from dynamic.py's ``--runs``
(runs.csv, of a run with the same ``--movers`` and ``--steps``: a run of others is refused by the option that
differs, before any work).

Writes to ``--out``: ``summary.md``, ``bounds.csv`` (one row per world, seed and threshold) and TensorBoard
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
    claim_results_dir,
    mean_std,
    parse_args,
    release_results_dir,
    run_grid,
    write_csv,
    write_summary,
)
from dynamic import CONFIGS
from event_policy_bound import EventTablePolicy, check_runs, dynamic_figures, fitted_decision, rl_labels

from envs.checks import integer, number

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("--configs", nargs="+", choices=tuple(CONFIGS), default=["b1", "b3"], help="dynamic.py's worlds")
parser.add_argument("--seeds", type=integer(0), nargs="+", default=[1, 2, 3, 4, 5], help="dynamic.py's reporting seeds")
parser.add_argument("--states", type=integer(1), default=100_000, help="oracle-labelled states per world and seed")
parser.add_argument("--thresholds", type=number(0, 1), nargs="+", default=[0.5, 0.2, 0.1, 0.05, 0.02])
parser.add_argument(
    "--epochs", type=integer(1), default=6, help="passes of the 3-beam worlds' reference over the states"
)
parser.add_argument("--movers", type=integer(0), default=4, help="dynamic.py's --movers")
parser.add_argument("--steps", type=integer(1), default=50_000, help="dynamic.py's --steps: the training budget")
parser.add_argument("--runs", type=Path, default=Path("results/dynamic/runs.csv"), help="dynamic.py's runs.csv")
parser.add_argument("--jobs", type=integer(1), default=os.cpu_count() or 1, help="parallel worker processes")
parser.add_argument(
    "--quick",
    action="store_true",
    help="smoke run: the first world, 1 seed, a few thousand states; options given keep theirs",
)
#: --quick's smoke-run values (options given on the command line keep theirs).
QUICK = {"seeds": lambda seeds: seeds[:1], "configs": lambda configs: configs[:1], "states": 3_000, "steps": 300}
parser.add_argument("--out", type=Path, default=Path("results/training_crash_bound"))
parser.add_argument("--overwrite", action="store_true", help="replace the results of an earlier run in --out")


def run(config: str, seed: int, settings: dict[str, Any]) -> list[dict[str, Any]]:
    """The policy of one world and seed, fitted on its training map and flown there at every threshold."""
    from dynamic import fly_training_map
    from torch.utils.tensorboard import SummaryWriter

    start = time.perf_counter()
    world = {"speed_control": True, "movers": settings["movers"], **CONFIGS[config]}
    # One map, the training map: map_seed=seed draws the map dynamic.py's learners train on.
    events, decision = fitted_decision(world, seed, settings["states"], settings["epochs"], n_maps=1, map_seed=seed)
    records = []
    for threshold in settings["thresholds"]:
        policy = decision(threshold)
        flight = fly_training_map(lambda vec, p=policy: p, seed, settings["steps"], world)
        table = isinstance(policy, EventTablePolicy)
        records.append(
            {
                "config": config,
                "seed": seed,
                "policy": "table" if table else "reference",
                "threshold": threshold,
                "states": len(events),
                "train_crashes": flight.crashes,
                "mover_crashes": flight.mover_crashes,
                "forward_fraction": flight.forward / settings["steps"],
                "fallback_fraction": policy.fallbacks / policy.decisions if table else 0.0,
                "wall_s": time.perf_counter() - start,
            }
        )
    with SummaryWriter(str(Path(settings["out"]) / "tensorboard" / f"{config}_seed{seed}")) as writer:
        for r in records:
            for key in ("train_crashes", "mover_crashes", "forward_fraction", "fallback_fraction"):
                writer.add_scalar(f"eval/{key}/threshold_{r['threshold']}", r[key], settings["steps"])
    return records


def summarise(rows: list[dict[str, Any]], figures: dict, args: argparse.Namespace, wall: float) -> list[str]:
    lines = [
        "# A bound on the training crashes of one-step decisions from the learner's event",
        "",
        f"Per world and seed: {args.states:,} oracle-labelled states sampled on the training map itself (2/3 "
        "forward-biased flight, 1/3 uniform), tabulated per event and action (with 3 beams: a classifier of the "
        f"event fitted on them, the reference), and flown on that map for {args.steps:,} steps ({args.movers} "
        "movers, episodes of at most 1000 steps, a collision ends one), as dynamic.py's learners train there. It "
        "reads the truth on the map it flies and learns nothing while flying: an evaluation tool and an optimistic "
        "bound, not a method. Mean +- std over seeds.",
        "",
        "| world | threshold | training crashes | of them movers | forward fraction | fallback | learner (dynamic.py) "
        "| oracle |",
        "|---|---|---|---|---|---|---|---|",
    ]
    verdicts = []
    for config in dict.fromkeys(r["config"] for r in rows):
        seeds = sorted({r["seed"] for r in rows if r["config"] == config})

        def of(method: str, config: str = config, seeds: list = seeds) -> list[float | None]:
            return [figures.get((method, config, s), {}).get("train_crashes") for s in seeds]

        learner, oracle = of("AdverseEventLearner"), of("oracle")
        kind = next(r["policy"] for r in rows if r["config"] == config)
        best = None
        for threshold in args.thresholds:
            mine = [r for r in rows if r["config"] == config and r["threshold"] == threshold]
            count = [r["train_crashes"] for r in mine]
            forward = [r["forward_fraction"] for r in mine]
            movers = [r["mover_crashes"] for r in mine]
            lines.append(
                f"| {config} | {threshold} | {mean_std(count, 1)} | {mean_std(movers, 1)} | {mean_std(forward, 3)} | "
                f"{mean_std([r['fallback_fraction'] for r in mine], 3)} | {mean_std(learner, 1)} | "
                f"{mean_std(oracle, 1)} |"
            )
            if np.mean(forward) >= 0.5 and (best is None or np.mean(count) < best[1]):
                best = (threshold, float(np.mean(count)))
        if best is None:
            continue
        chosen = [r for r in rows if r["config"] == config and r["threshold"] == best[0]]
        text = (
            f"**{config}**: the {kind}'s best (threshold {best[0]}, forward >= 0.5) crashes {best[1]:.1f} times in "
            f"{args.steps:,} steps, {np.mean([r['mover_crashes'] for r in chosen]):.1f} of them movers (per seed "
            + ", ".join(f"{r['seed']}: {r['train_crashes']}" for r in chosen)
            + ")"
        )
        rl = {m: of(m) for m in rl_labels()}
        rl = {m: float(np.mean(v)) for m, v in rl.items() if all(x is not None for x in v)}
        if rl:
            name, value = min(rl.items(), key=lambda item: item[1])
            text += f"; the target (1/5 of the best RL baseline's, {name}'s {value:.1f}) allows {value / 5:.1f}"
        if all(v is not None for v in learner):
            text += f"; the learner crashed {np.mean(learner):.1f} times while learning (per seed "
            text += ", ".join(f"{s}: {v:.0f}" for s, v in zip(seeds, learner)) + ")"
        if all(v is not None for v in oracle):
            text += f"; the oracle {np.mean(oracle):.1f}"
        verdicts.append(text + ".")
    return [*lines, "", *verdicts, "", f"Wall time {wall:.0f} s."]


#: Every entry a run writes in --out: an earlier run's are refused without --overwrite, and moved aside with it.
EARLIER = ("summary.md", "bounds.csv", "tensorboard")


def main() -> None:
    args = parse_args(parser, QUICK)
    check_runs(args, ("movers", "steps"))
    claim_results_dir(args.out, args.overwrite, earlier=EARLIER)
    start = time.perf_counter()
    try:
        settings = {k: getattr(args, k) for k in ("states", "thresholds", "epochs", "movers", "steps")}
        settings["out"] = str(args.out)
        grid = [(config, seed) for config in args.configs for seed in args.seeds]
        rows = [r for records in run_grid(run, grid, settings, args.jobs, None) for r in records]
        write_csv(args.out / "bounds.csv", rows)
        # A quick run's budget is not dynamic.py's, so its crashes are not set beside them.
        figures = {} if args.quick else dynamic_figures(args.runs)
        write_summary(args.out, summarise(rows, figures, args, time.perf_counter() - start))
    finally:
        release_results_dir(args.out)


if __name__ == "__main__":
    main()
