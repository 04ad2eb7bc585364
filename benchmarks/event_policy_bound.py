"""How few held-out collisions a one-step decision on the learner's event could reach: an optimistic bound.

    python benchmarks/event_policy_bound.py [--configs b1 b1_noise] [--seeds 1 2 3 4 5] [--jobs 2]
    python benchmarks/event_policy_bound.py --quick --out /tmp/bound     # smoke run (the first world), seconds

dynamic.py asks the learner for an excess of collisions over the oracle's of at most 1/5 of the best RL
baseline's, on its held-out flights. The learner decides one step at a time from its event (3 readings per beam
and the speed): forward while the predicted risk is under its threshold, else the action of lowest risk. This
script measures what that kind of decision can do at best, with risks no learner could have: for each world and
seed it samples ``--states`` oracle-labelled states (``sb3_adverse.sample_states``, two thirds flown
``FORWARD_BIASED`` like the learner explores, one third uniformly) on *the very held-out maps* dynamic.py's
flights use, tabulates per event the frequency with which each action collided there, and flies that table on
dynamic.py's held-out flights (``evaluate_flights``, the same maps, starts and steps) at each of
``--thresholds``: forward where its frequency is below the threshold, else the action of lowest frequency. An
event the table has not met falls back to the table of the latest forward reading and the speed (window 1),
then to forward. The best threshold is picked on the same flights. Everything here reads the truth (the
oracle's labels on the test maps themselves): an evaluation tool, nothing reaches a learner; its figure is a
bound a learner of the event would be lucky to reach, not a method.

With three beams nearly every event is met once in a sample of this size, so a table would be its window-1
fallback. There the table is replaced by mover_foresight_bound.py's reference, a classifier of the event fitted on
the same labels (a perceptron of 2 x 256 units, ``--epochs`` passes), flown by the learner's own rule on its
probabilities (``ReferencePolicy``): what a learner of the 3-beam event with ``--states`` labelled states of the
test maps could do.

The learner's, the RL baselines' and the oracle's figures are read from dynamic.py's ``--runs`` (runs.csv, of a
run with the same ``--movers``, ``--eval-maps`` and ``--eval-steps``: a run of others is refused by the option
that differs, before any work).

Writes to ``--out``: ``summary.md``, ``bounds.csv`` (one row per world, seed and threshold) and TensorBoard
scalars (``tensorboard --logdir <out>/tensorboard``).
"""

from __future__ import annotations

import argparse
import csv
import os
import time
from collections.abc import Callable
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
from dynamic import CONFIGS, check_same_settings, runs_in_csv

from envs.checks import integer, number

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument(
    "--configs",
    nargs="+",
    choices=tuple(CONFIGS),
    default=["b1", "b1_noise"],
    help="dynamic.py's worlds (b3, b3_noise: the reference)",
)
parser.add_argument("--seeds", type=integer(0), nargs="+", default=[1, 2, 3, 4, 5], help="dynamic.py's reporting seeds")
parser.add_argument("--states", type=integer(1), default=300_000, help="oracle-labelled states per world and seed")
parser.add_argument("--thresholds", type=number(0, 1), nargs="+", default=[0.5, 0.2, 0.1, 0.05, 0.02])
parser.add_argument(
    "--epochs", type=integer(1), default=6, help="passes of the 3-beam worlds' reference over the states"
)
parser.add_argument("--movers", type=integer(0), default=4, help="dynamic.py's --movers")
parser.add_argument("--eval-maps", type=integer(1), default=10, help="dynamic.py's --eval-maps")
parser.add_argument("--eval-steps", type=integer(1), default=1_000, help="dynamic.py's --eval-steps")
parser.add_argument("--runs", type=Path, default=Path("results/dynamic/runs.csv"), help="dynamic.py's runs.csv")
parser.add_argument("--jobs", type=integer(1), default=os.cpu_count() or 1, help="parallel worker processes")
parser.add_argument(
    "--quick",
    action="store_true",
    help="smoke run: the first world, 1 seed, 2 maps, a few thousand states; options given keep theirs",
)
#: --quick's smoke-run values (options given on the command line keep theirs).
QUICK = {
    "seeds": lambda seeds: seeds[:1],
    "configs": lambda configs: configs[:1],
    "states": 3_000,
    "eval_maps": 2,
    "eval_steps": 200,
}
parser.add_argument("--out", type=Path, default=Path("results/event_policy_bound"))
parser.add_argument("--overwrite", action="store_true", help="replace the results of an earlier run in --out")

#: Seed offsets of the two samples, so that they are not the flights' own random starts.
BIASED_SEED, UNIFORM_SEED = 1_000, 2_000


class EventTablePolicy:
    """SB3's ``predict`` over a table of collision frequencies per (event, action): forward where forward's
    frequency is below ``threshold``, else the action of lowest frequency (forward on a tie). An unknown event
    falls back to the table of its latest forward reading and speed, then to forward. Built from the oracle's
    labels: an evaluation tool."""

    def __init__(self, events: np.ndarray, outcomes: np.ndarray, window: int, threshold: float) -> None:
        self.threshold = threshold
        self.tables = [_frequencies(events, outcomes), _frequencies(events[:, [window - 1, window]], outcomes)]
        self.window = window
        self.fallbacks = self.unknown = self.decisions = 0

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        actions = []
        for event in np.asarray(obs, dtype=np.int64):
            self.decisions += 1
            rates = self.tables[0].get(tuple(event.tolist()))
            if rates is None:
                self.fallbacks += 1
                rates = self.tables[1].get((int(event[self.window - 1]), int(event[self.window])))
            if rates is None:
                self.unknown += 1
                actions.append(0)
                continue
            actions.append(0 if rates[0] < self.threshold else int(np.argmin(rates)))
        return np.asarray(actions), state


class ReferencePolicy:
    """SB3's ``predict`` over the collision probabilities of ``net``, a classifier of the event fitted on the
    oracle's labels (``mover_foresight_bound.fit``), by the learner's own deterministic rule
    (``deterministic_actions``): forward below ``threshold``, else a rotation predicted safe (right first), a
    speed change predicted safe, or the action of lowest risk. The table's rule, the action of lowest risk, would take
    the network's noise between the actions in place (a table has them equal: they are hit alike) for a
    difference, and pick a speed change that does nothing at the top or bottom speed again and again. An
    evaluation tool."""

    def __init__(self, net: Any, threshold: float) -> None:
        self.net, self.threshold = net, threshold

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        from mover_foresight_bound import probabilities

        from sb3_adverse.adverse_event.policies import deterministic_actions

        return deterministic_actions(probabilities(self.net, np.asarray(obs)), self.threshold), state


def _frequencies(events: np.ndarray, outcomes: np.ndarray) -> dict[tuple[int, ...], np.ndarray]:
    """Per distinct row of ``events``, the fraction of its states in which each action collided."""
    keys, inverse = np.unique(events, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    counts = np.bincount(inverse, minlength=len(keys)).astype(np.float64)
    hits = np.stack([np.bincount(inverse, weights=o, minlength=len(keys)) for o in outcomes.T.astype(float)], 1)
    return {tuple(key): rate for key, rate in zip(keys.tolist(), hits / counts[:, None])}


def fitted_decision(
    world: dict[str, Any], seed: int, n_states: int, epochs: int, n_maps: int, map_seed: int | None = None
) -> tuple[np.ndarray, Callable[[float], Any]]:
    """Oracle-labelled states of the ``n_maps`` maps from ``map_seed`` (None: ``sample_states``' own, the held-out
    maps of ``evaluate_flights``), 2/3 flown ``FORWARD_BIASED`` and 1/3 uniformly, and the one-step decision
    fitted to them: the table with one beam, the reference classifier (``epochs`` passes) with several. Returns
    the sampled events and the decision at a given threshold. An evaluation tool."""
    from sb3_adverse import sample_states
    from sb3_adverse.states import FORWARD_BIASED

    maps = {"n_maps": n_maps} | ({} if map_seed is None else {"map_seed": map_seed})
    biased = sample_states(2 * n_states // 3, BIASED_SEED + seed, action_probs=FORWARD_BIASED, **maps, **world)
    uniform = sample_states(n_states - 2 * n_states // 3, UNIFORM_SEED + seed, **maps, **world)
    events, outcomes = (np.concatenate(pair) for pair in zip(biased, uniform))
    if world["beams"] == 1:
        return events, lambda threshold: EventTablePolicy(events, outcomes, window=3, threshold=threshold)
    import torch as th
    from mover_foresight_bound import fit

    th.set_num_threads(1)
    net = fit(events, outcomes, epochs, seed=seed)
    return events, lambda threshold: ReferencePolicy(net, threshold)


def run(config: str, seed: int, settings: dict[str, Any]) -> list[dict[str, Any]]:
    """The table of one world and seed, flown at every threshold; one record per threshold."""
    from torch.utils.tensorboard import SummaryWriter

    from sb3_adverse.flights import evaluate_flights

    start = time.perf_counter()
    world = {"speed_control": True, "movers": settings["movers"], **CONFIGS[config]}
    maps = settings["eval_maps"]
    events, decision = fitted_decision(world, seed, settings["states"], settings["epochs"], maps)
    records = []
    for threshold in settings["thresholds"]:
        policy = decision(threshold)
        flights = evaluate_flights(policy, maps, steps=settings["eval_steps"], seed=seed, env_kwargs=world)
        table = isinstance(policy, EventTablePolicy)
        records.append(
            {
                "config": config,
                "seed": seed,
                "policy": "table" if table else "reference",
                "threshold": threshold,
                "states": len(events),
                "events": len(policy.tables[0]) if table else len(np.unique(events, axis=0)),
                "collisions_per_1000_steps": flights.collisions_per_1000_steps,
                "forward_fraction": flights.forward_fraction,
                "fallback_fraction": policy.fallbacks / policy.decisions if table else 0.0,
                "unknown_fraction": policy.unknown / policy.decisions if table else 0.0,
                "wall_s": time.perf_counter() - start,
            }
        )
    with SummaryWriter(str(Path(settings["out"]) / "tensorboard" / f"{config}_seed{seed}")) as writer:
        for r in records:
            for key in ("collisions_per_1000_steps", "forward_fraction", "fallback_fraction"):
                writer.add_scalar(f"eval/{key}/threshold_{r['threshold']}", r[key], settings["eval_steps"])
    return records


def dynamic_figures(path: Path) -> dict[tuple[str, str, int], dict[str, float]]:
    """dynamic.py's figures per (method label, world, seed): the held-out ``collisions`` and ``forward`` fraction,
    and the ``train_crashes``; empty where ``path`` does not exist."""
    if not path.is_file():
        return {}
    with open(path, newline="") as file:
        return {
            (r["method"], r["config"], int(r["seed"])): {
                "collisions": float(r["collisions_per_1000_steps"]),
                "forward": float(r["forward_fraction"]),
                "train_crashes": float(r["train_crashes"]),
            }
            for r in csv.DictReader(file)
        }


def check_runs(args: argparse.Namespace, keys: tuple[str, ...]) -> None:
    """Refuse, before any work, a ``--runs`` of dynamic.py made with other ``keys`` (its options) than ``args``:
    its figures would be set beside a bound of another setting. A quick run sets none beside its own."""
    if not args.quick and args.runs.is_file():
        check_same_settings(runs_in_csv(args.runs, "--runs"), vars(args), f"--runs {args.runs}", keys=keys)


def rl_labels() -> list[str]:
    """dynamic.py's labels of its RL baselines, as its runs.csv names them."""
    from dynamic import LABELS, RL_BASELINES

    return [LABELS[m] for m in RL_BASELINES]


def summarise(rows: list[dict[str, Any]], figures: dict, args: argparse.Namespace, wall: float) -> list[str]:
    lines = [
        "# A bound on one-step decisions from the learner's event, on dynamic.py's held-out flights",
        "",
        f"Per world and seed: {args.states:,} oracle-labelled states sampled on the {args.eval_maps} held-out maps "
        "themselves (2/3 forward-biased flight, 1/3 uniform), tabulated per event and action (with 3 beams: a "
        "classifier of the event fitted on them, the reference), and flown on "
        f"dynamic.py's held-out flights ({args.eval_maps} maps x {args.eval_steps:,} steps, {args.movers} movers). "
        "It reads the truth on the test maps: an evaluation tool and an optimistic bound, not a method. "
        "Fallback: decisions on an event the table had not met (judged by the latest reading and speed). "
        "Mean +- std over seeds.",
        "",
        "| world | threshold | collisions / 1000 steps | forward fraction | fallback | learner (dynamic.py) | oracle |",
        "|---|---|---|---|---|---|---|",
    ]
    verdicts = []
    for config in dict.fromkeys(r["config"] for r in rows):
        seeds = sorted({r["seed"] for r in rows if r["config"] == config})

        def of(method: str, key: str, config: str = config, seeds: list = seeds) -> list[float | None]:
            return [figures.get((method, config, s), {}).get(key) for s in seeds]

        learner, oracle = of("AdverseEventLearner", "collisions"), of("oracle", "collisions")
        kind = next(r.get("policy", "table") for r in rows if r["config"] == config)
        best = None
        for threshold in args.thresholds:
            mine = [r for r in rows if r["config"] == config and r["threshold"] == threshold]
            coll = [r["collisions_per_1000_steps"] for r in mine]
            forward = [r["forward_fraction"] for r in mine]
            lines.append(
                f"| {config} | {threshold} | {mean_std(coll, 2)} | {mean_std(forward, 3)} | "
                f"{mean_std([r['fallback_fraction'] for r in mine], 3)} | {mean_std(learner, 2)} | "
                f"{mean_std(oracle, 2)} |"
            )
            if np.mean(forward) >= 0.5 and (best is None or np.mean(coll) < best[1]):
                best = (threshold, float(np.mean(coll)))
        if best is None or any(v is None for v in oracle):
            continue
        rl = {m: of(m, "collisions") for m in rl_labels()}
        rl = {m: float(np.mean(v)) for m, v in rl.items() if all(x is not None for x in v)}
        ceiling = float(np.mean(oracle))
        text = (
            f"**{config}**: the {kind}'s best (threshold {best[0]}, forward >= 0.5) collides {best[1]:.2f} times per "
            f"1000 steps, {best[1] - ceiling:.2f} above the oracle's {ceiling:.2f}"
        )
        if rl:
            name, value = min(rl.items(), key=lambda item: item[1])
            text += (
                f"; the target (excess <= 1/5 of the best RL baseline's, {name}'s {value - ceiling:.2f}) needs "
                f"<= {ceiling + (value - ceiling) / 5:.2f}"
            )
        if all(v is not None for v in learner):
            text += f"; the learner collides {np.mean(learner):.2f} times"
        verdicts.append(text + ".")
    return [*lines, "", *verdicts, "", f"Wall time {wall:.0f} s."]


#: Every entry a run writes in --out: an earlier run's are refused without --overwrite, and moved aside with it.
EARLIER = ("summary.md", "bounds.csv", "tensorboard")


def main() -> None:
    args = parse_args(parser, QUICK)
    check_runs(args, ("movers", "eval_maps", "eval_steps"))
    claim_results_dir(args.out, args.overwrite, earlier=EARLIER)
    start = time.perf_counter()
    try:
        keys = ("states", "thresholds", "epochs", "movers", "eval_maps", "eval_steps")
        settings = {k: getattr(args, k) for k in keys}
        settings["out"] = str(args.out)
        grid = [(config, seed) for config in args.configs for seed in args.seeds]
        rows = [r for records in run_grid(run, grid, settings, args.jobs, None) for r in records]
        write_csv(args.out / "bounds.csv", rows)
        # A quick run's flights are not dynamic.py's, so its figures are not set beside them.
        figures = {} if args.quick else dynamic_figures(args.runs)
        lines = summarise(rows, figures, args, time.perf_counter() - start)
        write_summary(args.out, lines)
    finally:
        release_results_dir(args.out)


if __name__ == "__main__":
    main()
