"""The best event-only classifier of dynamic.py's band, in sample and cross-fitted, beside the learners' band errors.

    python benchmarks/event_reference.py [--runs results/dynamic/runs.csv] [--out results/event_reference]

dynamic.py holds the learner to "within 1.25x of the best any classifier seeing only its event reaches on the
same held-out sample": per distinct event the majority label of the sample it is scored on. Where almost every
event is met once (three beams) that in-sample classifier labels every state right by construction. This
script draws again the very states dynamic.py scored each learner on (``sb3_adverse.sample_states``: they depend
on the seed and the world, not on the learner) and gives, for the band (latest reading = speed + 1), the
in-sample best (which must equal the ``band_best_balanced_error`` dynamic.py recorded: checked, and the script
stops if not) and the cross-fitted best: each state judged by the majority labels of the other four of five
random folds (``StateEvaluation.cross_fitted_errors``), what a classifier that learned from such a sample could
do. Both use the true labels: evaluation only, nothing reaches a learner.

Writes to ``--out``: ``summary.md`` (mean +- std over seeds per world, and the learner's band error against each
reference), ``references.csv`` (one row per world and seed) and TensorBoard scalars per world and seed
(``tensorboard --logdir <out>/tensorboard``).
"""

from __future__ import annotations

import argparse
import csv
import time
from pathlib import Path

import numpy as np
from common import claim_results_dir, mean_std, release_results_dir, write_csv, write_scalars, write_summary

from envs.checks import integer

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("--runs", type=Path, default=Path("results/dynamic/runs.csv"), help="dynamic.py's runs.csv")
parser.add_argument("--states", type=integer(1), default=50_000, help="states per sample (dynamic.py's --states)")
parser.add_argument("--eval-maps", type=integer(1), default=10, help="held-out maps (dynamic.py's --eval-maps)")
parser.add_argument("--movers", type=integer(0), default=4, help="movers (dynamic.py's --movers)")
parser.add_argument("--folds", type=integer(1), default=5, help="folds of the cross-fitted reference")
parser.add_argument("--out", type=Path, default=Path("results/event_reference"))
parser.add_argument("--overwrite", action="store_true", help="replace the results of an earlier run in --out")

LEARNER = "AdverseEventLearner"  # dynamic.py's label of the learner of window 3, whose event the band is of


#: Every entry a run writes in --out: an earlier run's are refused without --overwrite, and moved aside with it.
EARLIER = ("summary.md", "references.csv", "tensorboard")


def main() -> None:
    from dynamic import CONFIGS

    from sb3_adverse import sample_states
    from sb3_adverse.states import StateEvaluation

    args = parser.parse_args()
    with open(args.runs, newline="") as file:
        learners = [r for r in csv.DictReader(file) if r["method"] == LEARNER]
    if not learners:
        raise SystemExit(f"--runs: {args.runs} has no {LEARNER} runs")
    claim_results_dir(args.out, args.overwrite, earlier=EARLIER)
    start = time.perf_counter()
    try:
        rows = []
        for run in learners:
            config, seed = run["config"], int(run["seed"])
            world = {"speed_control": True, "movers": args.movers, **CONFIGS[config]}
            events, outcomes = sample_states(args.states, seed=seed, n_maps=args.eval_maps, **world)
            evaluation = StateEvaluation(events, outcomes, np.zeros_like(outcomes), window=3)
            band = evaluation.band()
            in_sample = evaluation.errors(where=band)["best_balanced_error"]
            recorded = float(run["band_best_balanced_error"] or "nan")  # NaN: no band collision in the sample
            if not np.isclose(in_sample, recorded, rtol=0, atol=1e-12, equal_nan=True):
                raise SystemExit(
                    f"{config} seed {seed}: the redrawn sample's in-sample best is {in_sample}, dynamic.py recorded "
                    f"{recorded}: not the same states"
                )
            crossfit = evaluation.cross_fitted_errors(where=band, folds=args.folds, seed=seed)
            rows.append(
                {
                    "config": config,
                    "seed": seed,
                    "band_states": int(band.sum()),
                    "band_collisions": int(outcomes[band, 0].sum()),
                    "in_sample_best": in_sample,
                    "cross_fitted_best": crossfit["balanced_error"],
                    "learner_band_error": float(run["band_balanced_error"]),
                }
            )
            print(rows[-1], f"{time.perf_counter() - start:.0f} s", flush=True)
        write_csv(args.out / "references.csv", rows)
        figures = ("in_sample_best", "cross_fitted_best", "learner_band_error")
        write_scalars(args.out, [(f"eval/{r['config']}/{key}", r[key], r["seed"]) for r in rows for key in figures])
        lines = [
            "# The band's best event-only classifier: in sample and cross-fitted",
            "",
            f"dynamic.py's learners ({args.runs}); their sampled states drawn again ({args.states:,} per run, "
            f"{args.eval_maps} held-out maps, {args.movers} movers); band: latest reading = speed + 1; "
            f"cross-fitted: {args.folds} random folds, each judged by the others' majority labels. Mean +- std "
            "over seeds. The in-sample figures equal those dynamic.py recorded (checked per run).",
            "",
            "| world | band collisions | in-sample best | cross-fitted best | learner | learner / in-sample | "
            "learner / cross-fitted (target <= 1.25) |",
            "|---|---|---|---|---|---|---|",
        ]
        for config in dict.fromkeys(r["config"] for r in rows):
            mine = [r for r in rows if r["config"] == config]

            def col(key: str, rows_: list = mine) -> list[float]:
                return [r[key] for r in rows_]

            learner = np.mean(col("learner_band_error"))
            lines.append(
                f"| {config} | {mean_std(col('band_collisions'), 1)} | {mean_std(col('in_sample_best'), 3)} | "
                f"{mean_std(col('cross_fitted_best'), 3)} | {mean_std(col('learner_band_error'), 3)} | "
                f"{learner / np.mean(col('in_sample_best')):.2f} | {learner / np.mean(col('cross_fitted_best')):.2f} |"
            )
        lines += ["", f"Wall time {time.perf_counter() - start:.0f} s."]
        write_summary(args.out, lines)
    finally:
        release_results_dir(args.out)


if __name__ == "__main__":
    main()
