"""Steps per second of UavGrid-v0, single and batched, beside Gymnasium's CartPole on the same core.

    python benchmarks/env_throughput.py [--steps 200000] [--sizes 1 16 256 4096] [--out results/env_throughput.json]

Targets: the single env's step within 1.5x of CartPole's and the batched env >= 1M steps/s at N = 256 (issue
2), and >= 1M steps/s at N = 256 with 4 movers (issue 10); the dynamic rows (4 movers; 4 movers, 3 beams and
sensor noise 0.1) are timed at N = 256 (``--dynamic-sizes``). Each figure is the best of ``--repeats`` timed runs of
a pre-drawn random action sequence, so the action sampling is not timed; the batched env is stepped through
SB3's ``VecEnv.step``, once bare and once reading every info dict, as SB3's algorithms do every step (their
``_update_info_buffer`` reads each; the infos are built on first read, so a bare step builds none). It also
records the memory the batched env holds (``--memory-sizes``, 4 movers, 7 beams, sensor noise 0.05: the largest
state per env), as ``tracemalloc`` counts NumPy's and Python's allocations after construction, a reset and 100
steps, beside the peak. Results go to ``--out`` as JSON, with the machine they were measured on; an existing
file is kept unless ``--overwrite``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
import tracemalloc
from pathlib import Path

import gymnasium as gym
import numpy as np
from common import measured_on, pin_to_cpu, refuse_earlier_file, write_results_file

import envs
from envs.checks import integer

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("--steps", type=integer(1), default=200_000, help="steps per timed run of the single envs")
parser.add_argument(
    "--batched-steps", type=integer(1), default=2_000_000, help="env steps per batched run (<= 20k calls)"
)
parser.add_argument("--sizes", type=integer(1), nargs="+", default=[1, 16, 256, 4096], help="batch sizes N")
parser.add_argument(
    "--dynamic-sizes", type=integer(1), nargs="+", default=[256], help="batch sizes of the dynamic rows"
)
parser.add_argument(
    "--memory-sizes", type=integer(1), nargs="+", default=[256, 4096], help="batch sizes whose memory is recorded"
)
parser.add_argument("--repeats", type=integer(1), default=3, help="timed runs per figure; the best is kept")
parser.add_argument("--seed", type=integer(0), default=0)
parser.add_argument("--cpu", type=integer(-1), default=0, help="pin the process to this core (-1: do not pin)")
parser.add_argument("--out", type=Path, default=Path("results/env_throughput.json"))
parser.add_argument("--overwrite", action="store_true", help="replace --out if it exists")


def time_single(env: gym.Env, actions: np.ndarray, repeats: int) -> float:
    """Steps/s of ``env.unwrapped.step``, resetting on episode end."""
    raw = env.unwrapped
    best = 0.0
    for _ in range(repeats):
        raw.reset(seed=0)
        step, reset = raw.step, raw.reset
        start = time.perf_counter()
        for action in actions:
            _, _, terminated, truncated, _ = step(action)
            if terminated or truncated:
                reset()
        best = max(best, len(actions) / (time.perf_counter() - start))
    return best


#: The dynamic worlds timed besides the static one (UavGridEnv arguments).
DYNAMIC = {
    "4 movers": {"movers": 4},
    "4 movers, 3 beams, noise 0.1": {"movers": 4, "beams": 3, "sensor_noise": 0.1},
}


def time_batched(n: int, total_steps: int, repeats: int, seed: int, read_infos: bool = False, **env_kwargs) -> float:
    """Env steps/s of ``UavGridVecEnv.step``; with ``read_infos`` every info dict is also built and read."""
    vec = envs.UavGridVecEnv(n, speed_control=True, **env_kwargs)
    vec.seed(seed)
    vec.reset()
    calls = max(min(total_steps // n, 20_000), 10)  # small N: 20k calls are plenty
    actions = np.random.default_rng(seed).integers(0, vec.action_space.n, size=(calls, n))
    best = 0.0
    for _ in range(repeats):
        start = time.perf_counter()
        for batch in actions:
            infos = vec.step(batch)[3]
            if read_infos:
                for info in infos:
                    info["collision"]
        best = max(best, calls * n / (time.perf_counter() - start))
    return best


#: The world whose memory is recorded: every beam, movers and noise, so the most state per env.
MEMORY_WORLD = {"movers": 4, "beams": 7, "sensor_noise": 0.05}


def batched_megabytes(n: int, seed: int, **env_kwargs) -> tuple[float, float]:
    """Megabytes held by a batched env of ``n`` envs after a reset and 100 steps, and the peak on the way."""
    tracemalloc.start()
    try:
        vec = envs.UavGridVecEnv(n, speed_control=True, **env_kwargs)
        vec.seed(seed)
        vec.reset()
        actions = np.random.default_rng(seed).integers(0, vec.action_space.n, size=(100, n))
        for batch in actions:
            vec.step(batch)
        current, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return current / 1e6, peak / 1e6


def main() -> None:
    args = parser.parse_args()
    refuse_earlier_file(args.out, args.overwrite)
    pin_to_cpu(args.cpu)
    rng = np.random.default_rng(args.seed)
    uav = gym.make("UavGrid-v0", speed_control=True)
    cartpole = gym.make("CartPole-v1")
    uav_actions = [int(a) for a in rng.integers(0, 5, size=args.steps)]
    cart_actions = [int(a) for a in rng.integers(0, 2, size=args.steps)]
    results = {
        "machine": {"python": platform.python_version(), "numpy": np.__version__, "cpus": os.cpu_count()},
        "measured_on": measured_on(),
        "single_steps_per_s": {
            "UavGrid-v0": time_single(uav, uav_actions, args.repeats),
            "CartPole-v1": time_single(cartpole, cart_actions, args.repeats),
        },
        "pinned_cpu": args.cpu,
        "batched_steps_per_s": {},
        "batched_steps_per_s_reading_infos": {},
        "batched_dynamic_steps_per_s": {},
        "batched_dynamic_steps_per_s_reading_infos": {},
        "batched_megabytes": {},
    }
    single = results["single_steps_per_s"]
    ratio = single["CartPole-v1"] / single["UavGrid-v0"]
    results["uav_step_time_over_cartpole"] = ratio
    print(f"single env, env.unwrapped.step, best of {args.repeats} x {args.steps} steps:")
    for name, rate in single.items():
        print(f"  {name:12s} {rate:12,.0f} steps/s  ({1e6 / rate:.2f} us/step)")
    print(f"  UavGrid step time / CartPole step time = {ratio:.2f}  (target <= 1.5)")
    print(f"batched UavGridVecEnv.step, best of {args.repeats} x ~{args.batched_steps:,} env steps:")
    for n in args.sizes:
        rate = time_batched(n, args.batched_steps, args.repeats, args.seed)
        with_infos = time_batched(n, args.batched_steps, args.repeats, args.seed, read_infos=True)
        results["batched_steps_per_s"][str(n)] = rate
        results["batched_steps_per_s_reading_infos"][str(n)] = with_infos
        target = "  (target >= 1,000,000)" if n == 256 else ""
        print(f"  N = {n:5d} {rate:14,.0f} env steps/s{target};  reading every info: {with_infos:12,.0f}")
    print("batched UavGridVecEnv.step in the dynamic world:")
    for name, kwargs in DYNAMIC.items():
        for n in args.dynamic_sizes:
            rate = time_batched(n, args.batched_steps, args.repeats, args.seed, **kwargs)
            with_infos = time_batched(n, args.batched_steps, args.repeats, args.seed, read_infos=True, **kwargs)
            results["batched_dynamic_steps_per_s"][f"{name}, N = {n}"] = rate
            results["batched_dynamic_steps_per_s_reading_infos"][f"{name}, N = {n}"] = with_infos
            target = "  (target >= 1,000,000)" if n == 256 and name == "4 movers" else ""
            print(
                f"  {name:30s} N = {n:5d} {rate:14,.0f} env steps/s{target};  reading every info: {with_infos:12,.0f}"
            )
    print("memory of the batched env (tracemalloc, after a reset and 100 steps; peak):")
    world = ", ".join(f"{key}={value}" for key, value in MEMORY_WORLD.items())
    for n in args.memory_sizes:
        held, peak = batched_megabytes(n, args.seed, **MEMORY_WORLD)
        results["batched_megabytes"][f"{world}, N = {n}"] = {"held": held, "peak": peak}
        print(f"  {world}, N = {n:5d} {held:8.1f} MB held; peak {peak:8.1f} MB")
    write_results_file(args.out, json.dumps(results, indent=2) + "\n", args.overwrite)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
