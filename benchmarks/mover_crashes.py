"""Why the seekers still crash among movers: for every crash of ``BugSeeker`` (with a per-beam learner of 3
beams, ``goal_seeker.py --per-beam-learner``'s ``bug_seeker_per_beam``) or of ``MapSeeker`` (``--agent map_seeker``:
the one-beam learner flown on 3 beams, ``goal_seeker.py --movers 4``'s ``map_seeker`` row), whether the learner
foresaw it, whether another action would have been safe and whether a beam had shown the mover that hit; and,
over every step flown, how often each kind of step is hit.

    python benchmarks/mover_crashes.py                       # BugSeeker, learner seeds 0 1, episodes 100_000+
    python benchmarks/mover_crashes.py --agent map_seeker --episodes 1000 --out results/mover_crashes_map_seeker
    python benchmarks/mover_crashes.py --quick --out /tmp/mc  # smoke run, seconds

Per learner seed: the learner of ``goal_seeker.py`` (50,000 env steps on the default map with 4 movers,
``common.MOVING_LEARNER``; with ``--learner-beams 3``, the default for BugSeeker, of 3 beams, ``beam_model=
"per_beam"``), then ``--episodes`` random-map goal episodes on ``--beams`` beams (3 by default) of the agent
(MapSeeker with ``common.map_seeker_settings``, as goal_seeker.py flies it), episode ``i`` from
``reset(seed=--episode-seed + i)``. Before each step the oracle (``envs.action_outcomes``, evaluation only: it steps
copies of the env) says which actions would collide; the agent never sees it. Each crash is *foreseen* when the
learner's risk of the action taken was at or above its threshold (the shield, ``BugSeeker(shield=True)``, could then
have vetoed it), and *avoidable* when some other action was safe; a crash into a mover is *seen in the window* when
some beam showed that mover in the ``window`` observations before it, *seen earlier* when one did only before those,
and *never seen* otherwise (``common.mover_in_view``, reading the true map and movers). The hazard table sorts every
step by the action taken, the learner's verdict on a forward move at the current speed (what gates every forward
move of both seekers) and the oracle's truth about that forward move, and gives the crashes per 1000 such steps:
whether the hits come with moving or with staying, and whether staying was chosen where going was safe. For
MapSeeker each crash also says how many of its memory's tracks of what it saw move
(:meth:`~sb3_adverse.occupancy.Frame.threats`, what ``mover_clearance`` keeps clear of) moved into the UAV's cell
and into the cell ahead at the speed flown, as it chose the action: whether its memory saw the hit coming.

Writes to ``--out``: ``crashes.csv`` (one row per crash: the action, the learner's risk of every action, which
were safe, whether the hitter was seen, the observation), ``hazards.csv`` (the hazard table), ``summary.md`` and
TensorBoard scalars per learner seed (``tensorboard --logdir <out>/tensorboard``).
"""

from __future__ import annotations

import argparse
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
from common import (
    SIGHTINGS,
    add_quarter_look,
    claim_results_dir,
    hitter,
    learn_goal_learner,
    map_seeker_settings,
    parse_args,
    release_results_dir,
    sighting,
    write_csv,
    write_scalars,
    write_summary,
)

from envs.checks import integer

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("--agent", choices=("bug_seeker", "map_seeker"), default="bug_seeker", help="the seeker flown")
parser.add_argument(
    "--learner-beams",
    type=int,
    choices=(1, 3),
    help="beams of the learner's training env (default: 3 for bug_seeker, 1 for map_seeker, as goal_seeker.py)",
)
parser.add_argument(
    "--beams", type=int, choices=(3, 5, 7), default=3, help="beams of the flying env (the seekers read them all)"
)
parser.add_argument(
    "--seeds", type=integer(0), nargs="+", default=[0, 1], help="learner seeds (goal_seeker's tuning set)"
)
parser.add_argument("--episode-seed", type=integer(0), default=100_000, help="first episode seed (the tuning episodes)")
parser.add_argument("--learner-steps", type=integer(1), default=50_000, help="env steps the learner learns for")
parser.add_argument("--episodes", type=integer(1), default=200, help="random-map episodes per learner")
parser.add_argument("--max-steps", type=integer(1), default=300, help="steps per episode")
parser.add_argument("--movers", type=integer(0), default=4, help="moving obstacles, while learning and while flying")
parser.add_argument(
    "--quick",
    action="store_true",
    help="smoke run: 1 seed, 2,000 learner steps, 3 episodes; options given keep theirs",
)
#: --quick's smoke-run values (options given on the command line keep theirs).
QUICK = {"seeds": lambda seeds: seeds[:1], "learner_steps": 2_000, "episodes": 3}
add_quarter_look(parser)
parser.add_argument("--out", type=Path, default=Path("results/mover_crashes"))
parser.add_argument("--overwrite", action="store_true", help="replace the results of an earlier run in --out")

EARLIER = ("crashes.csv", "hazards.csv", "summary.md", "tensorboard")
ACTION_NAMES = ("forward", "left", "right", "faster", "slower")
AGENT_NAMES = {"bug_seeker": "BugSeeker", "map_seeker": "MapSeeker"}


def make_agent(name: str, learner: Any, movers: int, beams: int, quarter_look: bool = True) -> Any:
    from sb3_adverse import BugSeeker, MapSeeker

    if name == "bug_seeker":
        return BugSeeker(learner, quarter_look=quarter_look)
    return MapSeeker(learner, **map_seeker_settings(movers, 0.0, beams))


def run_seed(seed: int, config: dict[str, Any]) -> tuple[list[dict[str, Any]], Counter, int, int]:
    """One learner seed's crashes, its steps and crashes by hazard key (:func:`hazard_key`), its episodes'
    successes and its episodes."""
    import torch as th

    import envs
    from sb3_adverse.flights import Flight

    th.set_num_threads(1)
    learner = learn_goal_learner(
        seed, config["learner_steps"], beams=config["learner_beams"], movers=config["movers"], quick=config["quick"]
    )
    agent = make_agent(config["agent"], learner, config["movers"], config["beams"], config["quarter_look"])
    model = agent.model
    env = envs.UavGridEnv(
        goal="random",
        randomize_map=True,
        speed_control=True,
        max_episode_steps=config["max_steps"],
        movers=config["movers"],
        beams=config["beams"],
    )
    base = env.unwrapped
    window, max_speed, max_range = base.config.window, base.config.max_speed, base.config.max_range
    rows, hazards, successes = [], Counter(), 0
    for i in range(config["episodes"]):
        obs, info = env.reset(seed=config["episode_seed"] + i)
        flight = Flight(base.grid, [info["position"]], [info["heading"]], info["goal"], [], [], False, False)
        flight.movers.append(base.movers)
        state, start = None, np.ones(1, dtype=bool)
        for step in range(config["max_steps"]):
            collides = envs.action_outcomes(env)  # evaluation only: copies of the env, never seen by the agent
            action, state = agent.predict(obs[None], state=state, episode_start=start)
            action = int(np.asarray(action).reshape(-1)[0])
            seen = obs.astype(np.float64)
            speed = int(seen[window])
            forward_called = not model.beam_danger(seen[None], config["beams"])[0, 0, min(speed, max_speed) - 1]
            tracked = tracks_into(state, speed) if config["agent"] == "map_seeker" else ("-", "-")
            key = hazard_key(action, forward_called, not collides[0])
            hazards[key, "steps"] += 1
            obs, _, terminated, truncated, info = env.step(action)
            start = np.zeros(1, dtype=bool)
            flight.positions.append(info["position"])
            flight.headings.append(info["heading"])
            flight.movers.append(base.movers)
            if info["collision"]:
                cause = info["collision_cause"]
                hazards[key, "crashes"] += 1
                hazards[key, "mover crashes"] += cause == "mover"
                risks = model.risks(seen[None])[0]
                seen_as = "-"
                if cause == "mover":
                    who = hitter(flight, step + 1, max_speed)
                    seen_as = sighting(flight, step + 1, who, config["beams"], max_range, window)
                rows.append(
                    {
                        "seed": seed,
                        "episode": i,
                        "step": step,
                        "cause": cause,
                        "action": ACTION_NAMES[action],
                        "in_place": int(tuple(flight.positions[-1]) == tuple(flight.positions[-2])),
                        "hitter_seen": seen_as,
                        "foreseen": int(risks[action] >= model.threshold),
                        "avoidable": int(not collides.all()),
                        "tracks_into_cell": tracked[0],
                        "tracks_into_ahead": tracked[1],
                        "risk_of_action": round(float(risks[action]), 4),
                        "risks": " ".join(f"{r:.4f}" for r in risks),
                        "safe_actions": " ".join(ACTION_NAMES[a] for a in np.flatnonzero(~collides)),
                        "observation": " ".join(str(int(v)) for v in seen),
                    }
                )
            if terminated or truncated:
                successes += bool(info.get("is_success", False))
                break
    return rows, hazards, successes, config["episodes"]


def tracks_into(state: tuple[np.ndarray], speed: int) -> tuple[int, int]:
    """How many of MapSeeker's tracks move into the UAV's cell, and into the cell ahead at ``speed``, with their
    next step: the memory the seeker has just chosen from (``predict``'s state for one env)."""
    from envs.physics import HEADINGS

    memory = state[0][0]
    frame = memory.frame
    ahead = frame.position + speed * HEADINGS[memory.heading(frame)]
    stay, go = frame.threats(np.stack([frame.position, ahead]))
    return int(stay), int(go)


def hazard_key(action: int, forward_called_safe: bool, forward_safe: bool) -> tuple[str, str, str]:
    """A step's row of the hazard table: the action, the learner's verdict on forward at the current speed, and
    the oracle's truth about that forward move."""
    return (
        ACTION_NAMES[action],
        "safe" if forward_called_safe else "a collision",
        "safe" if forward_safe else "collides",
    )


def hazard_rows(hazards: Counter) -> list[dict[str, Any]]:
    keys = sorted({key for key, _ in hazards}, key=lambda k: (ACTION_NAMES.index(k[0]), k[1] != "safe", k[2]))
    rows = []
    for key in keys:
        steps, crashes = hazards[key, "steps"], hazards[key, "crashes"]
        rows.append(
            {
                "action": key[0],
                "forward_called": key[1],
                "forward_truly": key[2],
                "steps": steps,
                "crashes": crashes,
                "mover_crashes": hazards[key, "mover crashes"],
                "crashes_per_1000_steps": round(1000 * crashes / steps, 2) if steps else float("nan"),
            }
        )
    return rows


def main() -> None:
    args = parse_args(parser, QUICK)
    claim_results_dir(args.out, args.overwrite, EARLIER)
    learner_beams = args.learner_beams or (3 if args.agent == "bug_seeker" else 1)
    config = {
        "agent": args.agent,
        "learner_beams": learner_beams,
        "beams": args.beams,
        "learner_steps": args.learner_steps,
        "episodes": args.episodes,
        "max_steps": args.max_steps,
        "episode_seed": args.episode_seed,
        "movers": args.movers,
        "quarter_look": args.quarter_look,
        "quick": args.quick,
    }
    start = time.perf_counter()
    try:
        crashes, hazards, successes, episodes, scalars = [], Counter(), 0, 0, []
        for seed in args.seeds:
            rows, counts, won, flown = run_seed(seed, config)
            crashes, successes, episodes = crashes + rows, successes + won, episodes + flown
            hazards.update(counts)
            scalars += [("eval/success_rate", won / flown, seed), ("eval/crashes_per_episode", len(rows) / flown, seed)]
            scalars += [("eval/mover_crashes_per_episode", sum(r["cause"] == "mover" for r in rows) / flown, seed)]
            print(f"seed {seed}: {len(rows)} crashes, {time.perf_counter() - start:.0f} s", flush=True)
        fields = ["seed", "episode", "step", "cause", "action", "in_place", "hitter_seen", "foreseen", "avoidable"]
        fields += ["tracks_into_cell", "tracks_into_ahead", "risk_of_action", "risks", "safe_actions", "observation"]
        write_csv(args.out / "crashes.csv", crashes, fields)
        table = hazard_rows(hazards)
        write_csv(args.out / "hazards.csv", table)
        write_scalars(args.out, scalars)
        write_summary(args.out, summary_lines(args, config, crashes, table, successes, episodes, start))
    finally:
        release_results_dir(args.out)


def summary_lines(
    args: argparse.Namespace,
    config: dict[str, Any],
    crashes: list[dict[str, Any]],
    table: list[dict[str, Any]],
    successes: int,
    episodes: int,
    start: float,
) -> list[str]:
    risks = np.array([row["risk_of_action"] for row in crashes])
    n = len(crashes)
    movers = [r for r in crashes if r["cause"] == "mover"]
    sightings = " / ".join(str(sum(r["hitter_seen"] == s for r in movers)) for s in SIGHTINGS)
    beams = config["beams"]
    learner = (
        "goal_seeker.py's per-beam learner of 3 beams"
        if config["learner_beams"] == 3
        else f"goal_seeker.py's one-beam learner, flown on {beams} beams"
    )
    steps = sum(row["steps"] for row in table)
    return [
        f"# {AGENT_NAMES[config['agent']]}'s crashes among {args.movers} movers, {learner} "
        f"(learner seeds {args.seeds})",
        "",
        f"Learner: {learner}, {config['learner_steps']:,} env steps on the default map among {args.movers} movers. "
        f"{episodes} random-map episodes of {beams} beams (seeds {config['episode_seed']}+, at most "
        f"{config['max_steps']} steps). Foreseen: the learner's risk of the action taken was at or above its "
        "threshold. Avoidable: another action was safe (the oracle, evaluation only). Hitter seen: a beam showed "
        "the mover that hit in the window of observations before the crash / only earlier in the episode / never "
        "(the true map and movers, evaluation only).",
        "",
        "| episodes | success | crashes | into movers (in place) | hitter seen: in the window / earlier / never | "
        "avoidable | foreseen | median risk of the action taken |",
        "|---|---|---|---|---|---|---|---|",
        f"| {episodes} | {successes / max(episodes, 1):.3f} | {n} | {len(movers)} "
        f"({sum(r['in_place'] for r in movers)}) | {sightings} | {sum(r['avoidable'] for r in crashes)} | "
        f"{sum(r['foreseen'] for r in crashes)} | {np.median(risks) if n else float('nan'):.4f} |",
        "",
        "Crashes by action taken: "
        + ", ".join(f"{a} {sum(r['action'] == a for r in crashes)}" for a in ACTION_NAMES)
        + f". Wall time {time.perf_counter() - start:.0f} s.",
        *track_lines(config, crashes),
        "",
        f"Every one of the {steps:,} steps flown, by the action taken, the learner's verdict on a forward move at the "
        "current speed and the oracle's truth about that move (evaluation only):",
        "",
        "| action | learner calls forward | forward truly | steps | crashes | into movers | per 1000 steps |",
        "|---|---|---|---|---|---|---|",
        *(
            f"| {r['action']} | {r['forward_called']} | {r['forward_truly']} | {r['steps']:,} | {r['crashes']} | "
            f"{r['mover_crashes']} | {r['crashes_per_1000_steps']:.1f} |"
            for r in table
        ),
    ]


def track_lines(config: dict[str, Any], crashes: list[dict[str, Any]]) -> list[str]:
    """For MapSeeker: how many crashes its memory's tracks saw coming, in place and on the move."""
    if config["agent"] != "map_seeker":
        return []
    movers = [r for r in crashes if r["cause"] == "mover"]
    parts = []
    for forward, what, key in (
        (False, "rotating or changing speed", "tracks_into_cell"),
        (True, "forward", "tracks_into_ahead"),
    ):
        rows = [r for r in movers if (r["action"] == "forward") == forward]
        parts.append(f"{sum(r[key] > 0 for r in rows)} of the {len(rows)} {what}")
    return [
        "",
        "MapSeeker's tracks of what it saw move (its memory, as it chose the action) moved into the cell where the "
        "UAV would be after the action for " + " and ".join(parts) + " (mover crashes; rotating or changing speed: "
        "its cell; forward: the cell ahead at the speed flown).",
    ]


if __name__ == "__main__":
    main()
