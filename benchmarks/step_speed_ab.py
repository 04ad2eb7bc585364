"""The batched env's step speed in two checkouts, timed interleaved on one core.

    python benchmarks/step_speed_ab.py --roots ../old-checkout . [--movers 4] [--num-envs 256] [--rounds 3]

Arguments are at the top. On a machine whose speed drifts between runs (this project's 2-core VM drifts by a
third from minute to minute), one run of ``env_throughput.py`` per checkout cannot tell a change's gain from
the drift. Alternating short timed runs of the two can. Each round runs each checkout in a process of its own
(so that each imports its own ``envs``), pinned to ``--cpu``. A process makes ``--runs`` timed runs of ``--steps``
batched steps of seeded random actions, after one untimed run; with ``--read-infos`` it also reads every info dict
of every step, as SB3's algorithms do. The script prints, per checkout and round, the
best and the median rate (env steps/s), and writes every run's rate to ``--out`` as JSON (kept unless
``--overwrite``).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("--roots", type=Path, nargs="+", required=True, help="checkouts whose envs/ to time")
parser.add_argument("--num-envs", type=int, default=256, help="N, the batched env's size")
parser.add_argument("--movers", type=int, default=4, help="UavGridEnv(movers=...)")
parser.add_argument("--beams", type=int, default=1, help="UavGridEnv(beams=...)")
parser.add_argument("--sensor-noise", type=float, default=0.0, help="UavGridEnv(sensor_noise=...)")
parser.add_argument("--steps", type=int, default=400, help="batched steps per timed run")
parser.add_argument("--runs", type=int, default=40, help="timed runs per process")
parser.add_argument("--rounds", type=int, default=3, help="times each checkout is run, alternating")
parser.add_argument("--read-infos", action="store_true", help="read every info dict each step, as SB3's algorithms do")
parser.add_argument("--seed", type=int, default=0)
parser.add_argument("--cpu", type=int, default=0, help="pin every process to this core (-1: do not pin)")
parser.add_argument("--out", type=Path, default=Path("results/step_speed_ab.json"))
parser.add_argument("--overwrite", action="store_true", help="replace --out if it exists")
parser.add_argument("--worker", type=Path, help=argparse.SUPPRESS)  # one checkout's timing, in its own process


def time_runs(args: argparse.Namespace) -> list[float]:
    """Env steps/s of each timed run of the checkout ``args.worker`` (imported first on the path)."""
    sys.path.insert(0, str(args.worker.resolve()))
    import numpy as np

    import envs

    if not Path(envs.__file__).resolve().is_relative_to(args.worker.resolve()):
        raise SystemExit(f"--roots: {args.worker} has no envs package of its own (imported {envs.__file__})")
    kwargs = {"movers": args.movers, "beams": args.beams, "sensor_noise": args.sensor_noise}
    vec = envs.UavGridVecEnv(args.num_envs, speed_control=True, **kwargs)
    vec.seed(args.seed)
    vec.reset()
    actions = np.random.default_rng(args.seed).integers(0, vec.action_space.n, size=(args.steps, args.num_envs))
    rates = []
    for run in range(args.runs + 1):
        start = time.perf_counter()
        for batch in actions:
            infos = vec.step(batch)[3]
            if args.read_infos:  # as SB3's _update_info_buffer does every step
                for info in infos:
                    info.get("episode")
        if run:  # the first run warms up
            rates.append(args.steps * args.num_envs / (time.perf_counter() - start))
    return rates


def main() -> None:
    args = parser.parse_args()
    if args.worker is not None:
        if args.cpu >= 0 and hasattr(os, "sched_setaffinity"):
            os.sched_setaffinity(0, {args.cpu})  # a core the parent checked
        print(json.dumps(time_runs(args)))
        return
    from common import measured_on, pin_to_cpu, refuse_earlier_file, write_results_file

    pin_to_cpu(args.cpu)

    refuse_earlier_file(args.out, args.overwrite)
    for root in args.roots:
        if not (root / "envs" / "vec_env.py").is_file():
            raise SystemExit(f"--roots: {root} is not a checkout of this project (no envs/vec_env.py)")
    passed = [a for a in sys.argv[1:] if a != "--overwrite"]
    rates: dict[str, list[list[float]]] = {str(root): [] for root in args.roots}
    world = f"{args.movers} movers, {args.beams} beams, noise {args.sensor_noise}"
    print(f"N = {args.num_envs}, {world}{', reading every info' if args.read_infos else ''}: best / median")
    for round_ in range(args.rounds):
        for root in args.roots:
            command = [sys.executable, __file__, *passed, "--worker", str(root)]
            result = subprocess.run(command, capture_output=True, text=True)
            if result.returncode != 0:  # the worker's own error, not a CalledProcessError that hides it
                lines = result.stderr.strip().splitlines() or [f"exit status {result.returncode}"]
                raise SystemExit(f"the timing of {root} failed: {lines[-1]}")
            runs = sorted(json.loads(result.stdout))
            rates[str(root)].append(runs)
            print(
                f"  round {round_ + 1}  {str(root):30s} {runs[-1]:12,.0f} / {runs[len(runs) // 2]:12,.0f} env steps/s"
            )
    settings = {key: value for key, value in vars(args).items() if key not in ("worker", "overwrite")}
    record = {"settings": {**settings, "roots": [str(r) for r in args.roots], "out": str(args.out)}, "rates": rates}
    record["measured_on"] = measured_on()
    write_results_file(args.out, json.dumps(record, indent=1) + "\n", args.overwrite)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
