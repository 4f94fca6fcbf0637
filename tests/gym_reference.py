"""Reference traces of Gymnasium's MuJoCo environments (tests/mujoco.rs).

Runs Gymnasium's own v5 environment (with the x-position in the observation,
as rsvac's) on seeded random float32 actions, drawn from 1.25x the action box
so that MuJoCo's ctrl clamping and the unclipped control cost are exercised,
resetting after every termination, and prints one JSON document: for each
episode the initial qpos/qvel/observation, and for each step the action,
observation, reward, terminated, truncated and info's x_position.

`--kick V` starts every even-numbered episode with V added to qvel[2] (for
Ant: an upward launch that ends the episode above healthy z), so a trace
passes through terminations in environments that rarely end by chance.

Run by .tools/gym/bin/python, which scripts/setup installs.
"""

import argparse
import json

import gymnasium as gym
import numpy as np

IDS = {
    "inverted-pendulum": ("InvertedPendulum-v5", {}),
    "half-cheetah": ("HalfCheetah-v5", {"exclude_current_positions_from_observation": False}),
    "swimmer": ("Swimmer-v5", {"exclude_current_positions_from_observation": False}),
    "ant": ("Ant-v5", {"exclude_current_positions_from_observation": False}),
}


def main():
    p = argparse.ArgumentParser()
    p.add_argument("env", choices=sorted(IDS))
    p.add_argument("--steps", type=int, default=500)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--kick", type=float, default=0.0)
    args = p.parse_args()

    gym_id, kwargs = IDS[args.env]
    env = gym.make(gym_id, **kwargs)
    raw = env.unwrapped
    rng = np.random.default_rng(args.seed)
    low, high = env.action_space.low, env.action_space.high

    episodes = []

    def start(obs):
        if args.kick and len(episodes) % 2 == 0:
            qvel = raw.data.qvel.copy()
            qvel[2] += args.kick
            raw.set_state(raw.data.qpos.copy(), qvel)
            obs = raw._get_obs()
        episodes.append(
            {
                "qpos": raw.data.qpos.tolist(),
                "qvel": raw.data.qvel.tolist(),
                "obs": obs.tolist(),
                "steps": [],
            }
        )

    obs, _ = env.reset(seed=args.seed)
    start(obs)
    for _ in range(args.steps):
        action = rng.uniform(1.25 * low, 1.25 * high).astype(np.float32)
        obs, reward, terminated, truncated, info = env.step(action)
        episodes[-1]["steps"].append(
            {
                "action": action.tolist(),
                "obs": obs.tolist(),
                "reward": float(reward),
                "terminated": bool(terminated),
                "truncated": bool(truncated),
                "x_position": float(info["x_position"]) if "x_position" in info else None,
            }
        )
        if terminated or truncated:
            obs, _ = env.reset()
            start(obs)
    print(json.dumps({"env": gym_id, "gymnasium": gym.__version__, "episodes": episodes}))


if __name__ == "__main__":
    main()
