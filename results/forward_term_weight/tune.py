"""The forward_term_weight tuning runs (README, "forward_term_weight"): dynamic.py's learner in its b3 world
(4 movers, speed control, 3 beams, map_seed=SEED, 50,000 env steps) with the weight given, then its held-out
flights (10 maps x 1000 steps), and how many of the 1,350 one-beam windows whose latest reading is at or below
the speed its forward term alone calls safe (an evaluation read of the classifier; nothing reaches the learner).

    python results/forward_term_weight/tune.py SEED WEIGHT   # from the repository root; prints one JSON line
"""

import itertools
import json
import sys
import time

import numpy as np
import torch as th

sys.path.insert(0, "benchmarks")
from common import MOVING_LEARNER, make_model  # noqa: E402
from stable_baselines3.common.monitor import Monitor  # noqa: E402

import envs  # noqa: E402
from sb3_adverse.flights import evaluate_flights  # noqa: E402

th.set_num_threads(1)
seed, weight = int(sys.argv[1]), float(sys.argv[2])
kwargs = {"speed_control": True, "movers": 4, "beams": 3, "sensor_noise": 0.0}
env = Monitor(envs.UavGridEnv(map_seed=seed, max_episode_steps=1000, **kwargs))
start = time.time()
model = make_model("adverse", env, seed, {**MOVING_LEARNER, "forward_term_weight": weight}, False)
model.learn(50_000)
train_s = time.time() - start
flights = evaluate_flights(model, n_maps=10, steps=1000, seed=seed, env_kwargs=kwargs)
term = model.policy.numpy_classifier(forward_term=True)
windows = np.array([[*w, s] for w in itertools.product(range(1, 16), repeat=3) for s in (1, 2, 3) if w[-1] <= s])
record = {
    "seed": seed,
    "lam": weight,
    "beams": 3,
    "window": 3,
    "crashes": model.num_crashes,
    "events": model.num_collision_events,
    "coll": flights.collisions_per_1000_steps,
    "fwd_frac": flights.forward_fraction,
    "term_misses": int((term(windows) < 0.5).sum()),
    "of": len(windows),
    "train_s": round(train_s),
}
print(json.dumps(record), flush=True)
