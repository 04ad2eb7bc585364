"""Why the thesis's settings stay below Table IV here: each reading of the thesis's protocol, measured on the cube.

    python benchmarks/thesis_protocols.py [--seeds 0 1 2] [--protocols thesis run_per_speed ...]
        [--out results/thesis_protocols] [--overwrite]
    python benchmarks/thesis_protocols.py --quick --out /tmp/smoke      # every protocol, a few events

Every protocol is ``AdverseEventLearner("LstmCollisionPolicy", env, **THESIS_HYPERPARAMS)`` on the embedded
default map (``UavGridEnv(grid=DEFAULT_MAP, speed_control=True)``) with one thing changed, which the
protocol names; the classifier is audited on all 24,000 events of the cube after every collision event
(``EventClassifierEvalCallback``). The protocols (thesis passages in the README):

- ``thesis``: the preset as it is (the speed raised by one at each new episode: 1, 2, 3, 1, ...), 300 events.
  Scored at 50 events (Table IV's "50 iterations") and at 150 (the reading where an iteration is one episode
  at each of the 3 speeds, so that "100 iterations" are the thesis's 300 collision events).
- ``run_per_speed``: three runs of 100 collision events, at speed 1, then 2, then 3 (section 5.4: "increase
  its speed by 1 grid/movement after one complete run"), memory and classifier carried from run to run.
- ``block10``: the speed raised per run of 10 collision events rather than per episode (1 for events 1-10,
  2 for 11-20, 3 for 21-30, 1 again ...), 300 events.
- ``epochs200``, ``epochs500``, ``epochs1000``: ``train_epochs`` (``t_max_iter``) 200, 500, 1000 instead of
  100, 50 events.

A fixed speed per run is done with the public API only: the learner's ``speed_schedule=False`` (it then
never changes the speed: its random movements are forward, left and right), an env built with
``start_speed=s``, ``set_env`` for the next run and ``learn(..., reset_num_timesteps=False)``, so the memory,
the classifier and its optimizer carry over. Each env of a run is seeded from the seed and the run number.

Writes to ``--out``: ``runs.json`` (every run: its settings and the audit after every event, with the
memory size and the speed of the run), ``per_event.csv`` (the same audits, one row each), ``summary.csv``
and ``summary.md`` (per protocol and seed: best accuracy and least misclassified within 50 events, the
figures at 100, 150 and 300 events where the protocol reaches them, beside Table IV), and TensorBoard scalars
of every audit by collision event (``tensorboard --logdir <out>/tensorboard``). It refuses to
overwrite an earlier run without ``--overwrite``. One process, one torch thread.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch as th
from common import claim_results_dir, measured_on, parse_args, release_results_dir, write_csv, write_scalars

import envs
from envs.checks import integer
from sb3_adverse import THESIS_HYPERPARAMS, AdverseEventLearner, EventClassifierEvalCallback


@dataclass(frozen=True)
class Protocol:
    """A reading of the thesis: the preset with ``changes``; ``events`` collision events in runs of
    ``run_events`` at a fixed speed (1, 2, 3, 1, ...), or the preset's speed per episode when ``run_events`` is None."""

    description: str
    events: int
    run_events: int | None = None
    changes: tuple[tuple[str, Any], ...] = ()


PROTOCOLS = {
    "thesis": Protocol("the preset: speed 1, 2, 3, 1, ... per episode", 300),
    "run_per_speed": Protocol("3 runs of 100 events, at speed 1, then 2, then 3", 300, run_events=100),
    "block10": Protocol("speed raised per run of 10 events, 1, 2, 3, 1, ...", 300, run_events=10),
    "epochs200": Protocol("train_epochs 200", 50, changes=(("train_epochs", 200),)),
    "epochs500": Protocol("train_epochs 500", 50, changes=(("train_epochs", 500),)),
    "epochs1000": Protocol("train_epochs 1000", 50, changes=(("train_epochs", 1000),)),
}
#: Table IV (best accuracy within 50 iterations, trials 1-3) and Fig 18's least misclassified.
TABLE_IV_ACCURACY = (0.9986, 0.9999, 0.9990)
TABLE_IV_LEAST_MISCLASSIFIED = (37, 2, 21)
MILESTONES = (50, 100, 150, 300)

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("--seeds", type=integer(0), nargs="+", default=[0, 1, 2])
parser.add_argument("--protocols", nargs="+", choices=list(PROTOCOLS), default=list(PROTOCOLS))
parser.add_argument("--events", type=integer(1), help="collision events per run instead of each protocol's own")
parser.add_argument(
    "--quick",
    action="store_true",
    help="smoke run: 1 seed, 6 events, runs of 2, 3 epochs; options given keep theirs",
)
#: --quick's smoke-run values (options given on the command line keep theirs).
QUICK = {"seeds": lambda seeds: seeds[:1], "events": 6}
parser.add_argument("--out", type=Path, default=Path("results/thesis_protocols"))
parser.add_argument("--overwrite", action="store_true", help="replace the results of an earlier run in --out")


class Audit(EventClassifierEvalCallback):
    """The cube audit after every collision event, each row also holding the memory size and the run's speed."""

    speed: int | None = None

    def _audit(self) -> None:
        n = len(self.history)
        super()._audit()
        if len(self.history) > n:
            self.history[-1].update(memory=len(self.model.memory), run_speed=self.speed)


def env_at(speed: int | None) -> envs.UavGridEnv:
    if speed is None:
        return envs.UavGridEnv(grid=envs.DEFAULT_MAP, speed_control=True)
    return envs.UavGridEnv(grid=envs.DEFAULT_MAP, speed_control=True, start_speed=speed)


def run(name: str, seed: int, events: int, args: argparse.Namespace) -> dict[str, Any]:
    protocol = PROTOCOLS[name]
    changes = dict(protocol.changes)
    run_events = protocol.run_events
    if args.quick:
        changes = {key: 3 if key == "train_epochs" else value for key, value in changes.items()}
        run_events = run_events and 2
    hyperparams = {**THESIS_HYPERPARAMS, **changes, "max_collision_events": events}
    audit = Audit()
    if run_events is None:
        model = AdverseEventLearner("LstmCollisionPolicy", env_at(None), seed=seed, **hyperparams)
        model.learn(10_000_000, callback=audit)
    else:
        hyperparams["speed_schedule"] = False
        model = AdverseEventLearner("LstmCollisionPolicy", env_at(1), seed=seed, **hyperparams)
        for k, end in enumerate(range(run_events, events + run_events, run_events)):
            audit.speed = k % 3 + 1
            if k > 0:
                model.set_env(env_at(audit.speed))
                model.env.seed(seed + 1000 * k)
            model.max_collision_events = min(end, events)
            model.learn(10_000_000, callback=audit, reset_num_timesteps=k == 0)
    return {
        "protocol": name,
        "seed": seed,
        "events": model.num_collision_events,
        "timesteps": model.num_timesteps,
        "crashes": model.num_crashes,
        "memory": len(model.memory),
        "memory_collisions": int(model.memory.labels.sum()),
        "hyperparams": {k: v for k, v in hyperparams.items() if k != "policy_kwargs"},
        "policy_kwargs": hyperparams["policy_kwargs"],
        "run_events": run_events,
        "history": audit.history,
    }


def figures(result: dict[str, Any]) -> dict[str, Any]:
    """Best accuracy (and its event) and least misclassified within 50 events, and the figures at each milestone."""
    history = result["history"]
    within = [r for r in history if r["collision_events"] <= 50]
    best = max(within, key=lambda r: (r["accuracy"], -r["collision_events"]))
    row: dict[str, Any] = {
        "protocol": result["protocol"],
        "seed": result["seed"],
        "best_accuracy_50": best["accuracy"],
        "best_accuracy_50_event": best["collision_events"],
        "least_misclassified_50": min(r["misclassified"] for r in within),
        "best_recall_50": max(r["recall"] for r in within),
        "best_precision_50": max(r["precision"] for r in within),
    }
    by_event = {r["collision_events"]: r for r in history}
    for m in MILESTONES[1:]:
        if m <= result["events"]:
            row[f"best_accuracy_{m}"] = max(r["accuracy"] for r in history if r["collision_events"] <= m)
            row[f"least_misclassified_{m}"] = min(r["misclassified"] for r in history if r["collision_events"] <= m)
    for m in MILESTONES:
        if m in by_event:
            row[f"misclassified_at_{m}"] = by_event[m]["misclassified"]
            row[f"memory_at_{m}"] = by_event[m]["memory"]
    best_all = max(history, key=lambda r: (r["accuracy"], -r["collision_events"]))
    row.update(best_accuracy_all=best_all["accuracy"], best_accuracy_all_event=best_all["collision_events"])
    row.update(least_misclassified_all=min(r["misclassified"] for r in history), memory=result["memory"])
    return row


def summary(rows: list[dict[str, Any]], args: argparse.Namespace, command: str) -> str:
    def cell(row: dict[str, Any], key: str) -> str:
        value = row.get(key)
        if value is None:
            return "-"
        return f"{value:.2%}" if isinstance(value, float) else str(value)

    lines = [
        "# The thesis's protocols on the cube (24,000 events, audited after every collision event)",
        "",
        f"`{command}`",
        "",
        "Each protocol is `THESIS_HYPERPARAMS` with one change (see the script's docstring); default map. Table IV:"
        f" best accuracy within 50 iterations {' / '.join(f'{a:.2%}' for a in TABLE_IV_ACCURACY)}, least"
        f" misclassified {' / '.join(map(str, TABLE_IV_LEAST_MISCLASSIFIED))} (trials 1 / 2 / 3).",
        "",
        "| protocol | seed | best accuracy within 50 (event) | least misclassified within 50 | misclassified at 50 |"
        " best accuracy within 100 / 150 / 300 | least misclassified within 100 / 150 / 300 |"
        " misclassified at 100 / 150 / 300 | memory at 50 / 300 (events) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        lines.append(
            f"| {row['protocol']} | {row['seed']} | {row['best_accuracy_50']:.2%} ({row['best_accuracy_50_event']}) | "
            f"{row['least_misclassified_50']} | {cell(row, 'misclassified_at_50')} | "
            + " / ".join(cell(row, f"best_accuracy_{m}") for m in MILESTONES[1:])
            + " | "
            + " / ".join(cell(row, f"least_misclassified_{m}") for m in MILESTONES[1:])
            + " | "
            + " / ".join(cell(row, f"misclassified_at_{m}") for m in MILESTONES[1:])
            + f" | {cell(row, 'memory_at_50')} / {cell(row, 'memory_at_300')} |"
        )
    lines += ["", "Per protocol, over seeds (best accuracy within 50 events: min / mean / max):", ""]
    for name in dict.fromkeys(r["protocol"] for r in rows):
        best = [r["best_accuracy_50"] for r in rows if r["protocol"] == name]
        least = [r["least_misclassified_50"] for r in rows if r["protocol"] == name]
        lines.append(
            f"- {name} ({PROTOCOLS[name].description}): {min(best):.2%} / {sum(best) / len(best):.2%} / "
            f"{max(best):.2%}; least misclassified within 50: {', '.join(map(str, least))}"
        )
    return "\n".join(lines) + "\n"


#: Every entry a run writes in --out: an earlier run's are refused without --overwrite, and moved aside with it.
EARLIER = ("summary.md", "summary.csv", "per_event.csv", "runs.json", "tensorboard")


def main() -> None:
    args = parse_args(parser, QUICK)
    # Claimed before the runs, so that a run started at the same time cannot write the same folder.
    claim_results_dir(args.out, args.overwrite, earlier=EARLIER)
    try:
        run_protocols(args)
    finally:
        release_results_dir(args.out)


def run_protocols(args: argparse.Namespace) -> None:
    th.set_num_threads(1)
    command = "python benchmarks/thesis_protocols.py " + " ".join(
        [f"--seeds {' '.join(map(str, args.seeds))}", f"--protocols {' '.join(args.protocols)}"]
        + ([f"--events {args.events}"] if args.events else [])
        + (["--quick"] if args.quick else [])
    )
    print(f"{command}\nthesis preset, default map, cube audit after every collision event; one torch thread\n")
    results, rows = [], []
    for name in args.protocols:
        for seed in args.seeds:
            start = time.perf_counter()
            result = run(name, seed, args.events or PROTOCOLS[name].events, args)
            results.append(result)
            rows.append(figures(result))
            r = rows[-1]
            print(
                f"{name:14s} seed {seed}: best accuracy within 50 {r['best_accuracy_50']:.4%} "
                f"(event {r['best_accuracy_50_event']}), least misclassified within 50 {r['least_misclassified_50']}, "
                f"at {result['events']} events {result['history'][-1]['misclassified']} misclassified, best "
                f"{r['best_accuracy_all']:.4%} (event {r['best_accuracy_all_event']}); memory {result['memory']} "
                f"({result['memory_collisions']} collisions), {result['timesteps']} steps "
                f"[{time.perf_counter() - start:.0f} s]",
                flush=True,
            )
    machine = measured_on()
    (args.out / "runs.json").write_text(
        json.dumps({"command": command, "measured_on": machine, "runs": results}, indent=1)
    )
    audits = [{"protocol": r["protocol"], "seed": r["seed"], **row} for r in results for row in r["history"]]
    write_csv(args.out / "per_event.csv", audits)
    # The thesis's Figs 17-18, per protocol and seed, by collision event.
    write_scalars(
        args.out,
        [
            (f"eval/{a['protocol']}_seed{a['seed']}/{key}", a[key], a["collision_events"])
            for a in audits
            for key in ("accuracy", "precision", "recall", "misclassified")
        ],
    )
    fields = list(dict.fromkeys(key for row in rows for key in row))
    write_csv(args.out / "summary.csv", rows, fields)
    text = summary(rows, args, command) + f"\n{machine}\n"
    (args.out / "summary.md").write_text(text)
    print("\n" + text + f"\nwrote {args.out}")


if __name__ == "__main__":
    main()
