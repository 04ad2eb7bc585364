"""The ``sb3-adverse`` command: ``train`` the adverse-event learner, ``evaluate`` a saved model."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from tqdm import tqdm

import envs
from sb3_adverse.adverse_event import THESIS_HYPERPARAMS, AdverseEventLearner
from sb3_adverse.callbacks import EventClassifierEvalCallback
from sb3_adverse.evaluation import ClassifierMetrics, env_kwargs_for, evaluate_event_classifier, evaluate_flights


class EventProgressBar(BaseCallback):
    """A bar over collision events (learning ends on events, not timesteps) with one line per cube audit."""

    def __init__(self, total_events: int, audit: EventClassifierEvalCallback) -> None:
        super().__init__()
        self.total_events = total_events
        self.audit = audit
        self.bar: tqdm | None = None
        self._printed = 0

    def _on_training_start(self) -> None:
        self.bar = tqdm(total=self.total_events, unit="event", desc="collision events", dynamic_ncols=True)

    def _update(self) -> None:
        self.bar.update(self.model.num_collision_events - self.bar.n)
        for row in self.audit.history[self._printed :]:
            self.bar.write(
                f"event {row['collision_events']:3d} | steps {row['timesteps']:7d} | "
                f"precision {row['precision']:.4f} recall {row['recall']:.4f} accuracy {row['accuracy']:.4f} | "
                f"misclassified {row['misclassified']:5d} of {row['tp'] + row['fp'] + row['fn'] + row['tn']}"
            )
        self._printed = len(self.audit.history)

    def _on_rollout_start(self) -> None:
        self._update()

    def _on_step(self) -> bool:
        return True

    def _on_training_end(self) -> None:
        self._update()
        self.bar.close()


def load_map(value: str) -> str:
    if value == "default":
        return envs.DEFAULT_MAP
    path = Path(value)
    if not path.is_file():
        raise SystemExit(f"--map: {value} is neither 'default' nor an ASCII map file")
    return path.read_text()


def cube_rows(metrics: ClassifierMetrics) -> list[tuple[str, Any]]:
    return [
        ("cube TP / FP / FN / TN", f"{metrics.tp} / {metrics.fp} / {metrics.fn} / {metrics.tn}"),
        ("precision / recall", f"{metrics.precision:.4f} / {metrics.recall:.4f}"),
        ("accuracy", f"{metrics.accuracy:.4%} ({metrics.misclassified} of {metrics.total} misclassified)"),
    ]


def print_table(rows: list[tuple[str, Any]]) -> None:
    width = max(len(name) for name, _ in rows)
    for name, value in rows:
        print(f"  {name:<{width}}  {value}")


def train(args: argparse.Namespace) -> int:
    out = Path(args.out)
    if out.suffix != ".zip":
        out = out.with_suffix(".zip")
    if out.exists() and not args.overwrite:
        raise SystemExit(f"--out: {out} exists; pass --overwrite to replace it, or another --out")
    th.set_num_threads(1)
    grid = load_map(args.map)
    env = envs.UavGridEnv(grid=grid, speed_control=True)
    hyperparams = dict(THESIS_HYPERPARAMS) if args.thesis else {}
    hyperparams["max_collision_events"] = args.events
    model = AdverseEventLearner(
        "LstmCollisionPolicy", env, seed=args.seed, tensorboard_log=args.tensorboard_log, **hyperparams
    )
    audit = EventClassifierEvalCallback(eval_every=args.eval_every, stop_when_perfect=args.stop_when_perfect)
    name = "AdverseEventLearner_thesis" if args.thesis else "AdverseEventLearner"
    print(f"Learning {args.events} collision events on the {args.map} map (seed {args.seed}, {name} settings)")
    start = time.perf_counter()
    model.learn(args.timesteps, callback=[audit, EventProgressBar(args.events, audit)], tb_log_name=name)
    wall = time.perf_counter() - start
    model.save(out)
    metrics = evaluate_event_classifier(model)
    first_perfect = next((r["collision_events"] for r in audit.history if r["misclassified"] == 0), None)
    print("\nResult")
    print_table(
        [
            ("collision events learned", model.num_collision_events),
            ("env steps (movements)", model.num_timesteps),
            ("crashes while learning", model.num_crashes),
            ("memory: events / collisions", f"{len(model.memory)} / {model.memory.num_collisions}"),
            *cube_rows(metrics),
            ("first event with 0 misclassified", first_perfect if first_perfect is not None else "not reached"),
            ("wall time", f"{wall:.1f} s"),
            ("model", str(out)),
            ("TensorBoard", f"tensorboard --logdir {args.tensorboard_log}" if args.tensorboard_log else "off"),
        ]
    )
    return 0


def evaluate(args: argparse.Namespace) -> int:
    th.set_num_threads(1)
    path = Path(args.model)
    if not path.exists() and not path.with_suffix(".zip").exists():
        raise SystemExit(f"MODEL: {args.model} does not exist")
    try:
        model = AdverseEventLearner.load(path, device="cpu")
    except ValueError as error:
        raise SystemExit(str(error)) from None
    metrics = evaluate_event_classifier(model)
    flights = evaluate_flights(
        model, args.maps, args.map_seed, steps=args.steps, seed=args.seed, env_kwargs=env_kwargs_for(model)
    )
    print(f"{path}: {model.num_collision_events} collision events learned, memory {model.memory}")
    print_table(
        [
            *cube_rows(metrics),
            (
                f"flights on {args.maps} unseen maps",
                f"{flights.steps} steps from random starts (map seeds from {args.map_seed})",
            ),
            ("collisions per 1000 steps", f"{flights.collisions_per_1000_steps:.2f}"),
            ("forward fraction", f"{flights.forward_fraction:.3f}"),
        ]
    )
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="sb3-adverse", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)

    p = commands.add_parser("train", help="learn collision events on a map, print the cube audit, save the model")
    p.add_argument("--map", default="default", help="'default' (the embedded 25 x 25 map) or an ASCII map file")
    p.add_argument("--events", type=int, default=50, help="collision events to learn (s_max_iter)")
    p.add_argument("--timesteps", type=int, default=2_000_000, help="env step budget")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--thesis", action="store_true", help="the thesis's exact settings instead of the defaults")
    p.add_argument("--eval-every", type=int, default=1, help="cube audit every N collision events")
    p.add_argument("--stop-when-perfect", action="store_true", help="stop once nothing is misclassified")
    p.add_argument("--out", default="models/adverse_event.zip", help="where to save the model")
    p.add_argument("--overwrite", action="store_true", help="replace --out if it exists")
    p.add_argument("--tensorboard-log", default="runs", help="TensorBoard log directory ('' for none)")
    p.set_defaults(run=train)

    p = commands.add_parser("evaluate", help="cube audit and flights on unseen maps of a saved model")
    p.add_argument("model", help="path of a model zip saved by train")
    p.add_argument("--maps", type=int, default=10, help="unseen random maps to fly on")
    p.add_argument("--map-seed", type=int, default=10_000, help="seed of the first unseen map")
    p.add_argument("--steps", type=int, default=1000, help="steps per flight")
    p.add_argument("--seed", type=int, default=0, help="seed of the random starts")
    p.set_defaults(run=evaluate)

    args = parser.parse_args(argv)
    if getattr(args, "tensorboard_log", None) == "":
        args.tensorboard_log = None
    return args.run(args)


if __name__ == "__main__":
    sys.exit(main())
