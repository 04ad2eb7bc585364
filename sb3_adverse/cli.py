"""The ``sb3-adverse`` command."""

from __future__ import annotations

import argparse
import sys

import numpy as np

import envs


def fly(args: argparse.Namespace) -> int:
    """A random flight on the default map: what the sensor saw and how often the UAV crashed."""
    env = envs.UavGridEnv(grid=envs.DEFAULT_MAP, speed_control=True, render_mode="ansi")
    rng = np.random.default_rng(args.seed)
    obs, _ = env.reset(seed=args.seed)
    crashes = forward = 0
    for _ in range(args.steps):
        action = int(rng.integers(0, env.action_space.n))
        obs, _, terminated, truncated, info = env.step(action)
        forward += action == envs.FORWARD
        crashes += info["collision"]
        if terminated or truncated:
            obs, _ = env.reset()
    print(env.render())
    print(f"{args.steps} random steps: {crashes} collisions, {forward} forward moves, last observation {obs}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="sb3-adverse", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)
    fly_parser = commands.add_parser("fly", help="a random flight on the default map")
    fly_parser.add_argument("--steps", type=int, default=1000)
    fly_parser.add_argument("--seed", type=int, default=0)
    fly_parser.set_defaults(run=fly)
    args = parser.parse_args(argv)
    return args.run(args)


if __name__ == "__main__":
    sys.exit(main())
