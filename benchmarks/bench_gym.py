"""The Gymnasium shield's speed: agent steps per second on one core, the moving governor and
the paper's governor side by side, a seeded random policy over whole episodes (each agent step
is ``action_repeat`` = 10 control periods of 0.01 s), median of 3 rounds of 4 episodes.
``--stepped`` adds each layer with its periods stepped one at a time (``compiled_periods``
False: the same episodes, the Python loop), for the ratio in the same run.

Run: python benchmarks/bench_gym.py [--methods moving-governor,pbf] [--stepped]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from safetrack.gym import NavigationEnv


def episodes(method: str, seeds: range, compiled: bool = True) -> tuple[int, float, int]:
    """Agent steps, wall seconds and collisions of one episode per seed."""
    env = NavigationEnv(method=method, compiled_periods=compiled)
    policy = np.random.default_rng(0)
    steps, collisions, wall = 0, 0, 0.0
    for seed in seeds:
        env.reset(seed=seed)
        done = False
        t0 = time.perf_counter()
        while not done and steps < 100_000:
            _, _, terminated, truncated, info = env.step(policy.uniform(-1.0, 1.0, 2))
            steps += 1
            collisions += bool(info["collision"])
            done = terminated or truncated
        wall += time.perf_counter() - t0
    return steps, wall, collisions


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--methods", default="moving-governor,pbf")
    parser.add_argument("--stepped", action="store_true", help="also step periods one by one")
    args = parser.parse_args()
    variants = [(m, True) for m in args.methods.split(",")]
    if args.stepped:
        variants += [(m, False) for m in args.methods.split(",")]
    for method, compiled in variants:
        episodes(method, range(1), compiled)  # compile and warm up
        rates, total_collisions = [], 0
        for round_ in range(3):
            seeds = range(4 * round_, 4 * round_ + 4)
            steps, wall, collisions = episodes(method, seeds, compiled)
            rates.append(steps / wall)
            total_collisions += collisions
        name = method if compiled else f"{method}, stepped one period at a time"
        print(
            f"{name}: {statistics.median(rates):.0f} agent steps/s "
            f"({total_collisions} collisions over 12 episodes)",
            flush=True,
        )


if __name__ == "__main__":
    main()
