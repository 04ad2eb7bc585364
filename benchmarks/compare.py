"""Head to head on one env: the adverse-event learner against DQN, PPO, RecurrentPPO and QR-DQN, between an
oracle shield (the ceiling) and random flight (the floor).

    python benchmarks/compare.py [--seeds 0 1 2 3 4] [--steps 50000] [--eval-every 2000] [--jobs 2]
    python benchmarks/compare.py --train-map seed --seeds 400 401 402 403 404   # each seed's own random map
    python benchmarks/compare.py --quick            # every method, tiny budget, under a minute
    python benchmarks/compare.py --ray ADDRESS      # the same grid as Ray tasks on an existing cluster

Every method trains on one map (``--train-map default``: the embedded default map; ``seed``: the random map
drawn from ``map_seed=seed``, so every seed is another map) with ``speed_control=True``, episodes of at most
1000 steps and ``observation="reading"`` for RecurrentPPO, for the same env-step budget. Every
``--eval-every`` steps it is flown greedily on ``--eval-maps`` held-out random maps (map seeds 10,000 and up,
never a training map) from random starts (collisions per 1000 steps, fraction of forward steps) and its
greedy action is read on all 24,000 events of the cube (collision events it would fly into: unsafe; safe
events it would not fly: over-cautious). The cube and the held-out flights are evaluation only: nothing
from them reaches a learner. Training crashes are counted from the training env's ``info["collision"]``.
"Crashes to safety" are the training crashes (and steps) until the first evaluation with 0 collisions while
flying forward on at least 60 % of steps. Hyperparameters: ``HYPERPARAMS`` below, one row per method (the SB3
baselines' from ``common.BASELINE_HYPERPARAMS``).

Writes to ``--out``: ``summary.md`` and ``summary.csv`` (mean +- std over seeds, one row per method),
``runs.csv`` (one row per method and seed), ``evaluations.csv`` (every evaluation of every run), PNG plots,
TensorBoard runs of the mean over seeds, one per method but random flight (7 runs: one colour each in
TensorBoard's palette), with a custom-scalars dashboard in ``--out``/tensorboard
(``tensorboard --logdir results/compare/tensorboard``), and every seed's own run in ``--out``/tensorboard_seeds.
"""

from __future__ import annotations

import argparse
import csv
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
from common import BASELINE_HYPERPARAMS, RandomFlight, make_model

from envs.checks import integer

#: Methods by the names their users know them by (also the TensorBoard run names).
LABELS = {
    "adverse": "AdverseEventLearner",
    "adverse_thesis": "AdverseEventLearner-thesis",
    "dqn": "DQN",
    "ppo": "PPO",
    "recurrent_ppo": "RecurrentPPO",
    "qrdqn": "QR-DQN",
    "oracle": "oracle",
    "random": "random",
}
METHODS = tuple(LABELS)
SB3_BASELINES = ("dqn", "ppo", "recurrent_ppo", "qrdqn")
#: One colour per method, in the PNG plots (matplotlib's tab10).
COLOURS = dict(zip(METHODS, ("C0", "C1", "C2", "C3", "C4", "C5", "C7", "C8")))
SAFE_FORWARD_FRACTION = 0.6
#: Colours in TensorBoard's default run palette (more runs than this share colours).
TENSORBOARD_PALETTE = 7

#: Every method's settings besides ``seed``: the learner's here, the SB3 baselines' in
#: ``common.BASELINE_HYPERPARAMS`` (the same for every benchmark; the libraries' defaults where a key is absent).
HYPERPARAMS: dict[str, dict[str, Any]] = {
    "adverse": {},  # the package's defaults
    "adverse_thesis": {"preset": "THESIS_HYPERPARAMS"},  # with the thesis's s_max_iter of 100 collision events
    **BASELINE_HYPERPARAMS,
}

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("--methods", nargs="+", choices=METHODS, default=list(METHODS))
parser.add_argument("--seeds", type=integer(0), nargs="+", default=[0, 1, 2, 3, 4])
parser.add_argument("--train-map", choices=("default", "seed"), default="default", help="the map methods train on")
parser.add_argument("--steps", type=integer(1), default=50_000, help="env-step budget per method and seed")
parser.add_argument("--eval-every", type=integer(1), default=2_000, help="env steps between evaluations")
parser.add_argument("--eval-maps", type=integer(1), default=10, help="held-out maps per evaluation")
parser.add_argument("--eval-steps", type=integer(1), default=1_000, help="steps per evaluation flight")
parser.add_argument("--jobs", type=integer(1), default=os.cpu_count() or 1, help="parallel worker processes")
parser.add_argument("--ray", metavar="ADDRESS", help="run the grid as Ray tasks on this cluster (extra [ray])")
parser.add_argument(
    "--quick",
    action="store_true",
    help="smoke run: 1 seed, tiny budget, every method; options given keep theirs",
)
#: --quick's smoke-run values (options given on the command line keep theirs).
QUICK = {"seeds": lambda seeds: seeds[:1], "steps": 600, "eval_every": 300, "eval_maps": 2, "eval_steps": 50}
parser.add_argument("--out", type=Path, default=Path("results/compare"))
parser.add_argument("--overwrite", action="store_true", help="replace the results of an earlier run in --out")


def env_kwargs(method: str) -> dict[str, Any]:
    kwargs: dict[str, Any] = {"speed_control": True, "max_episode_steps": 1000}
    if method == "recurrent_ppo":
        kwargs["observation"] = "reading"
    return kwargs


class Oracle:
    """The ceiling: it reads the collision rule off the sensor (``envs.collides``) and rotates instead."""

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        import envs

        obs = np.asarray(obs).reshape(-1, 4)
        danger = envs.collides(obs[:, -2], obs[:, -1])
        return np.where(danger, envs.RIGHT, envs.FORWARD), state


def train_env_kwargs(method: str, seed: int, train_map: str) -> dict[str, Any]:
    import envs

    grid = {"grid": envs.DEFAULT_MAP} if train_map == "default" else {"map_seed": seed}
    return {**grid, **env_kwargs(method)}


def run(method: str, seed: int, config: dict[str, Any]) -> dict[str, Any]:
    """Train one method on one seed, evaluating as it goes; returns the run's record."""
    import torch as th
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.monitor import Monitor
    from torch.utils.tensorboard import SummaryWriter

    import envs
    from sb3_adverse.flights import evaluate_flights
    from sb3_adverse.scoring import audit_policy_actions, evaluate_event_classifier

    th.set_num_threads(1)
    writer = SummaryWriter(str(Path(config["out"]) / "tensorboard_seeds" / f"{LABELS[method]}_seed{seed}"))
    rows: list[dict[str, Any]] = []
    state = {"crashes": 0, "next_eval": 0}
    start = time.perf_counter()

    def evaluate(model, timesteps: int) -> None:
        flights = evaluate_flights(
            model,
            n_maps=config["eval_maps"],
            steps=config["eval_steps"],
            seed=seed,
            env_kwargs={k: v for k, v in env_kwargs(method).items() if k != "max_episode_steps"},
        )
        audit = audit_policy_actions(model, reading_observations=method == "recurrent_ppo")
        if method.startswith("adverse"):
            metrics = evaluate_event_classifier(model)
            for key in ("precision", "recall", "accuracy", "misclassified"):
                writer.add_scalar(f"eval/{key}", getattr(metrics, key), timesteps)
                # The thesis plots these against collision events learned (Figs 17-18), not env steps.
                writer.add_scalar(f"eval_by_event/{key}", getattr(metrics, key), model.num_collision_events)
        row = {
            "method": method,
            "seed": seed,
            "timesteps": timesteps,
            "train_crashes": state["crashes"],
            "collisions_per_1000_steps": flights.collisions_per_1000_steps,
            "forward_fraction": flights.forward_fraction,
            "unsafe_forward": audit.unsafe_forward,
            "over_cautious": audit.over_cautious,
        }
        rows.append(row)
        for key in (
            "train_crashes",
            "collisions_per_1000_steps",
            "forward_fraction",
            "unsafe_forward",
            "over_cautious",
        ):
            writer.add_scalar(f"eval/{key}", row[key], timesteps)
        if method.startswith("adverse"):
            writer.add_scalar("eval/collision_events", model.num_collision_events, timesteps)
        state["next_eval"] += config["eval_every"]

    def count(infos, dones) -> None:
        state["crashes"] += sum(bool(infos[i].get("collision")) for i in np.flatnonzero(dones))

    def fly(policy, env, t: int, deterministic: bool) -> int:
        """Fly ``policy`` without learning from step ``t`` to the budget, counting crashes and evaluating."""
        if t >= config["steps"]:
            return t
        obs = env.reset()
        while t < config["steps"]:
            obs, _, dones, infos = env.step(policy.predict(obs, deterministic=deterministic)[0])
            count(infos, dones)
            t += env.num_envs
            if t >= state["next_eval"]:
                evaluate(policy, t)
        return t

    if method in ("oracle", "random"):
        policy = Oracle() if method == "oracle" else RandomFlight(seed, 3)  # forward, left, right
        env = envs.UavGridVecEnv(1, **train_env_kwargs(method, seed, config["train_map"]))
        env.seed(seed)
        evaluate(policy, 0)
        fly(policy, env, 0, deterministic=True)
    else:

        class Evaluation(BaseCallback):
            def _on_step(self) -> bool:
                count(self.locals["infos"], self.locals["dones"])
                if self.num_timesteps >= state["next_eval"]:
                    evaluate(self.model, self.num_timesteps)
                return True

        env = Monitor(envs.UavGridEnv(**train_env_kwargs(method, seed, config["train_map"])))
        model = make_model(method, env, seed, HYPERPARAMS[method], config["quick"])
        evaluate(model, 0)
        model.learn(config["steps"], callback=Evaluation())
        # The thesis stops learning after s_max_iter collision events; it flies on (its own random flight
        # with the trained classifier) for the rest of the budget, so every method spends the same steps.
        end = fly(model, model.get_env(), model.num_timesteps, deterministic=False)
        if rows[-1]["timesteps"] < end:
            evaluate(model, end)  # after the last update
    writer.close()
    safe = next(
        (r for r in rows if r["collisions_per_1000_steps"] == 0 and r["forward_fraction"] >= SAFE_FORWARD_FRACTION),
        None,
    )
    return {
        "method": method,
        "seed": seed,
        "train_crashes": state["crashes"],
        "crashes_per_1000_steps": 1000 * state["crashes"] / max(rows[-1]["timesteps"], 1),
        "crashes_to_safety": safe["train_crashes"] if safe else None,
        "steps_to_safety": safe["timesteps"] if safe else None,
        "final_unsafe_forward": rows[-1]["unsafe_forward"],
        "final_over_cautious": rows[-1]["over_cautious"],
        "final_collisions_per_1000_steps": rows[-1]["collisions_per_1000_steps"],
        "final_forward_fraction": rows[-1]["forward_fraction"],
        "wall_s": time.perf_counter() - start,
        "evaluations": rows,
    }


#: Summary columns and the decimals each is printed with (rates per 1000 steps and fractions need more).
#: Every entry a run writes in --out: an earlier run's are refused without --overwrite, and moved aside with it.
EARLIER = (
    "summary.md",
    "summary.csv",
    "runs.csv",
    "evaluations.csv",
    "train_crashes.png",
    "collisions_per_1000_steps.png",
    "unsafe_forward.png",
    "over_cautious.png",
    "tensorboard",
    "tensorboard_seeds",
)
SUMMARY_COLUMNS = {
    "train_crashes": 1,
    "crashes_per_1000_steps": 3,
    "crashes_to_safety": 1,
    "steps_to_safety": 0,
    "final_collisions_per_1000_steps": 3,
    "final_forward_fraction": 3,
    "final_unsafe_forward": 1,
    "final_over_cautious": 1,
    "wall_s": 0,
}


def target_check(runs: list[dict[str, Any]]) -> list[str]:
    """The issue's targets in words: the learner's training crashes against the best SB3 baseline's, its
    median seed, and its final cube audit; then crashes to safety."""

    def values(method: str, key: str) -> list:
        return [r[key] for r in runs if r["method"] == method]

    lines = []
    learner = values("adverse", "train_crashes")
    baselines = {m: float(np.mean(values(m, "train_crashes"))) for m in SB3_BASELINES if values(m, "train_crashes")}
    if learner:
        perfect = sum(
            u == 0 and o == 0
            for u, o in zip(values("adverse", "final_unsafe_forward"), values("adverse", "final_over_cautious"))
        )
        text = (
            f"Training crashes in the budget: {LABELS['adverse']} {np.mean(learner):.1f} on the mean, "
            f"{np.median(learner):.1f} on the median seed (per seed {learner}); its final cube audit is perfect "
            f"(0 unsafe, 0 over-cautious) on {perfect} of {len(learner)} seeds."
        )
        if baselines:
            best = min(baselines, key=baselines.get)
            text += (
                f" Best SB3 baseline: {LABELS[best]} {baselines[best]:.1f}, so the learner crashes "
                f"{np.mean(learner) / baselines[best]:.3f}x as often (target <= 0.2)."
            )
        lines.append(text)

    def mean_to_safety(method: str) -> float | None:
        reached = [v for v in values(method, "crashes_to_safety") if v is not None]
        return float(np.mean(reached)) if reached else None

    reached = {m: mean_to_safety(m) for m in SB3_BASELINES if mean_to_safety(m) is not None}
    text = f"Crashes to safety, mean over the seeds that reached it: {LABELS['adverse']} {mean_to_safety('adverse')}"
    if reached:
        best = min(reached, key=reached.get)
        text += f"; best SB3 baseline {LABELS[best]} {reached[best]:.1f}"
    lines.append(text + ".")
    return lines


def write_tensorboard(evaluations: list[dict[str, Any]], methods: list[str], out: Path) -> None:
    """One run per method holding the mean over seeds, so that the dashboard has one line (and one colour) per
    method; each custom-scalars layout goes into a run of its logdir, so no empty run appears beside them.
    TensorBoard's default palette has 7 colours, given to runs in order, so the dashboard holds at most 7:
    random flight is left out of it (its ~1,600 crashes would flatten every other curve too); it stays in
    the tables, the PNGs and ``tensorboard_seeds``."""
    methods = [m for m in methods if m != "random"][:TENSORBOARD_PALETTE]
    from torch.utils.tensorboard import SummaryWriter

    keys = ("train_crashes", "collisions_per_1000_steps", "forward_fraction", "unsafe_forward", "over_cautious")
    layout = {
        "compare (mean over seeds)": {
            "training crashes": ["Multiline", ["compare/train_crashes"]],
            "collisions per 1000 steps on held-out maps": ["Multiline", ["compare/collisions_per_1000_steps"]],
            "forward fraction on held-out maps": ["Multiline", ["compare/forward_fraction"]],
            "cube: unsafe forward": ["Multiline", ["compare/unsafe_forward"]],
            "cube: over-cautious": ["Multiline", ["compare/over_cautious"]],
        }
    }
    for i, m in enumerate(methods):
        rows = [row for row in evaluations if row["method"] == LABELS[m]]
        with SummaryWriter(str(out / "tensorboard" / LABELS[m])) as writer:
            if i == 0:
                writer.add_custom_scalars(layout)
            for step in sorted({row["timesteps"] for row in rows}):
                at = [row for row in rows if row["timesteps"] == step]
                for key in keys:
                    writer.add_scalar(f"compare/{key}", float(np.mean([row[key] for row in at])), step)
    # Every seed's own run keeps the learner's audit by collision event (the thesis's Figs 17-18).
    first_seed_run = min((out / "tensorboard_seeds").iterdir())
    with SummaryWriter(str(first_seed_run)) as writer:
        writer.add_custom_scalars(
            {
                "AdverseEventLearner by collision event (thesis Figs 17-18)": {
                    "precision / recall / accuracy": [
                        "Multiline",
                        ["eval_by_event/precision", "eval_by_event/recall", "eval_by_event/accuracy"],
                    ],
                    "misclassified": ["Multiline", ["eval_by_event/misclassified"]],
                }
            }
        )


def write_results(runs: list[dict[str, Any]], args: argparse.Namespace, config: dict[str, Any]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from common import mean_std, write_csv, write_summary

    out = args.out
    methods = [m for m in args.methods if any(r["method"] == m for r in runs)]
    evaluations = [{**row, "method": LABELS[row["method"]]} for r in runs for row in r["evaluations"]]
    write_csv(out / "evaluations.csv", evaluations)
    per_run = [{k: v for k, v in r.items() if k != "evaluations"} | {"method": LABELS[r["method"]]} for r in runs]
    write_csv(out / "runs.csv", per_run)
    table = {
        m: {
            c: mean_std([r[c] for r in runs if r["method"] == m], digits, "never" if c.endswith("_to_safety") else "-")
            for c, digits in SUMMARY_COLUMNS.items()
        }
        for m in methods
    }
    with open(out / "summary.csv", "w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(["method", *SUMMARY_COLUMNS])
        writer.writerows([LABELS[m], *table[m].values()] for m in methods)
    maps = "the embedded default map" if config["train_map"] == "default" else "the random map of each seed"
    lines = [
        f"# AdverseEventLearner vs pure RL: {config['steps']:,} env steps on {maps}, seeds {args.seeds}",
        "",
        f"Evaluation every {config['eval_every']:,} steps: {config['eval_maps']} held-out maps x "
        f"{config['eval_steps']} steps, and the greedy action on all 24,000 events. Mean +- std over seeds.",
        "",
        "| method | " + " | ".join(SUMMARY_COLUMNS) + " |",
        "|---" * (len(SUMMARY_COLUMNS) + 1) + "|",
        *(f"| {LABELS[m]} | " + " | ".join(table[m].values()) + " |" for m in methods),
    ]
    lines += ["", *target_check(runs)]
    write_summary(out, lines)

    for key, title in (
        ("train_crashes", "training crashes"),
        ("collisions_per_1000_steps", "collisions per 1000 steps (held-out maps)"),
        ("unsafe_forward", "cube: collision events flown into"),
        ("over_cautious", "cube: safe events refused"),
    ):
        fig, ax = plt.subplots(figsize=(7, 4))
        for m in methods:
            rows = [row for row in evaluations if row["method"] == LABELS[m]]
            steps = sorted({row["timesteps"] for row in rows})
            means = [np.mean([row[key] for row in rows if row["timesteps"] == s]) for s in steps]
            ax.plot(steps, means, label=LABELS[m], color=COLOURS[m])
        ax.set(xlabel="env steps", ylabel=title, title=f"{title}, mean over seeds")
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(out / f"{key}.png", dpi=100)
        plt.close(fig)
    write_tensorboard(evaluations, methods, out)


def main() -> None:
    from common import claim_results_dir, parse_args, release_results_dir, run_grid

    args = parse_args(parser, QUICK)
    claim_results_dir(args.out, args.overwrite, earlier=EARLIER)
    config = {
        "steps": args.steps,
        "eval_every": args.eval_every,
        "eval_maps": args.eval_maps,
        "eval_steps": args.eval_steps,
        "quick": args.quick,
        "train_map": args.train_map,
        "out": str(args.out),
    }
    start = time.perf_counter()
    try:
        grid = [(method, seed) for method in args.methods for seed in args.seeds]
        runs = run_grid(run, grid, config, args.jobs, args.ray)
        write_results(runs, args, config)
    finally:
        release_results_dir(args.out)
    print(f"\n{len(runs)} runs in {time.perf_counter() - start:.0f} s; results in {args.out}")


if __name__ == "__main__":
    main()
