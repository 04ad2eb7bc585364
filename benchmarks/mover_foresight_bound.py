"""How much foresight of movers the learner's 3-beam event allows BugSeeker: a data-rich reference and an oracle.

    python benchmarks/mover_foresight_bound.py [--beams 3] [--states 600000] [--episodes 600] [--jobs 2]
    python benchmarks/mover_foresight_bound.py --quick --out /tmp/foresight     # smoke run, seconds
    python benchmarks/mover_foresight_bound.py --reference results/mover_foresight_bound/reference.pt \
        --thresholds 0.5 --lookahead 1 2 3 --out results/mover_foresight_lookahead  # refly a fitted reference

Issue 11 asks BugSeeker among 4 movers for >= 95 % of random-map goals and at most 1/5 of the crashes per episode
of PPO behind the shield. Its per-beam learner crashes about as often as PPO does (goal_seeker.py), and foresees
almost none of its crashes (mover_crashes.py). This script separates what the learner lacks from what the event
and a one-step decision allow, with two evaluation tools that read the truth; nothing here reaches a learner:

- *The reference*: a classifier of the learner's very event (every beam's 3 readings and the speed) fitted on
  ``--states`` oracle-labelled states (``sb3_adverse.sample_states``: flown ``FORWARD_BIASED`` like the learner
  explores, on random maps of seeds ``--map-seed``+, which are not the episodes' maps; every action of every state
  labelled by ``envs.action_outcomes``): 600,000 states are 12 times the learner's 50,000 steps and, with every
  action labelled, 60 times its labelled outcomes, including actions it did not take. A multilayer perceptron
  of 2 x 256 units over the readings, the speed and an indicator of each reading 1-4, per action; a second one
  of the forward beam's window and the speed judges a diagonal "as if facing it", as the per-beam learner's
  forward term does. It is scored on a
  held-out sample (maps of seeds 10,000+): AUC, and at each threshold the share of collisions foreseen and of
  safe states called collisions, for forward moves past the static range (the latest reading beyond the speed,
  where only a mover collides) and for actions in place (a rotation; every action in place is hit alike).
- *BugSeeker with the reference* as its collision model (the learner's verdicts replaced), at each of
  ``--thresholds``, with and without ``shield=True``, on goal_seeker.py's reporting episodes (random map, start
  and goal from ``reset(seed=--episode-seed + i)``, at most 300 steps).
- *The one-step ceiling*: BugSeeker with the reference at threshold 0.5, each action that would collide replaced
  by a safe one where one exists (``envs.action_outcomes``, before every step). Its crashes are those no
  decision of one step could avoid: every action collides.
- *Looking further* (``--lookahead 2 3 ...``): the same, with each action kept only where some choice of the next
  actions survives that many steps (:func:`survives`, on copies of the env, movers and all), else replaced by the
  first that does. Its crashes tell whether decisions that look further ahead could meet the target at all.

The target's figure, PPO behind the shield's crashes per episode, is read from shielded_navigation.py's
``--ppo-runs`` (its run among the same movers). ``--reference`` flies the networks of an earlier run's
``reference.pt`` instead of fitting them (the fitting sample is not drawn; the held-out one still scores them).

Writes to ``--out``: ``summary.md``, ``flights.csv`` (one row per threshold and shield), ``classifier.csv`` (one
row per action kind and threshold), ``reference.pt`` (the two networks' weights) and TensorBoard scalars
(``tensorboard --logdir <out>/tensorboard``).
"""

from __future__ import annotations

import argparse
import csv
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
from common import (
    add_quarter_look,
    claim_results_dir,
    parse_args,
    release_results_dir,
    run_grid,
    write_csv,
    write_summary,
)

from envs.checks import integer, number

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("--beams", type=integer(1), default=3, help="beams of the env (odd, >= 3)")
parser.add_argument("--movers", type=integer(0), default=4, help="moving obstacles")
parser.add_argument(
    "--states", type=integer(1), default=600_000, help="oracle-labelled states the reference is fitted on"
)
parser.add_argument("--test-states", type=integer(1), default=100_000, help="held-out states it is scored on")
parser.add_argument("--map-seed", type=integer(0), default=20_000, help="first map seed of the fitting sample")
parser.add_argument("--epochs", type=integer(1), default=6, help="passes over the fitting sample")
parser.add_argument("--thresholds", type=number(0, 1), nargs="+", default=[0.5, 0.2, 0.1, 0.05, 0.02])
parser.add_argument(
    "--lookahead",
    type=integer(1),
    nargs="+",
    default=[1, 2],
    help="steps the oracle veto looks ahead (one flight each)",
)
parser.add_argument("--reference", type=Path, help="an earlier run's reference.pt to fly instead of fitting one")
parser.add_argument("--episodes", type=integer(1), default=600, help="random-map goal episodes per flight")
parser.add_argument(
    "--episode-seed", type=integer(0), default=200_000, help="first episode seed (goal_seeker's report)"
)
parser.add_argument("--max-steps", type=integer(1), default=300, help="steps per episode")
parser.add_argument(
    "--ppo-runs",
    type=Path,
    default=Path("results/shielded_navigation_movers/runs.csv"),
    help="shielded_navigation.py's runs.csv among the same movers (PPO behind the shield: the target's figure)",
)
parser.add_argument("--jobs", type=integer(1), default=os.cpu_count() or 1, help="parallel worker processes")
parser.add_argument(
    "--quick",
    action="store_true",
    help="smoke run: a few thousand states, 1 epoch, 4 episodes; options given keep theirs",
)
#: --quick's smoke-run values (options given on the command line keep theirs).
QUICK = {"states": 2_000, "test_states": 1_000, "epochs": 1, "episodes": 4, "thresholds": [0.5]}
add_quarter_look(parser)
parser.add_argument("--out", type=Path, default=Path("results/mover_foresight_bound"))
parser.add_argument("--overwrite", action="store_true", help="replace the results of an earlier run in --out")

EARLIER = ("summary.md", "flights.csv", "classifier.csv", "reference.pt", "tensorboard")
#: Seeds of the fitting and the held-out samples' flights (their maps: --map-seed+ and 10,000+).
FIT_SEED, TEST_SEED, TEST_MAP_SEED = 1, 2, 10_000
#: Maps flown at once while sampling.
SAMPLE_MAPS = 50
#: Each sample is flown in this many parts, each from its own seed and maps, however many jobs fly them, so the
#: samples do not depend on --jobs (the recorded runs used 2 jobs, one part each).
SAMPLE_PARTS = 2
#: The fit's torch threads, however many jobs: sums over another count of threads can differ in the last bits,
#: and the fit's weights with them. The recorded runs fitted on 2.
FIT_THREADS = 2


def encode(events: np.ndarray) -> np.ndarray:
    """The reference's input: the raw cells over 10, and per cell whether it is 1, 2, 3 or 4 (the near readings,
    where a collision can begin), so that a small network need not carve them out of one scalar."""
    events = np.asarray(events, dtype=np.float32)
    near = np.stack([events == k for k in (1, 2, 3, 4)], axis=-1).reshape(len(events), -1)
    return np.concatenate([events / 10.0, near.astype(np.float32)], axis=1)


def network(event_size: int, outputs: int):
    from torch import nn

    return nn.Sequential(
        nn.Linear(5 * event_size, 256), nn.ReLU(), nn.Linear(256, 256), nn.ReLU(), nn.Linear(256, outputs)
    )


def fit(events: np.ndarray, labels: np.ndarray, epochs: int, seed: int = 0):
    """A :func:`network` fitted by Adam (0.001, batches of 512) to the binary cross-entropy of ``labels``
    ``(n, outputs)``: each output a collision probability. It runs on :data:`FIT_THREADS` torch threads whatever
    the caller's count, which it restores."""
    import torch as th
    from torch.nn import functional as F

    callers_threads = th.get_num_threads()
    th.set_num_threads(FIT_THREADS)
    try:
        th.manual_seed(seed)
        x, y = th.as_tensor(encode(events)), th.as_tensor(np.asarray(labels, dtype=np.float32))
        net = network(events.shape[1], y.shape[1])
        optimizer = th.optim.Adam(net.parameters(), lr=1e-3)
        for _ in range(epochs):
            order = th.randperm(len(x))
            for start in range(0, len(x), 512):
                batch = order[start : start + 512]
                loss = F.binary_cross_entropy_with_logits(net(x[batch]), y[batch])
                optimizer.zero_grad()
                loss.backward()
                optimizer.step()
    finally:
        th.set_num_threads(callers_threads)
    return net


def probabilities(net, events: np.ndarray) -> np.ndarray:
    import torch as th

    with th.no_grad():
        return th.sigmoid(net(th.as_tensor(encode(events)))).double().numpy()


def auc(scores: np.ndarray, positive: np.ndarray) -> float:
    """The area under the ROC curve (ties count half); NaN without both classes."""
    positive = np.asarray(positive, dtype=bool)
    n1, n0 = int(positive.sum()), int((~positive).sum())
    if not n1 or not n0:
        return float("nan")
    # Each distinct score's mid-rank (1-based): the ranks its tied states would share.
    _, inverse, counts = np.unique(scores, return_inverse=True, return_counts=True)
    ranks = (np.cumsum(counts) - (counts - 1) / 2)[inverse.reshape(-1)]
    return float((ranks[positive].sum() - n1 * (n1 + 1) / 2) / (n1 * n0))


def steps_survived(env: Any, action: int, depth: int) -> int:
    """Evaluation only: how many of the next ``depth`` steps taking ``action`` in ``env`` now (a copy of it) can
    go without a collision, for the best choice of the later actions: 0 if it collides now, ``depth`` if the
    episode ends first. Depth 1 is ``envs.action_outcomes``'s verdict; the movers' moves are part of the env, so a
    deeper look sees where they will be."""
    import copy

    after = copy.deepcopy(env.unwrapped)
    _, _, terminated, truncated, info = after.step(action)
    if info["collision"]:
        return 0
    if depth == 1 or terminated or truncated:
        return depth
    best = 0
    for later in range(after.config.n_actions):
        best = max(best, steps_survived(after, later, depth - 1))
        if best == depth - 1:  # no continuation can do better
            break
    return 1 + best


def survives(env: Any, action: int, depth: int) -> bool:
    """Whether taking ``action`` now collides in none of the next ``depth`` steps for some choice of the later
    actions (:func:`steps_survived`)."""
    return steps_survived(env, action, depth) == depth


class OracleVeto:
    """Evaluation only: ``agent``'s action, kept where it survives ``depth`` steps (:func:`survives`: depth 1, it
    does not collide now), else replaced by the first action (forward, left, right, faster, slower) that does;
    where none does, by the first that survives the most steps. ``env`` is the env being flown (the oracle steps
    copies of it). ``vetoes`` counts the replacements, ``unavoidable`` the steps where every action collides now,
    ``cornered`` those where some action survives this step but none ``depth`` steps."""

    def __init__(self, agent: Any, env: Any, depth: int = 1) -> None:
        if depth < 1:
            raise ValueError(f"depth must be >= 1, got {depth}")
        self.agent, self.env, self.depth = agent, env, depth
        self.vetoes = self.unavoidable = self.cornered = 0

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        actions, state = self.agent.predict(observation, state, episode_start, deterministic)
        asked = action = int(np.asarray(actions).reshape(-1)[0])
        survived = {asked: steps_survived(self.env, asked, self.depth)}
        if survived[asked] < self.depth:  # only then do the other actions matter
            for other in range(self.env.unwrapped.config.n_actions):
                survived.setdefault(other, steps_survived(self.env, other, self.depth))
            best = max(survived.values())
            if survived[asked] < best:
                action = min(a for a, steps in survived.items() if steps == best)
        reached = survived[action]
        self.vetoes += action != asked
        self.unavoidable += reached == 0
        self.cornered += 0 < reached < self.depth
        return (np.array([action]) if np.ndim(actions) else action), state


def reference_model(learner: Any, nets: dict[str, Any], threshold: float):
    """A :class:`sb3_adverse.shield.CollisionModel` of ``learner``'s shapes whose verdicts are the reference's."""
    from sb3_adverse.shield import CollisionModel

    class Reference(CollisionModel):
        def refresh(self) -> None:
            self._classify = lambda events: probabilities(nets["full"], events)[:, 0]
            self._classify_actions = lambda events: probabilities(nets["full"], events)
            self._classify_beam = lambda events: probabilities(nets["beam"], events)[:, 0]
            self.threshold = threshold

    return Reference(learner)


def world(settings: dict[str, Any]) -> dict[str, Any]:
    return {"movers": settings["movers"], "beams": settings["beams"], "speed_control": True}


def sample(kind: str, part: int, settings: dict[str, Any]) -> dict[str, Any]:
    """Part ``part`` of :data:`SAMPLE_PARTS` of the fitting (``"fit"``) or held-out (``"test"``) sample."""
    from sb3_adverse import sample_states
    from sb3_adverse.states import FORWARD_BIASED

    total = settings[f"{kind}_states"]
    n = total // SAMPLE_PARTS + (part < total % SAMPLE_PARTS)  # the parts add up to the states asked for
    seed, map_seed = (FIT_SEED, settings["map_seed"]) if kind == "fit" else (TEST_SEED, TEST_MAP_SEED)
    maps = settings["sample_maps"]
    events, outcomes = sample_states(
        n, 1_000 * part + seed, maps, map_seed + maps * part, action_probs=FORWARD_BIASED, **world(settings)
    )
    # sample_states rounds up to a multiple of the maps; the first n are this part's share.
    return {"kind": kind, "part": part, "events": events[:n], "outcomes": outcomes[:n]}


def fly_with(threshold: float, mode: str, lookahead: int, settings: dict[str, Any]) -> dict[str, Any]:
    """BugSeeker with the reference at ``threshold``: ``mode`` ``"seeker"``, ``"shield"`` (``shield=True``) or
    ``"oracle_veto"`` (:class:`OracleVeto` of depth ``lookahead`` around the seeker)."""
    import torch as th
    from goal_seeker import fly_set

    import envs
    from sb3_adverse import AdverseEventLearner, BugSeeker

    th.set_num_threads(1)
    start = time.perf_counter()
    nets = read_reference(Path(settings["reference"]), settings["beams"])
    # A learner only for the shapes (event size, speeds, beams): every verdict is the reference's.
    shapes = AdverseEventLearner("LstmCollisionPolicy", envs.UavGridEnv(**world(settings)), seed=0)
    shapes.policy.risky_actions = (1, 2, 3, 4)  # the shield asks about every action, as the reference judges all
    agent = BugSeeker(shapes, shield=mode == "shield", quarter_look=settings["quarter_look"])
    agent.model = reference_model(shapes, nets, threshold)
    env = envs.UavGridEnv(goal="random", randomize_map=True, max_episode_steps=settings["max_steps"], **world(settings))
    flown = OracleVeto(agent, env, lookahead) if mode == "oracle_veto" else agent
    rows = fly_set(flown, env, settings["episodes"], settings["episode_seed"], None)
    n = len(rows)
    return {
        "mode": mode,
        "threshold": threshold,
        "lookahead": lookahead,
        "episodes": n,
        "success_rate": sum(r["success"] for r in rows) / n,
        "crashes": sum(r["crashes"] for r in rows),
        "crashes_per_episode": sum(r["crashes"] for r in rows) / n,
        "mover_crashes": sum(r["mover_crashes"] for r in rows),
        "unseen_mover_crashes": sum(r["unseen_mover_crashes"] for r in rows),
        "truncated": sum(r["truncated"] for r in rows),
        "mean_steps": float(np.mean([r["steps"] for r in rows])),
        "vetoes": getattr(flown, "vetoes", 0),
        "unavoidable_steps": getattr(flown, "unavoidable", 0),
        "cornered_steps": getattr(flown, "cornered", 0),
        "wall_s": time.perf_counter() - start,
    }


def score(nets: dict[str, Any], events: np.ndarray, outcomes: np.ndarray, thresholds: list[float]) -> list[dict]:
    """The reference's rates on the held-out sample, per action kind and threshold."""
    p = probabilities(nets["full"], events)
    beyond = events[:, 2] > events[:, 3]  # the latest forward reading beyond the speed: only a mover collides
    kinds = {"forward past the static range": (0, beyond), "in place (a rotation)": (1, np.ones(len(p), bool))}
    rows = []
    for kind, (action, where) in kinds.items():
        collides, risk = outcomes[where, action], p[where, action]
        area = auc(risk, collides)
        for threshold in thresholds:
            called = risk >= threshold
            rows.append(
                {
                    "kind": kind,
                    "threshold": threshold,
                    "states": int(where.sum()),
                    "collisions": int(collides.sum()),
                    "auc": area,
                    "foreseen": float(called[collides].mean()) if collides.any() else float("nan"),
                    "false_alarms": float(called[~collides].mean()) if (~collides).any() else float("nan"),
                }
            )
    return rows


def read_reference(path: Path, beams: int) -> dict[str, Any]:
    """The two networks of an earlier run's ``reference.pt``; ``SystemExit`` naming ``--reference`` when the file
    is missing or holds networks of another event size (another ``--beams``)."""
    import torch as th

    if not path.is_file():
        raise SystemExit(f"--reference: {path} does not exist")
    nets = {"full": network(3 * beams + 1, 5), "beam": network(4, 1)}
    try:
        states = th.load(path)
        for key, net in nets.items():
            net.load_state_dict(states[key])
    except Exception as error:  # a corrupt file, another format, or another --beams
        raise SystemExit(
            f"--reference: {path} is not a reference.pt of this script with --beams {beams} "
            f"({str(error).splitlines()[0][:200]})"
        ) from None
    return nets


def ppo_shielded_crashes(path: Path) -> float | None:
    """PPO behind the shield's mean crashes per held-out episode in shielded_navigation.py's ``runs.csv``."""
    if not path.is_file():
        return None
    with open(path, newline="") as file:
        values = [float(r["crashes_per_episode"]) for r in csv.DictReader(file) if r["method"] == "shielded_ppo"]
    return float(np.mean(values)) if values else None


def veto_name(lookahead: int) -> str:
    return f"oracle veto of {lookahead} step{'s' * (lookahead > 1)}"


def name(flight: dict[str, Any]) -> str:
    if flight["mode"] == "oracle_veto":
        return f"reference + {veto_name(flight['lookahead'])}"
    return {"seeker": "reference", "shield": "reference, shield=True"}[flight["mode"]]


def summarise(flights: list[dict], scores: list[dict], target: float | None, args, wall: float) -> list[str]:
    lines = [
        f"# What foresight of movers the {args.beams}-beam event allows BugSeeker ({args.movers} movers)",
        "",
        "Evaluation tools that read the truth. The reference: a classifier of the learner's event fitted on "
        + (
            f"{args.states:,} oracle-labelled states (forward-biased flight, maps of seeds {args.map_seed}+, every "
            "action labelled)"
            if args.reference is None
            else f"an earlier run's sample ({args.reference})"
        )
        + f", scored on {args.test_states:,} held-out states (maps of seeds {TEST_MAP_SEED}+). "
        f"Flights: BugSeeker with the reference as its collision model on {args.episodes} random-map goal episodes "
        f"(seeds {args.episode_seed}+, at most {args.max_steps} steps); the oracle veto of k steps keeps an action "
        "only where some choice of the next ones survives k steps (k = 1: it does not collide now), else takes the "
        "first that does (the one-step ceiling: k = 1). Cornered: steps where an action survives this step but none "
        "survives k.",
        "",
        "| actions | threshold | collisions / states | AUC | foreseen | safe states called collisions |",
        "|---|---|---|---|---|---|",
    ]
    for r in scores:
        lines.append(
            f"| {r['kind']} | {r['threshold']} | {r['collisions']:,} / {r['states']:,} | {r['auc']:.3f} | "
            f"{r['foreseen']:.3f} | {r['false_alarms']:.4f} |"
        )
    lines += [
        "",
        "| BugSeeker | threshold | success | crashes per episode | by movers (unseen) | time-outs | mean steps | "
        "steps where every action collides | cornered |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in flights:
        veto = r["mode"] == "oracle_veto"
        lines.append(
            f"| {name(r)} | {r['threshold']} | {r['success_rate']:.3f} | {r['crashes_per_episode']:.4f} | "
            f"{r['mover_crashes']} ({r['unseen_mover_crashes']}) | {r['truncated']} | {r['mean_steps']:.1f} | "
            + (f"{r['unavoidable_steps']} | {r['cornered_steps']} |" if veto else "- | - |")
        )
    lines.append("")
    if target is not None:
        best = min((r for r in flights if r["mode"] != "oracle_veto"), key=lambda r: r["crashes_per_episode"])
        ceiling = [r for r in flights if r["mode"] == "oracle_veto"]
        text = (
            f"Target: crashes per episode <= 1/5 of PPO behind the shield's {target:.4f} ({args.ppo_runs}), so "
            f"<= {target / 5:.4f}, and success >= 0.95. The reference's fewest: {best['crashes_per_episode']:.4f} "
            f"({name(best)}, threshold {best['threshold']}, success {best['success_rate']:.3f})"
        )
        for r in ceiling:
            text += (
                f"; the {veto_name(r['lookahead'])}: {r['crashes_per_episode']:.4f} (success {r['success_rate']:.3f})"
            )
        lines += [text + ".", ""]
    return [*lines, f"Wall time {wall:.0f} s."]


def main() -> None:
    args = parse_args(parser, QUICK)
    if args.beams < 3 or args.beams % 2 == 0:
        raise SystemExit(f"--beams must be odd and >= 3 (BugSeeker judges the diagonals), got {args.beams}")
    if min(args.lookahead) < 1:
        raise SystemExit(f"--lookahead: steps must be >= 1, got {args.lookahead}")
    # Read before the claim: with --overwrite the claim moves this folder's own reference.pt aside.
    fitted = read_reference(args.reference, args.beams) if args.reference is not None else None
    claim_results_dir(args.out, args.overwrite, EARLIER)
    start = time.perf_counter()
    try:
        import torch as th
        from torch.utils.tensorboard import SummaryWriter

        jobs = max(1, min(args.jobs, 8))
        settings = {k: getattr(args, k) for k in ("beams", "movers", "states", "test_states", "map_seed")}
        settings.update(
            fit_states=args.states,
            jobs=jobs,
            sample_maps=SAMPLE_MAPS if not args.quick else 5,
            episodes=args.episodes,
            episode_seed=args.episode_seed,
            max_steps=args.max_steps,
            quarter_look=args.quarter_look,
            reference=str(args.out / "reference.pt"),
        )
        kinds = ("fit", "test") if fitted is None else ("test",)
        parts = run_grid(sample, [(kind, j) for kind in kinds for j in range(SAMPLE_PARTS)], settings, jobs, None)
        data = {
            kind: [np.concatenate([p[key] for p in parts if p["kind"] == kind]) for key in ("events", "outcomes")]
            for kind in kinds
        }
        if fitted is None:
            events, outcomes = data["fit"]
            nets = {
                "full": fit(events, outcomes, args.epochs),
                "beam": fit(events[:, :4], outcomes[:, :1], args.epochs),
            }
        else:
            nets = fitted
        th.save({name: net.state_dict() for name, net in nets.items()}, args.out / "reference.pt")
        scores = score(nets, *data["test"], args.thresholds)
        cells = [(t, mode, 0) for mode in ("seeker", "shield") for t in args.thresholds]
        cells += [(0.5, "oracle_veto", depth) for depth in args.lookahead]
        flights = run_grid(fly_with, cells, settings, jobs, None)
        for name, rows in (("flights.csv", flights), ("classifier.csv", scores)):
            write_csv(args.out / name, rows)
        with SummaryWriter(str(args.out / "tensorboard")) as writer:
            for r in flights:
                for key in ("success_rate", "crashes_per_episode"):
                    writer.add_scalar(f"eval/{r['mode']}/{key}", r[key], int(r["threshold"] * 1000))
            for r in scores:
                kind = "forward" if r["kind"].startswith("forward") else "in_place"
                for key in ("foreseen", "false_alarms"):
                    writer.add_scalar(f"eval/reference_{kind}/{key}", r[key], int(r["threshold"] * 1000))
        target = None if args.quick else ppo_shielded_crashes(args.ppo_runs)
        lines = summarise(flights, scores, target, args, time.perf_counter() - start)
        write_summary(args.out, lines)
    finally:
        release_results_dir(args.out)


if __name__ == "__main__":
    main()
