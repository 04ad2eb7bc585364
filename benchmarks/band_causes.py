"""Where the band's collisions come from, and how many of them three beams can see (issue 10's "report how much
of that 3 beams recover").

    python benchmarks/band_causes.py [--seeds 1 2 3 4 5] [--out results/band_causes]
    python benchmarks/band_causes.py --quick --out /tmp/band_causes   # smoke run, seconds

The band is dynamic.py's: states whose latest forward reading is the speed + 1, where a forward move is safe
past a static or receding obstacle and collides with a mover that enters the landing cell. Per seed and
behaviour this script flies again the very states dynamic.py scores the learners on
(``sb3_adverse.sample_states``: ``--states`` states on its ``--eval-maps`` held-out maps, 4 movers, speed
control, no noise; ``uniform``: every action equally likely, dynamic.py's ``band_*`` columns;
``forward_biased``: ``FORWARD_BIASED``, its ``flight_band_*`` columns; the band's states and collisions are
checked to equal those ``--runs`` recorded for the learners of b1 and b3), with 3 beams (the flights do not depend on
the beams: only what the UAV sees does). At each band state it steps the forward move on a copy of the env;
each collision there is a mover stepping into the landing cell (a static obstacle collides only at a reading
<= the speed). The mover that does it is the one whose next cell, on its heading, is the landing cell. Each
such collision is then sorted by what the observation could show of that mover, now and in the ``window - 1``
observations before (the learner's event):

- **ahead**: the mover was the first thing the forward beam saw at this state (taking it away lengthens the
  reading): one beam shows it, head-on;
- **side**: it was not; it came in from outside the forward beam. For these: whether the forward beam saw it in
  an earlier observation of the window, and whether any of the 3 beams saw it now or in the window: what three
  beams recover, as sight. Whether a learner reads the approach in what it sees is the learners' band error
  (dynamic.py) and mover_foresight_bound.py's question.

An evaluation tool: it reads the true map and the movers; nothing reaches a learner.

Writes to ``--out``: ``collisions.csv`` (one row per band collision), ``summary.md`` and TensorBoard scalars
(``tensorboard --logdir <out>/tensorboard``).
"""

from __future__ import annotations

import argparse
import copy
import time
from pathlib import Path
from typing import Any

import numpy as np
from common import claim_results_dir, first_seen, parse_args, release_results_dir, write_csv, write_summary

from envs.checks import integer

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("--seeds", type=integer(0), nargs="+", default=[1, 2, 3, 4, 5], help="dynamic.py's reporting seeds")
parser.add_argument("--states", type=integer(1), default=50_000, help="states per sample (dynamic.py's --states)")
parser.add_argument("--eval-maps", type=integer(1), default=10, help="held-out maps (dynamic.py's --eval-maps)")
parser.add_argument("--movers", type=integer(0), default=4, help="movers (dynamic.py's --movers)")
parser.add_argument(
    "--runs",
    type=Path,
    default=Path("results/dynamic/runs.csv"),
    help="dynamic.py's runs.csv: each seed's band states and collisions must equal its learners' (skipped if absent)",
)
parser.add_argument(
    "--quick",
    action="store_true",
    help="smoke run: 1 seed, 2,000 states; options given keep theirs",
)
#: --quick's smoke-run values (options given on the command line keep theirs).
QUICK = {"seeds": lambda seeds: seeds[:1], "states": 2_000}
parser.add_argument("--out", type=Path, default=Path("results/band_causes"))
parser.add_argument("--overwrite", action="store_true", help="replace the results of an earlier run in --out")

EARLIER = ("summary.md", "collisions.csv", "tensorboard")
#: collisions.csv's columns, one row per band collision.
COLUMNS = (
    "behaviour",
    "seed",
    "step",
    "map",
    "speed",
    "cause",
    "hitters",
    "ahead",
    "forward_beam_in_window",
    "any_beam_now",
    "any_beam_in_window",
)
BEAMS = 3


def entering(movers: list, landing: tuple[int, int]) -> list[int]:
    """The movers whose next cell on their heading is ``landing`` (those that can step into it this step)."""
    from envs.physics import HEADINGS

    return [k for k, (r, c, h) in enumerate(movers) if (r + HEADINGS[h][0], c + HEADINGS[h][1]) == landing]


def band_collisions(seed: int, behaviour: str, args: argparse.Namespace) -> tuple[list[dict[str, Any]], int]:
    """Fly ``sample_states``' flight of this seed and behaviour and sort every forward collision of the band."""
    from envs.config import FORWARD
    from envs.physics import HEADINGS, beam_offsets
    from sb3_adverse.flights import held_out_maps
    from sb3_adverse.states import FORWARD_BIASED

    world = {"speed_control": True, "movers": args.movers, "beams": BEAMS}
    rng = np.random.default_rng(seed)  # as sample_states: the same maps, starts and actions
    vec, obs = held_out_maps(args.eval_maps, 10_000, rng, world)
    config = vec.config
    window, max_range, n_actions = config.window, config.max_range, config.n_actions
    probs = None if behaviour == "uniform" else np.asarray(FORWARD_BIASED) / np.sum(FORWARD_BIASED)
    offsets = beam_offsets(BEAMS).tolist()
    grids = vec.get_attr("grid")
    infos = list(vec.reset_infos)
    history: list[list] = [[] for _ in range(vec.num_envs)]  # per env: (row, col, heading, movers), this episode
    rows, band_states = [], 0
    for step in range(-(-args.states // args.eval_maps)):
        movers = vec.get_attr("movers")
        for i, info in enumerate(infos):
            history[i] = (history[i] + [(*info["position"], info["heading"], movers[i])])[-window:]
        speed = obs[:, window].astype(np.int64)
        band = obs[:, window - 1].astype(np.int64) == speed + 1
        band_states += int(band.sum())
        if band.any():
            forward = copy.deepcopy(vec).step(np.full(vec.num_envs, FORWARD))[3]
            for i in np.flatnonzero(band).tolist():
                if not forward[i]["collision"]:
                    continue
                row, col, heading, now = history[i][-1]
                landing = (row + int(speed[i]) * HEADINGS[heading][0], col + int(speed[i]) * HEADINGS[heading][1])
                hitters = entering(now, landing)
                views = [first_seen(grids[i], m, r, c, h, offsets, max_range) for r, c, h, m in history[i]]
                ahead = any(views[-1][0] == k for k in hitters)
                rows.append(
                    {
                        "behaviour": behaviour,
                        "seed": seed,
                        "step": step,
                        "map": i,
                        "speed": int(speed[i]),
                        "cause": forward[i]["collision_cause"],
                        "hitters": len(hitters),
                        "ahead": int(ahead),
                        "forward_beam_in_window": int(any(v[0] == k for v in views for k in hitters)),
                        "any_beam_now": int(any(seen == k for seen in views[-1].values() for k in hitters)),
                        "any_beam_in_window": int(any(s == k for v in views for s in v.values() for k in hitters)),
                    }
                )
        actions = (
            rng.integers(0, n_actions, size=vec.num_envs)
            if probs is None
            else rng.choice(n_actions, vec.num_envs, p=probs)
        )
        obs, _, dones, step_infos = vec.step(actions)
        infos = [vec.reset_infos[i] if dones[i] else step_infos[i] for i in range(vec.num_envs)]
        for i in np.flatnonzero(dones).tolist():
            history[i] = []
    return rows, band_states


def recorded_band(runs: Path) -> dict[tuple[str, int], tuple[int, int]]:
    """dynamic.py's band states and collisions per (behaviour, seed), from its noiseless learners' runs."""
    import csv

    recorded = {}
    if not runs.exists():
        return recorded
    with open(runs, newline="") as file:
        for run in csv.DictReader(file):
            if run["method"] == "AdverseEventLearner" and run["config"] in ("b1", "b3"):
                for behaviour, prefix in (("uniform", "band"), ("forward_biased", "flight_band")):
                    if run.get(f"{prefix}_states"):
                        counts = (int(float(run[f"{prefix}_states"])), int(float(run[f"{prefix}_collisions"])))
                        recorded[behaviour, int(run["seed"])] = counts
    return recorded


def share(rows: list[dict[str, Any]], key: str) -> str:
    return f"{sum(r[key] for r in rows)} ({sum(r[key] for r in rows) / len(rows):.0%})" if rows else "-"


def main() -> None:
    from torch.utils.tensorboard import SummaryWriter

    args = parse_args(parser, QUICK)
    recorded = {} if args.quick else recorded_band(args.runs)
    claim_results_dir(args.out, args.overwrite, earlier=EARLIER)
    start = time.perf_counter()
    try:
        writer = SummaryWriter(str(args.out / "tensorboard"))
        rows, lines, checked = [], [], 0
        table = [
            "| behaviour | seeds | band states | band collisions | of them: mover ahead (one beam sees it) "
            "| from the side | side, seen by the forward beam earlier in the window | side, seen by one of 3 beams now "
            "| side, seen by one of 3 beams in the window |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for behaviour in ("uniform", "forward_biased"):
            mine, states = [], 0
            for seed in args.seeds:
                found, band_states = band_collisions(seed, behaviour, args)
                mine += found
                states += band_states
                expected = recorded.get((behaviour, seed))
                checked += expected is not None
                if expected is not None and expected != (band_states, len(found)):
                    raise SystemExit(
                        f"{behaviour} seed {seed}: {band_states} band states and {len(found)} collisions, {args.runs} "
                        f"recorded {expected}: not dynamic.py's states"
                    )
                side = [r for r in found if not r["ahead"]]
                writer.add_scalar(f"eval/{behaviour}/band_collisions", len(found), seed)
                writer.add_scalar(f"eval/{behaviour}/side_fraction", len(side) / max(len(found), 1), seed)
                writer.add_scalar(
                    f"eval/{behaviour}/side_seen_by_3_beams_in_window",
                    sum(r["any_beam_in_window"] for r in side) / max(len(side), 1),
                    seed,
                )
                print(behaviour, seed, len(found), "band collisions,", len(side), "from the side", flush=True)
            not_mover = [r for r in mine if r["cause"] != "mover" or r["hitters"] == 0]
            if not_mover:  # the band's rule: only a mover stepping into the landing cell collides there
                raise SystemExit(
                    f"{behaviour}: {len(not_mover)} band collisions not by an entering mover: {not_mover[:3]}"
                )
            side = [r for r in mine if not r["ahead"]]
            table.append(
                f"| {behaviour} | {len(args.seeds)} | {states:,} | {len(mine)} | {share(mine, 'ahead')} | "
                f"{len(side)} ({len(side) / max(len(mine), 1):.0%}) | {share(side, 'forward_beam_in_window')} | "
                f"{share(side, 'any_beam_now')} | {share(side, 'any_beam_in_window')} |"
            )
            rows += mine
        writer.close()
        write_csv(args.out / "collisions.csv", rows, COLUMNS)  # the header alone when no band state collided
        lines = [
            "# Where the band's collisions come from, and what three beams see of them",
            "",
            f"dynamic.py's sampled states flown again (seeds {args.seeds}, {args.states:,} states per seed on "
            f"{args.eval_maps} held-out maps, {args.movers} movers, speed control, no noise, {BEAMS} beams). Band: "
            f"latest forward reading = speed + 1 ({checked} of the {2 * len(args.seeds)} samples checked to have the "
            f"band states and collisions dynamic.py recorded for its learners of b1 and b3 in {args.runs}). "
            "Every band collision is a mover stepping into the landing cell "
            "(checked). Ahead: that mover was the first thing the forward beam saw; side: it was not. Seen: the "
            "mover was the first thing a beam saw, now or in the window's earlier observations (the learner's event). "
            "An evaluation tool: it reads the true map and movers.",
            "",
            *table,
            "",
            f"Wall time {time.perf_counter() - start:.0f} s.",
        ]
        write_summary(args.out, lines)
    finally:
        release_results_dir(args.out)


if __name__ == "__main__":
    main()
