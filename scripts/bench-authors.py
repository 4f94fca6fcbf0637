#!/usr/bin/env python3
"""Times the authors' own rsVAC code per environment step, on this machine, so
that `rsvac bench` can be compared with it on the same CPU in the same session
(docs/performance.md, "Against the authors' code").

It imports the authors' modules from a checkout of their repository (nothing of
it is copied here) and runs their training step unchanged:

    git clone https://github.com/AlonsoGranados/rsVAC /tmp/rsvac-authors   # a723ffe
    python3 -m venv /tmp/tv
    /tmp/tv/bin/pip install torch numpy matplotlib "mujoco==3.17.0" "gymnasium[mujoco]==1.4.0"
    /tmp/tv/bin/python scripts/bench-authors.py --repo /tmp/rsvac-authors --task 2d
    /tmp/tv/bin/python scripts/bench-authors.py --repo /tmp/rsvac-authors --task half-cheetah

--task 2d: variationalDynamics/main.py's objects (at a723ffe main.py imports
the environment under its old name, MultiGoalEnv, which the script supplies), built as its main() builds
them with its default arguments (β = 100 is irrelevant to the cost), and the
body of its epoch loop: the prior's and the variational model's steps, one
environment step, one SAC update on 128 model rollouts. Their warm-up (10,000
random steps, 10,000 prior steps) is shortened to `--random` and `--pretrain`,
untimed; then `--warmup` steps untimed and `--steps` timed. Their evaluation
(20 episodes after every 1,000 steps) is timed apart and reported as its own
figure, so "training" is the same work rsvac's bench times and "with
evaluation" is their run end to end.

--task half-cheetah: variationalReward/TD3's agent (rsVAC on TD3: the reward
model's and the variational reward model's steps, then TD3's update on the
variational reward), with their main()'s sizes, on Gymnasium's HalfCheetah-v5
with x kept in the observation, and the body of their experiment loop (action
with exploration noise, environment step, buffer insert, one training step)
after `--random` uniform steps. Their evaluation every 10,000 steps is not
timed (rsvac's bench times none).

PyTorch keeps its default thread count (both cores here) unless --threads.
Each figure is the median of --repeat runs.
"""

import argparse
import os
import statistics
import sys
import time

import numpy as np
import torch


def task_2d(a):
    sys.path.insert(0, os.path.join(a.repo, "variationalDynamics"))
    sys.argv = [sys.argv[0]]
    import risk_environment  # the authors' variationalDynamics/risk_environment.py

    # At a723ffe main.py imports MultiGoalEnv, which the last commit renamed RiskyEnv.
    if not hasattr(risk_environment, "MultiGoalEnv"):
        risk_environment.MultiGoalEnv = risk_environment.RiskyEnv
    import main as m  # the authors' variationalDynamics/main.py

    args = m.readParser()
    args.init_exploration_steps = a.random
    env = m.MultiGoalEnv()
    device = torch.device("cpu")
    agent = m.SAC(env.observation_space.shape[0], env.action_space, args, device)
    risky = m.SAC(env.observation_space.shape[0], env.action_space, args, device)
    ds = int(np.prod(env.observation_space.shape))
    da = int(np.prod(env.action_space.shape))
    model = m.GaussianDynamicsModel(ds, da, device, args.pred_hidden_size)
    var = m.VariationalGaussianDynamicsModel(ds, da, device, args.pred_hidden_size)
    predict = m.VariationalGaussianPredictEnv(model, var, args.env_name)
    pool = m.ReplayMemory(args.replay_size)
    sampler = m.EnvSampler(env, max_path_length=args.max_path_length)

    m.exploration(args, sampler, pool, agent)
    for _ in range(a.pretrain):
        predict.model.optimize_model(pool)
    for q, p in zip(predict.var_model.gaussian_model.parameters(),
                    predict.model.gaussian_model.parameters()):
        q.data.copy_(p.data)

    def step():
        predict.model.optimize_model(pool)
        predict.var_model.optimize_model(pool, predict.model, risky.value, beta=args.beta)
        s, act, s2, r, done, _ = sampler.sample(risky)
        pool.push(s, act, r, s2, done)
        m.train_policy_repeats(args, pool, predict, risky, args.beta)

    for _ in range(a.warmup):
        step()
    train, evals = [], []
    for _ in range(a.repeat):
        t0 = time.perf_counter()
        for _ in range(a.steps):
            step()
        train.append((time.perf_counter() - t0) * 1e3 / a.steps)
        t0 = time.perf_counter()
        m.evaluation(args, sampler, risky)
        sampler.current_state = None
        evals.append((time.perf_counter() - t0) * 1e3)
    return train, evals


def task_half_cheetah(a):
    import gymnasium as gym

    sys.path.insert(0, os.path.join(a.repo, "variationalReward", "TD3"))
    import TD3  # the authors' variationalReward/TD3/TD3.py
    import utils  # the authors' variationalReward/TD3/utils.py

    env = gym.make("HalfCheetah-v5", exclude_current_positions_from_observation=False)
    ds = env.observation_space.shape[0]
    da = env.action_space.shape[0]
    high = float(env.action_space.high[0])
    # main()'s kwargs, save_dir unused while timing
    agent = TD3.TD3Agent(state_dim=ds, action_dim=da, net_width=256, max_action=high,
                         lr=3e-4, discount=0.99, tau=0.005, policy_noise=0.2,
                         noise_clip=0.5, policy_freq=2, save_dir=None)
    buf = utils.ReplayBuffer(ds, da)
    state, _ = env.reset(seed=0)
    t = 0

    def step(random):
        nonlocal state, t
        if random:
            action = env.action_space.sample()
        else:
            action = (agent.select_action(np.array(state))
                      + np.random.normal(0, high * 0.1, size=da)).clip(-high, high)
        s2, r, done, _, _ = env.step(action)
        buf.add(state, action, s2, r, done)
        agent.online_rewards.append(r)
        state = s2
        t += 1
        if not random:
            agent.train(buf, 256)
        if done or t % 500 == 0:
            state, _ = env.reset()

    for _ in range(a.random):
        step(True)
    for _ in range(a.warmup):
        step(False)
    train = []
    for _ in range(a.repeat):
        t0 = time.perf_counter()
        for _ in range(a.steps):
            step(False)
        train.append((time.perf_counter() - t0) * 1e3 / a.steps)
    return train, []


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--repo", required=True, help="a checkout of AlonsoGranados/rsVAC")
    p.add_argument("--task", choices=["2d", "half-cheetah"], default="2d")
    p.add_argument("--random", type=int, default=1000)
    p.add_argument("--pretrain", type=int, default=500)
    p.add_argument("--warmup", type=int, default=300)
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--threads", type=int, default=0, help="0: PyTorch's default")
    a = p.parse_args()
    if a.threads:
        torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    np.random.seed(0)
    run = task_2d if a.task == "2d" else task_half_cheetah
    train, evals = run(a)
    med = statistics.median(train)
    print(f"authors' code, {a.task}, torch {torch.__version__}, {torch.get_num_threads()} threads")
    print("training ms/step, each run:", " ".join(f"{x:.2f}" for x in train))
    print(f"training ms/step, median: {med:.2f}")
    if evals:
        ev = statistics.median(evals)
        print(f"one evaluation (20 episodes): {ev:.0f} ms, each run: "
              + " ".join(f"{x:.0f}" for x in evals))
        print(f"with evaluation after every 1,000 steps: {med + ev / 1000:.2f} ms/step")


if __name__ == "__main__":
    main()
