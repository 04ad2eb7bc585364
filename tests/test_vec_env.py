import copy
import pickle

import numpy as np
import pytest
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

from envs import UavGridEnv, UavGridVecEnv


def both(num_envs, seed, **kwargs):
    batched = UavGridVecEnv(num_envs, **kwargs)
    singles = DummyVecEnv([lambda: UavGridEnv(**kwargs) for _ in range(num_envs)])
    for vec in (batched, singles):
        vec.seed(seed)
    return batched, singles


def assert_infos_equal(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b):
        x, y = dict(x), dict(y)
        tx, ty = x.pop("terminal_observation", None), y.pop("terminal_observation", None)
        assert x == y
        assert (tx is None) == (ty is None)
        if tx is not None:
            assert np.array_equal(tx, ty)


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"speed_control": True, "max_episode_steps": 40},
        {"observation": "reading", "speed_control": True},
        {"randomize_map": True, "n_obstacles": 40, "max_episode_steps": 25},
        {"grid": "S....#\n..#...\n......", "max_range": 4, "collision_penalty": 3.0},
        {"movers": 4, "speed_control": True, "max_episode_steps": 40},
        {"sensor_noise": 0.3, "observation": "reading"},
        {"beams": 3, "speed_control": True},
        {"beams": 3, "observation": "reading", "movers": 2},
        {"movers": 3, "mover_speed": 2, "beams": 3, "sensor_noise": 0.2, "speed_control": True},
        {
            "movers": 4,
            "beams": 5,
            "sensor_noise": 0.1,
            "randomize_map": True,
            "n_obstacles": 40,
            "max_episode_steps": 25,
        },
        {"grid": "S...>.#\n..v....\n.^....<", "max_range": 4, "movers": 2, "sensor_noise": 0.2},
        # A mover next to the start hits the UAV at every episode's first step: the cause of a forward collision
        # there comes from what the start state read ahead of the map alone.
        {"grid": ".v....#\n.S.....", "max_range": 4, "sensor_noise": 0.2},
        # Episodes of 3 steps: each env goes through more than one block of mover placements (64 resets).
        {"grid": "S...>.#\n..v....\n.^....<", "movers": 2, "beams": 3, "sensor_noise": 0.2, "max_episode_steps": 3},
    ],
)
def test_identical_to_single_envs(kwargs):
    num_envs = 6
    batched, singles = both(num_envs, seed=11, **kwargs)
    assert batched.observation_space == singles.observation_space
    assert batched.action_space == singles.action_space
    assert np.array_equal(batched.reset(), singles.reset())
    assert_infos_equal(batched.reset_infos, singles.reset_infos)
    rng = np.random.default_rng(0)
    dones_seen = 0
    for _ in range(400):
        actions = rng.integers(0, batched.action_space.n, num_envs)
        obs_a, rew_a, done_a, info_a = batched.step(actions)
        obs_b, rew_b, done_b, info_b = singles.step(actions)
        assert np.array_equal(obs_a, obs_b) and obs_a.dtype == obs_b.dtype
        assert np.array_equal(rew_a, rew_b) and rew_a.dtype == rew_b.dtype
        assert np.array_equal(done_a, done_b)
        assert_infos_equal(info_a, info_b)
        assert_infos_equal(batched.reset_infos, singles.reset_infos)  # those of the auto-resets too
        assert batched.get_attr("movers") == singles.get_attr("movers")
        dones_seen += done_a.sum()
    assert dones_seen > 10
    assert all(np.array_equal(a, b) for a, b in zip(batched.get_attr("grid"), singles.get_attr("grid")))


def test_infos_read_by_index_then_whole_agree_with_the_single_envs():
    # An index builds one info, iteration and slices build the rest at once: both must give the single envs'
    # dicts, and an info read first must stay the object later reads return (a caller may have changed it).
    kwargs = {"movers": 3, "sensor_noise": 0.2, "speed_control": True, "max_episode_steps": 6}
    batched, singles = both(5, seed=4, **kwargs)
    batched.reset(), singles.reset()
    rng = np.random.default_rng(1)
    kinds_seen = set()
    for step in range(60):
        actions = rng.integers(0, batched.action_space.n, 5)
        dones, infos = batched.step(actions)[2:]
        expected = singles.step(actions)[3]
        first = [int(np.flatnonzero(dones)[0]) if dones.any() else step % 5, -1]
        read = [infos[i] for i in first]
        read[0]["read first"] = expected[first[0]]["read first"] = True
        assert_infos_equal([infos[-1]], [expected[-1]])
        assert infos[first[0]] is read[0] and infos[4] is read[1]
        whole = infos[1:4] if step % 2 else list(infos)
        expected_whole = expected[1:4] if step % 2 else expected
        assert_infos_equal(whole, expected_whole)
        assert list(infos)[first[0]]["read first"] and infos[1:3] == list(infos)[1:3]
        assert [list(info) for info in infos] == [list(info) for info in expected]  # the keys in the same order
        kinds_seen |= {"collision_cause" in info for info in infos} | {"terminal_observation" in i for i in infos}
    assert kinds_seen == {True, False}


def test_a_numpy_count_of_envs_is_an_int():
    vec = UavGridVecEnv(np.int64(2))
    assert type(vec.num_envs) is int and vec.reset().shape == (2, 4)


def test_infos_compare_and_concatenate_as_a_list():
    vec = UavGridVecEnv(2, speed_control=True)
    vec.reset()
    infos = vec.step(np.array([0, 3]))[3]
    as_list = [dict(info) for info in infos]
    assert infos == as_list and as_list == infos and not infos != as_list
    assert infos != as_list[:1] and infos != tuple(as_list)  # as a list: not equal to a tuple
    assert infos + [] == as_list and [{}] + infos == [{}, *as_list]
    with pytest.raises(TypeError):
        hash(infos)  # mutable, as a list


@pytest.mark.parametrize("copy_of", [copy.deepcopy, lambda vec: pickle.loads(pickle.dumps(vec))])
def test_a_copy_continues_identically_and_apart(copy_of):
    # The state's views (position, movers, windows...) must be views of the copy's own state: a copy that shared
    # them with the original, or held stale copies of them, would drift from it.
    vec = UavGridVecEnv(4, movers=3, sensor_noise=0.2, beams=3, speed_control=True, max_episode_steps=5)
    vec.seed(3)
    vec.reset()
    actions = np.random.default_rng(3).integers(0, vec.action_space.n, (80, 4))
    for batch in actions[:10]:
        vec.step(batch)
    clone = copy_of(vec)
    for batch in actions[10:]:
        a, b = vec.step(batch), clone.step(batch)
        assert np.array_equal(a[0], b[0]) and np.array_equal(a[2], b[2])
        assert_infos_equal(a[3], b[3])
        assert vec.get_attr("movers") == clone.get_attr("movers")
    clone.step(actions[0])
    assert not np.array_equal(vec._state, clone._state)  # stepping one left the other as it was


def test_options_apply_at_the_next_reset_only():
    batched, singles = both(3, seed=2, grid="S....#")
    for vec in (batched, singles):
        vec.set_options([{"speed": 2}, {"heading": 2}, {}])
    assert np.array_equal(batched.reset(), singles.reset())
    assert batched.reset()[0, -1] == 1


def test_options_among_movers_and_noise_agree_with_the_single_envs():
    # A start, heading or map of its own places an env's movers around another cell or senses another way;
    # the auto-resets after it go back to the map's start (with the new map's start states).
    kwargs = {"grid": "S......\n.......\n...#...\n.......", "movers": 2, "beams": 3, "sensor_noise": 0.2}
    batched, singles = both(4, seed=5, max_episode_steps=4, speed_control=True, **kwargs)
    options = [{"start": (2, 6)}, {"heading": 3, "speed": 2}, {"grid": "S.#....\n.......\n.....#.\n......."}, {}]
    rng = np.random.default_rng(5)
    for episode in range(2):  # options at the first reset only
        for vec in (batched, singles):
            if episode == 0:
                vec.set_options(options)
        assert np.array_equal(batched.reset(), singles.reset())
        assert_infos_equal(batched.reset_infos, singles.reset_infos)
        if episode == 0:
            assert batched.reset_infos[0]["position"] == (2, 6) and batched.reset_infos[1]["heading"] == 3
        for _ in range(30):
            actions = rng.integers(0, batched.action_space.n, 4)
            a, b = batched.step(actions), singles.step(actions)
            assert np.array_equal(a[0], b[0]) and np.array_equal(a[2], b[2])
            assert_infos_equal(a[3], b[3])
            assert_infos_equal(batched.reset_infos, singles.reset_infos)
            assert batched.get_attr("movers") == singles.get_attr("movers")


def test_sb3_algorithms_and_wrappers_run_on_it():
    vec = VecMonitor(UavGridVecEnv(4, speed_control=True, max_episode_steps=50))
    vec.seed(0)
    model = PPO("MlpPolicy", vec, n_steps=32, batch_size=64, n_epochs=1, seed=0)
    model.learn(256)
    assert len(model.ep_info_buffer) > 0


def test_bad_actions_and_sizes():
    vec = UavGridVecEnv(2)
    vec.reset()
    with pytest.raises(ValueError, match="action must be one of 0 forward, 1 left, 2 right"):
        vec.step(np.array([0, 3]))
    with pytest.raises(ValueError, match="actions must be 2 integers"):
        vec.step(np.array([0, 1, 2]))
    for bad in (np.array([True, False]), np.array([0.0, 1.5])):  # as the single env refuses them one by one
        with pytest.raises(ValueError, match=r"actions must be 2 integers in 0\.\.2, got array"):
            vec.step(bad)
    assert vec.step(np.array([0.0, 1.0]))[0].shape == (2, 4)  # integral floats are actions in both
    with pytest.raises(ValueError, match="num_envs"):
        UavGridVecEnv(0)
    with pytest.raises(AttributeError, match="no per-env attribute"):
        vec.get_attr("wind")


def test_images_are_the_single_envs_frames_pixel_for_pixel():
    kwargs = {"movers": 2, "speed_control": True}
    vec = UavGridVecEnv(2, render_mode="rgb_array", **kwargs)
    singles = DummyVecEnv([lambda: UavGridEnv(render_mode="rgb_array", **kwargs)] * 2)
    vec.seed(4)
    singles.seed(4)
    vec.reset()
    singles.reset()
    for actions in ([0, 0], [1, 3], [0, 0]):
        vec.step(np.array(actions))
        singles.step(np.array(actions))
        images, expected = vec.get_images(), singles.get_images()
        assert len(images) == 2 and images[0].shape == (400, 400, 3) and images[0].dtype == np.uint8
        for image, frame in zip(images, expected):
            assert np.array_equal(image, frame)
    assert not np.array_equal(images[0], images[1])  # two maps, two pictures


def test_the_batched_env_reseeded_repeats_its_episodes_as_the_single_envs_do():
    kwargs = {"movers": 3, "sensor_noise": 0.3, "speed_control": True}
    vec, single = UavGridVecEnv(3, **kwargs), DummyVecEnv([lambda: UavGridEnv(**kwargs)] * 3)
    actions = np.random.default_rng(0).integers(0, 5, (20, 3))

    def episodes(env):
        env.seed(11)
        steps = [env.reset().tolist()]
        steps += [env.step(a)[0].tolist() for a in actions]
        return steps

    first = episodes(vec)
    assert episodes(vec) == first  # the kept maps are drawn again from the reseeded RNGs
    assert episodes(single) == episodes(single) == first
