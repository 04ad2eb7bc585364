"""MapSeeker's rules among movers, varied (tried 2026-12-18 on the AMD machine, none adopted).

    python results/mover_crashes_map_seeker/variants.py SEED [VARIANT ...]   # from the repository root

Trains goal_seeker.py's one-beam learner of SEED among 4 movers (``common.learn_goal_learner``, as
``mover_crashes.py --agent map_seeker`` does), then, per VARIANT (default: all), flies MapSeeker
(``common.map_seeker_settings``) on 1000 random-map goal episodes of 3 beams from ``reset(seed=100_000 + i)``,
goal_seeker's tuning episodes, with one rule changed, and prints a JSON line: success, crashes and the mean
steps of the successful episodes. The variants patch
``MapSeeker`` on the instance; nothing of them is in the package:

- ``base``: the package's MapSeeker;
- ``tie_forward``: keeping clear, fly forward (where the learner predicts it safe) also where as many tracks
  move into the UAV's cell as into the cell ahead;
- ``horizon2`` / ``horizon3``: keeping clear, count the tracks moving into either cell within 2 / 3 steps;
- ``no_cruise_slowing``: never slow down for the cruise (only where forward at the speed is predicted to collide);
- ``cap2``: cruise at most at speed 2; ``cap2_no_cruise_slowing``: both;
- ``no_speed_control``: ``MapSeeker(speed_control=False)`` (speed 1 throughout);
- ``clearance2`` / ``clearance8``: ``mover_clearance`` 2 / 8 instead of 4.
"""

import inspect
import json
import sys
import textwrap
import types
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path[:0] = [str(ROOT), str(ROOT / "benchmarks")]

import numpy as np  # noqa: E402
import torch as th  # noqa: E402
from common import learn_goal_learner, map_seeker_settings  # noqa: E402

import envs  # noqa: E402
import sb3_adverse.map_seeker as map_seeker  # noqa: E402
from envs.config import FORWARD  # noqa: E402
from envs.physics import HEADINGS  # noqa: E402
from sb3_adverse import MapSeeker  # noqa: E402

VARIANTS = (
    "base tie_forward horizon2 horizon3 no_cruise_slowing cap2 cap2_no_cruise_slowing no_speed_control "
    "clearance2 clearance8"
).split()


def patched_act(agent, replacements):
    source = textwrap.dedent(inspect.getsource(map_seeker.MapSeeker._act))
    for old, new in replacements:
        assert old in source, old
        source = source.replace(old, new)
    namespace = dict(vars(map_seeker))
    exec(source, namespace)
    agent._act = types.MethodType(namespace["_act"], agent)


def patched_keep_clear(agent, horizon=1, tie_forward=False):
    def keep_clear(memory, action, speed, safe_forward, wait):
        frame = memory.frame
        cells = np.stack([frame.position, frame.position + speed * HEADINGS[memory.heading(frame)]])
        stay = go = 0
        if len(frame.tracks):
            ahead = np.concatenate([frame.tracks[:, :2] + k * frame.tracks[:, 2:4] for k in range(1, horizon + 1)])
            stay, go = np.all(ahead[None] == cells[:, None], axis=-1).sum(axis=1)
        if action == FORWARD:
            return wait if go > stay else action
        return FORWARD if safe_forward and (stay > go or (tie_forward and stay == go and stay > 0)) else action

    agent._keep_clear = keep_clear


def fly(learner, variant, episodes=1000):
    settings = map_seeker_settings(4, 0.0)
    if variant == "no_speed_control":
        settings["speed_control"] = False
    if variant.startswith("clearance"):
        settings["mover_clearance"] = int(variant.removeprefix("clearance"))
    agent = MapSeeker(learner, **settings)
    slow = ("if speed > want and safe(speed - 1):", "if speed > want and safe(speed - 1) and not safe(speed):")
    cap = ("cruise = int(np.clip(distance // 2, 1, max_speed))", "cruise = int(np.clip(distance // 2, 1, 2))")
    patches = {"no_cruise_slowing": [slow], "cap2": [cap], "cap2_no_cruise_slowing": [cap, slow]}
    if variant in patches:
        patched_act(agent, patches[variant])
    if variant.startswith("horizon"):
        patched_keep_clear(agent, horizon=int(variant.removeprefix("horizon")))
    if variant == "tie_forward":
        patched_keep_clear(agent, tie_forward=True)
    env = envs.UavGridEnv(
        goal="random", randomize_map=True, speed_control=True, max_episode_steps=300, beams=3, movers=4
    )
    successes, crashes, steps = 0, 0, []
    for i in range(episodes):
        obs, _ = env.reset(seed=100_000 + i)
        state, start = None, np.ones(1, dtype=bool)
        for step in range(1, 301):
            action, state = agent.predict(obs[None], state=state, episode_start=start)
            obs, _, terminated, truncated, info = env.step(int(action[0]))
            start = np.zeros(1, dtype=bool)
            crashes += info["collision"]
            if terminated or truncated:
                if info.get("is_success", False):
                    successes += 1
                    steps.append(step)
                break
    return {
        "variant": variant,
        "episodes": episodes,
        "success": successes / episodes,
        "crashes": crashes,
        "mean_steps_to_goal": round(float(np.mean(steps)), 2),
    }


def main():
    seed, variants = int(sys.argv[1]), sys.argv[2:] or VARIANTS
    unknown = [v for v in variants if v not in VARIANTS]
    if unknown:
        raise SystemExit(f"VARIANT must be among {VARIANTS}, got {unknown}")
    th.set_num_threads(1)
    learner = learn_goal_learner(seed, 50_000, movers=4)
    for variant in variants:
        print(json.dumps({"seed": seed} | fly(learner, variant)), flush=True)


if __name__ == "__main__":
    main()
