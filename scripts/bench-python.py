#!/usr/bin/env python3
"""The Python vector environment's control steps/s with both cameras rendered and handed to
numpy, beside what `s2s-bench env` measures for the Rust pool. One JSON line per configuration.

Usage: ~/.cache/seed2scale/test-venv/bin/python scripts/bench-python.py [--size 96] [--steps 300]
"""
import argparse
import json
import time

import gymnasium
import numpy as np

import seed2scale

parser = argparse.ArgumentParser()
parser.add_argument("--size", type=int, default=96)
parser.add_argument("--steps", type=int, default=300)
args = parser.parse_args()

for num_envs, threads in [(1, 1), (8, 2)]:
    envs = gymnasium.make_vec("seed2scale/CylinderToBox-v0", num_envs=num_envs, vectorization_mode="vector_entry_point", image_size=args.size, threads=threads)
    obs, _ = envs.reset(seed=0)
    home = obs["agent_pos"].copy()
    steps = max(1, args.steps // num_envs)
    started = time.perf_counter()
    for t in range(steps):
        # The arm sweeps (as in s2s-bench env) so every frame differs.
        actions = home.copy()
        actions[:, 0] += 0.3 * np.sin(t / 10.0)
        obs, *_ = envs.step(actions)
    secs = time.perf_counter() - started
    envs.close()
    print(json.dumps({"bench": "python-vector-env", "num_envs": num_envs, "threads": threads, "size": args.size, "control_steps_per_s": round(steps * num_envs / secs, 1)}))
