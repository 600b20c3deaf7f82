"""Train a PPO policy (stable-baselines3, on the CPU) behind the safety shield, and count
collisions while it learns and when it is evaluated: the shield keeps every step safe whatever
the policy does, so even the untrained one never touches an obstacle.

    pip install -e ".[gym]" torch==2.13.0 stable-baselines3
    python examples/train_ppo.py --steps 4000

(torch==2.13.0 is a CPU build this machine keeps on disk; a plain `pip install torch` pulls a
CUDA build of several GB.) Prints what it measured; nothing here is asserted.
"""

from __future__ import annotations

import argparse
import time

import gymnasium
import numpy as np

import safetrack.gym  # noqa: F401  (registers safetrack/Navigation-v0)


class SafetyCounter(gymnasium.Wrapper):
    """Counts the shield's collisions and least true clearance over every step."""

    def __init__(self, env: gymnasium.Env) -> None:
        super().__init__(env)
        self.collisions, self.steps, self.least = 0, 0, np.inf

    def step(self, action):  # type: ignore[no-untyped-def]
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.collisions += int(info["collision"])
        self.steps += 1
        self.least = min(self.least, float(info["true_clearance"]))
        return obs, reward, terminated, truncated, info


def evaluate(model, episodes: int, seed: int) -> tuple[float, int, int]:  # type: ignore[no-untyped-def]
    env = SafetyCounter(gymnasium.make("safetrack/Navigation-v0", max_episode_steps=300))
    reached, progress = 0, 0.0
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed + episode)
        done = False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, info = env.step(action)
            progress += reward
            done = terminated or truncated
        reached += int(info["reached"])
    return progress / episodes, reached, env.collisions


def main() -> None:
    from stable_baselines3 import PPO

    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=4000, help="agent steps of training")
    ap.add_argument("--episodes", type=int, default=5, help="evaluation episodes")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    train = SafetyCounter(gymnasium.make("safetrack/Navigation-v0", max_episode_steps=300))
    model = PPO("MultiInputPolicy", train, n_steps=512, batch_size=64, seed=args.seed, verbose=0)
    before = evaluate(model, args.episodes, 1000)
    start = time.perf_counter()
    model.learn(total_timesteps=args.steps)
    wall = time.perf_counter() - start
    after = evaluate(model, args.episodes, 1000)
    print(
        f"training: {train.steps} agent steps in {wall:.0f} s ({train.steps / wall:.0f} steps/s), "
        f"{train.collisions} collisions, least true clearance {train.least:.3f} m"
    )
    for name, (progress, reached, collisions) in (("untrained", before), ("trained", after)):
        print(
            f"{name}: mean progress {progress:.2f} m per episode, {reached}/{args.episodes} "
            f"reached, {collisions} collisions"
        )


if __name__ == "__main__":
    main()
