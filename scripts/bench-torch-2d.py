#!/usr/bin/env python3
"""A plain PyTorch version of one rsvac training step on the 2D world, with the
default config's sizes and schedule, timed per step: the reference for
`rsvac bench` (docs/performance.md, "Training speed").

Not part of the test suite and not installed by scripts/setup (PyTorch is large):

    python3 -m venv /tmp/tv
    /tmp/tv/bin/pip install torch numpy
    /tmp/tv/bin/python scripts/bench-torch-2d.py --threads 1

The step does the work rsvac's does (src/agent/rsvac.rs, `train_step`), network
for network and product for product (43 products of 128 x 256 x 256 each), on
random batches (the environment and the buffers cost rsvac well under 1% of a
step and are left out here):

- rollouts: 128 states, the actor's sample, q_d's next state, q_r's reward
  (no gradients);
- SAC's update on a batch of 128 (Eqs. 16-17): the target from the actor and
  both target critics, the actor's step through both frozen critics (actor
  first, as rsvac's default), both critics' step, the Polyak step;
- V_psi's target (the mean action through both critics) and its step;
- the E-step on a real batch of 128: both priors' NLL step (Eq. 12), then q_r
  (Eq. 14) and q_d (Eq. 15, through p_r and V_psi, both frozen) in one step.

The actor's heading density is a plain Gaussian here (rsvac's wrapped normal
adds a few [128, 1] ops); everything else is the same shape of work. Networks:
2x256 ReLU MLPs, Adam 3e-4 (PyTorch's defaults otherwise), as rsvac's.
"""

import argparse
import math
import time

import torch
import torch.nn as nn

HALF_LN_2PI = 0.5 * math.log(2 * math.pi)


def mlp(inp, out, hidden=256):
    return nn.Sequential(
        nn.Linear(inp, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, out)
    )


def gaussian_head(h, d, lo, hi):
    mean, raw = h[:, :d], h[:, d:]
    # rsvac's tanh bound of log sigma into [lo, hi].
    log_std = lo + 0.5 * (hi - lo) * (torch.tanh(raw) + 1)
    return mean, log_std


def log_prob(x, mean, log_std):
    return (-0.5 * ((x - mean) / log_std.exp()) ** 2 - log_std - HALF_LN_2PI).sum(-1, keepdim=True)


def kl(mq, lq, mp, lp):
    return (lp - lq + (torch.exp(2 * lq) + (mq - mp) ** 2) / (2 * torch.exp(2 * lp)) - 0.5).sum(-1, keepdim=True)


class Step:
    def __init__(self, n=128, ds=2, beta=-3.0, gamma=0.9, alpha=0.2, tau=0.005, lr=3e-4):
        self.n, self.ds, self.beta, self.gamma, self.alpha, self.tau = n, ds, beta, gamma, alpha, tau
        da, g = 2, 1  # a heading (cos, sin) from one Gaussian angle
        self.da, self.g = da, g
        self.actor = mlp(ds, 2 * g)
        self.q1, self.q2 = mlp(ds + da, 1), mlp(ds + da, 1)
        self.q1_t, self.q2_t = mlp(ds + da, 1), mlp(ds + da, 1)
        self.q1_t.load_state_dict(self.q1.state_dict())
        self.q2_t.load_state_dict(self.q2.state_dict())
        self.v = mlp(ds, 1)
        r_in = 2 * ds + da + 1
        self.p_d, self.q_d = mlp(ds + da, 2 * ds), mlp(ds + da, 2 * ds)
        self.p_r, self.q_r = mlp(r_in, 2), mlp(r_in, 2)
        adam = lambda *nets: torch.optim.Adam([p for m in nets for p in m.parameters()], lr=lr)
        self.opt_actor = adam(self.actor)
        self.opt_critic = adam(self.q1, self.q2)
        self.opt_v = adam(self.v)
        self.opt_p = adam(self.p_d, self.p_r)
        self.opt_q = adam(self.q_d, self.q_r)

    def sample(self, obs, frozen):
        h = self.actor(obs)
        mean, log_std = gaussian_head(h, self.g, -5.0, 0.5)
        eps = torch.randn_like(mean)
        u = mean + log_std.exp() * eps
        lp = (-0.5 * eps**2 - log_std - HALF_LN_2PI).sum(-1, keepdim=True)
        a = torch.cat([u.cos(), u.sin()], 1)
        return (a.detach(), lp.detach()) if frozen else (a, lp)

    def batch(self):
        n, ds, da = self.n, self.ds, self.da
        th = torch.rand(n, 1) * 2 * math.pi
        return dict(
            obs=torch.randn(n, ds),
            action=torch.cat([th.cos(), th.sin()], 1),
            reward=torch.randn(n, 1),
            next_obs=torch.randn(n, ds),
            done=(torch.rand(n, 1) < 0.01).float(),
        )

    def rollouts(self):
        with torch.no_grad():
            obs = torch.randn(self.n, self.ds)
            a, _ = self.sample(obs, True)
            sa = torch.cat([obs, a], 1)
            mu, ls = gaussian_head(self.q_d(sa), self.ds, -2.5, 0.5)
            nxt = (obs + mu + ls.exp() * torch.randn_like(mu)).clamp(-8, 8)
            done = torch.zeros(self.n, 1)
            mr, lr_ = gaussian_head(self.q_r(torch.cat([obs, a, nxt, done], 1)), 1, -5.0, 1.0)
            return mr + lr_.exp() * torch.randn_like(mr)

    def sac(self, b):
        obs, act, rew, nxt, done = b["obs"], b["action"], b["reward"], b["next_obs"], b["done"]
        with torch.no_grad():
            a2, lp2 = self.sample(nxt, True)
            sa2 = torch.cat([nxt, a2], 1)
            q_next = torch.min(self.q1_t(sa2), self.q2_t(sa2)) - self.alpha * lp2
            y = (rew + self.gamma * (1 - done) * q_next).clamp(-100, 100)
        # Actor first (Eq. 17), through the frozen critics.
        a, lp = self.sample(obs, False)
        sa = torch.cat([obs, a], 1)
        for p in list(self.q1.parameters()) + list(self.q2.parameters()):
            p.requires_grad_(False)
        q_pi = torch.min(self.q1(sa), self.q2(sa))
        for p in list(self.q1.parameters()) + list(self.q2.parameters()):
            p.requires_grad_(True)
        actor_loss = (self.alpha * lp - q_pi).mean()
        self.opt_actor.zero_grad()
        actor_loss.backward()
        self.opt_actor.step()
        # Critics (Eq. 16).
        sa = torch.cat([obs, act], 1)
        critic_loss = ((self.q1(sa) - y) ** 2).mean() + ((self.q2(sa) - y) ** 2).mean()
        self.opt_critic.zero_grad()
        critic_loss.backward()
        self.opt_critic.step()
        with torch.no_grad():
            for t, s in ((self.q1_t, self.q1), (self.q2_t, self.q2)):
                for pt, ps in zip(t.parameters(), s.parameters()):
                    pt.mul_(1 - self.tau).add_(ps, alpha=self.tau)

    def value(self, obs):
        with torch.no_grad():
            mean, _ = gaussian_head(self.actor(obs), self.g, -5.0, 0.5)
            sa = torch.cat([obs, mean.cos(), mean.sin()], 1)
            target = torch.min(self.q1(sa), self.q2(sa))
        loss = ((self.v(obs) - target) ** 2).mean()
        self.opt_v.zero_grad()
        loss.backward()
        self.opt_v.step()

    def e_step(self, b):
        obs, act, rew, nxt, done = b["obs"], b["action"], b["reward"], b["next_obs"], b["done"]
        beta, ds = self.beta, self.ds
        sa = torch.cat([obs, act], 1)
        sas = torch.cat([obs, act, nxt, done], 1)
        # Priors, Eq. 12.
        mu_d, ls_d = gaussian_head(self.p_d(sa), ds, -2.5, 0.5)
        mu_r, ls_r = gaussian_head(self.p_r(sas), 1, -5.0, 1.0)
        nll = -log_prob(nxt - obs, mu_d, ls_d).mean() - log_prob(rew, mu_r, ls_r).mean()
        self.opt_p.zero_grad()
        nll.backward()
        self.opt_p.step()
        frozen = [self.p_d, self.p_r, self.v]
        for m in frozen:
            for p in m.parameters():
                p.requires_grad_(False)
        # q_r, Eq. 14 (the log-ratio's expectation as the closed-form KL).
        mq, lq = gaussian_head(self.q_r(sas), 1, -5.0, 1.0)
        mp, lp = gaussian_head(self.p_r(sas), 1, -5.0, 1.0)
        r = mq + lq.exp() * torch.randn_like(mq)
        loss_r = -(r / beta - kl(mq, lq, mp.detach(), lp.detach())).mean()
        # q_d, Eq. 15: through p_r's soft reward and V_psi at the sampled s'.
        mq, lq = gaussian_head(self.q_d(sa), ds, -2.5, 0.5)
        mp, lp = gaussian_head(self.p_d(sa), ds, -2.5, 0.5)
        s2 = (obs + mq + lq.exp() * torch.randn_like(mq)).clamp(-8, 8)
        alive = (s2.abs().max(1, keepdim=True).values < 7).float()
        mr, lr_ = gaussian_head(self.p_r(torch.cat([obs, act, s2, 1 - alive], 1)), 1, -5.0, 1.0)
        soft = mr / beta + torch.exp(2 * lr_) / (2 * beta * beta)
        future = self.v(s2) * alive * (self.gamma / beta)
        loss_d = -(soft + future - kl(mq, lq, mp.detach(), lp.detach())).mean()
        self.opt_q.zero_grad()
        (loss_d + loss_r).backward()
        self.opt_q.step()
        for m in frozen:
            for p in m.parameters():
                p.requires_grad_(True)

    def __call__(self):
        self.rollouts()
        model_batch = self.batch()
        self.sac(model_batch)
        self.value(model_batch["obs"])
        self.e_step(self.batch())


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--warmup", type=int, default=300)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    step = Step()
    for _ in range(args.warmup):
        step()
    runs = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        for _ in range(args.steps):
            step()
        runs.append((time.perf_counter() - t0) / args.steps * 1e3)
    runs_s = ", ".join(f"{r:.2f}" for r in runs)
    print(
        f"torch {torch.__version__}, {args.threads} thread(s): "
        f"{sorted(runs)[len(runs) // 2]:.2f} ms/step (median of {args.repeat}; runs {runs_s})"
    )


if __name__ == "__main__":
    main()
