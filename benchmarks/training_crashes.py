"""Where the learner's training crashes go among movers: each crash of dynamic.py's learner while it learns,
by the decision that flew it, by what it hit, and whether another action was safe.

    python benchmarks/training_crashes.py                      # b1 and b3, seeds 0 6 7 (the tuning maps)
    python benchmarks/training_crashes.py --configs b3 --seeds 1 2 3 4 5 --jobs 2
    python benchmarks/training_crashes.py --quick --out /tmp/tc  # smoke run, seconds

Per world and seed: dynamic.py's learner (``method="adverse"``: ``common.MOVING_LEARNER``, 3 readings per beam)
learns for ``--steps`` env steps on the random map of its seed with ``--movers`` movers, speed control and
episodes of at most 1000 steps, exactly as in dynamic.py (the same crashes and weights; ``--learner-hyperparams``
as there). Before each step an
evaluation wrapper asks the oracle (``envs.action_outcomes``, on copies of the env, so the flight is untouched)
which actions would collide; the learner never reads it (it reads only ``info["collision"]``). Each crash is put
in one of these, from the learner's own state just before the step (its memory and its classifier's verdict):

- ``first_flight``: forward on an event never flown forward, that the classifier did not call a collision
  (or before its first training): the thesis's price of learning an event.
- ``test_predicted``: forward on an event never flown forward that the classifier called a collision, flown
  with the testing probability (``test_predicted_collisions``, decayed by ``test_decay``).
- ``retest``: forward on an event flown forward before that the classifier calls a collision, tested again
  because some pair has had both outcomes.
- ``predicted_safe``: forward on a known event the classifier calls safe (its random movement).
- ``in_place``: a rotation or a speed change (an escape, a random rotation, the warm-up turn), hit by a mover.

and, across them, by ``info["collision_cause"]`` (obstacle or mover) and whether some other action was safe
(*avoidable*). Writes to ``--out``: ``crashes.csv`` (one row per crash), ``runs.csv`` (one row per run: the
counts), ``summary.md`` (mean +- std over seeds) and TensorBoard runs (``tensorboard --logdir <out>/tensorboard``).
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
    add_learner_hyperparams,
    claim_results_dir,
    describe_hyperparams,
    make_model,
    mean_std,
    parse_args,
    release_results_dir,
    run_grid,
    write_csv,
    write_summary,
)
from dynamic import CONFIGS, method_hyperparams, world

from envs.checks import integer

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("--configs", nargs="+", choices=tuple(CONFIGS), default=["b1", "b3"], help="dynamic.py's worlds")
parser.add_argument(
    "--seeds", type=integer(0), nargs="+", default=[0, 6, 7], help="map and learner seeds (0 6 7: tuning)"
)
parser.add_argument("--movers", type=integer(0), default=4, help="moving obstacles")
parser.add_argument("--steps", type=integer(1), default=50_000, help="env steps the learner learns for")
parser.add_argument("--jobs", type=integer(1), default=os.cpu_count() or 1, help="parallel worker processes")
add_learner_hyperparams(parser)
parser.add_argument(
    "--quick",
    action="store_true",
    help="smoke run: 1 seed, 1 world, 3,000 steps; options given keep theirs",
)
#: --quick's smoke-run values (options given on the command line keep theirs).
QUICK = {"seeds": lambda seeds: seeds[:1], "configs": lambda configs: configs[:1], "steps": 3_000}
parser.add_argument("--out", type=Path, default=Path("results/training_crashes"))
parser.add_argument("--overwrite", action="store_true", help="replace the results of an earlier run in --out")

KINDS = ("first_flight", "test_predicted", "retest", "predicted_safe", "in_place")
EARLIER = ("crashes.csv", "runs.csv", "summary.md", "tensorboard")


def run(config: str, seed: int, settings: dict[str, Any]) -> dict[str, Any]:
    """One learner's training, its crashes sorted; returns the run's counts and, under ``"crashes_rows"``, one
    row per crash."""
    from torch.utils.tensorboard import SummaryWriter

    start = time.perf_counter()
    model, rows = learn_sorted(config, seed, settings)
    record: dict[str, Any] = {"config": config, "seed": seed, "crashes": len(rows)}
    for kind in KINDS:
        mine = [r for r in rows if r["kind"] == kind]
        record[kind] = len(mine)
        record[f"{kind}_mover"] = sum(r["cause"] == "mover" for r in mine)
        record[f"{kind}_avoidable"] = sum(r["avoidable"] for r in mine)
    record["mover"] = sum(r["cause"] == "mover" for r in rows)
    record["avoidable"] = sum(r["avoidable"] for r in rows)
    record["collision_events"] = model.num_collision_events
    record["train_s"] = time.perf_counter() - start
    with SummaryWriter(str(Path(settings["out"]) / "tensorboard" / f"{config}_seed{seed}")) as writer:
        for key, value in record.items():
            if key not in ("config", "seed"):
                writer.add_scalar(f"train_crashes/{key}", value, settings["steps"])
    return record | {"crashes_rows": rows}


def learn_sorted(config: str, seed: int, settings: dict[str, Any]) -> tuple[Any, list[dict[str, Any]]]:
    """dynamic.py's learner of ``config`` and ``seed`` after ``settings["steps"]`` env steps, and its crashes
    sorted, one row each."""
    import gymnasium as gym
    import torch as th
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.monitor import Monitor

    import envs
    from envs.config import FORWARD

    th.set_num_threads(1)

    class OutcomesBeforeStep(gym.Wrapper):
        """On a collision, puts which actions would have collided (the oracle, evaluation only) in the step's
        info, asked of a copy of the env taken before the step (one copy a step, the oracle only on a crash)."""

        def step(self, action):
            before = copy.deepcopy(self.env.unwrapped)
            obs, reward, terminated, truncated, info = self.env.step(action)
            if info["collision"]:
                info = {**info, "outcomes_before": envs.action_outcomes(before)}
            return obs, reward, terminated, truncated, info

    class SortCrashes(BaseCallback):
        """Reads the learner's locals at each step (after the env stepped, before the memory counts it)."""

        def __init__(self) -> None:
            super().__init__()
            self.rows: list[dict[str, Any]] = []

        def _on_step(self) -> bool:
            loc, model = self.locals, self.model
            flown = {i: danger for i, _, danger in loc["flown"]}
            for i in np.flatnonzero(loc["collided"]):
                action, event, info = int(loc["actions"][i]), loc["event_keys"][i], loc["infos"][i]
                flown_before = model.memory.counts(event, FORWARD)[0] > 0
                if action != FORWARD:
                    kind = "in_place"
                elif i in flown:
                    kind = ("retest" if flown_before else "test_predicted") if flown[i] else "first_flight"
                else:
                    kind = "predicted_safe"
                outcomes = info["outcomes_before"]
                self.rows.append(
                    {
                        "config": config,
                        "seed": seed,
                        "timestep": model.num_timesteps,
                        "kind": kind,
                        "cause": info["collision_cause"],
                        "action": action,
                        "avoidable": bool(not outcomes.all()),
                        "event": " ".join(str(x) for x in event),
                    }
                )
            return True

    kwargs = world("adverse", config, settings["movers"])
    env = Monitor(OutcomesBeforeStep(envs.UavGridEnv(map_seed=seed, max_episode_steps=1000, **kwargs)))
    model = make_model("adverse", env, seed, method_hyperparams("adverse", settings), settings["quick"])
    sorter = SortCrashes()
    model.learn(settings["steps"], callback=sorter)
    if len(sorter.rows) != model.num_crashes:
        raise RuntimeError(f"sorted {len(sorter.rows)} crashes of the learner's {model.num_crashes}")
    return model, sorter.rows


def write_results(records: list[dict[str, Any]], args: argparse.Namespace, settings: dict[str, Any]) -> None:
    columns = ["config", "seed", "timestep", "kind", "cause", "action", "avoidable", "event"]  # SortCrashes' rows
    write_csv(args.out / "crashes.csv", [row for r in records for row in r["crashes_rows"]], columns)
    runs = [{k: v for k, v in r.items() if k != "crashes_rows"} for r in records]
    write_csv(args.out / "runs.csv", runs)
    header = ["crashes", *KINDS, "mover", "avoidable", "collision_events"]
    lines = [
        f"# Where the learner's training crashes go: {settings['movers']} movers, {settings['steps']:,} env steps, "
        f"seeds {args.seeds}",
        "",
        "dynamic.py's learner (`adverse`"
        + (
            f", `--learner-hyperparams` {describe_hyperparams(settings['learner_hyperparams'])}"
            if settings["learner_hyperparams"]
            else ""
        )
        + ") on the map of its seed. Each crash by the decision that flew it (see the "
        "script's docstring), by what it hit (`mover`), and whether some other action was safe (`avoidable`, the "
        "oracle's verdict before the step, evaluation only). Mean +- std over seeds; in each kind's cell, after "
        "the count, how many of them were movers and how many avoidable.",
        "",
        "| world | " + " | ".join(header) + " |",
        "|---" * (len(header) + 1) + "|",
    ]

    def cell(mine: list[dict[str, Any]], key: str) -> str:
        text = mean_std([r[key] for r in mine], 1)
        if key in KINDS:
            movers = np.mean([r[f"{key}_mover"] for r in mine])
            avoidable = np.mean([r[f"{key}_avoidable"] for r in mine])
            text += f" ({movers:.1f} movers; {avoidable:.1f} avoidable)"
        return text

    for config in args.configs:
        mine = [r for r in runs if r["config"] == config]
        lines.append(f"| {config} | " + " | ".join(cell(mine, key) for key in header) + " |")
    lines += ["", "Per run: " + "; ".join(f"{r['config']} seed {r['seed']} {r['crashes']}" for r in runs) + "."]
    write_summary(args.out, lines)


def main() -> None:
    args = parse_args(parser, QUICK)
    claim_results_dir(args.out, args.overwrite, earlier=EARLIER)
    settings = {
        "steps": args.steps,
        "movers": args.movers,
        "quick": args.quick,
        "out": str(args.out),
        "learner_hyperparams": args.learner_hyperparams,
    }
    start = time.perf_counter()
    try:
        grid = [(config, seed) for config in args.configs for seed in args.seeds]
        records = run_grid(run, grid, settings, args.jobs, None)
        write_results(records, args, settings)
    finally:
        release_results_dir(args.out)
    print(f"{len(records)} runs in {time.perf_counter() - start:.0f} s; results in {args.out}")


if __name__ == "__main__":
    main()
