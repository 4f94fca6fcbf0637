"""A third-party offline learner on an `rsvac export minari` dataset: d3rlpy's
TD3+BC (or CQL) trained for a few thousand steps on a risky InvertedPendulum
dataset, then evaluated on Gymnasium's InvertedPendulum-v5 with the dataset's
risky region (N(0, sigma^2) reward noise where x is in it, as recorded in the
dataset's metadata). Not in CI: d3rlpy pulls PyTorch, gigabytes
(docs/minari.md, "A third-party learner").

    python3 -m venv .tools/d3rlpy
    .tools/d3rlpy/bin/pip install d3rlpy==2.8.1 "minari[arrow]==0.5.3" pyarrow==26.0.1 \
        mujoco==3.17.0 pillow imageio
    target/release/rsvac export minari datasets/inverted-pendulum_td3_seed1.mcap --out recordings/minari
    MINARI_DATASETS_PATH=recordings/minari .tools/d3rlpy/bin/python scripts/d3rlpy-offline.py \
        rsvac/inverted-pendulum-td3-seed1-v0 [--algo td3+bc|cql] [--steps 3000] [--seed 0]
"""

import argparse
import time

import gymnasium as gym
import minari
import numpy as np


class Risky(gym.Wrapper):
    """The dataset's risky region on a Gymnasium environment: reward noise
    where x (the observation's first coordinate, as in rsvac's tasks) is in
    it, and the share of steps there."""

    def __init__(self, env, region, seed):
        super().__init__(env)
        self.side, self.threshold, self.std = region["side"], region["threshold"], region["noise_std"]
        self.rng = np.random.default_rng(seed)
        self.steps = self.inside = 0

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        x = obs[0]
        inside = x > self.threshold if self.side == "above" else x < self.threshold
        self.steps += 1
        self.inside += int(inside)
        if inside:
            reward += self.std * self.rng.standard_normal()
        return obs, reward, terminated, truncated, info


def main():
    p = argparse.ArgumentParser()
    p.add_argument("dataset_id")
    p.add_argument("--algo", choices=["td3+bc", "cql"], default="td3+bc")
    p.add_argument("--steps", type=int, default=3000)
    p.add_argument("--episodes", type=int, default=10, help="evaluation episodes")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()

    import d3rlpy

    ds = minari.load_dataset(args.dataset_id)
    meta = ds.storage.metadata
    print(f"dataset {args.dataset_id}: {ds.total_episodes} episodes, {ds.total_steps} steps, "
          f"source sha256 {meta['rsvac']['source_sha256'][:16]}, agent {meta['rsvac']['agent']}")
    obs, act, rew, term, tout = [], [], [], [], []
    for e in ds.iterate_episodes():
        obs.append(e.observations[:-1])
        act.append(e.actions)
        rew.append(e.rewards)
        term.append(e.terminations)
        tout.append(e.truncations)
    data = d3rlpy.dataset.MDPDataset(
        observations=np.concatenate(obs),
        actions=np.concatenate(act),
        rewards=np.concatenate(rew).astype(np.float32),
        terminals=np.concatenate(term).astype(np.float32),
        timeouts=np.concatenate(tout).astype(np.float32),
        action_space=d3rlpy.constants.ActionSpace.CONTINUOUS,
    )
    d3rlpy.seed(args.seed)
    if args.algo == "td3+bc":
        algo = d3rlpy.algos.TD3PlusBCConfig().create(device="cpu:0")
    else:
        algo = d3rlpy.algos.CQLConfig().create(device="cpu:0")
    t0 = time.time()
    algo.fit(data, n_steps=args.steps, n_steps_per_epoch=min(1000, args.steps),
             show_progress=False, save_interval=10**9,
             logger_adapter=d3rlpy.logging.NoopAdapterFactory())
    print(f"{args.algo}: {args.steps} gradient steps in {time.time() - t0:.0f} s")

    env = Risky(ds.recover_environment(), meta["rsvac"]["risky_region"], args.seed)
    returns = []
    for k in range(args.episodes):
        o, _ = env.reset(seed=args.seed + k)
        total, done = 0.0, False
        while not done:
            a = algo.predict(o[None].astype(np.float32))[0]
            o, r, terminated, truncated, _ = env.step(a)
            total += r
            done = terminated or truncated
        returns.append(total)
    print(f"evaluation, {args.episodes} episodes of {ds.spec.env_spec.id} with the region: "
          f"return {np.mean(returns):.1f} ± {np.std(returns):.1f}, "
          f"{100 * env.inside / max(env.steps, 1):.1f}% of steps in the risky region")


if __name__ == "__main__":
    main()
