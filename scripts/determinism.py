#!/usr/bin/env python3
"""Checks a build of `s2s` through its command line alone: a run killed with SIGKILL in each
stage and rerun ends with the figures of an uninterrupted run, and a training repeated under one
seed repeats its losses and its evaluation.

For builds the test suite does not cover (`--features s2s-policy/tch` or `cuda`): the same
checks as `crates/s2s/tests/run.rs`, weaker in one respect (it compares the final losses that
checkpoint.json records, every loss of train_log.csv and the evaluations, not the weights' bytes).

    python3 scripts/determinism.py target/release/s2s [--work DIR]

Exit status 0 when everything repeated, 1 when something differed, 2 for bad arguments.
Needs only Python's standard library; about 1 minute on 2 cores for a CPU build.
"""

import argparse
import glob
import json
import os
import subprocess
import sys
import tempfile
import time

TINY = """iterations = 2
rollouts-per-iteration = 4
rollout-starts = "frontier"
train-steps = 4
batch-size = 4
envs = 2
image-size = 32
eval-episodes = 1
verifier = "none"
compute-matched-baseline = true
held-out-episodes = 2
[target]
steps = 4
epochs = 0.02
batch-size = 4
"""

# Where a run pauses (S2S_DEBUG_PAUSE_STAGE) to be killed, and whether its target models train
# beside the loop in child processes ("1") or after it ("0").
KILLS = [("train", "1"), ("eval", "1"), ("rollouts", "1"), ("target", "1"), ("target", "0")]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("s2s", help="the s2s binary to check")
    parser.add_argument("--work", help="an empty or new directory for the runs (default: a temporary one)")
    args = parser.parse_args()
    if not os.access(args.s2s, os.X_OK):
        parser.error(f"{args.s2s} is not an executable")
    if args.work:
        if os.path.exists(args.work) and (not os.path.isdir(args.work) or os.listdir(args.work)):
            parser.error(f"--work {args.work} exists and is not an empty directory")
        os.makedirs(args.work, exist_ok=True)
        return check(args.s2s, args.work)
    with tempfile.TemporaryDirectory(prefix="s2s-determinism-") as work:
        return check(args.s2s, work)


def s2s(binary, *args, env=None):
    process = subprocess.run([binary, *args], capture_output=True, text=True, env={**os.environ, **(env or {})})
    if process.returncode != 0:
        sys.exit(f"s2s {' '.join(args)}: exit {process.returncode}\n{process.stderr[-2000:]}")
    return process.stdout


def trainings(root):
    """Every checkpoint's recorded final loss, and every train_log.csv's losses, under root."""
    found = {}
    for path in sorted(glob.glob(os.path.join(root, "**", "checkpoint.json"), recursive=True)):
        with open(path) as f:
            found[os.path.relpath(path, root)] = json.load(f)["training"]["final_loss"]
    for path in sorted(glob.glob(os.path.join(root, "**", "train_log.csv"), recursive=True)):
        with open(path) as f:
            found[os.path.relpath(path, root)] = f.read()
    return found


def figures(binary, run):
    """What must repeat: the report's figures (not its timings), the trainings and every episode
    of the curated dataset (its per-episode trajectory metrics)."""
    with open(os.path.join(run, "report.json")) as f:
        report = json.load(f)
    rows = [[r[k] for k in ("iteration", "success_rate", "rollouts", "admitted", "dataset_episodes", "rollout_successes")] for r in report["iterations"]]
    metrics = json.loads(s2s(binary, "metrics", os.path.join(run, "dataset"), "--json"))
    return {"rows": rows, "target": report.get("target"), "baseline": report.get("baseline"), "held_out": report.get("held_out"),
            "episodes": metrics["episodes"], "trainings": trainings(run)}


def evaluation(binary, policy):
    result = json.loads(s2s(binary, "eval", "--policy", policy, "--task", "cylinder-to-box", "--json"))
    return {k: v for k, v in result.items() if k not in ("secs", "policy")}


def check(binary, work):
    start = time.time()
    config = os.path.join(work, "tiny.toml")
    with open(config, "w") as f:
        f.write(TINY)
    reference = os.path.join(work, "reference")
    s2s(binary, "run", "--quiet", "--config", config, "--out", reference, env={"S2S_BACKGROUND_TRAINING": "0"})
    expected = figures(binary, reference)
    print(f"uninterrupted run: {time.time() - start:.0f} s, {len(expected['trainings'])} trainings", flush=True)
    same_everywhere = True
    for stage, background in KILLS:
        out = os.path.join(work, f"killed-in-{stage}-{background}")
        env = {**os.environ, "S2S_DEBUG_PAUSE_STAGE": stage, "S2S_BACKGROUND_TRAINING": background}
        run = subprocess.Popen([binary, "run", "--config", config, "--out", out], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env)
        if not any(f"paused in stage {stage}" in line for line in run.stderr):
            sys.exit(f"the run never reached stage {stage}")
        run.kill()
        run.wait()
        time.sleep(1)  # its background trainings see their stdin close and end
        s2s(binary, "run", "--quiet", "--config", config, "--out", out)
        got = figures(binary, out)
        same = got == expected
        same_everywhere &= same
        print(f"SIGKILL in {stage} (background training {background}), then the same command: {'identical' if same else 'DIFFERENT'}", flush=True)
        for key in expected:
            if expected[key] != got[key]:
                print(f"  {key}: {json.dumps(expected[key])[:300]}\n  against {json.dumps(got[key])[:300]}")
    dataset = os.path.join(reference, "dataset")
    for family in ("collector", "target"):
        outs = [os.path.join(work, f"{family}-{i}") for i in (1, 2)]
        for out in outs:
            s2s(binary, "train", family, "--quiet", "--data", dataset, "--out", out, "--seed", "3", "--steps", "30", "--batch-size", "8")
        losses = [trainings(out) for out in outs]
        evals = [evaluation(binary, out) for out in outs]
        same = losses[0] == losses[1] and evals[0] == evals[1]
        same_everywhere &= same
        print(f"s2s train {family} twice, seed 3, 30 steps: losses {'identical' if losses[0] == losses[1] else 'DIFFERENT'}, "
              f"evaluation {'identical' if evals[0] == evals[1] else 'DIFFERENT'}", flush=True)
    print(f"{'everything repeated' if same_everywhere else 'SOMETHING DIFFERED'} ({time.time() - start:.0f} s)")
    return 0 if same_everywhere else 1


if __name__ == "__main__":
    sys.exit(main())
