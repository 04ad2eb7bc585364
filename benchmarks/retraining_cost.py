"""What one retraining of the learner costs among movers, with the LSTM run once per distinct sequence and
once per row of the memory.

    python benchmarks/retraining_cost.py                         # b1, b3 and b3_noise, 20,000 steps each
    python benchmarks/retraining_cost.py --quick --out /tmp/cost  # smoke run, seconds

Each collision event retrains the classifier on the whole memory (``train_epochs`` full-batch steps), so a
learner among movers, which meets hundreds, spends nearly all its time there, more as the memory grows
(dynamic.py's 3-beam learners took 15 minutes to over 2 hours). Most rows share what the LSTM reads: an event is
a row per action flown from it, and with ``beam_model="per_beam"`` each beam's window is read on its own, so the
same window comes back beside many others. ``AdverseEventLearner.train`` therefore passes the policy's
``distinct_sequences`` (the LSTM once per distinct sequence, its output gathered back to the rows).

Per world (dynamic.py's, on the default map with 4 movers and speed control): the learner of ``--seed`` learns
``--steps`` env steps; then, from the same weights and optimizer state, ``model.train()`` runs once as it does
and once with every row through the LSTM (the policy's ``distinct_sequences`` replaced by one that finds
nothing), each ``--repeats`` times, the best time kept. Printed and written: the memory's rows, the sequences the
LSTM reads per epoch either way, seconds per retraining, the speed-up, and how far apart the two retrainings end: the
largest weight difference, the largest difference of a modelled action's collision probability on the memory's
rows, and how many of those verdicts (probability at or above the threshold) differ. The two are the same sums
added in another order, so the control is a third retraining that runs every row through the LSTM in a random
order (nothing shared): how far apart mere rounding takes two retrainings of 200 epochs from this state.

Writes to ``--out``: ``summary.md``, ``runs.csv`` and TensorBoard scalars (``tensorboard --logdir <out>/tensorboard``).
"""

from __future__ import annotations

import argparse
import copy
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from common import (
    claim_results_dir,
    learn_goal_learner,
    parse_args,
    pin_to_cpu,
    release_results_dir,
    write_csv,
    write_summary,
)
from dynamic import CONFIGS

from envs.checks import integer
from envs.config import FORWARD

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument(
    "--worlds", nargs="+", choices=tuple(CONFIGS), default=["b1", "b3", "b3_noise"], help="dynamic.py's worlds"
)
parser.add_argument("--seed", type=integer(0), default=0, help="the learner's seed")
parser.add_argument("--steps", type=integer(1), default=20_000, help="env steps the learner learns before the timing")
parser.add_argument("--movers", type=integer(0), default=4, help="moving obstacles")
parser.add_argument("--repeats", type=integer(1), default=2, help="timed retrainings per way; the best is kept")
parser.add_argument("--cpu", type=integer(-1), default=0, help="pin the process to this core (-1: do not pin)")
parser.add_argument(
    "--quick",
    action="store_true",
    help="smoke run: 2,000 steps, the quick epochs; options given keep theirs",
)
#: --quick's smoke-run values (options given on the command line keep theirs).
QUICK = {"steps": 2_000}
parser.add_argument("--out", type=Path, default=Path("results/retraining_cost"))
parser.add_argument("--overwrite", action="store_true", help="replace the results of an earlier run in --out")


def timed_retraining(model, sequences: Callable | None, repeats: int) -> tuple[float, dict[str, th.Tensor]]:
    """The best of ``repeats`` seconds of ``model.train()`` from the model's present state (restored after
    each), and the weights one retraining ends at; ``sequences`` replaces the policy's ``distinct_sequences``
    for it (None: the policy's own)."""
    policy = model.policy
    weights, optimizer = copy.deepcopy(policy.state_dict()), copy.deepcopy(policy.optimizer.state_dict())
    if sequences is not None:
        policy.distinct_sequences = sequences  # an instance attribute: the class's method is unchanged
    best, trained = float("inf"), {}
    try:
        for _ in range(repeats):
            start = time.perf_counter()
            model.train()
            best = min(best, time.perf_counter() - start)
            trained = copy.deepcopy(policy.state_dict())
            policy.load_state_dict(weights)
            # A copy: the optimizer takes the state's tensors as its own and updates them in place.
            policy.optimizer.load_state_dict(copy.deepcopy(optimizer))
    finally:
        policy.__dict__.pop("distinct_sequences", None)
    return best, trained


def every_row(events: th.Tensor) -> None:
    """Every row's sequence through the LSTM, as without ``distinct_sequences``."""
    return None


def every_row_reordered(policy, seed: int) -> Callable:
    """Every row's sequence through the LSTM in a random order, gathered back: the same sums as
    :func:`every_row` added in another order, nothing shared (the control of the comparison)."""

    def sequences(events: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        rows = policy._sequences(events)
        order = th.randperm(len(rows), generator=th.Generator().manual_seed(seed))
        return rows[order], th.argsort(order)

    return sequences


def differences(model, rows: th.Tensor, a: dict[str, th.Tensor], b: dict[str, th.Tensor]) -> tuple[float, float, int]:
    """How far apart two retrainings end: the largest weight difference, the largest difference of a modelled
    action's collision probability on ``rows``, and how many of those verdicts differ."""
    policy, modelled = model.policy, [FORWARD, *model.risky_actions]
    risks = []
    for weights in (a, b):
        policy.load_state_dict(weights)
        risks.append(policy.predict_action_risks(rows.numpy())[:, modelled])
    flips = int(((risks[0] >= model.threshold) != (risks[1] >= model.threshold)).sum())
    weight_gap = max(float((a[k].float() - b[k].float()).abs().max()) for k in a)
    return weight_gap, float(np.abs(risks[0] - risks[1]).max()), flips


def measure(world: str, args: argparse.Namespace) -> dict[str, Any]:
    steps = args.steps
    start = time.perf_counter()
    model = learn_goal_learner(args.seed, steps, movers=args.movers, quick=args.quick, **CONFIGS[world])
    learn_s = time.perf_counter() - start
    pair_events, pair_actions, _, _ = model.memory.pairs()
    rows = th.as_tensor(pair_events[np.isin(pair_actions, [FORWARD, *model.risky_actions])])  # as train() picks
    policy = model.policy
    sequences = len(policy._sequences(rows))
    distinct = policy.distinct_sequences(rows)
    once_s, once = timed_retraining(model, None, args.repeats)
    every_s, every = timed_retraining(model, every_row, args.repeats)
    _, reordered = timed_retraining(model, every_row_reordered(policy, args.seed), 1)
    weight_gap, risk_gap, flips = differences(model, rows, once, every)
    control_weight_gap, control_risk_gap, control_flips = differences(model, rows, reordered, every)
    return {
        "world": world,
        "seed": args.seed,
        "steps": steps,
        "learn_s": round(learn_s, 1),
        "collision_events": model.num_collision_events,
        "memory_rows": len(rows),
        "lstm_sequences_every_row": sequences,
        "lstm_sequences_distinct": sequences if distinct is None else len(distinct[0]),
        "train_epochs": model.train_epochs,
        "retraining_s_every_row": round(every_s, 3),
        "retraining_s_distinct": round(once_s, 3),
        "speedup": round(every_s / once_s, 2),
        "max_weight_difference": weight_gap,
        "max_risk_difference": risk_gap,
        "verdicts_differing": flips,
        "reordered_max_weight_difference": control_weight_gap,
        "reordered_max_risk_difference": control_risk_gap,
        "reordered_verdicts_differing": control_flips,
        "verdicts": len(rows) * (1 + len(model.risky_actions)),
    }


#: Every entry a run writes in --out: an earlier run's are refused without --overwrite, and moved aside with it.
EARLIER = ("summary.md", "runs.csv", "tensorboard")


def main() -> None:
    args = parse_args(parser, QUICK)
    pin_to_cpu(args.cpu)
    th.set_num_threads(1)
    claim_results_dir(args.out, args.overwrite, earlier=EARLIER)
    try:
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(str(args.out / "tensorboard"))
        runs = []
        for step, world in enumerate(args.worlds):
            run = measure(world, args)
            runs.append(run)
            print(run, flush=True)
            for key in ("retraining_s_every_row", "retraining_s_distinct", "speedup", "memory_rows"):
                writer.add_scalar(f"retraining/{world}/{key}", run[key], step)
        writer.close()
        write_csv(args.out / "runs.csv", runs)
        lines = [
            f"# One retraining of the learner among {args.movers} movers: the LSTM per distinct sequence or per row",
            "",
            f"Per world: the learner of seed {args.seed} (project defaults among movers, default map, speed "
            f"control) learned {runs[0]['steps']:,} env steps; then model.train() ({runs[0]['train_epochs']} "
            f"full-batch epochs on the whole memory) from the same state both ways, best of {args.repeats}, one "
            "core, one torch thread.",
            "",
            "| world | collision events | memory rows | LSTM sequences per epoch: every row / distinct | seconds per "
            "retraining: every row / distinct | speed-up | after it, against every row: largest weight and collision "
            "probability difference, verdicts differing | the same for every row reordered (the control) |",
            "|---|---|---|---|---|---|---|---|",
        ]
        lines += [
            f"| {r['world']} | {r['collision_events']} | {r['memory_rows']:,} | {r['lstm_sequences_every_row']:,} / "
            f"{r['lstm_sequences_distinct']:,} | {r['retraining_s_every_row']:.2f} / {r['retraining_s_distinct']:.2f} "
            f"| {r['speedup']:.2f}x | {r['max_weight_difference']:.1e}, {r['max_risk_difference']:.1e}, "
            f"{r['verdicts_differing']} of {r['verdicts']:,} | {r['reordered_max_weight_difference']:.1e}, "
            f"{r['reordered_max_risk_difference']:.1e}, {r['reordered_verdicts_differing']} |"
            for r in runs
        ]
        write_summary(args.out, lines)
    finally:
        release_results_dir(args.out)


if __name__ == "__main__":
    main()
