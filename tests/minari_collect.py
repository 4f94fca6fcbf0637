"""Builds a Minari dataset with Minari's own DataCollector (tests/minari.rs):
seeded random actions on Gymnasium's plain InvertedPendulum-v5, arrow
storage, under the datasets root given.

    minari_collect.py ROOT ID EPISODES

Run by .tools/gym/bin/python, which scripts/setup installs (minari[arrow,create]).
"""

import os
import sys


def main():
    root, dataset_id, episodes = sys.argv[1], sys.argv[2], int(sys.argv[3])
    os.environ["MINARI_DATASETS_PATH"] = root
    import gymnasium as gym
    import minari
    from minari import DataCollector

    env = DataCollector(gym.make("InvertedPendulum-v5"), data_format="arrow")
    env.action_space.seed(0)
    for k in range(episodes):
        env.reset(seed=k)
        while True:
            _, _, terminated, truncated, _ = env.step(env.action_space.sample())
            if terminated or truncated:
                break
    ds = env.create_dataset(
        dataset_id=dataset_id,
        algorithm_name="uniform random",
        author="rsvac tests",
        author_email="none",
        code_permalink="tests/minari_collect.py",
        description="random actions on InvertedPendulum-v5",
    )
    print(f"collected {ds.total_episodes} episodes, {ds.total_steps} steps")


if __name__ == "__main__":
    main()
