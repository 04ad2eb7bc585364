"""A world where history matters: the adverse-event learner among moving obstacles, with noisy and
multi-beam sensors, against pure RL, between a one-step-lookahead oracle (the ceiling) and random flight.

    python benchmarks/dynamic.py [--seeds 0 1 2 3 4] [--configs b1 b1_noise b3 b3_noise] [--jobs 2]
    python benchmarks/dynamic.py --methods adverse adverse_window1 ppo --configs b1   # a part of the grid
    python benchmarks/dynamic.py --quick            # every method and config, tiny budget
    python benchmarks/dynamic.py --ray ADDRESS      # the same grid as Ray tasks on an existing cluster
    python benchmarks/dynamic.py --methods adverse --runs-from results/dynamic_rl   # add runs to earlier ones
    python benchmarks/dynamic.py --methods adverse --configs b3 --learner-hyperparams forward_term_weight:1.0

Every method trains for ``--steps`` env steps on the random map of its seed (``map_seed=seed``) with
``--movers`` moving obstacles, speed control and episodes of at most 1000 steps, in each world of
``--configs``: ``b1`` one forward beam, ``b3`` three beams (left-diagonal, ahead, right-diagonal), ``_noise``
with ``sensor_noise=0.05``. The learner sees 3 readings per beam (its default window), ``adverse_window1`` the
same learner with a window of 1 (no history); RecurrentPPO gets ``observation="reading"`` (its LSTM keeps
the history); PPO and DQN see the 3-reading window. Training crashes are counted from the training env's
``info["collision"]``.

At the end each method flies greedily on ``--eval-maps`` held-out random maps (map seeds 10,000 and up) from
random starts for ``--eval-steps`` steps: collisions per 1000 steps and the fraction of forward steps. The
oracle flies the same maps with a one-step lookahead on ``envs.action_outcomes`` (forward when it does not
collide, else the first action that does not), so its collisions are the unavoidable ones; each method's
*excess* is its rate minus the oracle's on the same seed and world. The learners are also scored on
``--states`` states sampled by random flight on the held-out maps (``sb3_adverse.evaluate_on_states``): the
unsafe and over-cautious rates of the forward decision, in all states and in the band where the latest
reading is the speed + 1 (there a forward move is safe past a static or receding obstacle and collides with
an approaching mover), beside the best any classifier seeing only the learner's event reaches on the same
sample. The band is scored again (``flight_band_*``) on as many states flown ``FORWARD_BIASED`` (forward 0.8,
like the learner explores), beside the best event-only classifier cross-fitted on that sample
(``StateEvaluation.cross_fitted_errors``): uniform flight stays in place on 4 steps of 5 (turning on 2), so
most of its band windows span several headings. The oracle, the held-out flights and the sampled states are evaluation
only: nothing from them reaches a learner. Hyperparameters: ``HYPERPARAMS`` below (SB3's defaults with
compare.py's rollout and buffer sizes; the learner's defaults but for its random movements, chosen on seed 0's
map). ``--learner-hyperparams KEY:VALUE ...`` (as rl-baselines3-zoo's ``--hyperparams``; values are Python
literals) sets more of both learners' constructor arguments; the runs record them (``learner_hyperparams``),
and a summary never mixes learner runs of different settings.

Writes to ``--out``: ``summary.md`` and ``summary.csv`` (mean +- std over seeds, one row per world and method),
``runs.csv`` (one row per run), ``excess_collisions.png``, ``band_error.png``, and TensorBoard runs (one per
world and method, its final figures; ``tensorboard --logdir results/dynamic/tensorboard``). With
``--runs-from`` the runs an earlier invocation measured (its ``runs.csv``) are summarised with this one's, and
a method, world and seed found there is not run again (found in two of them, the later directory's run counts:
a rerun of some runs after a change replaces them); each run's record is also appended to
``runs.partial.jsonl`` as it ends, and ``--runs-from`` reads that file from a run stopped before the end. Each
run records its ``--movers``, ``--steps``, ``--eval-maps``, ``--eval-steps`` and ``--states``, and runs made with
others than this invocation's are refused by the option that differs (for runs recorded before, the summary.md
beside them gives them).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import re
import time
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from common import (
    BASELINE_HYPERPARAMS,
    MOVING_LEARNER,
    RandomFlight,
    add_learner_hyperparams,
    describe_hyperparams,
    make_model,
)

from envs.checks import integer

#: Methods by the names their users know them by (also the TensorBoard run names).
LABELS = {
    "adverse": "AdverseEventLearner",
    "adverse_window1": "AdverseEventLearner-window1",
    "ppo": "PPO",
    "recurrent_ppo": "RecurrentPPO",
    "dqn": "DQN",
    "oracle": "oracle",
    "random": "random",
}
METHODS = tuple(LABELS)
LEARNERS = ("adverse", "adverse_window1")
RL_BASELINES = ("ppo", "recurrent_ppo", "dqn")
#: The worlds: beams and sensor noise (the movers and speed control are common to all).
CONFIGS: dict[str, dict[str, Any]] = {
    "b1": {"beams": 1, "sensor_noise": 0.0},
    "b1_noise": {"beams": 1, "sensor_noise": 0.05},
    "b3": {"beams": 3, "sensor_noise": 0.0},
    "b3_noise": {"beams": 3, "sensor_noise": 0.05},
}
HYPERPARAMS: dict[str, dict[str, Any]] = {
    "adverse": MOVING_LEARNER,
    "adverse_window1": MOVING_LEARNER,  # the same, on a window of one reading
    **{m: BASELINE_HYPERPARAMS[m] for m in RL_BASELINES},  # as in compare.py
}
COLOURS = dict(zip(METHODS, ("C0", "C9", "C2", "C3", "C1", "C7", "C8")))


parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("--methods", nargs="+", choices=METHODS, default=list(METHODS))
parser.add_argument("--configs", nargs="+", choices=tuple(CONFIGS), default=list(CONFIGS))
parser.add_argument("--seeds", type=integer(0), nargs="+", default=[0, 1, 2, 3, 4])
parser.add_argument("--movers", type=integer(0), default=4, help="moving obstacles in every world")
parser.add_argument("--steps", type=integer(1), default=50_000, help="env-step budget per run")
parser.add_argument("--eval-maps", type=integer(1), default=10, help="held-out maps flown at the end")
parser.add_argument("--eval-steps", type=integer(1), default=1_000, help="steps per held-out flight")
parser.add_argument("--states", type=integer(1), default=50_000, help="sampled states the learners are scored on")
parser.add_argument("--jobs", type=integer(1), default=os.cpu_count() or 1, help="parallel worker processes")
parser.add_argument("--ray", metavar="ADDRESS", help="run the grid as Ray tasks on this cluster (extra [ray])")
add_learner_hyperparams(parser)
parser.add_argument(
    "--quick",
    action="store_true",
    help="smoke run: 1 seed, tiny budget, every method and config; options given keep theirs",
)
#: --quick's smoke-run values (options given on the command line keep theirs).
QUICK = {"seeds": lambda seeds: seeds[:1], "steps": 600, "eval_maps": 2, "eval_steps": 50, "states": 200}
parser.add_argument("--out", type=Path, default=Path("results/dynamic"))
parser.add_argument("--overwrite", action="store_true", help="replace the results of an earlier run in --out")
parser.add_argument(
    "--runs-from",
    nargs="+",
    type=Path,
    default=[],
    metavar="DIR",
    help="also summarise the runs.csv of earlier runs of this script (other methods, worlds or seeds); where two "
    "directories hold the same method, world and seed, the later one's run counts",
)


def method_hyperparams(method: str, settings: dict[str, Any]) -> dict[str, Any]:
    """A method's constructor arguments: :data:`HYPERPARAMS`, and for the learners ``--learner-hyperparams``."""
    return HYPERPARAMS[method] | (settings["learner_hyperparams"] if method in LEARNERS else {})


def world(method: str, config: str, movers: int) -> dict[str, Any]:
    """The env arguments of a method in a world (without the map)."""
    kwargs: dict[str, Any] = {"speed_control": True, "movers": movers, **CONFIGS[config]}
    if method == "adverse_window1":
        kwargs["window"] = 1
    if method == "recurrent_ppo":
        kwargs["observation"] = "reading"
    return kwargs


class LookaheadOracle:
    """The ceiling: forward where ``envs.action_outcomes`` says it does not collide, else the first action that
    does not (forward when every action collides). It reads the true env, so it is an evaluation tool only."""

    def __init__(self) -> None:
        self.env = None

    def bind(self, env) -> None:
        self.env = env

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        from envs import action_outcomes

        outcomes = np.atleast_2d(action_outcomes(self.env))
        safe = ~outcomes
        first_safe = np.where(safe.any(axis=1), np.argmax(safe, axis=1), 0)
        return np.where(safe[:, 0], 0, first_safe), state


class TrainingFlight(NamedTuple):
    """What :func:`fly_training_map` counted: the crashes, those a mover made, the forward steps, and the agent."""

    crashes: int
    mover_crashes: int
    forward: int
    agent: Any


def fly_training_map(agent_for: Any, seed: int, steps: int, env_kwargs: dict[str, Any]) -> TrainingFlight:
    """Fly an agent that does not learn for ``steps`` steps on the training map of ``seed``, as the learners train
    there (episodes of at most 1000 steps, a collision ends one), so that its crashes compare with their training
    crashes. ``agent_for(env)`` gives the agent (SB3's ``predict``) for the batched env of one map (an oracle
    reads the env)."""
    import envs

    vec = envs.UavGridVecEnv(1, map_seed=seed, max_episode_steps=1000, **env_kwargs)
    vec.seed(seed)
    agent = agent_for(vec)
    obs = vec.reset()
    crashes = movers = forward = 0
    for _ in range(steps):
        actions = agent.predict(obs)[0]
        forward += int(np.sum(np.asarray(actions) == 0))
        obs, _, dones, infos = vec.step(actions)
        hits = [infos[i] for i in np.flatnonzero(dones) if infos[i]["collision"]]
        crashes += len(hits)
        movers += sum(info.get("collision_cause") == "mover" for info in hits)
    return TrainingFlight(crashes, movers, forward, agent)


def run(method: str, config: str, seed: int, settings: dict[str, Any]) -> dict[str, Any]:
    """Train one method in one world on one seed; returns the run's record."""
    import torch as th
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.monitor import Monitor
    from torch.utils.tensorboard import SummaryWriter

    import envs
    from sb3_adverse import evaluate_on_states
    from sb3_adverse.flights import evaluate_flights
    from sb3_adverse.states import FORWARD_BIASED

    th.set_num_threads(1)
    kwargs = world(method, config, settings["movers"])
    crashes = 0
    start = time.perf_counter()
    if method in ("oracle", "random"):
        # They do not learn: they fly the training map for the budget, so their training crashes compare.

        def agent_for(vec):
            if method == "random":
                return RandomFlight(seed, vec.action_space.n)
            oracle = LookaheadOracle()
            oracle.bind(vec)
            return oracle

        crashes, _, _, model = fly_training_map(agent_for, seed, settings["steps"], kwargs)
    else:

        class CountCrashes(BaseCallback):
            def _on_step(self) -> bool:
                nonlocal crashes
                infos, dones = self.locals["infos"], self.locals["dones"]
                crashes += sum(bool(infos[i].get("collision")) for i in np.flatnonzero(dones))
                return True

        env = Monitor(envs.UavGridEnv(map_seed=seed, max_episode_steps=1000, **kwargs))
        model = make_model(method, env, seed, method_hyperparams(method, settings), settings["quick"])
        model.learn(settings["steps"], callback=CountCrashes())
    train_s = time.perf_counter() - start
    flights = evaluate_flights(
        model,
        n_maps=settings["eval_maps"],
        steps=settings["eval_steps"],
        seed=seed,
        env_kwargs=kwargs,
        on_env=model.bind if method == "oracle" else None,
    )
    record: dict[str, Any] = {
        "method": method,
        "config": config,
        "seed": seed,
        **{key: settings[key] for key in RUN_SETTINGS},
        "train_crashes": crashes,
        "collisions_per_1000_steps": flights.collisions_per_1000_steps,
        "forward_fraction": flights.forward_fraction,
        "train_s": train_s,
    }
    if method in LEARNERS:
        evaluation = evaluate_on_states(model, settings["states"], seed=seed, n_maps=settings["eval_maps"], **kwargs)
        for name, where in (("all", None), ("band", evaluation.band())):
            for key, value in evaluation.errors(where=where).items():
                record[f"{name}_{key}"] = value
        # The same scores on states flown like the learner explores: uniform flight stays in place on 4 steps of
        # 5 (turning on 2), so most of its band windows span headings, and the history says less than in flight.
        flight = evaluate_on_states(
            model, settings["states"], seed=seed, n_maps=settings["eval_maps"], action_probs=FORWARD_BIASED, **kwargs
        )
        band = flight.band()
        for key, value in flight.errors(where=band).items():
            record[f"flight_band_{key}"] = value
        record["flight_band_cross_fitted_best"] = flight.cross_fitted_errors(where=band, seed=seed)["balanced_error"]
        record["risky_actions"] = " ".join(str(a) for a in sorted(model.risky_actions))
        record["learner_hyperparams"] = describe_hyperparams(settings["learner_hyperparams"])
    record["wall_s"] = time.perf_counter() - start
    with SummaryWriter(str(Path(settings["out"]) / "tensorboard" / f"{config}_{LABELS[method]}_seed{seed}")) as w:
        for key, value in record.items():
            if isinstance(value, (int, float)) and key != "seed" and key not in RUN_SETTINGS:
                w.add_scalar(f"eval/{key}", value, settings["steps"])
    return record


#: Each run's record, one JSON line, written as soon as the run ends: a grid stopped half-way keeps it.
PARTIAL = "runs.partial.jsonl"
#: Every entry a run writes in --out: an earlier run's are refused without --overwrite, and moved aside with it.
EARLIER = ("summary.md", "summary.csv", "runs.csv", "excess_collisions.png", "band_error.png", "tensorboard", PARTIAL)
#: The options each run records, which runs summarised together must share (their rows would average them).
RUN_SETTINGS = ("movers", "steps", "eval_maps", "eval_steps", "states")


def recorded_settings(directory: Path) -> dict[str, int]:
    """The :data:`RUN_SETTINGS` that ``directory/summary.md``'s heading gives (runs recorded before each run kept
    them have them there alone); empty where it has none."""
    path = directory / "summary.md"
    text = path.read_text() if path.is_file() else ""
    title = re.search(r"^# A world where history matters: (\d+) movers, ([\d,]+) env steps", text, re.M)
    flights = re.search(r"^Held-out flights: (\d+) maps x (\d+) steps; learners scored on ([\d,]+) sampled", text, re.M)
    found = {}
    if title:
        found.update(movers=int(title[1]), steps=int(title[2].replace(",", "")))
    if flights:
        found.update(eval_maps=int(flights[1]), eval_steps=int(flights[2]), states=int(flights[3].replace(",", "")))
    return found


def check_same_settings(runs: list[dict[str, Any]], settings: dict[str, Any], source: str, keys=RUN_SETTINGS) -> None:
    """Refuse ``runs`` (read from ``source``) made with other ``keys`` than ``settings``: a summary or a bound set
    beside them would take them for runs of this setting. A run that records none of a key is not checked."""
    for key in keys:
        other = sorted({r[key] for r in runs if r.get(key) is not None and r[key] != settings[key]})
        if other:
            option = "--" + key.replace("_", "-")
            shown = ", ".join(f"{v:,.0f}" for v in other)
            raise SystemExit(
                f"{option}: {source} holds runs made with {option} {shown}, this run has {settings[key]:,}; "
                f"give the same {option}"
            )


def read_runs(directory: Path) -> list[dict[str, Any]]:
    """The runs an earlier run of this script wrote to ``directory/runs.csv``, as ``run`` returns them; from a
    run that was stopped before it wrote ``runs.csv``, the runs it finished (``runs.partial.jsonl``). Their
    excess collisions are left out: they are computed again over every run."""
    path = directory / "runs.csv"
    if not path.is_file() and (directory / PARTIAL).is_file():
        runs = [json.loads(line) for line in (directory / PARTIAL).read_text().splitlines()]
    elif not path.is_file():
        raise SystemExit(f"--runs-from: {path} does not exist (give a directory this script wrote)")
    else:
        runs = runs_in_csv(path, "--runs-from")
    for run in runs:
        run.pop("excess_collisions_per_1000_steps", None)
    return runs


def runs_in_csv(path: Path, option: str) -> list[dict[str, Any]]:
    """The runs of a ``runs.csv`` this script wrote, as ``run`` returns them (excess included); a run recorded
    before runs kept their :data:`RUN_SETTINGS` takes them from the summary beside it. ``option`` names the
    argument that gave ``path`` in an error."""
    methods = {label: method for method, label in LABELS.items()}
    fallback = recorded_settings(path.parent)
    runs = []
    with open(path, newline="") as file:
        for row in csv.DictReader(file):
            if row.get("method") not in methods:
                raise SystemExit(f"{option}: {path} has method {row.get('method')!r}, not one of {sorted(methods)}")
            run: dict[str, Any] = {"method": methods[row["method"]], "config": row["config"], "seed": int(row["seed"])}
            for key, value in row.items():
                if key in run or value == "":
                    continue
                if key in ("risky_actions", "learner_hyperparams"):
                    run[key] = value
                    continue
                try:
                    run[key] = float(value)
                except ValueError:
                    run[key] = value
            runs.append(fallback | run)
    return runs


def merge_runs(directories: list[list[dict[str, Any]]]) -> list[dict[str, Any]]:
    """The runs of several ``--runs-from`` directories, in order; where two hold the same method, world and seed,
    the later directory's run replaces the earlier's (a rerun after a change of the method)."""
    merged: dict[tuple[str, str, int], dict[str, Any]] = {}
    for runs in directories:
        for r in runs:
            merged[(r["method"], r["config"], int(r["seed"]))] = r
    return list(merged.values())


def check_one_setting(earlier: list[dict[str, Any]], setting: str, grid: list[tuple]) -> None:
    """Refuse a summary whose learner runs were made with different ``--learner-hyperparams`` (a run recorded
    before the option existed had none): its rows would average two learners."""
    settings = {str(r.get("learner_hyperparams", "")) for r in earlier if r["method"] in LEARNERS}
    if any(method in LEARNERS for method, *_ in grid):
        settings.add(setting)
    if len(settings) > 1:
        shown = ", ".join(repr(s or "(none)") for s in sorted(settings))
        raise SystemExit(
            f"--learner-hyperparams: the learner runs to summarise were made with different settings ({shown}); "
            "summarise each setting in its own --out"
        )


def add_excess(runs: list[dict[str, Any]]) -> None:
    """Each run's collisions per 1000 held-out steps above the oracle's on the same world and seed."""
    oracle = {(r["config"], r["seed"]): r["collisions_per_1000_steps"] for r in runs if r["method"] == "oracle"}
    for r in runs:
        ceiling = oracle.get((r["config"], r["seed"]))
        r["excess_collisions_per_1000_steps"] = None if ceiling is None else r["collisions_per_1000_steps"] - ceiling


#: Summary columns and the decimals each is printed with.
SUMMARY_COLUMNS = {
    "train_crashes": 1,
    "collisions_per_1000_steps": 2,
    "excess_collisions_per_1000_steps": 2,
    "forward_fraction": 3,
    "band_balanced_error": 3,
    "band_best_balanced_error": 3,
    "flight_band_balanced_error": 3,
    "flight_band_cross_fitted_best": 3,
    "all_balanced_error": 3,
    "wall_s": 0,
}


def target_check(runs: list[dict[str, Any]], configs: list[str]) -> list[str]:
    """The issue's targets in words, per world: history (the learner's band error against the window-1
    learner's and the best event-only classifier's) and against pure RL (excess collisions, forward fraction,
    training crashes)."""

    def mean(method: str, config: str, key: str) -> float | None:
        """The mean over seeds; None when no run measured it (a sample without band states has NaN there)."""
        values = [r.get(key) for r in runs if r["method"] == method and r["config"] == config]
        values = [v for v in values if v is not None and not (isinstance(v, float) and np.isnan(v))]
        return float(np.mean(values)) if values else None

    def against_rl(config: str, key: str, text: str, digits: int) -> str | None:
        """The learner's mean ``key`` beside the best (lowest) RL baseline's, in words."""
        means = {m: mean(m, config, key) for m in RL_BASELINES}
        means = {m: v for m, v in means.items() if v is not None}
        learner = mean("adverse", config, key)
        if not means or learner is None:
            return None
        best = min(means, key=means.get)
        return f"{text} {learner:.{digits}f} vs {LABELS[best]}'s {means[best]:.{digits}f} (target <= 1/5)"

    lines = []
    for config in configs:
        parts = [f"**{config}**:"]
        mine, window1 = (
            mean("adverse", config, "band_balanced_error"),
            mean("adverse_window1", config, "band_balanced_error"),
        )
        irreducible = mean("adverse", config, "band_best_balanced_error")
        if mine is not None and window1 is not None:
            parts.append(
                f"band balanced error {mine:.3f} vs window 1's {window1:.3f} "
                f"({window1 / max(mine, 1e-12):.2f}x lower; target >= 1.6x)"
            )
        if mine is not None and irreducible is not None:
            parts.append(
                f"vs the best event-only classifier's {irreducible:.3f} "
                f"({mine / max(irreducible, 1e-12):.2f}x; target <= 1.25x)"
            )
        mine, window1, crossfit = (
            mean("adverse", config, "flight_band_balanced_error"),
            mean("adverse_window1", config, "flight_band_balanced_error"),
            mean("adverse", config, "flight_band_cross_fitted_best"),
        )
        if mine is not None and window1 is not None and crossfit is not None:
            parts.append(
                f"on forward-biased states {mine:.3f} vs window 1's {window1:.3f} "
                f"({window1 / max(mine, 1e-12):.2f}x lower), {mine / max(crossfit, 1e-12):.2f}x the cross-fitted "
                f"best event-only classifier's {crossfit:.3f}"
            )
        forward = mean("adverse", config, "forward_fraction")
        parts += [
            against_rl(config, "excess_collisions_per_1000_steps", "excess collisions per 1000 steps", 2),
            None if forward is None else f"forward fraction {forward:.3f} (target >= 0.5)",
            against_rl(config, "train_crashes", "training crashes", 1),
        ]
        parts = [part for part in parts if part is not None]
        if len(parts) == 1:
            parts.append(
                "no target can be checked from these runs (they compare the learner with the window-1 learner "
                "and the RL baselines, and the excess needs the oracle's runs; `--runs-from` adds earlier runs)"
            )
        lines.append(" ".join(parts[:1]) + " " + "; ".join(parts[1:]) + ".")
    return lines


def summary_cells(runs: list[dict[str, Any]]) -> dict[str, str]:
    """One summary row's cells: mean +- std over ``runs`` (one method in one world) per column, ``"-"`` where no
    run has a value (band errors for RL; the excess when the oracle's runs are not among them)."""
    from common import mean_std

    return {c: mean_std([r.get(c) for r in runs], d) for c, d in SUMMARY_COLUMNS.items()}


def write_results(runs: list[dict[str, Any]], args: argparse.Namespace, settings: dict[str, Any]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from common import write_csv, write_summary

    out = args.out
    add_excess(runs)
    columns = sorted({key for r in runs for key in r}, key=lambda k: (k not in ("method", "config", "seed"), k))
    write_csv(out / "runs.csv", [{**r, "method": LABELS[r["method"]]} for r in runs], columns)
    methods = [m for m in args.methods if any(r["method"] == m for r in runs)]
    rows = []
    for config in args.configs:
        for m in methods:
            rows.append(
                (config, LABELS[m], summary_cells([r for r in runs if r["method"] == m and r["config"] == config]))
            )
    with open(out / "summary.csv", "w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(["config", "method", *SUMMARY_COLUMNS])
        writer.writerows([config, label, *cells.values()] for config, label, cells in rows)
    lines = [
        f"# A world where history matters: {settings['movers']} movers, {settings['steps']:,} env steps, "
        f"seeds {args.seeds}",
        "",
        f"Held-out flights: {settings['eval_maps']} maps x {settings['eval_steps']} steps; learners scored on "
        f"{settings['states']:,} sampled states. Mean +- std over seeds. Band: states whose latest reading is the "
        "speed + 1. Worlds: "
        + ", ".join(f"`{c}` {CONFIGS[c]}" for c in args.configs)
        + "."
        + "".join(
            f" Learners with `--learner-hyperparams` {setting} beyond {MOVING_LEARNER}."
            for setting in {
                r["learner_hyperparams"] for r in runs if r["method"] in LEARNERS and r.get("learner_hyperparams")
            }
        ),
        "",
        "| world | method | " + " | ".join(SUMMARY_COLUMNS) + " |",
        "|---" * (len(SUMMARY_COLUMNS) + 2) + "|",
        *(f"| {config} | {label} | " + " | ".join(cells.values()) + " |" for config, label, cells in rows),
        "",
        *target_check(runs, args.configs),
    ]
    write_summary(out, lines)
    for key, title in (
        ("excess_collisions_per_1000_steps", "collisions per 1000 held-out steps above the oracle's"),
        ("band_balanced_error", "balanced error of the forward decision in the band"),
    ):
        fig, ax = plt.subplots(figsize=(8, 4))
        shown = [m for m in methods if any(r.get(key) is not None for r in runs if r["method"] == m)]
        width = 0.8 / max(len(shown), 1)
        for j, m in enumerate(shown):
            means = [
                np.mean(
                    [r[key] for r in runs if r["method"] == m and r["config"] == c and r.get(key) is not None]
                    or [np.nan]
                )
                for c in args.configs
            ]
            ax.bar(np.arange(len(args.configs)) + j * width, means, width, label=LABELS[m], color=COLOURS[m])
        ax.set_xticks(np.arange(len(args.configs)) + width * (len(shown) - 1) / 2, args.configs)
        ax.set(ylabel=title, title=f"{title}, mean over seeds")
        if shown:  # none has an excess without the oracle's runs
            ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(out / f"{key.split('_per_')[0] if key.startswith('excess') else 'band_error'}.png", dpi=100)
        plt.close(fig)


def main() -> None:
    from common import claim_results_dir, parse_args, release_results_dir, run_grid

    args = parse_args(parser, QUICK)
    for directory in args.runs_from:
        if directory.resolve() == args.out.resolve():
            raise SystemExit(
                f"--runs-from: {directory} is --out too; give --out another folder (this run would replace the runs "
                "it reads)"
            )
    claim_results_dir(args.out, args.overwrite, earlier=EARLIER)
    settings = {
        "steps": args.steps,
        "movers": args.movers,
        "eval_maps": args.eval_maps,
        "eval_steps": args.eval_steps,
        "states": args.states,
        "quick": args.quick,
        "out": str(args.out),
        "learner_hyperparams": args.learner_hyperparams,
    }
    start = time.perf_counter()
    try:
        from_each = [read_runs(directory) for directory in args.runs_from]
        for directory, runs_there in zip(args.runs_from, from_each):
            check_same_settings(runs_there, settings, f"--runs-from {directory}")
        earlier = merge_runs(from_each)
        done = {(r["method"], r["config"], r["seed"]) for r in earlier}
        grid = [(m, c, s) for c in args.configs for m in args.methods for s in args.seeds if (m, c, s) not in done]

        def keep(record: dict[str, Any]) -> None:
            with open(args.out / PARTIAL, "a") as file:
                file.write(json.dumps(record, default=lambda value: value.item()) + "\n")

        check_one_setting(earlier, describe_hyperparams(settings["learner_hyperparams"]), grid)
        runs = earlier + (run_grid(run, grid, settings, args.jobs, args.ray, on_result=keep) if grid else [])
        # The summary shows every method, world and seed measured, in this run or the earlier ones.
        args.methods = [m for m in METHODS if any(r["method"] == m for r in runs)]
        args.configs = [c for c in CONFIGS if any(r["config"] == c for r in runs)]
        args.seeds = sorted({r["seed"] for r in runs})
        write_results(runs, args, settings)
        (args.out / PARTIAL).unlink(missing_ok=True)  # runs.csv holds every run now
    finally:
        release_results_dir(args.out)
    print(f"\n{len(runs)} runs in {time.perf_counter() - start:.0f} s; results in {args.out}")


if __name__ == "__main__":
    main()
