import numpy as np
import pytest

from envs import UavGridEnv, collides, event_space


def test_thesis_cube_size_and_collisions():
    events, labels = event_space()
    assert events.shape == (24_000, 4) and events.dtype == np.int64
    assert labels.sum() == 2_400
    assert len(np.unique(events, axis=0)) == 24_000
    assert events[:, :3].min() == 1 and events[:, :3].max() == 20
    assert set(np.unique(events[:, 3])) == {1, 2, 3}


@pytest.mark.parametrize("max_range,max_speed,window", [(5, 2, 2), (7, 3, 1), (4, 4, 3)])
def test_cube_size_for_other_settings(max_range, max_speed, window):
    events, labels = event_space(max_range, max_speed, window)
    assert events.shape == (max_range**window * max_speed, window + 1)


def corridor_for(reading: int, max_range: int) -> str:
    """A one-row map: start at the left, the first wall `reading` cells ahead (none when reading == max_range)."""
    width = max_range + 2
    row = ["."] * width
    row[0] = "S"
    if reading < max_range:
        row[reading] = "#"
    return "".join(row)


@pytest.mark.parametrize("max_range,max_speed,window", [(20, 3, 3), (5, 2, 2), (7, 3, 1), (6, 4, 3)])
def test_cube_labels_are_what_a_forward_move_does(max_range, max_speed, window):
    """Each (newest reading, speed) of the cube is flown in the env: the label must be the env's outcome, and
    ``envs.collides`` the same rule."""
    events, labels = event_space(max_range, max_speed, window)
    kwargs = {"max_range": max_range, "max_speed": max_speed, "window": window, "start_heading": 2}
    for reading in range(1, max_range + 1):
        for speed in range(1, max_speed + 1):
            env = UavGridEnv(grid=corridor_for(reading, max_range), **kwargs)
            obs, info = env.reset(options={"speed": speed})
            assert info["distance"] == reading and obs[window - 1 : window + 1].tolist() == [reading, speed]
            _, _, terminated, _, info = env.step(0)
            rows = (events[:, window - 1] == reading) & (events[:, window] == speed)
            assert rows.sum() == max_range ** (window - 1)
            assert (labels[rows] == info["collision"]).all()
            assert terminated == info["collision"] == collides(reading, speed)


def test_bad_arguments():
    with pytest.raises(ValueError, match="max_range"):
        event_space(0, 3, 3)
