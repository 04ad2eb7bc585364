"""The cube audit (an evaluation tool: the static world's labels) of goal_seeker.py's learners among 4 movers,
learner seeds 0 and 1, with and without weight decay 1e-4: the same learners the seekers flew in
``results/weight_decay/goal_seeker_movers_7beams_tuning_*`` (``common.learn_goal_learner``, one thread).

Run from the repository root: ``python results/weight_decay/goal_seeker_learners_cube/cube_audit.py default``
(or ``wd1e-4``); each line printed is one learner, as in ``cube_audit.jsonl`` beside this file.
"""

import json
import sys
import time

import torch as th

sys.path.insert(0, "benchmarks")
from common import learn_goal_learner  # noqa: E402

from sb3_adverse.scoring import evaluate_event_classifier  # noqa: E402

th.set_num_threads(1)
setting = sys.argv[1]
hyperparams = {"policy_kwargs": {"optimizer_kwargs": {"weight_decay": 1e-4}}} if setting == "wd1e-4" else {}
for seed in (0, 1):
    start = time.perf_counter()
    model = learn_goal_learner(seed, 50_000, movers=4, hyperparams=hyperparams)
    cube = evaluate_event_classifier(model)
    record = {"setting": setting, "seed": seed, "crashes": model.num_crashes, "FN": cube.fn, "metrics": str(cube)}
    print(json.dumps(record | {"s": round(time.perf_counter() - start)}), flush=True)
