"""The paper's governor as a safety shield for a policy: a random agent in
``safetrack/Navigation-v0`` (swap in your own policy). Nothing is trained; the point is the
loop and that no step collides. Run: python examples/gym_shield.py
"""

import gymnasium
import numpy as np

import safetrack.gym  # noqa: F401  (registers safetrack/Navigation-v0)


def main(episodes: int = 3, seed: int = 0) -> None:
    env = gymnasium.make("safetrack/Navigation-v0", max_episode_steps=300)
    for episode in range(episodes):
        obs, info = env.reset(seed=seed + episode)
        total, steps, collisions, min_de = 0.0, 0, 0, np.inf
        done = False
        while not done:
            # A scripted policy: head for the goal, plus noise the shield has to catch.
            action = obs["goal"] / max(np.linalg.norm(obs["goal"]), 1e-9) * 0.6
            action = np.clip(action + env.np_random.normal(0.0, 0.4, 2), -1.0, 1.0)
            obs, reward, terminated, truncated, info = env.step(action.astype(np.float32))
            total += reward
            steps += 1
            collisions += info["collision"]
            min_de = min(min_de, info["delta_e"])
            done = terminated or truncated
        print(
            f"episode {episode}: {steps} steps, progress {total:.1f} m, reached {info['reached']}, "
            f"collisions {collisions}, least ΔE {min_de:.3g}"
        )
    env.close()


if __name__ == "__main__":
    main()
