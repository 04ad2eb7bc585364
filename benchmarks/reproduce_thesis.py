"""Reproduce the thesis's results: Table IV and Figs 15-18, for the thesis's settings and the project's defaults.

    python benchmarks/reproduce_thesis.py [--seeds 0 1 2] [--events 100] [--out results/thesis] [--overwrite]
    python benchmarks/reproduce_thesis.py --from-csv --overwrite   # redraw table and figures from --out's per_event.csv

Each trial learns on the embedded default map with a cube audit (all 24,000 events) after every collision
event. The thesis's settings learn ``--events`` collision events (its s_max_iter of 100), the thesis's protocol.
The defaults spend few crashes (``test_decay``), so collision events become rare once the classifier is right
and a count of events is no budget for them: they learn for ``--default-timesteps`` env steps instead, and
their rows are the events they found in that budget. Writes to ``--out``: ``table4.md`` (the best precision,
recall and accuracy within 50 events and the event where each was first reached, beside the thesis's Table
IV), ``fig15_movements_per_event.png`` (mean movements per event over intervals of 10 events),
``fig16_total_movements.png``, ``fig17_precision_recall_accuracy.png``, ``fig18_misclassified.png``,
``per_event.csv`` (every audit of every trial), ``measured_on.txt`` (the machine and libraries, also at the foot
of the table, and of a redraw's) and TensorBoard runs under ``--out``/tensorboard. An earlier run in ``--out`` is
kept unless ``--overwrite``.
"""

from __future__ import annotations

import argparse
import csv
import time
from pathlib import Path

import numpy as np
import torch as th

import envs
from envs.checks import integer
from sb3_adverse import THESIS_HYPERPARAMS, AdverseEventLearner, EventClassifierEvalCallback

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("--seeds", type=integer(0), nargs="+", default=[0, 1, 2], help="one trial per seed")
parser.add_argument("--events", type=integer(1), default=100, help="collision events per thesis trial (s_max_iter)")
parser.add_argument("--default-timesteps", type=integer(1), default=50_000, help="env steps per trial of the defaults")
parser.add_argument("--settings", nargs="+", choices=["thesis", "default"], default=["thesis", "default"])
parser.add_argument("--cpu", type=integer(-1), default=0, help="pin to this core (-1: do not pin)")
parser.add_argument("--out", type=Path, default=Path("results/thesis"))
parser.add_argument("--from-csv", action="store_true", help="redraw table and figures from --out's per_event.csv")
parser.add_argument("--overwrite", action="store_true", help="replace the results of an earlier run in --out")

#: Table IV of the thesis: best value within 50 iterations (and the iteration), trials 1-3.
TABLE_IV = {
    "precision": [(1.0, 36), (1.0, 46), (1.0, 39)],
    "recall": [(0.9888, 31), (0.9996, 43), (0.9904, 46)],
    "accuracy": [(0.9986, 36), (0.9999, 44), (0.9990, 46)],
}
HORIZON = 50


def trial(settings: str, seed: int, args: argparse.Namespace) -> list[dict]:
    if settings == "thesis":
        hyperparams, budget = {**THESIS_HYPERPARAMS, "max_collision_events": args.events}, 10_000_000
    else:
        hyperparams, budget = {}, args.default_timesteps
    model = AdverseEventLearner(
        "LstmCollisionPolicy",
        envs.UavGridEnv(grid=envs.DEFAULT_MAP, speed_control=True),
        seed=seed,
        tensorboard_log=str(args.out / "tensorboard"),
        **hyperparams,
    )
    audit = EventClassifierEvalCallback()
    start = time.perf_counter()
    model.learn(budget, callback=audit, tb_log_name=f"{settings}_seed{seed}")
    print(
        f"{settings} seed {seed}: {model.num_collision_events} events, {model.num_crashes} crashes in "
        f"{model.num_timesteps:,} env steps, {time.perf_counter() - start:.1f} s"
    )
    movements = model.movements_per_event
    return [
        {"settings": settings, "seed": seed, "movements": int(movements[i]), **row}
        for i, row in enumerate(audit.history)
    ]


def best_within(rows: list[dict], metric: str) -> tuple[float, int]:
    rows = [r for r in rows if r["collision_events"] <= HORIZON]
    best = max(r[metric] for r in rows)
    return best, next(r["collision_events"] for r in rows if r[metric] == best)


#: The figures, which a redraw (--from-csv) draws again.
FIGURES = (
    "fig15_movements_per_event.png",
    "fig16_total_movements.png",
    "fig17_precision_recall_accuracy.png",
    "fig18_misclassified.png",
)
#: Where the machine that measured per_event.csv is named (``common.measured_on``), for the table and its redraws.
MEASURED_ON = "measured_on.txt"
#: Every entry a run writes in --out: an earlier run's are refused without --overwrite, and moved aside with it.
EARLIER = ("per_event.csv", MEASURED_ON, "table4.md", *FIGURES, "tensorboard")


def table(rows: list[dict], args: argparse.Namespace) -> str:
    lines = [
        f"# Table IV: best value within {HORIZON} collision events (event where first reached)",
        "",
        "| metric | "
        + " | ".join(f"Table IV trial {i + 1}" for i in range(3))
        + " | "
        + " | ".join(f"{s} seed {seed}" for s in args.settings for seed in args.seeds)
        + " |",
        "|---" * (1 + 3 + len(args.settings) * len(args.seeds)) + "|",
    ]
    for metric, paper in TABLE_IV.items():
        cells = [f"{v:.2%} ({i})" for v, i in paper]
        for settings in args.settings:
            for seed in args.seeds:
                value, event = best_within([r for r in rows if (r["settings"], r["seed"]) == (settings, seed)], metric)
                cells.append(f"{value:.2%} ({event})")
        lines.append(f"| {metric} | " + " | ".join(cells) + " |")
    least = []
    for settings in args.settings:
        for seed in args.seeds:
            mine = [r for r in rows if (r["settings"], r["seed"]) == (settings, seed) and r["collision_events"] <= 50]
            least.append(f"{settings} seed {seed}: {min(r['misclassified'] for r in mine)}")
    lines += ["", "Least misclassified within 50 events: Table IV trials 37, 2, 21; here " + ", ".join(least) + "."]
    return "\n".join(lines) + "\n"


def figures(rows: list[dict], args: argparse.Namespace) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def runs():
        for settings in args.settings:
            for seed in args.seeds:
                yield settings, seed, [r for r in rows if (r["settings"], r["seed"]) == (settings, seed)]

    fig, ax = plt.subplots(figsize=(7, 4))
    width = 0.8 / (len(args.settings) * len(args.seeds))
    for k, (settings, seed, mine) in enumerate(runs()):
        movements = np.array([r["movements"] for r in mine])
        intervals = np.arange(0, len(movements), 10)
        means = [movements[i : i + 10].mean() for i in intervals]
        ax.bar(intervals / 10 + k * width, means, width, label=f"{settings} seed {seed}")
    n_intervals = -(-max(r["collision_events"] for r in rows) // 10)
    ax.set_xticks(np.arange(n_intervals) + 0.4 - width / 2, [f"{10 * i + 1}-{10 * i + 10}" for i in range(n_intervals)])
    ax.set(
        xlabel="collision events learned",
        ylabel="mean movements per event",
        title="Fig. 15: movements to discover a new collision event",
    )
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(args.out / "fig15_movements_per_event.png", dpi=100)
    plt.close(fig)

    for name, key, title, ylabel in (
        ("fig16_total_movements", "timesteps", "Fig. 16: accumulated movements", "total movements"),
        ("fig18_misclassified", "misclassified", "Fig. 18: misclassified events (FP + FN)", "misclassified"),
    ):
        fig, ax = plt.subplots(figsize=(7, 4))
        for settings, seed, mine in runs():
            ax.plot([r["collision_events"] for r in mine], [r[key] for r in mine], label=f"{settings} seed {seed}")
        ax.set(xlabel="collision events learned", ylabel=ylabel, title=title)
        if key == "timesteps":
            ax.set_yscale("log")
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(args.out / f"{name}.png", dpi=100)
        plt.close(fig)

    fig, axes = plt.subplots(1, 3, figsize=(13, 4), sharey=True)
    for ax, metric in zip(axes, ("precision", "recall", "accuracy")):
        for settings, seed, mine in runs():
            mine = [r for r in mine if r["collision_events"] <= HORIZON]
            ax.plot([r["collision_events"] for r in mine], [r[metric] for r in mine], label=f"{settings} seed {seed}")
        ax.set(xlabel="collision events learned", title=metric)
    axes[0].legend(fontsize=7)
    fig.suptitle("Fig. 17: precision, recall and accuracy on all 24,000 events")
    fig.tight_layout()
    fig.savefig(args.out / "fig17_precision_recall_accuracy.png", dpi=100)
    plt.close(fig)


def main() -> None:
    from common import claim_results_dir, measured_on, pin_to_cpu, release_results_dir, write_csv

    args = parser.parse_args()
    pin_to_cpu(args.cpu)
    th.set_num_threads(1)

    if args.from_csv:
        source = args.out / "per_event.csv"
        if not source.is_file():
            raise SystemExit(f"--from-csv: {source} does not exist; run without --from-csv to measure it first")
        # A redraw replaces the table and the figures: as any rerun, only with --overwrite, never a read-only file.
        claim_results_dir(args.out, args.overwrite, earlier=("table4.md", *FIGURES))
        try:
            with open(source) as file:
                rows = [
                    {k: v if k == "settings" else float(v) if "." in v else int(v) for k, v in row.items()}
                    for row in csv.DictReader(file)
                ]
            args.settings = list(dict.fromkeys(r["settings"] for r in rows))
            args.seeds = list(dict.fromkeys(r["seed"] for r in rows))
            report(rows, args)
        finally:
            release_results_dir(args.out)
        return
    claim_results_dir(args.out, args.overwrite, earlier=EARLIER)
    try:  # the claim lasts until the tables are written, so that no run started meanwhile writes them too
        rows = [row for settings in args.settings for seed in args.seeds for row in trial(settings, seed, args)]
        write_csv(args.out / "per_event.csv", rows)
        (args.out / MEASURED_ON).write_text(measured_on() + "\n")
        report(rows, args)
    finally:
        release_results_dir(args.out)


def report(rows: list[dict], args: argparse.Namespace) -> None:
    # A redraw (--from-csv) names the machine per_event.csv was measured on, not its own.
    machine = args.out / MEASURED_ON
    text = table(rows, args) + (f"\n{machine.read_text()}" if machine.is_file() else "")
    (args.out / "table4.md").write_text(text)
    figures(rows, args)
    print(text)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
