"""Environment steps per second through the Python API: edirl's Hopper-v5 against gymnasium's own MuJoCo
Hopper-v5 in the same process, random actions (drawn beforehand), resets included.

    python python/bench/bench_envs.py [--steps 20000] [--repeats 3] [--num-envs 8]

Prints a Markdown table (median of the repeats, and the range). Needs gymnasium[mujoco] with mujoco==3.17.0
(the package's own dependency) for the gymnasium rows.
"""

import argparse
import os
import platform
import statistics
import time

import gymnasium as gym
import numpy as np

import edirl  # registers edirl/...


def run_single(env, actions):
    env.reset(seed=0)
    t0 = time.perf_counter()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    return len(actions) / (time.perf_counter() - t0)


def run_task_env(env, actions):
    env.reset(0)
    t0 = time.perf_counter()
    seed = 0
    for a in actions:
        _, _, term, _, _ = env.step(a)
        if term:
            seed += 1
            env.reset(seed)
    return len(actions) / (time.perf_counter() - t0)


def run_vector(env, actions):
    env.reset(seed=0)
    t0 = time.perf_counter()
    for a in actions:
        env.step(a)
    return actions.shape[0] * actions.shape[1] / (time.perf_counter() - t0)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=20000, help="environment steps per single-env measurement")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--num-envs", type=int, default=8)
    args = p.parse_args()
    if args.steps < 1 or args.repeats < 1 or args.num_envs < 1:
        p.error("--steps, --repeats and --num-envs must be positive")
    rng = np.random.default_rng(0)
    single = rng.uniform(-1, 1, (args.steps, 3)).astype(np.float32)
    n = args.num_envs
    batched = rng.uniform(-1, 1, (max(1, args.steps // n), n, 3)).astype(np.float32)

    cases = [
        ("gymnasium Hopper-v5, gymnasium.make", lambda: run_single(gym.make("Hopper-v5"), single)),
        ("edirl/Hopper-v5, gymnasium.make", lambda: run_single(gym.make("edirl/Hopper-v5"), single)),
        ("gymnasium Hopper-v5, unwrapped", lambda: run_single(gym.make("Hopper-v5").unwrapped, single)),
        ("edirl/Hopper-v5, unwrapped", lambda: run_single(gym.make("edirl/Hopper-v5").unwrapped, single)),
        ("edirl.TaskEnv (no gymnasium)", lambda: run_task_env(edirl.TaskEnv("hopper"), single)),
        (f"gymnasium Hopper-v5, SyncVectorEnv x{n}",
         lambda: run_vector(gym.make_vec("Hopper-v5", num_envs=n, vectorization_mode="sync"), batched)),
        (f"edirl/Hopper-v5, make_vec x{n}, serial",
         lambda: run_vector(gym.make_vec("edirl/Hopper-v5", num_envs=n, parallel=False), batched)),
        (f"edirl/Hopper-v5, make_vec x{n}, rayon",
         lambda: run_vector(gym.make_vec("edirl/Hopper-v5", num_envs=n), batched)),
    ]
    results = {name: [] for name, _ in cases}
    for _ in range(args.repeats):  # interleaved, so that load changes hit every case alike
        for name, fn in cases:
            results[name].append(fn())
    import mujoco

    print(f"python {platform.python_version()}, gymnasium {gym.__version__}, mujoco {mujoco.__version__}, "
          f"{os.cpu_count()} CPUs, {args.steps} steps x {args.repeats} repeats")
    base = statistics.median(results[cases[0][0]])
    print("| environment | steps/s (median) | range | vs gymnasium.make |")
    print("|---|---|---|---|")
    for name, _ in cases:
        r = results[name]
        med = statistics.median(r)
        print(f"| {name} | {med:,.0f} | {min(r):,.0f}-{max(r):,.0f} | {med / base:.2f}x |")


if __name__ == "__main__":
    main()
