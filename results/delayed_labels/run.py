"""Tried, not kept: a collision one step after an (event, action) pair also counts against that pair.

    python results/delayed_labels/run.py SEED VARIANT CONFIG     # from the repository root

VARIANT: ``default`` (the learner as it is), ``inplace`` (a collision while rotating or changing speed in place
also counts against the pair flown the step before, in the same episode), ``mover`` (every collision the env
says a mover made does). CONFIG: ``b1``, ``b1_noise``, ``b3`` or ``b3_noise`` as in dynamic.py. The learner
trains for 50,000 steps on the map of SEED among 4 movers (dynamic.py's training), the propagation done by a
callback on the learner's own memory; it then flies 10 held-out maps from map seed 20,000 (not dynamic.py's
10,000, which score the reporting seeds). Run on tuning seeds only. Writes ``CONFIG_VARIANT_SEED.json`` here.
"""

import json
import sys
import time

import numpy as np
import torch as th

sys.path.insert(0, "benchmarks")
from common import MOVING_LEARNER, make_model  # noqa: E402
from stable_baselines3.common.callbacks import BaseCallback  # noqa: E402
from stable_baselines3.common.monitor import Monitor  # noqa: E402

import envs  # noqa: E402
from envs.config import FORWARD  # noqa: E402
from sb3_adverse.flights import evaluate_flights  # noqa: E402

seed, variant, config = int(sys.argv[1]), sys.argv[2], sys.argv[3]
th.set_num_threads(1)
kwargs = {
    "speed_control": True,
    "movers": 4,
    "beams": 1 if config.startswith("b1") else 3,
    "sensor_noise": 0.05 if config.endswith("noise") else 0.0,
}


class Delayed(BaseCallback):
    def __init__(self):
        super().__init__()
        self.prev = None
        self.propagated = 0

    def _on_step(self):
        loc = self.locals
        keys, actions, collided = loc["event_keys"], loc["actions"], loc["collided"]
        dones, infos = loc["dones"], loc["infos"]
        if variant != "default" and self.prev is not None:
            pkeys, pactions, pdones = self.prev
            mem = self.model.memory
            for i, hit in enumerate(collided):
                if not hit or pdones[i]:
                    continue
                if variant == "inplace" and actions[i] == FORWARD:
                    continue
                if variant == "mover" and infos[i].get("collision_cause") != "mover":
                    continue
                row = mem._index.get((pkeys[i], int(pactions[i])), -1)
                if row >= 0 and mem._collided[row] < mem._flown[row]:
                    mem._collided[row] += 1
                    mem.mixed_outcomes = True
                    self.propagated += 1
                    if pactions[i] != FORWARD and mem._collided[row] == 1:
                        self.model.policy.add_risky_action(int(pactions[i]))
        self.prev = (list(keys), np.array(actions).copy(), np.array(dones).copy())
        return True


start = time.perf_counter()
env = Monitor(envs.UavGridEnv(map_seed=seed, max_episode_steps=1000, **kwargs))
model = make_model("adverse", env, seed, MOVING_LEARNER, False)
cb = Delayed()
model.learn(50_000, callback=cb)
train_s = time.perf_counter() - start
out = {
    "seed": seed,
    "variant": variant,
    "config": config,
    "train_crashes": model.num_crashes,
    "propagated": cb.propagated,
    "train_s": train_s,
}
for name, map_seed in (("tuning_maps_20000", 20_000),):
    f = evaluate_flights(model, n_maps=10, map_seed=map_seed, steps=1000, seed=seed, env_kwargs=kwargs)
    out[name] = {"collisions_per_1000_steps": f.collisions_per_1000_steps, "forward_fraction": f.forward_fraction}
print(json.dumps(out))
with open(f"results/delayed_labels/{config}_{variant}_{seed}.json", "x") as fh:  # never replaced
    json.dump(out, fh)
