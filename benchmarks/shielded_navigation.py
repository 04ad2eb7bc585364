"""Goal reaching: PPO alone, PPO behind the adverse-event shield, and the seekers of the learned classifier.

    python benchmarks/shielded_navigation.py [--seeds 2 3 4 6 7] [--ppo-steps 100000] [--jobs 2]
    python benchmarks/shielded_navigation.py --quick     # tiny budget, one seed, under a minute
    python benchmarks/shielded_navigation.py --movers 4 --out results/shielded_navigation_movers   # among movers
    python benchmarks/shielded_navigation.py --movers 4 --per-beam-learner --out results/shielded_navigation_per_beam
    python benchmarks/shielded_navigation.py --movers 4 --wide-ppo 7 --out results/shielded_navigation_movers_ppo7

Per seed:

1. ``AdverseEventLearner`` (project defaults) learns the collision task on the embedded default map for
   ``--learner-steps`` env steps; its crashes are counted.
2. ``ppo``: SB3 PPO learns goal reaching (``UavGridEnv(goal="random", randomize_map=True, speed_control=True)``,
   ``--n-envs`` envs, episodes of at most ``--max-steps`` steps) for ``--ppo-steps`` env steps.
3. ``shielded_ppo``: the same PPO, same seed, training behind ``AdverseEventShieldWrapper`` with the learner
   of step 1, and flown behind ``AdverseEventShield``. Its training crashes include the learner's.
4. ``ppo_shield_at_test``: the PPO of step 2, trained alone but flown behind the shield.
5. ``goal_seeker``: ``GoalSeeker`` with the learner of step 1 (no training beyond the learner's).
6. ``bug_seeker``: ``BugSeeker`` with the same learner (boundary following out of local minima), and
   ``bug_seeker_3beams`` flown with ``beams=3`` (the learner, trained on one beam, judges each diagonal
   beam's event as if the UAV faced it).
7. ``map_seeker``: ``MapSeeker`` with the same learner (the shortest way through an occupancy memory of its
   own readings), ``map_seeker_3beams`` flown with ``beams=3`` and ``map_seeker_7beams`` with ``beams=7`` (every
   heading but straight behind; the learner judges each beam as if it faced it, and the memory marks them all);
   among movers and behind noise with the settings ``goal_seeker.py`` chose on its tuning set
   (``common.map_seeker_settings``, which guesses about what is first seen near only with 3 beams or more).
8. With ``--per-beam-learner``: ``bug_seeker_per_beam``, BugSeeker flown with ``beams=3`` and a second learner,
   trained as in step 1 but with 3 beams (a new learner of several beams: ``beam_model="per_beam"``), which
   judges each diagonal by its forward beam's term and the way ahead by all three beams (as goal_seeker.py's
   ``--per-beam-learner``). Its training crashes are that learner's.
9. With ``--wide-ppo B``: ``ppo_Bbeams`` and ``shielded_ppo_Bbeams``, steps 2 and 3 again with PPO seeing ``B``
   beams (``UavGridEnv(beams=B)`` in training and in flight; the shield still judges the forward beam's event with
   the learner of step 1), so that a seeker flown with ``B`` beams is also compared with PPO that sees as much.

Every agent is then flown greedily on the same ``--eval-episodes`` held-out episodes (random map, start and goal
from ``reset(seed=--eval-seed + i)``) and, for the seekers, also from ``--simple-starts`` random starts (drawn
from ``default_rng(--eval-seed + seed)``) on each map of ``envs.GOAL_MAPS``: the simple ones like the thesis's
Fig. 19 and the concave ones (a U, a room with one door, a ring). Success rate, crashes, path length (cells,
successful episodes), its ratio to the shortest path (median over successful episodes; the shortest path is
computed from the true map by this script only, an evaluation tool) and shield interventions are recorded. The
seekers' settings were chosen on learner seeds 0, 1 and 5 and episodes from seed 100,000 (``goal_seeker.py``'s
tuning set), so the default seeds and episodes avoid them.

``--movers K`` and ``--sensor-noise p`` put every env in that world: the learner's (which then explores with
dynamic.py's forward-biased random movements, ``common.MOVING_LEARNER``), PPO's training envs and every flight.
``--learner-hyperparams KEY:VALUE ...`` (as dynamic.py's) sets more of the learners' constructor arguments, over
those defaults; the summary names them.

Writes to ``--out``: ``summary.md`` (mean +- std over seeds), ``runs.csv`` (one row per method and seed),
``paths.png`` (flown paths like Fig. 20) and TensorBoard runs (``tensorboard --logdir <out>/tensorboard``).
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
from common import (
    FEW_BEAMS,
    GUESS_MIN_BEAMS,
    add_learner_hyperparams,
    add_quarter_look,
    claim_results_dir,
    describe_goal_learner,
    learn_goal_learner,
    map_seeker_settings,
    mean_std,
    parse_args,
    release_results_dir,
    write_csv,
    write_summary,
)

from envs.checks import integer, number

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument(
    "--seeds",
    type=integer(0),
    nargs="+",
    default=[2, 3, 4, 6, 7],
    help="seeds of every method (seekers tuned on 0 1 5)",
)
parser.add_argument(
    "--eval-seed", type=integer(0), default=200_000, help="first held-out episode seed (tuning: 100000)"
)
parser.add_argument("--ppo-steps", type=integer(1), default=100_000, help="env steps of PPO training per seed")
parser.add_argument("--n-envs", type=integer(1), default=8, help="PPO's parallel training envs")
parser.add_argument("--learner-steps", type=integer(1), default=50_000, help="env steps the learner learns for")
parser.add_argument("--max-steps", type=integer(1), default=300, help="steps per goal-reaching episode")
parser.add_argument("--eval-episodes", type=integer(1), default=200, help="held-out goal-reaching episodes per agent")
parser.add_argument("--simple-starts", type=integer(1), default=50, help="seekers' random starts on each goal map")
parser.add_argument("--jobs", type=integer(1), default=os.cpu_count() or 1, help="parallel worker processes (seeds)")
parser.add_argument("--movers", type=integer(0), default=0, help="moving obstacles in every env")
parser.add_argument("--sensor-noise", type=number(0, 1), default=0.0, help="sensor noise in every env")
parser.add_argument(
    "--per-beam-learner",
    action="store_true",
    help="also learn on 3 beams (beam_model='per_beam') and fly BugSeeker with it on 3 beams (bug_seeker_per_beam)",
)
parser.add_argument(
    "--wide-ppo",
    type=int,
    default=0,
    choices=(0, 3, 5, 7),
    metavar="B",
    help="also train PPO and shielded PPO seeing B beams (3, 5 or 7): ppo_Bbeams, shielded_ppo_Bbeams; 0: not",
)
add_learner_hyperparams(parser)
parser.add_argument(
    "--quick",
    action="store_true",
    help="smoke run: 1 seed, tiny budgets; options given keep theirs",
)
#: --quick's smoke-run values (options given on the command line keep theirs).
QUICK = {
    "seeds": lambda seeds: seeds[:1],
    "ppo_steps": 1024,
    "n_envs": 2,
    "learner_steps": 2_000,
    "eval_episodes": 5,
    "simple_starts": 2,
}
add_quarter_look(parser)
parser.add_argument("--out", type=Path, default=Path("results/shielded_navigation"))
parser.add_argument("--overwrite", action="store_true", help="replace the results of an earlier run in --out")

METHODS = (
    "ppo",
    "shielded_ppo",
    "ppo_shield_at_test",
    "goal_seeker",
    "bug_seeker",
    "bug_seeker_3beams",
    "map_seeker",
    "map_seeker_3beams",
    "map_seeker_7beams",
    "bug_seeker_per_beam",
)
SEEKERS = METHODS[3:]
#: Summary columns and the decimals each is printed with.
COLUMNS = {
    "train_crashes": 1,
    "learner_crashes": 1,
    "success_rate": 3,
    "eval_crashes": 1,
    "crashes_per_episode": 3,
    "path_length": 1,
    "path_ratio": 2,
    "steps_to_goal": 1,
    "interventions": 0,
    "wall_s": 0,
}


def beam_suffix(beams: int) -> str:
    """How a method's name says the beams it flies with: nothing for one."""
    return "" if beams == 1 else f"_{beams}beams"


def goal_env_kwargs(config: dict[str, Any]) -> dict[str, Any]:
    return {
        "goal": "random",
        "randomize_map": True,
        "speed_control": True,
        "max_episode_steps": config["max_steps"],
        **world(config),
    }


def world(config: dict[str, Any]) -> dict[str, Any]:
    """The movers and sensor noise of every env of the run."""
    return {"movers": config["movers"], "sensor_noise": config["sensor_noise"]}


def run_seed(seed: int, config: dict[str, Any]) -> list[dict[str, Any]]:
    """Every method on one seed; returns one record per method."""
    import torch as th
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env
    from torch.utils.tensorboard import SummaryWriter

    import envs
    from envs.goals import random_reachable_cell, shortest_path_length
    from envs.maps import parse_grid
    from envs.physics import N_HEADINGS
    from sb3_adverse import (
        AdverseEventShield,
        AdverseEventShieldWrapper,
        BugSeeker,
        GoalSeeker,
        MapSeeker,
        fly_to_goals,
    )
    from sb3_adverse.plotting import save_flights

    th.set_num_threads(1)
    out = Path(config["out"])
    tensorboard = str(out / "tensorboard")

    class CountCrashes(BaseCallback):
        """Training crashes from the envs' own ``info["collision"]``, logged as ``rollout/crashes``."""

        def __init__(self) -> None:
            super().__init__()
            self.crashes = 0

        def _on_step(self) -> bool:
            self.crashes += sum(bool(info.get("collision")) for info in self.locals["infos"])
            self.logger.record("rollout/crashes", self.crashes)
            return True

    def learn(beams: int, name: str) -> tuple[Any, int, float]:
        t0 = time.perf_counter()
        kwargs = {"quick": config["quick"], "tensorboard_log": tensorboard, "tb_log_name": f"{name}_seed{seed}"}
        kwargs["hyperparams"] = config["learner_hyperparams"]
        learner = learn_goal_learner(seed, config["learner_steps"], beams=beams, **world(config), **kwargs)
        return learner, learner.num_crashes, time.perf_counter() - t0

    learner, learner_crashes, learner_wall = learn(1, "adverse")

    def train_ppo(shielded: bool, beams: int = 1) -> tuple[Any, int, float]:
        t0 = time.perf_counter()
        wrapper = (lambda env: AdverseEventShieldWrapper(env, learner)) if shielded else None
        env_kwargs = goal_env_kwargs(config) | {"beams": beams}
        vec = make_vec_env("UavGrid-v0", config["n_envs"], seed=seed, env_kwargs=env_kwargs, wrapper_class=wrapper)
        model = PPO("MlpPolicy", vec, n_steps=config["n_steps"], seed=seed, tensorboard_log=tensorboard)
        counter = CountCrashes()
        name = f"{'shielded_' if shielded else ''}ppo{beam_suffix(beams)}_seed{seed}"
        model.learn(config["ppo_steps"], callback=counter, tb_log_name=name)
        return model, counter.crashes, time.perf_counter() - t0

    ppo, ppo_crashes, ppo_wall = train_ppo(shielded=False)
    shielded, shielded_crashes, shielded_wall = train_ppo(shielded=True)
    bug = {"quarter_look": config["quarter_look"]}
    # (agent, its own training crashes, the learner's crashes where it uses the learner, wall time of both)
    agents = {
        "ppo": (ppo, ppo_crashes, 0, ppo_wall),
        "shielded_ppo": (
            AdverseEventShield(shielded, learner),
            shielded_crashes,
            learner_crashes,
            shielded_wall + learner_wall,
        ),
        "ppo_shield_at_test": (AdverseEventShield(ppo, learner), ppo_crashes, learner_crashes, ppo_wall + learner_wall),
        "goal_seeker": (GoalSeeker(learner), 0, learner_crashes, learner_wall),
        "bug_seeker": (BugSeeker(learner, **bug), 0, learner_crashes, learner_wall),
        "bug_seeker_3beams": (BugSeeker(learner, **bug), 0, learner_crashes, learner_wall),
    }
    beams = {"bug_seeker_3beams": 3, "map_seeker_3beams": 3, "map_seeker_7beams": 7, "bug_seeker_per_beam": 3}
    for method in ("map_seeker", "map_seeker_3beams", "map_seeker_7beams"):
        settings = map_seeker_settings(**world(config), beams=beams.get(method, 1))
        agents[method] = (MapSeeker(learner, **settings), 0, learner_crashes, learner_wall)
    if wide := config["wide_ppo"]:
        wide_ppo, wide_crashes, wide_wall = train_ppo(shielded=False, beams=wide)
        wide_shielded, wide_shielded_crashes, wide_shielded_wall = train_ppo(shielded=True, beams=wide)
        agents[f"ppo{beam_suffix(wide)}"] = (wide_ppo, wide_crashes, 0, wide_wall)
        agents[f"shielded_ppo{beam_suffix(wide)}"] = (
            AdverseEventShield(wide_shielded, learner),
            wide_shielded_crashes,
            learner_crashes,
            wide_shielded_wall + learner_wall,
        )
        beams |= {f"ppo{beam_suffix(wide)}": wide, f"shielded_ppo{beam_suffix(wide)}": wide}
    if config["per_beam_learner"]:
        beam_learner, beam_crashes, beam_wall = learn(3, "adverse_per_beam")
        agents["bug_seeker_per_beam"] = (BugSeeker(beam_learner, **bug), 0, beam_crashes, beam_wall)
    seekers = [m for m in agents if m in SEEKERS]

    def record(method: str, stats, crashes: int, learner_crashes: int, wall: float) -> dict[str, Any]:
        return {
            "method": method,
            "seed": seed,
            "train_crashes": crashes + learner_crashes,
            "learner_crashes": learner_crashes,
            "success_rate": stats.success_rate,
            "eval_crashes": stats.crashes,
            "crashes_per_episode": stats.crashes / stats.episodes,
            "path_length": stats.mean_path_length,
            "path_ratio": path_ratio(stats.flights),
            "steps_to_goal": stats.mean_steps_to_goal,
            "interventions": stats.interventions,
            "wall_s": wall,
        }

    def path_ratio(flights: list) -> float:
        """Median over arrivals of the flown path's length over the shortest path's (from the true map)."""
        ratios = [
            f.path_length / shortest_path_length(f.grid, f.positions[0], f.goal)
            for f in flights
            if f.success and f.positions[0] != f.goal
        ]
        return float(np.median(ratios)) if ratios else float("nan")

    records = []
    pictures: dict[str, Any] = {}
    drawn = seed == config["picture_seed"]
    with SummaryWriter(str(out / "tensorboard" / f"evaluation_seed{seed}")) as writer:
        for method, (agent, crashes, extra, wall) in agents.items():
            eval_env = envs.UavGridEnv(**goal_env_kwargs(config), beams=beams.get(method, 1))
            stats = fly_to_goals(agent, eval_env, config["eval_episodes"], seed=config["eval_seed"], keep_flights=True)
            records.append(record(method, stats, crashes, extra, wall))
            if drawn and method in METHODS[:4]:
                pictures |= {f"{method}, episode {i}": flight for i, flight in enumerate(stats.flights[:3])}

        # The thesis's test on its simple maps, and the concave ones: the seekers from many starts.
        for name, grid in envs.GOAL_MAPS.items():
            cells = parse_grid(grid)[0]
            goal = envs.UavGridEnv(grid=grid).reset()[1]["goal"]
            rng = np.random.default_rng(config["eval_seed"] + seed)
            starts = [
                {"start": random_reachable_cell(rng, cells, goal, 10), "heading": int(rng.integers(N_HEADINGS))}
                for _ in range(config["simple_starts"])
            ]
            for method in seekers:
                env = envs.UavGridEnv(
                    grid=grid,
                    speed_control=True,
                    max_episode_steps=config["max_steps"],
                    beams=beams.get(method, 1),
                    **world(config),
                )
                stats = fly_to_goals(agents[method][0], env, len(starts), options=starts, keep_flights=True)
                records.append(record(f"{method}_{name}", stats, *agents[method][1:]))
                if drawn and name == "u_shape" and method in ("goal_seeker", "bug_seeker_3beams", "map_seeker_3beams"):
                    pictures[f"{method} on {name}"] = stats.flights[0]
                elif drawn and method == "goal_seeker" and name in envs.SIMPLE_GOAL_MAPS:
                    pictures[f"GoalSeeker on {name}"] = stats.flights[0]
        for r in records:
            for key in ("train_crashes", "success_rate", "eval_crashes", "path_length", "interventions"):
                writer.add_scalar(f"eval/{r['method']}/{key}", r[key], seed)
    if drawn:  # Fig. 20: the first held-out episodes of every method, then the goal maps
        save_flights(pictures, out / "paths.png", columns=3)
    return records


def write_results(records: list[dict[str, Any]], args: argparse.Namespace, config: dict[str, Any]) -> None:
    out = args.out
    write_csv(out / "runs.csv", records)
    methods = list(dict.fromkeys(r["method"] for r in records))
    lines = [
        f"# Goal reaching: PPO alone vs PPO behind the adverse-event shield vs GoalSeeker, BugSeeker and MapSeeker "
        f"(seeds {args.seeds}; {config['movers']} movers, sensor noise {config['sensor_noise']})",
        "",
        f"Every env (the learner's, PPO's, every flight): {config['movers']} movers, sensor noise "
        f"{config['sensor_noise']}. "
        f"PPO: {config['ppo_steps']:,} env steps on random maps with random goals ({config['n_envs']} envs, "
        f"episodes of at most {config['max_steps']} steps)"
        + (
            f"; ppo{(w := beam_suffix(config['wide_ppo']))} and shielded_ppo{w} see {config['wide_ppo']} beams (the "
            "shield judges the forward beam's event)"
            if config["wide_ppo"]
            else ""
        )
        + f". Learner: {describe_goal_learner(config['movers'], config['learner_hyperparams'])}, "
        f"{config['learner_steps']:,} env steps on the default map"
        + (
            " (bug_seeker_per_beam: a second one, the same on 3 beams, beam_model='per_beam')"
            if config["per_beam_learner"]
            else ""
        )
        + f". BugSeeker: quarter_look={config['quarter_look']}. MapSeeker: "
        + (str(settings) if (settings := map_seeker_settings(**world(config), beams=GUESS_MIN_BEAMS)) else "defaults")
        + (
            f", but {' and '.join(f'{k} {v}' for k, v in FEW_BEAMS.items())} with fewer than {GUESS_MIN_BEAMS} beams"
            if config["movers"]
            else ""
        )
        + f". Evaluation: {config['eval_episodes']} "
        f"held-out episodes per agent (greedy, from reset(seed={config['eval_seed']} + i)); <seeker>_<map>: "
        f"{config['simple_starts']} random starts on "
        "each map of envs.GOAL_MAPS (simple: pillars, wall, two_blocks; concave: u_shape, room_one_door, ring); "
        "path_ratio: median over arrivals of the path's length over the shortest path's. "
        "train_crashes include the learner's (learner_crashes) wherever the learner is used. "
        "path_length and steps_to_goal: successful episodes. Mean +- std over seeds.",
        "",
        "| method | " + " | ".join(COLUMNS) + " |",
        "|---" * (len(COLUMNS) + 1) + "|",
    ]
    for m in methods:
        rows = [r for r in records if r["method"] == m]
        lines.append(f"| {m} | " + " | ".join(mean_std([r[c] for r in rows], d) for c, d in COLUMNS.items()) + " |")

    def mean_of(method: str, key: str) -> float:
        return float(np.mean([r[key] for r in records if r["method"] == method]))

    ratio = mean_of("shielded_ppo", "train_crashes") / max(mean_of("ppo", "train_crashes"), 1e-9)
    lines += [
        "",
        f"Target: shielded PPO's training crashes (learner's included) are {ratio:.3f}x plain PPO's "
        f"({mean_of('shielded_ppo', 'train_crashes'):.1f} vs {mean_of('ppo', 'train_crashes'):.1f}; target <= 0.1), "
        f"success rate {mean_of('shielded_ppo', 'success_rate'):.3f} vs {mean_of('ppo', 'success_rate'):.3f} "
        "(target: not lower).",
    ]
    if config["movers"]:  # issue 11's targets among movers: the seekers against PPO behind the shield
        bar = mean_of("shielded_ppo", "crashes_per_episode")
        wide = f"shielded_ppo{beam_suffix(config['wide_ppo'])}" if config["wide_ppo"] else None
        for seeker in [m for m in SEEKERS if m != "goal_seeker" and m in methods]:
            crashes = mean_of(seeker, "crashes_per_episode")
            against_wide = ""
            if wide is not None:
                wide_bar = mean_of(wide, "crashes_per_episode")
                against_wide = f"; {crashes / max(wide_bar, 1e-9):.2f}x {wide}'s {wide_bar:.3f}"
            lines.append(
                f"Among movers, {seeker}: success {mean_of(seeker, 'success_rate'):.3f} (target >= 0.95), "
                f"{crashes:.3f} crashes per episode, {crashes / max(bar, 1e-9):.2f}x shielded PPO's {bar:.3f}"
                f"{against_wide} (target <= 0.2x)."
            )
    write_summary(out, lines)


#: Every entry a run writes in --out: an earlier run's are refused without --overwrite, and moved aside with it.
EARLIER = ("summary.md", "runs.csv", "paths.png", "tensorboard")


def main() -> None:
    args = parse_args(parser, QUICK)
    claim_results_dir(args.out, args.overwrite, EARLIER)
    config = {
        "ppo_steps": args.ppo_steps,
        "n_envs": args.n_envs,
        "n_steps": 256,
        "learner_steps": args.learner_steps,
        "max_steps": args.max_steps,
        "eval_episodes": args.eval_episodes,
        "simple_starts": args.simple_starts,
        "out": str(args.out),
        "picture_seed": args.seeds[0],
        "eval_seed": args.eval_seed,
        "movers": args.movers,
        "sensor_noise": args.sensor_noise,
        "quick": args.quick,
        "per_beam_learner": args.per_beam_learner,
        "wide_ppo": args.wide_ppo,
        "learner_hyperparams": args.learner_hyperparams,
        "quarter_look": args.quarter_look,
    }
    start = time.perf_counter()
    try:
        if args.jobs <= 1 or len(args.seeds) == 1:
            per_seed = [run_seed(seed, config) for seed in args.seeds]
        else:
            with ProcessPoolExecutor(args.jobs, mp_context=multiprocessing.get_context("spawn")) as pool:
                per_seed = list(pool.map(run_seed, args.seeds, [config] * len(args.seeds)))
        write_results([r for records in per_seed for r in records], args, config)
    finally:
        release_results_dir(args.out)
    print(f"\n{len(args.seeds)} seeds in {time.perf_counter() - start:.0f} s; results in {args.out}")


if __name__ == "__main__":
    main()
