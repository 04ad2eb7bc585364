"""How fast the adverse-event learner gets the whole event cube right, per seed: default vs thesis settings.

    python benchmarks/learner_accuracy.py [--seeds 0 1 2 ...] [--settings default thesis] [--map default|seed]
    python benchmarks/learner_accuracy.py --settings default --map seed --seeds 400 401 ... 409   # held-out maps

Two protocols. ``events`` (the thesis's, and the thesis preset's by default): learn ``--events`` collision
events with a cube audit (all 24,000 events) after every one, and print the first event with 0
misclassified, the number misclassified after 30 and 50 events and the best accuracy within 50 events.
``timesteps`` (the defaults' by default: they spend few crashes, so collision events become rare once the
classifier is right and a count of events is no budget): learn ``--timesteps`` env steps with a cube audit
every ``--audit-every`` steps, and print the crashes in the budget, the crashes (and steps) until the first
audit with 0 misclassified, and the misclassified at the end. The audits only read the classifier: nothing
from the cube's labels reaches the learner, and no run stops on them.

Both print the learner's wall time without the audits, its training time, and the data-gathering rate (env
steps per second outside training and audits). ``--map default`` trains on the embedded default map; ``--map seed`` on
the random map drawn from each seed (``map_seed=seed``). The defaults were chosen on the default map with
seeds 0-9 and on the maps of seeds 100-109, 200-209 and 300-319; maps 400 and up were used for no choice.
The process is pinned to one core with one torch thread. Everything goes to ``--out`` (JSON, with every
audit) and to TensorBoard under ``--tensorboard-log``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch as th
from common import measured_on, pin_to_cpu, refuse_earlier_file, write_results_file
from stable_baselines3.common.vec_env import VecMonitor

import envs
from envs.checks import integer
from sb3_adverse import THESIS_HYPERPARAMS, AdverseEventLearner, EventClassifierEvalCallback

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("--seeds", type=integer(0), nargs="+", default=list(range(10)))
parser.add_argument("--settings", nargs="+", default=["default", "thesis"], help="names from SETTINGS below")
parser.add_argument("--protocol", choices=("events", "timesteps"), help="default: events for thesis, else timesteps")
parser.add_argument("--map", choices=("default", "seed"), default="default", help="the embedded map, or each seed's")
parser.add_argument("--events", type=integer(1), default=50, help="events protocol: collision events to learn per run")
parser.add_argument("--timesteps", type=integer(1), default=50_000, help="timesteps protocol: env steps per run")
parser.add_argument(
    "--audit-every", type=integer(1), default=1_000, help="timesteps protocol: env steps between audits"
)
parser.add_argument(
    "--n-envs", type=integer(1), default=1, help="1: one UavGridEnv; more: a UavGridVecEnv of that size"
)
parser.add_argument("--cpu", type=integer(-1), default=0, help="pin to this core (-1: do not pin)")
parser.add_argument("--out", type=Path, default=Path("results/learner_accuracy.json"))
parser.add_argument("--overwrite", action="store_true", help="replace --out if it exists")
parser.add_argument("--tensorboard-log", default="runs/learner_accuracy")

# The defaults, the thesis, and the defaults with one difference from the thesis undone (the README's table).
SETTINGS = {
    "default": {},
    "thesis": THESIS_HYPERPARAMS,
    "default-thesis_encoding": {"policy_kwargs": {"input_encoding": "thesis", "input_scale": 1.0}},
    "default-unscaled_pair": {"policy_kwargs": {"input_scale": 1.0}},
    "default-lr_1e-3": {"learning_rate": 1e-3},
    "default-no_class_weight": {"class_weight": None},
    "default-balanced_class_weight": {"class_weight": "balanced"},
    "default-100_epochs": {"train_epochs": 100},
    "default-fly_every_unknown": {"test_predicted_collisions": 1.0},
    "default-no_decay": {"test_decay": 1.0},
}

#: The events protocol's budget: enough env steps for any settings to find its events.
EVENTS_BUDGET = 5_000_000


def protocol_of(settings: str, args: argparse.Namespace) -> str:
    return args.protocol or ("events" if settings == "thesis" else "timesteps")


def run(settings: str, seed: int, args: argparse.Namespace) -> dict:
    if settings not in SETTINGS:
        raise SystemExit(f"--settings: {settings!r} is not one of {sorted(SETTINGS)}")
    protocol = protocol_of(settings, args)
    hyperparams = dict(SETTINGS[settings])
    if protocol == "events":
        hyperparams["max_collision_events"] = args.events
        budget, audit = EVENTS_BUDGET, EventClassifierEvalCallback()
    else:
        budget, audit = args.timesteps, EventClassifierEvalCallback(eval_every=None, eval_freq=args.audit_every)
    env_kwargs = {"grid": envs.DEFAULT_MAP} if args.map == "default" else {"map_seed": seed}
    if args.n_envs == 1:
        env = envs.UavGridEnv(speed_control=True, **env_kwargs)
    else:
        env = VecMonitor(envs.UavGridVecEnv(args.n_envs, speed_control=True, **env_kwargs))
    model = AdverseEventLearner(
        "LstmCollisionPolicy", env, seed=seed, tensorboard_log=args.tensorboard_log, **hyperparams
    )
    start = time.perf_counter()
    model.learn(budget, callback=audit, tb_log_name=f"{settings}_{args.map}map_seed{seed}_envs{args.n_envs}")
    wall = time.perf_counter() - start - audit.audit_seconds
    history = audit.history
    gathering = wall - model.train_seconds
    record = {
        "settings": settings,
        "protocol": protocol,
        "map": args.map,
        "seed": seed,
        "events": model.num_collision_events,
        "timesteps": model.num_timesteps,
        "crashes": model.num_crashes,
        "memory_size": len(model.memory),
        "final_misclassified": history[-1]["misclassified"] if history else None,
        "wall_s": wall,
        "train_s": model.train_seconds,
        "gathering_steps_per_s": model.num_timesteps / gathering if gathering > 0 else float("nan"),
    }
    if protocol == "events":
        by_event = {row["collision_events"]: row for row in history}
        best = max(history, key=lambda row: (row["accuracy"], -row["collision_events"]))
        record.update(
            first_perfect_event=next((r["collision_events"] for r in history if r["misclassified"] == 0), None),
            misclassified_at_30=by_event.get(30, {}).get("misclassified"),
            misclassified_at_50=by_event.get(50, {}).get("misclassified"),
            best_accuracy=best["accuracy"],
            best_accuracy_event=best["collision_events"],
            best_precision=max(r["precision"] for r in history),
            best_recall=max(r["recall"] for r in history),
        )
    else:
        perfect = next((r for r in history if r["misclassified"] == 0), None)
        record.update(
            crashes_to_perfect=perfect["crashes"] if perfect else None,
            steps_to_perfect=perfect["timesteps"] if perfect else None,
            # Perfect from the first 0 to the end of the budget, or did it relapse?
            stayed_perfect=perfect is not None
            and all(r["misclassified"] == 0 for r in history[history.index(perfect) :]),
        )
    return {**record, "history": history}


def print_run(r: dict) -> None:
    common = (
        f"{r['memory_size']:6d} {r['timesteps']:8d} {r['wall_s']:6.1f} {r['train_s']:7.1f} "
        f"{r['gathering_steps_per_s']:11,.0f}"
    )
    if r["protocol"] == "events":
        first = "-" if r["first_perfect_event"] is None else str(r["first_perfect_event"])
        print(
            f"{r['settings']:26s} {r['seed']:4d} events    first 0 at event {first:>3s}, misclassified at 30 / 50: "
            f"{r['misclassified_at_30']} / {r['misclassified_at_50']}, best {r['best_accuracy']:.4%} "
            f"(event {r['best_accuracy_event']}) | {common}",
            flush=True,
        )
    else:
        first = "-" if r["crashes_to_perfect"] is None else f"{r['crashes_to_perfect']} ({r['steps_to_perfect']} steps)"
        print(
            f"{r['settings']:26s} {r['seed']:4d} timesteps crashes {r['crashes']:4d}, to 0 misclassified {first:>16s}, "
            f"misclassified at the end {r['final_misclassified']:5d} | {common}",
            flush=True,
        )


def summarise(settings: str, rows: list[dict], args: argparse.Namespace) -> str:
    walls = np.array([r["wall_s"] for r in rows])
    rates = np.array([r["gathering_steps_per_s"] for r in rows])
    tail = f"wall {walls.mean():.1f} +- {walls.std():.1f} s; gathering {rates.mean():,.0f} env steps/s"
    if rows[0]["protocol"] == "events":
        within_30 = sum(r["first_perfect_event"] is not None and r["first_perfect_event"] <= 30 for r in rows)
        best = np.array([r["best_accuracy"] for r in rows])
        return (
            f"{settings}: 0 misclassified within 30 events on {within_30} of {len(rows)} seeds; "
            f"best accuracy within {args.events} events {best.mean():.4%} +- {best.std():.4%} "
            f"(min {best.min():.4%}, max {best.max():.4%}); {tail}"
        )
    crashes = np.array([r["crashes"] for r in rows])
    to_perfect = [r["crashes_to_perfect"] for r in rows if r["crashes_to_perfect"] is not None]
    perfect_end = sum(r["final_misclassified"] == 0 for r in rows)
    return (
        f"{settings} ({args.map} map): crashes in {args.timesteps:,} env steps {crashes.mean():.1f} +- "
        f"{crashes.std():.1f}, median {np.median(crashes):.1f} (min {crashes.min()}, max {crashes.max()}); "
        f"0 misclassified reached on {len(to_perfect)} of {len(rows)} seeds"
        + (f", after {np.mean(to_perfect):.1f} crashes on the mean" if to_perfect else "")
        + f"; 0 misclassified at the end on {perfect_end} of {len(rows)}; {tail}"
    )


def main() -> None:
    args = parser.parse_args()
    unknown = [name for name in args.settings if name not in SETTINGS]
    if unknown:  # before any seed runs, not after the first settings' seeds
        parser.error(f"argument --settings: {unknown[0]!r} is not one of {sorted(SETTINGS)}")
    refuse_earlier_file(args.out, args.overwrite)
    pin_to_cpu(args.cpu)
    th.set_num_threads(1)
    results = []
    print(f"{'settings':26s} {'seed':>4s} protocol  result | memory    steps wall s train s gather st/s")
    for settings in args.settings:
        for seed in args.seeds:
            results.append(run(settings, seed, args))
            print_run(results[-1])
    print()
    for settings in args.settings:
        print(summarise(settings, [r for r in results if r["settings"] == settings], args))
    text = json.dumps(
        {"args": {**vars(args), "out": str(args.out)}, "measured_on": measured_on(), "runs": results}, indent=2
    )
    write_results_file(args.out, text, args.overwrite)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
