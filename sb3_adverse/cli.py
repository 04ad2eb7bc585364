"""The ``sb3-adverse`` command: ``train`` the adverse-event learner, ``evaluate`` a saved model, ``render`` a
flight of any saved model (optionally behind the shield, optionally to a goal) to PNG or GIF.

A user's mistake is one line on stderr and no traceback: exit status 2 for a usage error (an option's value, or
what it names, refused before any work starts, as argparse refuses its own), 1 for a failure while working (a
file created by someone else meanwhile, a budget spent before the requested collision events)."""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
import zipfile
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import torch as th
from gymnasium import spaces

import envs
from envs.checks import integer
from envs.config import has_speed_actions
from sb3_adverse.adverse_event import THESIS_HYPERPARAMS, AdverseEventLearner
from sb3_adverse.agents import SIDE_TIES
from sb3_adverse.callbacks import EventClassifierEvalCallback, FlightEvalCallback, LearningProgressBar
from sb3_adverse.files import read_only, write_new
from sb3_adverse.flights import env_kwargs_for, evaluate_flights
from sb3_adverse.scoring import ClassifierMetrics, evaluate_event_classifier

#: Exit statuses: a usage error (as argparse's own), and a failure while working.
USAGE, FAILURE = 2, 1


class CliError(SystemExit):
    """A user-facing error: ``main`` prints ``message`` as one line on stderr and exits with ``code`` (``USAGE`` or
    ``FAILURE``) without a traceback."""

    def __init__(self, message: str, code: int = USAGE) -> None:
        super().__init__(code)
        self.message = message

    def __str__(self) -> str:
        return self.message


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Help with each option's default, unless it has none (None, False) or its text already says it."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if "%(default)" in text or default is None or default is False or default == argparse.SUPPRESS:
            return text
        if not action.option_strings:
            return text
        return f"{text} (default: %(default)s)"


def load_map(value: str) -> str:
    """The ASCII map ``--map`` names: ``default``, a file, or (no such file) a map of ``envs.GOAL_MAPS``."""
    if value == "default":
        return envs.DEFAULT_MAP
    path = Path(value)
    if not path.is_file():
        if value in envs.GOAL_MAPS:
            return envs.GOAL_MAPS[value]
        raise CliError(
            f"--map: {value} is neither 'default', an ASCII map file nor a map of envs.GOAL_MAPS "
            f"({', '.join(envs.GOAL_MAPS)})"
        )
    try:
        return path.read_text(encoding="utf-8-sig")  # an editor's byte-order mark is no part of the first row
    except UnicodeDecodeError:
        raise CliError(f"--map: {value} is not a text file (UTF-8) of # . S G ^ > v < rows") from None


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


#: ``sb3-adverse train``'s budget: env steps for the defaults, which spend few crashes and so find collision events
#: ever more rarely; a run that ends on a number of collision events (the thesis's) gets a budget it will not reach.
DEFAULT_TIMESTEPS = 50_000
EVENTS_TIMESTEPS = 2_000_000
#: ``train --beams 3`` (5, 7): held-out flights every ``--eval-freq`` env steps, on this many maps of this many
#: steps (a second each on 2 cores), and at the end as ``evaluate``'s defaults fly them.
FLIGHT_AUDIT_MAPS, FLIGHT_AUDIT_STEPS = 5, 500
EVALUATE_MAPS, EVALUATE_STEPS = 10, 1000


def check_writable(out: Path, overwrite: bool) -> None:
    """Fail before the work, not after: ``--out`` must be creatable (or replaceable with ``--overwrite``)."""
    if out.is_dir():
        raise CliError(f"--out: {out} is a directory; name the file to write")
    if out.is_symlink():
        # The CLI writes files it names, not what a link points to, which may lie anywhere (a dangling link's
        # target, with its folders, would be made wherever it points).
        raise CliError(f"--out: {out} is a symbolic link; name the file itself")
    if out.exists() and not overwrite:
        raise CliError(f"--out: {out} exists; pass --overwrite to replace it, or another --out")
    if out.exists() and read_only(out):
        raise CliError(f"--out: {out} is read-only; it is not replaced, even with --overwrite")
    probe_directory(out.parent, "--out")


def marked_goal_of(grid: str, where: str) -> tuple[int, int] | None:
    """The ``G`` of an ASCII map, or None; a map that does not parse is a CliError after ``where``."""
    from envs.maps import marked_goal

    try:
        return marked_goal(grid)
    except ValueError as error:
        raise CliError(f"{where}: {error}") from None


def check_log_dir(log_dir: str | None) -> None:
    """Fail before the work, not after: ``--tensorboard-log`` must be a directory this run can write in."""
    if log_dir is None:
        return
    path = Path(log_dir)
    if path.exists() and not path.is_dir():
        raise CliError(f"--tensorboard-log: {log_dir} is a file; name a directory, or '' for no TensorBoard log")
    probe_directory(path, "--tensorboard-log")


def probe_directory(path: Path, option: str) -> None:
    """Write a temporary file in ``path``, or in the nearest folder above it that exists (the write makes the
    missing ones, so a run refused later leaves none behind), or fail naming ``option``: permissions alone do not
    say whether a write will succeed (a read-only mount, a full disk, root's bypass)."""
    existing = next(p for p in [path, *path.parents] if os.path.lexists(p))
    if existing.is_symlink() and not existing.exists():
        raise CliError(f"{option}: cannot write to {path} ({existing} is a symbolic link to nothing)")
    if not existing.is_dir():
        raise CliError(f"{option}: cannot write to {path} ({existing} is a file, not a folder)")
    try:
        with tempfile.TemporaryFile(dir=existing):
            pass
    except OSError as error:
        raise CliError(f"{option}: cannot write to {path} ({error.strerror})") from None


def train(args: argparse.Namespace) -> int:
    out = Path(args.out)
    if out.is_dir() or args.out.endswith(("/", os.sep)) or out.name in ("", ".", ".."):
        raise CliError(f"--out: {args.out!r} is a directory; name the model's file, e.g. models/adverse_event.zip")
    if out.suffix not in ("", ".zip"):
        raise CliError(f"--out must end in .zip (or have no suffix, which gets .zip, as SB3's save), got {args.out}")
    out = out.with_suffix(".zip")
    check_writable(out, args.overwrite)
    check_log_dir(args.tensorboard_log)
    th.set_num_threads(1)
    grid = load_map(args.map)
    if marked_goal_of(grid, f"--map: {args.map}") is not None:
        raise CliError(
            f"--map: {args.map} marks a goal G; train learns the collision task, which has none: leave the G out "
            "(render --algo goal_seeker, bug_seeker or map_seeker flies to it)"
        )
    if args.beams > 1:
        # The cube lists one beam's events: a learner of several is audited by held-out flights instead.
        for given, option in ((args.thesis, "--thesis"), (args.stop_when_perfect, "--stop-when-perfect")):
            if given:
                raise CliError(f"{option}: applies to one beam (the cube's events); --beams {args.beams} has no cube")
        if args.eval_every is not None:
            raise CliError(
                f"--eval-every: --beams {args.beams} is audited by held-out flights every --eval-freq env steps"
            )
    world = {"movers": args.movers, "sensor_noise": args.sensor_noise, "beams": args.beams}
    try:
        env = envs.UavGridEnv(grid=grid, speed_control=True, **world)
    except ValueError as error:
        option = render_option(str(error))
        raise CliError(f"--map: {args.map}: {error}" if option == "--map" else f"{option}: {error}") from None
    hyperparams = dict(THESIS_HYPERPARAMS) if args.thesis else {}
    if args.eval_every is not None and args.events is None and not args.thesis:
        raise CliError("--eval-every: audits every N collision events with --events or --thesis; pass --eval-freq")
    if args.events is not None:
        hyperparams["max_collision_events"] = args.events
    events = hyperparams.get("max_collision_events")  # the thesis's 100 unless --events says otherwise
    timesteps = args.timesteps or (EVENTS_TIMESTEPS if events is not None else DEFAULT_TIMESTEPS)
    model = AdverseEventLearner(
        "LstmCollisionPolicy", env, seed=args.seed, tensorboard_log=args.tensorboard_log, **hyperparams
    )
    if args.beams > 1:
        audit = FlightEvalCallback(args.eval_freq, FLIGHT_AUDIT_MAPS, steps=FLIGHT_AUDIT_STEPS, env_kwargs=world)
        # The final flights' maps begin with the audits': checked on them before learning, not after it.
        try:
            flight_world = FlightEvalCallback(n_maps=EVALUATE_MAPS, env_kwargs=world).flight_env_kwargs(model)
        except ValueError as error:
            detail = str(error).removeprefix("env_kwargs: the held-out flights' maps: ")
            raise CliError(f"{render_option(detail)}: the held-out flights' random maps: {detail}") from None
        goal = f"{events} collision events (within {timesteps:,} env steps)" if events else f"{timesteps:,} env steps"
    elif events is not None:  # the thesis's protocol: an audit after every collision event
        audit = EventClassifierEvalCallback(eval_every=args.eval_every or 1, stop_when_perfect=args.stop_when_perfect)
        goal = f"{events} collision events (within {timesteps:,} env steps)"
    else:
        audit = EventClassifierEvalCallback(
            eval_every=None, eval_freq=args.eval_freq, stop_when_perfect=args.stop_when_perfect
        )
        goal = f"{timesteps:,} env steps"
    name = "AdverseEventLearner_thesis" if args.thesis else "AdverseEventLearner"
    described = [f"{args.movers} movers, sensor noise {args.sensor_noise}"] if args.movers or args.sensor_noise else []
    described += [f"{args.beams} beams"] if args.beams > 1 else []
    world_text = "".join(f"; {text}" for text in described)
    print(f"Learning {goal} on the {args.map} map (seed {args.seed}, {name} settings{world_text})", flush=True)
    start = time.perf_counter()
    model.learn(timesteps, callback=[audit, LearningProgressBar(audit, events)], tb_log_name=name)
    wall = time.perf_counter() - start
    try:
        model.save(out, overwrite=args.overwrite)
    except FileExistsError:
        raise CliError(
            f"--out: {out} was created by someone else while this run learned; it was not replaced", FAILURE
        ) from None
    except PermissionError:
        message = f"--out: {out} was made read-only while this run learned; it was not replaced"
        raise CliError(message, FAILURE) from None
    # The zip holds the world it learned in (training_world), which evaluate flies unless told otherwise; a
    # map's own movers count in there, and the random maps flown here have none of them.
    trained = model.training_world or {}
    differs = (trained.get("movers"), trained.get("sensor_noise")) != (args.movers, args.sensor_noise)
    again = f"sb3-adverse evaluate {out}"
    if differs:
        again += f" --movers {args.movers} --sensor-noise {args.sensor_noise}"
    if args.beams > 1:
        flights = evaluate_flights(model, EVALUATE_MAPS, steps=EVALUATE_STEPS, env_kwargs=flight_world)
        dynamic = args.movers or args.sensor_noise
        among = f"{args.movers} movers, sensor noise {args.sensor_noise}" if dynamic else "no movers, no noise"
        audit_rows = [
            ("cube audit", f"none: the cube holds one beam's events, and this model reads {args.beams} beams"),
            (
                f"flights on {EVALUATE_MAPS} unseen maps",
                f"{flights.steps} steps from random starts, random 25 x 25 maps, {among}",
            ),
            ("collisions per 1000 steps", f"{flights.collisions_per_1000_steps:.2f}"),
            ("forward fraction", f"{flights.forward_fraction:.3f}"),
            ("the same flights again", again),
        ]
    else:
        perfect = next((r for r in audit.history if r["misclassified"] == 0), None)
        final = evaluate_event_classifier(model)
        if perfect is None and final.misclassified == 0:  # perfect only at the end, after the last audit
            perfect = {
                "crashes": model.num_crashes,
                "timesteps": model.num_timesteps,
                "collision_events": model.num_collision_events,
            }
            when = " (the final audit)"
        else:
            when = ""
        audit_rows = [
            *cube_rows(final),
            (
                "first audit with 0 misclassified",
                f"after {perfect['crashes']} crashes, {perfect['timesteps']:,} env steps, "
                f"{perfect['collision_events']} collision events{when}"
                if perfect
                else "not reached",
            ),
            ("flights on unseen maps", again),
        ]
    ran_out = events is not None and model.num_collision_events < events and model.num_timesteps >= timesteps
    if events is not None:
        ending = f" (the budget of {timesteps:,} env steps ran out first)" if ran_out else ""
        learned = [("collision events learned", f"{model.num_collision_events} of {events}{ending}")]
    else:
        learned = [("collision events learned", model.num_collision_events)]
    print("\nResult")
    print_table(
        [
            *learned,
            ("env steps (movements)", model.num_timesteps),
            ("crashes while learning", model.num_crashes),
            ("memory: events / collisions", f"{len(model.memory)} / {model.memory.num_collisions}"),
            *audit_rows,
            ("wall time", f"{wall:.1f} s"),
            ("model", str(out)),
            ("TensorBoard", f"tensorboard --logdir {args.tensorboard_log}" if args.tensorboard_log else "off"),
        ]
    )
    if ran_out:  # the model is saved, but the run did not do what was asked
        raise CliError(
            f"--events: learned {model.num_collision_events} of {events} collision events before the budget of "
            f"{timesteps:,} env steps ran out (the model is saved); pass a larger --timesteps, or another --map",
            FAILURE,
        )
    return 0


#: ``--algo`` choices: the algorithm a saved zip was made by (SB3 zips do not say it reliably).
ALGOS = ("adverse", "goal_seeker", "bug_seeker", "map_seeker", "ppo", "a2c", "dqn", "qrdqn", "recurrent_ppo")

#: ``--algo`` choices whose MODEL is a learner flown by a rule-based agent (or alone).
LEARNER_AGENTS = ("adverse", "goal_seeker", "bug_seeker", "map_seeker")
#: The rule-based agents that fly a learner to a goal.
SEEKERS = ("goal_seeker", "bug_seeker", "map_seeker")


def load_model(path_text: str, algo: str, name: str = "MODEL") -> Any:
    """Load a saved model by ``algo``; any failure becomes one line that names the argument."""
    path = Path(path_text)
    if path.is_dir():
        raise CliError(f"{name}: {path_text} is a directory; name the saved model's zip file")
    if not path.exists() and not path.with_suffix(".zip").exists():
        raise CliError(f"{name}: {path_text} does not exist")
    if algo in LEARNER_AGENTS:
        cls = AdverseEventLearner
    else:
        import sb3_contrib
        import stable_baselines3

        cls = {
            "ppo": stable_baselines3.PPO,
            "a2c": stable_baselines3.A2C,
            "dqn": stable_baselines3.DQN,
            "qrdqn": sb3_contrib.QRDQN,
            "recurrent_ppo": sb3_contrib.RecurrentPPO,
        }[algo]
    try:
        return cls.load(path, device="cpu")
    except (ValueError, KeyError, TypeError, AttributeError, RuntimeError, zipfile.BadZipFile) as error:
        if str(error).startswith("path: "):  # the learner's load names the path and says why already
            raise CliError(f"{name}: {str(error).removeprefix('path: ')}") from None
        raise CliError(f"{name}: {path_text} is not a {cls.__name__} model ({error})") from None


def render(args: argparse.Namespace) -> int:
    from sb3_adverse.agents import BugSeeker, GoalSeeker
    from sb3_adverse.flights import fly
    from sb3_adverse.map_seeker import MapSeeker
    from sb3_adverse.plotting import FIGURE_FORMATS, flight_title, save_flight
    from sb3_adverse.shield import AdverseEventShield

    th.set_num_threads(1)
    out = Path(args.out)
    if out.suffix.lower() not in FIGURE_FORMATS:
        raise CliError(f"--out must end in one of {FIGURE_FORMATS}, got {args.out}")
    check_writable(out, args.overwrite)
    if args.side_tie is not None and args.algo != "bug_seeker":
        raise CliError(f"--side-tie: only --algo bug_seeker breaks a tie between sides, got --algo {args.algo}")
    model = load_model(args.model, args.algo)
    try:
        seekers = {
            "goal_seeker": GoalSeeker,
            # Only a given --side-tie is passed, so that BugSeeker's own default holds otherwise.
            "bug_seeker": lambda m: BugSeeker(m, **({"side_tie": args.side_tie} if args.side_tie else {})),
            "map_seeker": MapSeeker,
        }
        agent = seekers.get(args.algo, lambda m: m)(model)
    except ValueError as error:
        raise CliError(f"MODEL: {error}") from None
    if args.shield:
        learner = load_model(args.shield, "adverse", "--shield")
        try:
            agent = AdverseEventShield(agent, learner)
        except ValueError as error:
            raise CliError(f"--shield: {error}") from None

    space = model.observation_space
    goal: Any = None
    if args.goal:
        goal = "random" if args.goal == ["random"] else tuple(int(v) for v in args.goal)
    elif args.algo in SEEKERS:
        goal = "random"
    kwargs: dict[str, Any] = {"speed_control": has_speed_actions(model.action_space), "max_episode_steps": args.steps}
    if isinstance(model, AdverseEventLearner):
        kwargs.update(env_kwargs_for(model))
    elif space.shape[0] == 2:
        kwargs["observation"] = "reading"
    if args.map_seed is not None and args.map != "default":
        raise CliError(f"--map-seed: draws a random map, and --map {args.map} gives one: pass only one of them")
    if args.map_seed is not None:
        kwargs["map_seed"] = args.map_seed
    else:
        kwargs["grid"] = load_map(args.map)
        if marked_goal_of(kwargs["grid"], f"--map: {args.map}") is not None:
            if args.algo == "adverse":
                raise CliError(
                    f"--map: {args.map} marks a goal G, which the learner alone does not fly to: use --algo "
                    "goal_seeker, bug_seeker or map_seeker, or leave the G out"
                )
            if not args.goal:
                goal = None  # the map's own G, not a random one
    if args.start:
        kwargs["start"] = tuple(args.start)
    if isinstance(model, AdverseEventLearner) and args.beams is not None:
        model_beams = model.policy.beams
        if model_beams > 1 and args.beams != model_beams:
            raise CliError(f"--beams: MODEL reads {model_beams} beams; pass --beams {model_beams} or leave it out")
        if model_beams == 1 and args.beams > 1 and args.algo not in SEEKERS:
            raise CliError(
                f"--beams: MODEL reads 1 beam, and only {', '.join(SEEKERS)} fly a one-beam learner with more "
                f"(got --beams {args.beams} with --algo {args.algo})"
            )
    if args.beams is not None and args.beams != 1:
        kwargs["beams"] = args.beams
    if args.movers:
        kwargs["movers"] = args.movers
    if args.sensor_noise:
        kwargs["sensor_noise"] = args.sensor_noise
    if args.algo == "adverse" and goal is not None:
        raise CliError("--goal: the learner alone flies the collision task; use --algo goal_seeker to reach a goal")
    try:
        env = envs.UavGridEnv(goal=goal, **kwargs)
    except ValueError as error:
        raise CliError(f"{render_option(str(error))}: {error}") from None
    if args.algo not in LEARNER_AGENTS and space.shape != env.observation_space.shape:
        raise CliError(
            f"MODEL expects observations of shape {space.shape}, the env built from --map, --goal and --beams gives "
            f"{env.observation_space.shape}: {fitting_options(space.shape, kwargs)}"
        )
    flown = env.observation_space
    if args.algo not in LEARNER_AGENTS and not (
        isinstance(space, spaces.Box) and (flown.low >= space.low).all() and (flown.high <= space.high).all()
    ):
        # Same shape, other bounds: a model of another env (CartPole's 4 values) or of another sensor range.
        raise CliError(
            f"MODEL was trained on observations in {space}, and this env gives {flown}, beyond them: it was "
            "trained on another env (or another max_range)"
        )
    try:
        flight = fly(agent, env, seed=args.seed, deterministic=not args.stochastic)
    except ValueError as error:
        raise CliError(f"{render_option(str(error))}: {error}") from None
    side_tie = f" (side_tie={args.side_tie})" if args.side_tie else ""
    beams = env.config.beams
    title = f"{args.algo}{side_tie}{', ' + str(beams) + ' beams' if beams > 1 else ''}"
    title += " + shield" if args.shield else ""
    try:
        write_new(
            out,
            lambda tmp: save_flight(flight, tmp, title=flight_title(title, flight), fps=args.fps),
            args.overwrite,
            suffix=out.suffix,
        )
    except FileExistsError:
        raise CliError(
            f"--out: {out} was created by someone else while this run worked; it was not replaced", FAILURE
        ) from None
    except PermissionError:
        raise CliError(f"--out: {out} was made read-only while this run worked; it was not replaced", FAILURE) from None
    outcome = "reached the goal" if flight.success else ("collided" if flight.collisions else "flew on")
    print_table(
        [
            ("flight", f"{flight.steps} steps, {outcome}"),
            ("path length", f"{flight.path_length:.1f} cells"),
            ("goal", flight.goal if flight.goal is not None else "none"),
            ("collisions", len(flight.collisions)),
            ("shield interventions", len(flight.interventions) if args.shield else "no shield"),
            ("picture", str(out)),
        ]
    )
    return 0


def fitting_options(shape: tuple[int, ...], kwargs: dict[str, Any]) -> str:
    """Which ``--beams`` and ``--goal`` give an env of observations of ``shape`` (an SB3 model's zip does not
    say which env it learned on, only its spaces)."""
    fits = []
    for beams in (1, 3, 5, 7):
        for goal in (None, "random"):
            try:
                flown = envs.UavGridEnv(**{**kwargs, "beams": beams}, goal=goal).observation_space.shape
            except ValueError:
                continue
            if flown == shape:
                fits.append(f"--beams {beams}" + (" --goal random (or ROW COL)" if goal else " without --goal"))
    if not fits:
        return "no --beams and --goal fit it: it was trained on another env (or another window)"
    return "pass " + ", or ".join(fits)


def render_option(message: str) -> str:
    """The option behind an env's error in ``render``: the error names the env's argument."""
    options = (
        ("goal", "--goal"),
        ("start", "--start"),
        ("grid", "--map"),
        ("movers", "--movers"),
        ("sensor_noise", "--sensor-noise"),
        ("beams", "--beams"),
    )
    for argument, option in options:
        if message.startswith(argument):
            return option
    return "--map" if "grid" in message else "MODEL"


def evaluate(args: argparse.Namespace) -> int:
    th.set_num_threads(1)
    path = Path(args.model)
    model = load_model(args.model, "adverse")
    beams = model.policy.beams
    # The cube lists one beam's events; a learner of several beams is judged by its flights alone.
    audit = (
        cube_rows(evaluate_event_classifier(model))
        if beams == 1
        else [("cube audit", f"none: the cube holds one beam's events, and this model reads {beams} beams")]
    )
    world, source = flight_world(model, args.movers, args.sensor_noise)
    try:
        flights = evaluate_flights(
            model, args.maps, args.map_seed, steps=args.steps, seed=args.seed, env_kwargs=env_kwargs_for(model) | world
        )
    except ValueError as error:
        raise CliError(f"{render_option(str(error))}: {error}") from None
    speed = f" at speed {world['mover_speed']}" if world.get("mover_speed", 1) != 1 else ""
    print(f"{path}: {model.num_collision_events} collision events learned, memory {model.memory}")
    print_table(
        [
            *audit,
            (
                f"flights on {args.maps} unseen maps",
                f"{flights.steps} steps from random starts (map seeds from {args.map_seed}; "
                f"{world['movers']} movers{speed}, sensor noise {world['sensor_noise']}: {source})",
            ),
            ("collisions per 1000 steps", f"{flights.collisions_per_1000_steps:.2f}"),
            ("forward fraction", f"{flights.forward_fraction:.3f}"),
        ]
    )
    return 0


def flight_world(model: AdverseEventLearner, movers: int | None, sensor_noise: float | None):
    """The movers and sensor noise ``evaluate`` flies in: those given, else those the model learned among (saved
    in its zip since the model's ``training_world``; an older zip, or one of a model that learned on another
    env, flies a static world); returns them and a note of where they came from."""
    trained = getattr(model, "training_world", None) or {}
    default = {"movers": 0, "sensor_noise": 0.0} | trained
    given = {k: v for k, v in (("movers", movers), ("sensor_noise", sensor_noise)) if v is not None}
    world = default | given
    if not trained:
        source = "as given" if given else "a static world: the zip does not say which world the model learned in"
    elif world == default:
        source = "the world it learned in"
    else:
        source = "as given; it learned among {movers} movers, sensor noise {sensor_noise}".format(**trained)
    return world, source


def package_version() -> str:
    try:
        return version("sb3-adverse")
    except PackageNotFoundError:  # run from a source tree that was never installed
        return "unknown (not installed)"


class _GoalAction(argparse.Action):
    """``--goal ROW COL`` or ``--goal random``; anything else is the subcommand's usage error."""

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        if values != ["random"] and (len(values) != 2 or not all(v.lstrip("-").isdigit() for v in values)):
            parser.error(f"argument --goal: takes ROW COL (two integers) or 'random', got {' '.join(values)!r}")
        setattr(namespace, self.dest, values)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="sb3-adverse", description=__doc__, formatter_class=HelpFormatter)
    parser.add_argument("--version", action="version", version=f"%(prog)s {package_version()}")
    commands = parser.add_subparsers(dest="command", required=True, metavar="{train,evaluate,render}")
    seed = integer(0, 2**32 - 1)

    p = commands.add_parser(
        "train",
        help="learn on a map with cube audits (or held-out flights) as it goes, save the model",
        description="Learn on a map with cube audits (held-out flights with --beams > 1) as it goes, then save the "
        "model.",
        formatter_class=HelpFormatter,
    )
    p.add_argument(
        "--map",
        default="default",
        help="'default' (the embedded 25 x 25 map), an ASCII map file, or the name of a map of envs.GOAL_MAPS",
    )
    p.add_argument(
        "--timesteps",
        type=integer(1),
        help=f"env step budget (default {DEFAULT_TIMESTEPS:,}; {EVENTS_TIMESTEPS:,} when learning ends on events)",
    )
    p.add_argument(
        "--events",
        type=integer(1),
        help="end after this many collision events (s_max_iter; default: none, by --timesteps; --thesis: 100); "
        "exit status 1 if the budget runs out first",
    )
    p.add_argument("--seed", type=seed, default=0, help="seed of the learner, its classifier and the env")
    p.add_argument("--thesis", action="store_true", help="the thesis's exact settings instead of the defaults")
    p.add_argument(
        "--eval-freq", type=integer(1), default=2_000, help="cube audit (with --beams > 1, flights) every N env steps"
    )
    p.add_argument(
        "--eval-every",
        type=integer(1),
        default=None,
        help="with --events or --thesis: cube audit every N collision events (1 unless given)",
    )
    p.add_argument(
        "--stop-when-perfect",
        action="store_true",
        help="an oracle, for evaluation only: stop once the cube's true labels say nothing is misclassified",
    )
    p.add_argument(
        "--movers",
        type=integer(0),
        default=0,
        help="moving obstacles placed at random at each reset (the cube audits still score the static rule)",
    )
    p.add_argument("--sensor-noise", type=float, default=0.0, help="probability that a reading is off by one cell")
    p.add_argument(
        "--beams",
        type=int,
        choices=(1, 3, 5, 7),
        default=1,
        help="beams of the sensor, at 45 degree steps centred on the heading; with more than one there is no "
        "cube, and the audits are held-out flights every --eval-freq env steps",
    )
    p.add_argument("--out", default="models/adverse_event.zip", help="where to save the model (.zip)")
    p.add_argument("--overwrite", action="store_true", help="replace --out if it exists (never a read-only file)")
    p.add_argument("--tensorboard-log", default="runs", help="TensorBoard log directory ('' for none)")
    p.set_defaults(run=train)

    p = commands.add_parser(
        "evaluate",
        help="cube audit and flights on unseen maps of a saved model",
        description="Audit a saved model of one beam on all 24,000 events, and fly any saved model on unseen random "
        "maps.",
        formatter_class=HelpFormatter,
    )
    p.add_argument("model", help="path of a model zip saved by train")
    p.add_argument("--maps", type=integer(1), default=EVALUATE_MAPS, help="unseen random maps to fly on")
    p.add_argument("--map-seed", type=integer(0), default=10_000, help="seed of the first unseen map")
    p.add_argument("--steps", type=integer(1), default=EVALUATE_STEPS, help="steps per flight")
    p.add_argument("--seed", type=seed, default=0, help="seed of the random starts")
    p.add_argument(
        "--movers",
        type=integer(0),
        help="moving obstacles placed at random in the flights (default: as many as the model learned among)",
    )
    p.add_argument(
        "--sensor-noise",
        type=float,
        help="probability that a reading is off by one cell in the flights (default: the model's training noise)",
    )
    p.set_defaults(run=evaluate)

    p = commands.add_parser(
        "render",
        help="draw a flight of a saved model to PNG or GIF (path, heading, shield)",
        description="Draw a flight of a saved model to PNG or GIF (path, heading, shield interventions).",
        formatter_class=HelpFormatter,
    )
    p.add_argument("model", help="path of a saved model zip (see --algo)")
    p.add_argument(
        "--algo",
        choices=ALGOS,
        default="adverse",
        help="what MODEL is; goal_seeker, bug_seeker, map_seeker: MODEL is a learner",
    )
    p.add_argument(
        "--map",
        default="default",
        help="'default' (the embedded map), an ASCII map file, or the name of a map of envs.GOAL_MAPS (u_shape, ...)",
    )
    p.add_argument("--map-seed", type=integer(0), help="fly on a random map from this seed instead of --map")
    p.add_argument(
        "--goal",
        nargs="+",
        action=_GoalAction,
        metavar="ROW COL | random",
        help="fly to this cell, or a random one (default: none)",
    )
    p.add_argument(
        "--start", nargs=2, type=integer(0), metavar=("ROW", "COL"), help="the start cell (default: the map's)"
    )
    p.add_argument(
        "--beams",
        type=int,
        choices=(1, 3, 5, 7),
        help="beams of the env's sensor (default: the model's; bug_seeker and map_seeker fly a one-beam learner "
        "with more)",
    )
    p.add_argument(
        "--movers", type=integer(0), default=0, help="moving obstacles placed at random (besides the map's ^ > v <)"
    )
    p.add_argument("--sensor-noise", type=float, default=0.0, help="probability that a reading is off by one cell")
    p.add_argument("--shield", metavar="LEARNER", help="fly MODEL behind the shield of this learner zip")
    p.add_argument(
        "--side-tie",
        choices=SIDE_TIES,
        help="bug_seeker: turn toward the longer (default) or the shorter reading where two sides tie at a "
        "collision moment (BugSeeker's side_tie)",
    )
    p.add_argument("--steps", type=integer(1), default=300, help="most steps to fly")
    p.add_argument("--seed", type=seed, default=0, help="seed of the episode (random goal, the agent's sampling)")
    p.add_argument("--stochastic", action="store_true", help="sample actions instead of the greedy ones")
    p.add_argument("--fps", type=integer(1), default=8, help="frames per second of a GIF")
    p.add_argument("--out", default="flight.png", help="the picture: .png (still) or .gif (every step)")
    p.add_argument("--overwrite", action="store_true", help="replace --out if it exists (never a read-only file)")
    p.set_defaults(run=render)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "tensorboard_log", None) == "":
        args.tensorboard_log = None
    try:
        return args.run(args)
    except CliError as error:
        # One line, no traceback; the status says which kind (USAGE 2, FAILURE 1).
        print(f"sb3-adverse {args.command}: error: {error.message}", file=sys.stderr)
        raise
    except KeyboardInterrupt:
        message = "interrupted; --out was not written (an earlier file there is intact)"
        print(f"sb3-adverse {args.command}: {message}", file=sys.stderr)
        raise SystemExit(130) from None


if __name__ == "__main__":
    sys.exit(main())
