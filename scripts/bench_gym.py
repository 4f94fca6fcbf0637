"""Steps per second of Gymnasium's MuJoCo environments, as `rsvac bench-env`
times rsvac's: uniformly random float32 actions, a reset at every episode end,
through gymnasium.make (the wrappers a user gets), median of --repeat runs.
Run by .tools/gym/bin/python (scripts/setup); scripts/bench-envs runs both."""

import argparse
import statistics
import time

import gymnasium as gym
import numpy as np

IDS = {
    "inverted-pendulum": ("InvertedPendulum-v5", {}),
    "half-cheetah": ("HalfCheetah-v5", {"exclude_current_positions_from_observation": False}),
    "swimmer": ("Swimmer-v5", {"exclude_current_positions_from_observation": False}),
    "ant": ("Ant-v5", {"exclude_current_positions_from_observation": False}),
}


def once(name, steps):
    gym_id, kwargs = IDS[name]
    env = gym.make(gym_id, **kwargs)
    rng = np.random.default_rng(0)
    low, high = env.action_space.low, env.action_space.high
    env.reset(seed=0)
    start = time.perf_counter()
    for _ in range(steps):
        a = rng.uniform(low, high).astype(np.float32)
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - start)


def main():
    p = argparse.ArgumentParser()
    p.add_argument("envs", nargs="*", default=sorted(IDS))
    p.add_argument("--steps", type=int, default=20000)
    p.add_argument("--repeat", type=int, default=3)
    a = p.parse_args()
    print(f"gymnasium {gym.__version__}: {a.steps} random steps per environment, median of {a.repeat}")
    for name in a.envs:
        rate = statistics.median(once(name, a.steps) for _ in range(a.repeat))
        print(f"  {name:<18} {rate:>10.0f} steps/s")


if __name__ == "__main__":
    main()
