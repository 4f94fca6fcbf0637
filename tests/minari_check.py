"""Checks an `rsvac export minari` dataset with the `minari` package itself
(tests/minari.rs): every transition of the source recording, to the bit.

    minari_check.py ROOT ID RECORDING.mcap EXPECTED.json

EXPECTED.json is what tests/minari.rs read from the recording with rsvac's
own reader: the recording's transitions (obs, action, reward, next_obs,
terminated, truncated, x_position, in_risky_region, exit_region, episode),
the action bound, the risky region, the Gymnasium id (null for the 2D
world) and whether the task has exit regions. Prints one line per check
that fails, and `ok N episodes, M steps` when none does.

Run by .tools/gym/bin/python, which scripts/setup installs (minari[arrow]).
"""

import hashlib
import json
import os
import sys

import numpy as np


def main():
    root, dataset_id, recording, expected = sys.argv[1:5]
    os.environ["MINARI_DATASETS_PATH"] = root
    import minari  # after the root is set

    with open(expected) as f:
        want = json.load(f)
    ds = minari.load_dataset(dataset_id)
    failures = []

    def check(ok, what):
        if not ok:
            failures.append(what)

    # Complete episodes of the recording, in order.
    steps = want["transitions"]
    episodes = []
    start = 0
    for i, t in enumerate(steps):
        if t["terminated"] or t["truncated"]:
            episodes.append(steps[start : i + 1])
            start = i + 1
    check(ds.total_episodes == len(episodes), f"total_episodes {ds.total_episodes} != {len(episodes)}")
    check(ds.total_steps == sum(map(len, episodes)), f"total_steps {ds.total_steps}")

    high = np.float32(want["action_high"])
    threshold, side = want["threshold"], want["side"]
    for k, (got, rows) in enumerate(zip(ds.iterate_episodes(), episodes)):
        n = len(rows)
        obs = np.array([rows[0]["obs"]] + [r["next_obs"] for r in rows], dtype=np.float64)
        act = np.array([r["action"] for r in rows], dtype=np.float32) * high
        rew = np.array([r["reward"] for r in rows], dtype=np.float64)
        term = np.array([r["terminated"] for r in rows])
        trunc = np.array([r["truncated"] for r in rows])
        x = np.array([rows[0]["obs"][0]] + [r["x_position"] for r in rows])
        x0 = rows[0]["obs"][0]
        at_reset = {
            "above": x0 > threshold,
            "below": x0 < threshold,
            "abs_at_least": abs(x0) >= threshold,
        }[side]
        inside = np.array([bool(at_reset)] + [r["in_risky_region"] for r in rows])
        where = f"episode {k} (recording episode {rows[0]['episode']})"
        check(got.id == k, f"{where}: id {got.id}")
        check(got.observations.shape == obs.shape, f"{where}: observations {got.observations.shape} != {obs.shape}")
        check(got.actions.shape == act.shape, f"{where}: actions {got.actions.shape} != {act.shape}")
        if failures:
            break
        # Bit for bit: the same float64 and float32 values, not close ones.
        check(got.observations.dtype == np.float64 and np.array_equal(got.observations.view(np.uint64), obs.view(np.uint64)), f"{where}: observations differ")
        check(got.actions.dtype == np.float32 and np.array_equal(got.actions.view(np.uint32), act.view(np.uint32)), f"{where}: actions differ")
        check(np.array_equal(np.asarray(got.rewards, dtype=np.float64).view(np.uint64), rew.view(np.uint64)), f"{where}: rewards differ")
        check(np.array_equal(got.terminations, term), f"{where}: terminations differ")
        check(np.array_equal(got.truncations, trunc), f"{where}: truncations differ")
        check(bool(got.terminations[-1] or got.truncations[-1]), f"{where}: does not end")
        check(not np.any(got.terminations[:-1] | got.truncations[:-1]), f"{where}: ends before its last step")
        check(np.array_equal(got.infos["x_position"].view(np.uint64), x.view(np.uint64)), f"{where}: infos x_position differ")
        check(np.array_equal(got.infos["in_risky_region"], inside), f"{where}: infos in_risky_region differ")
        if want["exits"]:
            exits = ["none"] + [r["exit_region"] for r in rows]
            check(list(got.infos["exit_region"]) == exits, f"{where}: infos exit_region differ")
        else:
            check("exit_region" not in got.infos, f"{where}: infos exit_region on a MuJoCo task")
        check(len(got.rewards) == n, f"{where}: {len(got.rewards)} steps, not {n}")
        if failures:
            break

    meta = ds.storage.metadata
    with open(recording, "rb") as f:
        sha = hashlib.sha256(f.read()).hexdigest()
    check(meta["rsvac"]["source_sha256"] == sha, "metadata: the source's sha256 is not the recording's")
    check(meta["rsvac"]["seed"] == want["seed"] and meta["rsvac"]["agent"] == want["agent"], "metadata: seed or agent")
    check(meta["minari_version"] == minari.__version__, f"metadata: minari_version {meta['minari_version']}")
    if want["gymnasium_id"] is None:
        check(ds.spec.env_spec is None, "an env spec for the 2D world")
        check(ds.observation_space.shape == (2,) and ds.action_space.shape == (2,), "the 2D world's spaces")
        report(failures, ds)
        return
    # The env spec is Gymnasium's own, and the dataset's spaces are its.
    import gymnasium as gym

    env = ds.recover_environment()
    check(env.spec.id == want["gymnasium_id"], f"env spec id {env.spec.id}")
    check(env.observation_space == ds.observation_space, f"observation space {env.observation_space} != {ds.observation_space}")
    check(env.action_space == ds.action_space, f"action space {env.action_space} != {ds.action_space}")
    plain = gym.make(want["gymnasium_id"], **env.spec.kwargs)
    check(plain.spec.entry_point == env.spec.entry_point, "entry point")
    check(plain.spec.reward_threshold == env.spec.reward_threshold, "reward threshold")

    report(failures, ds)


def report(failures, ds):
    for f in failures:
        print(f)
    if not failures:
        print(f"ok {ds.total_episodes} episodes, {ds.total_steps} steps")
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
