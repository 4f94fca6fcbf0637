#!/usr/bin/env python3
"""A plain PyTorch TD3 of rsvac's sizes, shaped as CleanRL's single-file TD3,
timed per environment step with training: the reference for
`rsvac bench --env ENV --agent td3` (docs/performance.md, "Training speed").

Not part of the test suite and not installed by scripts/setup (PyTorch is large):

    python3 -m venv /tmp/tv
    /tmp/tv/bin/pip install torch numpy "mujoco==3.17.0" "gymnasium[mujoco]==1.4.0"
    /tmp/tv/bin/python scripts/bench-torch-td3.py --env HalfCheetah-v5 --threads 1

Sizes and schedule as rsvac's `[td3]` defaults: 2x256 ReLU actor and twin
critics, Adam 3e-4, batch 256, gamma 0.99, tau 0.005, policy delay 2, target
noise 0.2 clipped at 0.5, exploration N(0, 0.1^2) on the normalised action.
It runs `--warmup` training steps untimed (after `--random` uniform steps
that fill the buffer), then times `--steps` steps: one environment step, one
buffer insert and one TD3 update each, the same work rsvac's bench times.
"""

import argparse
import time

import gymnasium as gym
import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F


def mlp(inp, out, hidden=256):
    return nn.Sequential(
        nn.Linear(inp, hidden), nn.ReLU(),
        nn.Linear(hidden, hidden), nn.ReLU(),
        nn.Linear(hidden, out),
    )


class Critic(nn.Module):
    def __init__(self, ds, da):
        super().__init__()
        self.q = mlp(ds + da, 1)

    def forward(self, s, a):
        return self.q(torch.cat([s, a], 1))


class Actor(nn.Module):
    def __init__(self, ds, da):
        super().__init__()
        self.pi = mlp(ds, da)

    def forward(self, s):
        return torch.tanh(self.pi(s))


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--env", default="HalfCheetah-v5")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--random", type=int, default=1000)
    p.add_argument("--warmup", type=int, default=300)
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--seed", type=int, default=1)
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(a.seed)
    rng = np.random.default_rng(a.seed)
    # rsvac's observations keep the x-position (docs/mujoco.md).
    keep_x = {} if "InvertedPendulum" in a.env else {"exclude_current_positions_from_observation": False}
    env = gym.make(a.env, **keep_x)
    ds, da = env.observation_space.shape[0], env.action_space.shape[0]
    high = env.action_space.high
    actor, actor_t = Actor(ds, da), Actor(ds, da)
    q1, q2, q1_t, q2_t = Critic(ds, da), Critic(ds, da), Critic(ds, da), Critic(ds, da)
    for t, s in [(actor_t, actor), (q1_t, q1), (q2_t, q2)]:
        t.load_state_dict(s.state_dict())
    opt_q = torch.optim.Adam(list(q1.parameters()) + list(q2.parameters()), lr=3e-4)
    opt_pi = torch.optim.Adam(actor.parameters(), lr=3e-4)
    n = a.random + a.warmup + a.steps
    buf = {
        "s": np.zeros((n, ds), np.float32), "a": np.zeros((n, da), np.float32),
        "r": np.zeros((n, 1), np.float32), "s2": np.zeros((n, ds), np.float32),
        "d": np.zeros((n, 1), np.float32),
    }
    size, updates = 0, 0
    obs, _ = env.reset(seed=a.seed)

    def update():
        nonlocal updates
        idx = rng.integers(0, size, 256)
        s, act, r, s2, d = (torch.as_tensor(buf[k][idx]) for k in ("s", "a", "r", "s2", "d"))
        with torch.no_grad():
            noise = (torch.randn_like(act) * 0.2).clamp(-0.5, 0.5)
            a2 = (actor_t(s2) + noise).clamp(-1.0, 1.0)
            y = r + 0.99 * (1.0 - d) * torch.min(q1_t(s2, a2), q2_t(s2, a2))
        loss = F.mse_loss(q1(s, act), y) + F.mse_loss(q2(s, act), y)
        opt_q.zero_grad()
        loss.backward()
        opt_q.step()
        updates += 1
        if updates % 2 == 0:
            pi_loss = -q1(s, actor(s)).mean()
            opt_pi.zero_grad()
            pi_loss.backward()
            opt_pi.step()
            with torch.no_grad():
                for t, m in [(actor_t, actor), (q1_t, q1), (q2_t, q2)]:
                    for pt, pm in zip(t.parameters(), m.parameters()):
                        pt.mul_(0.995).add_(pm, alpha=0.005)

    t0 = None
    for step in range(n):
        if step == a.random + a.warmup:
            t0 = time.perf_counter()
        if step < a.random:
            act = rng.uniform(-1.0, 1.0, da).astype(np.float32)
        else:
            with torch.no_grad():
                act = actor(torch.as_tensor(obs, dtype=torch.float32)[None])[0].numpy()
            act = (act + rng.normal(0.0, 0.1, da)).clip(-1.0, 1.0).astype(np.float32)
        obs2, r, term, trunc, _ = env.step(act * high)
        buf["s"][size], buf["a"][size], buf["r"][size] = obs, act, r
        buf["s2"][size], buf["d"][size] = obs2, float(term)
        size += 1
        obs = obs2
        if term or trunc:
            obs, _ = env.reset()
        if step >= a.random:
            update()
    dt = time.perf_counter() - t0
    print(f"{a.env}: torch {torch.__version__}, {a.threads} thread(s): "
          f"{1e3 * dt / a.steps:.2f} ms per training step ({a.steps} steps)")


if __name__ == "__main__":
    main()
