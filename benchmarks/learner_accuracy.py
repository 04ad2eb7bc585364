"""How fast the adverse-event learner gets the whole event cube right, per seed, default vs thesis settings.

    python benchmarks/learner_accuracy.py [--seeds 0 1 2 ...] [--settings default thesis] [--events 50]

For each settings and seed it learns on the embedded default map with a cube audit (all 24,000 events)
after every collision event, and prints: the first event with 0 misclassified, the number misclassified
after 30 and 50 events, the best accuracy within 50 events (and its event), the learner's wall time without
the audits, its training time, and the data-gathering rate (env steps per second outside training and
audits). The process is pinned to one core with one torch thread. Everything goes to ``--out`` (JSON, with
the per-event audit history) and to TensorBoard under ``--tensorboard-log``.

Targets (issue 3): default settings 0 misclassified within 30 events on >= 9 of 10 seeds; thesis settings
next to Table IV (99.86 / 99.99 / 99.90 %); 50 events in <= 20 s; gathering >= 20k env steps/s.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
import torch as th
from stable_baselines3.common.vec_env import VecMonitor

import envs
from sb3_adverse import THESIS_HYPERPARAMS, AdverseEventLearner, EventClassifierEvalCallback

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("--seeds", type=int, nargs="+", default=list(range(10)))
parser.add_argument("--settings", nargs="+", default=["default", "thesis"], help="names from SETTINGS below")
parser.add_argument("--events", type=int, default=50, help="collision events to learn per run")
parser.add_argument("--timesteps", type=int, default=5_000_000, help="env step budget per run")
parser.add_argument("--n-envs", type=int, default=1, help="1: one UavGridEnv; more: a UavGridVecEnv of that size")
parser.add_argument("--cpu", type=int, default=0, help="pin to this core (-1: do not pin)")
parser.add_argument("--out", type=Path, default=Path("results/learner_accuracy.json"))
parser.add_argument("--tensorboard-log", default="runs/learner_accuracy")

# The defaults, the thesis, and the defaults with one difference from the thesis undone (the README's table).
SETTINGS = {
    "default": {},
    "thesis": THESIS_HYPERPARAMS,
    "default-thesis_encoding": {"policy_kwargs": {"input_encoding": "thesis", "input_scale": 1.0}},
    "default-unscaled_pair": {"policy_kwargs": {"input_scale": 1.0}},
    "default-lr_1e-3": {"learning_rate": 1e-3},
    "default-no_class_weight": {"class_weight": None},
    "default-fly_every_unknown": {"test_predicted_collisions": 1.0},
}


def run(settings: str, seed: int, args: argparse.Namespace) -> dict:
    if settings not in SETTINGS:
        raise SystemExit(f"--settings: {settings!r} is not one of {sorted(SETTINGS)}")
    hyperparams = {**SETTINGS[settings], "max_collision_events": args.events}
    if args.n_envs == 1:
        env = envs.UavGridEnv(grid=envs.DEFAULT_MAP, speed_control=True)
    else:
        env = VecMonitor(envs.UavGridVecEnv(args.n_envs, grid=envs.DEFAULT_MAP, speed_control=True))
    model = AdverseEventLearner(
        "LstmCollisionPolicy", env, seed=seed, tensorboard_log=args.tensorboard_log, **hyperparams
    )
    audit = EventClassifierEvalCallback()
    start = time.perf_counter()
    model.learn(args.timesteps, callback=audit, tb_log_name=f"{settings}_seed{seed}_envs{args.n_envs}")
    wall = time.perf_counter() - start - audit.audit_seconds
    history = audit.history
    by_event = {row["collision_events"]: row for row in history}
    best = max(history, key=lambda row: (row["accuracy"], -row["collision_events"]))
    gathering = wall - model.train_seconds
    return {
        "settings": settings,
        "seed": seed,
        "events": model.num_collision_events,
        "first_perfect_event": next((r["collision_events"] for r in history if r["misclassified"] == 0), None),
        "misclassified_at_30": by_event.get(30, {}).get("misclassified"),
        "misclassified_at_50": by_event.get(50, {}).get("misclassified"),
        "best_accuracy": best["accuracy"],
        "best_accuracy_event": best["collision_events"],
        "best_precision": max(r["precision"] for r in history),
        "best_recall": max(r["recall"] for r in history),
        "timesteps": model.num_timesteps,
        "crashes": model.num_crashes,
        "memory_size": len(model.memory),
        "wall_s": wall,
        "train_s": model.train_seconds,
        "gathering_steps_per_s": model.num_timesteps / gathering if gathering > 0 else float("nan"),
        "history": history,
    }


def main() -> None:
    args = parser.parse_args()
    if args.cpu >= 0 and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {args.cpu})
    th.set_num_threads(1)
    results = []
    header = (
        f"{'settings':26s} {'seed':>4s} {'first 0':>7s} {'mis@30':>6s} {'mis@50':>6s} {'best acc (event)':>17s} "
        f"{'memory':>6s} {'steps':>7s} {'wall s':>6s} {'train s':>7s} {'gather st/s':>11s}"
    )
    print(header)
    for settings in args.settings:
        for seed in args.seeds:
            r = run(settings, seed, args)
            results.append(r)
            first = "-" if r["first_perfect_event"] is None else str(r["first_perfect_event"])
            at_30, at_50 = str(r["misclassified_at_30"]), str(r["misclassified_at_50"])
            print(
                f"{settings:26s} {seed:4d} {first:>7s} {at_30:>6s} {at_50:>6s} "
                f"{r['best_accuracy']:>10.4%} ({r['best_accuracy_event']:3d}) {r['memory_size']:6d} "
                f"{r['timesteps']:7d} {r['wall_s']:6.1f} {r['train_s']:7.1f} {r['gathering_steps_per_s']:11,.0f}",
                flush=True,
            )
    print()
    for settings in args.settings:
        rows = [r for r in results if r["settings"] == settings]
        within_30 = sum(r["first_perfect_event"] is not None and r["first_perfect_event"] <= 30 for r in rows)
        walls = np.array([r["wall_s"] for r in rows])
        rates = np.array([r["gathering_steps_per_s"] for r in rows])
        best = np.array([r["best_accuracy"] for r in rows])
        print(
            f"{settings}: 0 misclassified within 30 events on {within_30} of {len(rows)} seeds; "
            f"best accuracy within {args.events} events {best.mean():.4%} +- {best.std():.4%} "
            f"(min {best.min():.4%}, max {best.max():.4%}); wall {walls.mean():.1f} +- {walls.std():.1f} s; "
            f"gathering {rates.mean():,.0f} env steps/s"
        )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"args": {**vars(args), "out": str(args.out)}, "runs": results}, indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
