import numpy as np
import pytest
import torch as th

# The classifier is tiny: one thread is many times faster than several contending for two cores.
th.set_num_threads(1)


@pytest.fixture(scope="session", autouse=True)
def sb3_log_dir(tmp_path_factory: pytest.TempPathFactory):
    """SB3's ``learn`` without ``tensorboard_log`` makes a log folder, ``$SB3_LOGDIR`` or else a new
    ``SB3-<date>`` folder in the system's temporary directory: hundreds of them a test run. With ``$SB3_LOGDIR``
    every ``learn`` reuses one folder, here under pytest's own temporary directory (which it prunes), and
    subprocesses inherit it."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("SB3_LOGDIR", str(tmp_path_factory.mktemp("sb3_logs")))
        yield


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


class ConstantAgent:
    """Takes one action everywhere, with SB3's ``predict``."""

    def __init__(self, action: int) -> None:
        self.action = action

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return np.full(len(obs), self.action), state


@pytest.fixture
def constant_agent() -> type[ConstantAgent]:
    """Agents that take one action everywhere: ``constant_agent(action)``."""
    return ConstantAgent


def replay_matches(make_agent, env, seed: int, max_steps: int = 300) -> None:
    """Fly ``make_agent()`` one episode of ``env``, then replay the episode's observations to a new
    ``make_agent()`` with no env at all: it must return the same action at every step."""
    observations, actions, state = [], [], None
    agent = make_agent()
    obs, _ = env.reset(seed=seed)
    for _ in range(max_steps):
        action, state = agent.predict(obs[None], state)
        observations.append(obs.copy())
        actions.append(int(action[0]))
        obs, _, terminated, truncated, _ = env.step(int(action[0]))
        if terminated or truncated:
            break
    replay, state = make_agent(), None
    for step, (o, a) in enumerate(zip(observations, actions)):
        action, state = replay.predict(o[None], state)
        assert int(action[0]) == a, f"the replay's action differs at step {step}"


@pytest.fixture
def assert_replays():
    """``assert_replays(make_agent, env, seed)``: an agent flies from its observations alone
    (:func:`replay_matches`)."""
    return replay_matches


@pytest.fixture(scope="session")
def trained_learner():
    """Project defaults, seed 0, 10 collision events (4,000 env steps): its classifier is right on all 24,000
    events."""
    import envs
    from sb3_adverse import AdverseEventLearner, evaluate_event_classifier

    env = envs.UavGridEnv(grid=envs.DEFAULT_MAP, speed_control=True)
    model = AdverseEventLearner("LstmCollisionPolicy", env, seed=0, max_collision_events=10).learn(100_000)
    assert evaluate_event_classifier(model).misclassified == 0  # the precondition of the tests that use it
    return model


def _benchmark_module(script):
    """A benchmark script imported as a module (from its folder, as the scripts import one another)."""
    import importlib
    import sys

    sys.path.insert(0, str(script.parent))
    try:
        return importlib.import_module(script.stem)
    finally:
        sys.path.remove(str(script.parent))


@pytest.fixture
def benchmark_module():
    """``benchmark_module(script)``: a benchmark script (its path) imported as a module (:func:`_benchmark_module`)."""
    return _benchmark_module


@pytest.fixture
def assert_claimed():
    """``assert_claimed(out, script)``: every entry the script's run left in ``out`` is in its ``EARLIER``, so an
    earlier run's results are refused without ``--overwrite`` and moved aside (not rewritten in place) with it."""

    def check(out, script) -> None:
        earlier = set(_benchmark_module(script).EARLIER)
        left = sorted(entry.name for entry in out.iterdir())
        assert [name for name in left if name not in earlier] == [], f"{script.name} writes entries not in EARLIER"

    return check


def reached_among_movers(stats, episodes: int) -> None:
    """Each of ``stats``'s ``episodes`` flights (``fly_to_goals(keep_flights=True)``) reached its goal without a
    collision, among movers that moved, and the stats count what the flights show. (Not their step counts: the
    trained learner's last bits, and so a flight's detours, can differ on another CPU.)"""
    assert stats.episodes == len(stats.flights) == episodes and stats.successes == episodes
    assert stats.arrivals == [True] * episodes and stats.crashes == 0
    for flight, n in zip(stats.flights, stats.steps):
        assert flight.success and not flight.truncated and flight.collisions == [] and len(flight.positions) == n + 1
        assert flight.positions[-1] == flight.goal and flight.movers[0] != flight.movers[-1]


@pytest.fixture
def assert_reached_among_movers():
    """``assert_reached_among_movers(stats, episodes)``: :func:`reached_among_movers`."""
    return reached_among_movers


@pytest.fixture
def tensorboard_tags():
    """``tensorboard_tags(directory)``: the scalar tags of every TensorBoard run under ``directory``."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    def tags(directory) -> set[str]:
        found = set()
        for events in directory.rglob("events.out.tfevents.*"):
            accumulator = EventAccumulator(str(events))
            accumulator.Reload()
            found |= set(accumulator.Tags()["scalars"])
        return found

    return tags


def saved_before(new_zip, old_zip, *keys: str) -> dict:
    """Write ``old_zip``: ``new_zip`` as a model saved before it kept ``keys`` (its data without them); returns
    the values dropped."""
    import json
    import zipfile

    dropped = {}
    with zipfile.ZipFile(new_zip) as new, zipfile.ZipFile(old_zip, "w") as old:
        for item in new.infolist():
            content = new.read(item)
            if item.filename == "data":
                data = json.loads(content)
                dropped = {key: data.pop(key) for key in keys}
                content = json.dumps(data).encode()
            old.writestr(item, content)
    return dropped


@pytest.fixture
def zip_saved_before():
    """``zip_saved_before(new_zip, old_zip, *keys)``: a model's zip as saved before it kept ``keys``
    (:func:`saved_before`)."""
    return saved_before
