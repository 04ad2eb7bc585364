"""What the benchmark scripts share: the SB3 baselines' settings and how every method's model is made, claiming
a results folder without replacing anyone's run, writing its tables (CSV, summary.md), running a grid of runs in
worker processes or as Ray tasks, and the "mean +- std over seeds" cells of their tables."""

from __future__ import annotations

import argparse
import ast
import csv
import json
import multiprocessing
import os
import shutil
import stat
import sys
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

import numpy as np

#: The SB3 and sb3-contrib baselines' settings besides ``seed`` (the libraries' defaults where a key is absent),
#: the same in every benchmark. ``--quick`` shrinks the on-policy rollouts to 128 steps of one epoch, the
#: off-policy warm-up to 200 steps and the learner's retraining to :data:`QUICK_TRAIN_EPOCHS` epochs: a smoke
#: run checks that every method runs and is recorded, not what it learns.
_OFF_POLICY = {
    "learning_starts": 1000,
    "buffer_size": 50_000,
    "target_update_interval": 500,
    "exploration_fraction": 0.2,
}
QUICK_TRAIN_EPOCHS = 20
BASELINE_HYPERPARAMS: dict[str, dict[str, Any]] = {
    "dqn": _OFF_POLICY,
    "qrdqn": _OFF_POLICY,
    "ppo": {"n_steps": 1024, "batch_size": 64},
    "recurrent_ppo": {"n_steps": 1024, "batch_size": 64},
}

#: Among movers the learner explores with forward-biased random movements (chosen in dynamic.py on the map of
#: seed 0, 1 beam, among (1/3, 1/3, 1/3), (0.6, 0.2, 0.2) and (0.8, 0.1, 0.1): a UAV rotating in place is hit
#: by movers it cannot see); everything else is the package's defaults. Every benchmark among movers uses it.
MOVING_LEARNER: dict[str, Any] = {"random_action_probs": (0.8, 0.1, 0.1)}

#: MapSeeker's settings in a world with movers or sensor noise, chosen in goal_seeker.py on learner seeds 0-1 and
#: episodes 100,000+ (the README's "Keeping clear" and "MapSeeker behind noise"): among movers a cell seen blocked
#: is forgotten after 30 steps, passing near a change costs 10 more, what was seen move is followed for 8
#: steps (4 before tracks turned back at walls: "Where a track meets a wall"), and the seeker keeps out of its
#: way two steps ahead, weighing every action ("Two steps ahead", "Every way out"), and with
#: :data:`GUESS_MIN_BEAMS` beams or more it guesses that what it first sees alone within 2 cells may be coming
#: ("What is first seen near") and that what it follows into a cell never seen may turn back there ("Out of
#: sight"); behind noise alone it looks again before a move a misread cell would forbid.
MAP_SEEKER_AMONG_MOVERS: dict[str, Any] = {
    "forget_after": 30,
    "mover_cost": 10.0,
    "mover_clearance": 8,
    "mover_lookahead": 2,
    "mover_suspect": 2,
    "mover_turn_unseen": True,
}
MAP_SEEKER_BEHIND_NOISE: dict[str, Any] = {"confirm": True}
#: Among movers behind noise MapSeeker also leaves the last cell before each reading's end unmarked: a wall read
#: one cell too long would be seen free, and seen blocked again, forgotten as what came there, so that walls
#: open again (tuning set, learners 0-1 retrained in that world, 7 beams: the room's goals 0.44 and 0.33 -> 0.92
#: and 0.87, random maps 0.92 -> 0.96 and 0.95; the README's "Among movers and behind noise at once"). Without
#: movers nothing seen blocked is forgotten, and behind noise alone it is not flown. It does not look again
#: there (no ``MAP_SEEKER_BEHIND_NOISE``): on the same learners and sets, with the margin, ``confirm`` took the
#: random maps from 0.960 and 0.953 to 0.950 and 0.933 and the room from 0.92 and 0.87 to 0.83 and 0.88.
AMONG_MOVERS_BEHIND_NOISE: dict[str, Any] = {"free_margin": 1}
#: The fewest beams with which MapSeeker makes its two guesses about movers (``mover_suspect``,
#: ``mover_turn_unseen``): on the tuning set (learners 0-1, 2,000 episodes each from 101,000 and 103,000) each
#: cut the crashes with 3 and 7 beams, and with one beam, which seldom looks at a guessed cell again to let it
#: go, the first added to them and the second changed none and lengthened the flights.
GUESS_MIN_BEAMS = 3
#: What MapSeeker flies with instead among movers with fewer than :data:`GUESS_MIN_BEAMS` beams.
FEW_BEAMS: dict[str, Any] = {"mover_suspect": 0, "mover_turn_unseen": False}


def map_seeker_settings(movers: int, sensor_noise: float, beams: int = 1) -> dict[str, Any]:
    """MapSeeker's keyword arguments in a world of ``movers`` movers and sensor noise ``sensor_noise``, flown with
    ``beams`` beams."""
    settings = MAP_SEEKER_AMONG_MOVERS if movers else {}
    if movers and beams < GUESS_MIN_BEAMS:
        settings = settings | FEW_BEAMS
    if sensor_noise:
        settings = settings | (AMONG_MOVERS_BEHIND_NOISE if movers else MAP_SEEKER_BEHIND_NOISE)
    return settings


def add_learner_hyperparams(parser: argparse.ArgumentParser) -> None:
    """The ``--learner-hyperparams KEY:VALUE ...`` option. ``parse_args`` checks each pair (:func:`hyperparam_pair`)
    and stores them as one dict of keyword arguments, so a bad value is refused before a script claims its
    ``--out``, whatever the script does after parsing."""
    parser.add_argument(
        "--learner-hyperparams",
        nargs="+",
        type=hyperparam_pair,
        action=_StoreHyperparams,
        default={},
        metavar="KEY:VALUE",
        help="more constructor arguments of the learners, VALUE a Python literal (e.g. forward_term_weight:1.0)",
    )


def add_quarter_look(parser: argparse.ArgumentParser) -> None:
    """The ``--no-quarter-look`` option of the scripts that fly ``BugSeeker``: its following rule before
    ``quarter_look`` (a look of 45 degrees toward the followed obstacle, no further), which every run committed
    before that rule flew; ``args.quarter_look`` is the keyword argument."""
    parser.add_argument(
        "--no-quarter-look",
        dest="quarter_look",
        action="store_false",
        help="BugSeeker: look 45 degrees toward the followed obstacle, no further (the rule before quarter_look)",
    )


class _StoreHyperparams(argparse.Action):
    """Stores the checked ``(key, value)`` pairs of ``--learner-hyperparams`` as a dict (the last of a repeated key)."""

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        setattr(namespace, self.dest, dict(values))


def hyperparam_pair(pair: str) -> tuple[str, Any]:
    """``"forward_term_weight:1.0"`` as ``("forward_term_weight", 1.0)``, the key checked against
    ``AdverseEventLearner``'s constructor (a learner's own arguments only: the policy, env and seed are the
    benchmark's) and the value read as a Python literal; else ``argparse.ArgumentTypeError`` naming both."""
    import inspect

    from sb3_adverse import AdverseEventLearner

    allowed = sorted(
        set(inspect.signature(AdverseEventLearner).parameters) - {"policy", "env", "seed", "_init_setup_model"}
    )
    key, colon, text = pair.partition(":")
    if not colon or key not in allowed:
        raise argparse.ArgumentTypeError(
            f"{pair!r} is not KEY:VALUE with KEY one of AdverseEventLearner's arguments ({', '.join(allowed)})"
        )
    try:
        return key, ast.literal_eval(text)
    except (ValueError, SyntaxError):
        raise argparse.ArgumentTypeError(f"the value of {key!r}, {text!r}, is not a Python literal") from None


def check_hyperparam_values(parser: argparse.ArgumentParser, hyperparams: dict[str, Any]) -> None:
    """A usage error (exit 2) naming ``--learner-hyperparams`` where the learner's constructor refuses a value,
    before any run. ``policy_kwargs`` is left to the runs, since what it may hold depends on each world's beams."""
    import envs
    from sb3_adverse import AdverseEventLearner

    given = {k: v for k, v in hyperparams.items() if k != "policy_kwargs"}
    try:
        AdverseEventLearner("LstmCollisionPolicy", envs.UavGridEnv(speed_control=True), **given)
    except (ValueError, TypeError) as error:
        parser.error(f"argument --learner-hyperparams: {error}")


def describe_hyperparams(hyperparams: dict[str, Any]) -> str:
    """How a run records its learner's extra settings (``""``: none), one canonical string per setting."""
    return json.dumps(hyperparams, sort_keys=True) if hyperparams else ""


def quick_learner_kwargs(kwargs: dict[str, Any], quick: bool) -> dict[str, Any]:
    """The learner's ``kwargs``, with its retraining capped at :data:`QUICK_TRAIN_EPOCHS` epochs in a smoke run."""
    if not quick:
        return dict(kwargs)
    return {**kwargs, "train_epochs": min(kwargs.get("train_epochs", QUICK_TRAIN_EPOCHS), QUICK_TRAIN_EPOCHS)}


def learn_goal_learner(
    seed: int,
    steps: int,
    beams: int = 1,
    movers: int = 0,
    sensor_noise: float = 0.0,
    quick: bool = False,
    tensorboard_log: str | None = None,
    tb_log_name: str = "AdverseEventLearner",
    hyperparams: dict[str, Any] | None = None,
):
    """The learner the goal-reaching benchmarks fly with: the project's defaults (among movers,
    :data:`MOVING_LEARNER`) on the default map with speed control and ``beams`` beams, ``steps`` env steps. A
    new learner of several beams judges each on its own (``beam_model="per_beam"``). ``quick`` (a smoke run)
    retrains for :data:`QUICK_TRAIN_EPOCHS` epochs; ``tensorboard_log`` and ``tb_log_name`` as in SB3;
    ``hyperparams`` (``--learner-hyperparams``, :func:`add_learner_hyperparams`) are more constructor arguments, over
    those defaults."""
    import envs
    from sb3_adverse import AdverseEventLearner

    env = envs.UavGridEnv(
        grid=envs.DEFAULT_MAP, speed_control=True, beams=beams, movers=movers, sensor_noise=sensor_noise
    )
    kwargs = quick_learner_kwargs((MOVING_LEARNER if movers else {}) | (hyperparams or {}), quick)
    learner = AdverseEventLearner("LstmCollisionPolicy", env, seed=seed, tensorboard_log=tensorboard_log, **kwargs)
    return learner.learn(steps, tb_log_name=tb_log_name)


def describe_goal_learner(movers: int, hyperparams: dict[str, Any]) -> str:
    """How a goal-reaching benchmark's summary names the settings of :func:`learn_goal_learner`'s learner."""
    base = "project defaults" + (f" but {MOVING_LEARNER} (as dynamic.py)" if movers else "")
    return base + (f", with `--learner-hyperparams` {describe_hyperparams(hyperparams)}" if hyperparams else "")


def make_model(method: str, env, seed: int, hyperparams: dict[str, Any], quick: bool):
    """The model of ``method`` (a name beginning with ``adverse`` is an ``AdverseEventLearner``; else one of
    :data:`BASELINE_HYPERPARAMS`) with ``hyperparams``; ``{"preset": "THESIS_HYPERPARAMS"}`` stands for the
    thesis's settings."""
    from sb3_contrib import QRDQN, RecurrentPPO
    from stable_baselines3 import DQN, PPO

    from sb3_adverse import THESIS_HYPERPARAMS, AdverseEventLearner

    kwargs = dict(hyperparams)
    if kwargs.pop("preset", None) == "THESIS_HYPERPARAMS":
        kwargs.update(THESIS_HYPERPARAMS)
    if quick and "n_steps" in kwargs:
        kwargs.update(n_steps=128, n_epochs=1)
    if quick and "learning_starts" in kwargs:
        kwargs["learning_starts"] = 200
    if method.startswith("adverse"):
        kwargs = quick_learner_kwargs(kwargs, quick)
    classes = {
        "dqn": (DQN, "MlpPolicy"),
        "qrdqn": (QRDQN, "MlpPolicy"),
        "ppo": (PPO, "MlpPolicy"),
        "recurrent_ppo": (RecurrentPPO, "MlpLstmPolicy"),
    }
    if method.startswith("adverse"):
        cls, policy = AdverseEventLearner, "LstmCollisionPolicy"
    elif method in classes:
        cls, policy = classes[method]
    else:
        raise ValueError(f"method must be one of {sorted(classes)} or begin with 'adverse', got {method!r}")
    return cls(policy, env, seed=seed, **kwargs)


class RandomFlight:
    """The floor of the comparisons: each of the first ``n_actions`` actions equally likely, from its own seed."""

    def __init__(self, seed: int, n_actions: int) -> None:
        self.rng = np.random.default_rng(seed)
        self.n_actions = n_actions

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return self.rng.integers(0, self.n_actions, size=len(np.atleast_2d(obs))), state


#: The marker a run leaves in its results folder from its start to its end: a second run started at the same
#: time finds it and stops instead of writing into the same folder.
CLAIM = ".run-in-progress"


def given_options(parser: argparse.ArgumentParser, argv: Sequence[str] | None = None) -> set[str]:
    """The destinations of the options the command line ``argv`` (``sys.argv[1:]`` if None) gives."""
    # argparse sets a default only where the namespace lacks the attribute, so an option whose marker survives
    # the parse was not given.
    unset = object()
    probe = argparse.Namespace(**dict.fromkeys(vars(parser.parse_args(argv)), unset))
    return {dest for dest, value in vars(parser.parse_args(argv, namespace=probe)).items() if value is not unset}


def parse_args(
    parser: argparse.ArgumentParser, quick: dict[str, Any], argv: Sequence[str] | None = None
) -> argparse.Namespace:
    """``parser.parse_args(argv)``, where ``--quick`` is a smoke run's set of defaults: each option named in
    ``quick`` takes its value there (a callable is given the option's value, as ``seeds[:1]``), unless the
    command line gives that option, which keeps what it was given."""
    args = parser.parse_args(argv)
    if getattr(args, "learner_hyperparams", None):
        check_hyperparam_values(parser, args.learner_hyperparams)
    if args.quick:
        given = given_options(parser, argv)
        for dest, value in quick.items():
            if dest not in vars(args):
                raise ValueError(f"quick: {dest!r} is not an option of this parser")
            if dest not in given:
                setattr(args, dest, value(getattr(args, dest)) if callable(value) else value)
    return args


def pin_to_cpu(cpu: int) -> None:
    """Run this process on core ``cpu`` alone (``-1``: anywhere); a core it may not run on is a ``SystemExit``
    naming ``--cpu`` and the cores it may, before any work."""
    if cpu < 0 or not hasattr(os, "sched_setaffinity"):
        return
    allowed = sorted(os.sched_getaffinity(0))
    if cpu not in allowed:
        raise SystemExit(f"--cpu: core {cpu} is not one this process may run on ({allowed}); -1 does not pin")
    os.sched_setaffinity(0, {cpu})


#: With ``--overwrite`` the earlier run's entries wait here until this run has finished: one that fails or is
#: stopped leaves them there (and says so), so that no result is lost to a run that did not end.
EARLIER_RUN = ".earlier-run"


def claim_results_dir(out: Path, overwrite: bool, earlier: Iterable[str] = ("summary.md", "tensorboard")) -> None:
    """Make ``out`` this run's own: refuse (``SystemExit`` naming ``--out``) when it holds an earlier run's
    ``earlier`` entries and ``overwrite`` is False, or when another run holds it now. With ``overwrite`` the
    earlier entries are moved aside (to :data:`EARLIER_RUN`) and removed only when the run finishes
    (:func:`release_results_dir`); a read-only file among those entries (or inside one of them) refuses the
    run before anything moves, as a read-only file is never replaced. ``earlier`` names every entry the run
    writes (each script's ``EARLIER``, which its smoke test checks), and nothing else: a file a user keeps in
    ``out`` (a rendered GIF beside the summary) is neither refused nor moved. The claim is an exclusive create,
    so two runs started together cannot both get it. An ``out`` that is a file, or lies in one, is refused."""
    from sb3_adverse.files import file_in_the_way, read_only

    above = file_in_the_way([out, *out.parents])
    if above is not None:
        where = "is a file" if above == out else f"lies in {above}, which is a file"
        raise SystemExit(f"--out: {out} {where}; name the folder for the results (it is made if missing)")
    out.mkdir(parents=True, exist_ok=True)
    try:
        fd = os.open(out / CLAIM, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
    except FileExistsError:
        raise SystemExit(
            f"--out: {out} is being written by another run (or one that was interrupted: remove {out / CLAIM})"
        ) from None
    with os.fdopen(fd, "w") as file:
        file.write(f"pid {os.getpid()}\n")
    found = [name for name in earlier if (out / name).exists()]
    refusal = None
    if found and not overwrite:
        refusal = f"--out: {out} holds an earlier run ({', '.join(found)}); pass --overwrite to replace it"
    elif (out / EARLIER_RUN).exists():
        refusal = (
            f"--out: {out / EARLIER_RUN} holds the results a run that did not finish was to replace; move them back "
            "into place (or remove them) first"
        )
    elif found:
        entries = [out / name for name in found]
        inside = [path for entry in entries if entry.is_dir() for path in sorted(entry.rglob("*"))]
        # A read-only folder too: its entries could not be removed when the run ends.
        locked = [path for path in [*entries, *inside] if read_only(path)]
        if locked:
            refusal = f"--out: {locked[0]} is read-only; the earlier run is not replaced, even with --overwrite"
    if refusal:
        (out / CLAIM).unlink()
        raise SystemExit(refusal)
    if found:
        aside = out / EARLIER_RUN
        aside.mkdir()
        for name in found:
            (out / name).rename(aside / name)


def release_results_dir(out: Path) -> None:
    """End the claim. Called in a ``finally``: when the run finished, the earlier run's entries moved aside are
    removed, a file of the same name keeping its mode; when it did not (an exception is on its way), they stay
    aside, and the message says where."""
    aside = out / EARLIER_RUN
    if aside.exists():
        if sys.exc_info()[0] is None:
            for entry in aside.iterdir():
                new = out / entry.name
                if entry.is_file() and new.is_file():
                    os.chmod(new, stat.S_IMODE(entry.stat().st_mode))
            shutil.rmtree(aside)
        else:
            print(f"--out: the run did not finish; the earlier run's results are in {aside}", file=sys.stderr)
    (out / CLAIM).unlink(missing_ok=True)


def refuse_earlier_file(out: Path, overwrite: bool) -> None:
    """Stop (``SystemExit`` naming ``--out``) before a run whose results file ``out`` already exists, unless
    ``overwrite``: checked at the start, so that a long run does not end in the refusal
    :func:`write_results_file` would give; nor, with it, one that is read-only, which is never replaced."""
    from sb3_adverse.files import file_in_the_way, read_only

    if out.is_dir():
        raise SystemExit(f"--out: {out} is a directory; name the results file to write, e.g. {out / 'results.json'}")
    if out.exists() and not overwrite:
        raise SystemExit(f"--out: {out} exists; pass --overwrite to replace it, or another --out")
    if out.exists() and read_only(out):
        raise SystemExit(f"--out: {out} is read-only; it is not replaced, even with --overwrite")
    above = file_in_the_way(out.parents)
    if above is not None:
        raise SystemExit(f"--out: {out} lies in {above}, which is a file, not a folder")


def write_results_file(out: Path, text: str, overwrite: bool) -> None:
    """Write ``text`` to the results file ``out`` whole or not at all (a temporary file beside it, then moved
    there), never replacing a file that exists without ``overwrite`` (one another run wrote meanwhile
    included: the move is an exclusive create) nor a read-only one even with it; a file it replaces keeps its
    mode (:func:`sb3_adverse.files.write_new`). Refusals are a ``SystemExit`` naming ``--out``."""
    from sb3_adverse.files import write_new

    try:
        write_new(out, lambda tmp: Path(tmp).write_text(text), overwrite)
    except FileExistsError:
        raise SystemExit(f"--out: {out} exists (written meanwhile?); pass --overwrite to replace it") from None
    except PermissionError:
        raise SystemExit(f"--out: {out} is read-only; it was not replaced") from None


#: Issue 11's path target: within 1.5x of the shortest path on the median episode.
PATH_TARGET = 1.5


def path_ratios(rows: Iterable[dict[str, Any]]) -> np.ndarray:
    """Each episode's path ratio (flown / shortest) in ``rows``, in their order; a failure is infinitely long,
    so that a median counts it as the longest path."""
    return np.array([r["path_ratio"] if r["success"] else np.inf for r in rows], dtype=float)


def write_csv(path: Path, rows: Iterable[dict[str, Any]], fieldnames: Sequence[str] | None = None) -> None:
    """Write ``rows`` to ``path`` with a header; the columns are ``fieldnames``, or the first row's keys (no
    rows and no ``fieldnames``: an empty file, as there is no header to write)."""
    rows = list(rows)
    with open(path, "w", newline="") as file:
        if fieldnames is None and not rows:
            return
        writer = csv.DictWriter(file, fieldnames=list(fieldnames or rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def measured_on() -> str:
    """The machine and the libraries a run measured on. Training on the CPU reproduces on one of them; on
    another the learners' runs were seen to come out otherwise (the README's Results say how far), and without
    this line the cause could not be traced."""
    import platform
    from importlib.metadata import version

    import torch as th

    info = {}
    for line in _read_lines("/proc/cpuinfo"):
        key, _, value = line.partition(":")
        info.setdefault(key.strip(), value.strip())
    cpu = info.get("model name") or platform.processor() or platform.machine()
    # Two machines that both call themselves "AMD EPYC" trained the same learners otherwise: the family and model
    # tell the CPUs apart, and torch's kernels (AVX2, AVX512, ...) are chosen by what the CPU offers.
    if "cpu family" in info and "model" in info:
        cpu += f" (family {info['cpu family']}, model {info['model']})"
    kernels = th.backends.cpu.get_cpu_capability()
    packages = ", ".join(f"{name} {version(name)}" for name in ("torch", "numpy", "gymnasium", "stable-baselines3"))
    return (
        f"Measured on: {cpu}, {os.cpu_count()} cores, torch's {kernels} kernels; Python {platform.python_version()}, "
        f"{packages}."
    )


def _read_lines(path: str) -> list[str]:
    try:
        with open(path) as file:
            return file.read().splitlines()
    except OSError:
        return []


def write_summary(out: Path, lines: Sequence[str]) -> None:
    """Write ``lines`` and :func:`measured_on` to ``out / "summary.md"`` and print them: every benchmark shows
    what it wrote, and where it measured it."""
    text = "\n".join([*lines, "", measured_on()])
    (out / "summary.md").write_text(text + "\n")
    print(text)


def write_scalars(out: Path, scalars: Iterable[tuple[str, float | None, int]]) -> None:
    """TensorBoard scalars ``(tag, value, step)`` in ``out / "tensorboard"``, as CleanRL's scripts log what they
    measure (``tensorboard --logdir <out>/tensorboard``); a value that is None or NaN (not measured) is left out."""
    from torch.utils.tensorboard import SummaryWriter

    with SummaryWriter(str(out / "tensorboard")) as writer:
        for tag, value, step in scalars:
            if value is not None and not np.isnan(value):  # an infinite median (most failed) is a value
                writer.add_scalar(tag, float(value), step)


def mean_std(values: Sequence[float | None], digits: int = 1, missing: str = "-") -> str:
    """``"mean +- std"`` over the seeds that have a value, with ``digits`` decimals, ``missing`` when none has one
    (``"never"`` suits a time to reach something; ``"-"``, the default, a figure a run did not measure), and
    ``"(k of n seeds)"`` when only some have."""
    known = [v for v in values if v is not None and not np.isnan(v)]
    if not known:
        return missing
    text = f"{np.mean(known):,.{digits}f} +- {np.std(known):,.{digits}f}"
    return text if len(known) == len(values) else f"{text} ({len(known)} of {len(values)} seeds)"


def run_grid(
    run: Callable[..., dict[str, Any]],
    grid: list[tuple],
    settings: dict[str, Any],
    jobs: int,
    ray: str | None,
    on_result: Callable[[dict[str, Any]], None] | None = None,
) -> list[dict[str, Any]]:
    """``run(*cell, settings)`` for every cell of ``grid``, returned in grid order: as Ray tasks on the cluster at
    ``ray``, in ``jobs`` spawned worker processes, or in this process when ``jobs <= 1``. ``on_result`` is
    called with each record as soon as its run ends (in the order they end), so that a long grid stopped
    half-way keeps what it measured."""
    report = on_result or (lambda record: None)
    if ray:
        import ray as ray_module

        # The tasks call this module's helpers (make_model): ship it with them, since a Ray worker need not
        # have benchmarks/ on its path.
        ray_module.cloudpickle.register_pickle_by_value(sys.modules[__name__])
        ray_module.init(address=ray, ignore_reinit_error=True)
        remote = ray_module.remote(run)
        refs = [remote.remote(*cell, settings) for cell in grid]
        records, pending = {}, list(refs)
        while pending:
            (ready,), pending = ray_module.wait(pending, num_returns=1)
            records[ready] = ray_module.get(ready)  # fetched once, kept for the grid-order list
            report(records[ready])
        return [records[ref] for ref in refs]
    if jobs <= 1:
        records = []
        for cell in grid:
            records.append(run(*cell, settings))
            report(records[-1])
        return records
    with ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = [pool.submit(run, *cell, settings) for cell in grid]
        for future in as_completed(futures):
            report(future.result())
        return [future.result() for future in futures]


def first_seen(grid: np.ndarray, movers: list, row: int, col: int, heading: int, offsets: list[int], max_range: int):
    """Evaluation only (it reads the true map and the movers): per beam offset, the index of the mover that
    beam sees first at (row, col, heading), or None: the mover whose removal lengthens that beam's reading (the
    beams see movers as blocked cells). band_causes.py names the mover; :func:`mover_in_view` asks whether it
    (or any) was seen."""
    from envs.physics import N_HEADINGS, sense

    blocked = grid.copy()
    for m_row, m_col, _ in movers:
        blocked[m_row, m_col] = True
    seen = {}
    for offset in offsets:
        beam = (heading + offset) % N_HEADINGS
        reading = sense(blocked, row, col, beam, max_range)
        seen[offset] = None
        for k, (m_row, m_col, _) in enumerate(movers):
            blocked[m_row, m_col] = False
            if sense(blocked, row, col, beam, max_range) > reading:
                seen[offset] = k
            blocked[m_row, m_col] = True
            if seen[offset] is not None:
                break
    return seen


def hitter(flight: Any, step: int, max_speed: int) -> int | None:
    """Evaluation only: the index of the mover that hit the UAV in the step that ended at ``step`` (one of
    ``flight.collisions``): the one that entered the UAV's cell, else the first one on the way of the forward
    move that met it (within ``max_speed`` cells, before any blocked cell); None where no mover did."""
    from envs.physics import HEADINGS

    after = tuple(flight.positions[step])
    entered = [k for k, (row, col, _) in enumerate(flight.movers[step]) if (row, col) == after]
    if entered:
        return entered[0]
    cells = {(row, col): k for k, (row, col, _) in enumerate(flight.movers[step - 1])}
    (row, col), course = flight.positions[step - 1], HEADINGS[flight.headings[step - 1]]
    for _ in range(max_speed):
        row, col = row + int(course[0]), col + int(course[1])
        if (row, col) in cells:
            return cells[row, col]
        if not (0 <= row < flight.grid.shape[0] and 0 <= col < flight.grid.shape[1]) or flight.grid[row, col]:
            return None
    return None


def mover_in_view(flight: Any, step: int, beams: int, max_range: int, window: int, mover: int | None = None) -> bool:
    """Evaluation only (it reads the true map and the movers): whether a mover (the one of index ``mover``,
    or any where None) was the first thing some beam saw in the ``window`` observations before ``step``, i.e.
    whether the agent's observation could show it."""
    from envs.physics import beam_offsets

    offsets = beam_offsets(beams).tolist()
    for k in range(max(0, step - window), step):
        (row, col), heading = flight.positions[k], flight.headings[k]
        seen = first_seen(flight.grid, flight.movers[k], row, col, heading, offsets, max_range)
        if any(m is not None and (mover is None or m == mover) for m in seen.values()):
            return True
    return False


#: How the mover that hit was seen (:func:`sighting`), from the most to the least recent.
SIGHTINGS = ("in the window", "earlier", "never")


def sighting(flight: Any, step: int, mover: int | None, beams: int, max_range: int, window: int) -> str:
    """Evaluation only: one of :data:`SIGHTINGS`: whether some beam showed ``mover`` (the one that hit in the step
    that ended at ``step``, :func:`hitter`) in the ``window`` observations before, only earlier in the episode, or
    never. The whole episode is read back only where the window did not show it."""
    if mover_in_view(flight, step, beams, max_range, window, mover):
        return SIGHTINGS[0]
    return SIGHTINGS[1] if mover_in_view(flight, step, beams, max_range, step, mover) else SIGHTINGS[2]
