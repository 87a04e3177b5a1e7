#!/usr/bin/env python3
"""Times, in PyTorch, the ops `s2s-bench ops` timed in burn: reads its JSON lines on stdin and
prints one JSON line per op with PyTorch's forward and forward+backward times (median of
repeats, after 2 warm-up runs), on as many threads as burn had.

    cargo run --release -p s2s-bench -- ops --preset paper --batch-size 8 > burn.jsonl
    ~/.cache/seed2scale/lerobot-venv/bin/python scripts/bench-ops-torch.py < burn.jsonl
"""

import json
import statistics
import sys
import time

import torch


def build(spec):
    kind = spec["kind"]
    if kind == "conv":
        k = spec["kernel"]
        return torch.nn.Conv2d(spec["cin"], spec["cout"], k, stride=spec["stride"], padding=k // 2, bias=False)
    if kind == "batch_norm_relu":
        return torch.nn.Sequential(torch.nn.BatchNorm2d(spec["channels"]), torch.nn.ReLU())
    if kind == "group_norm_relu":
        return torch.nn.Sequential(torch.nn.GroupNorm(spec["groups"], spec["channels"]), torch.nn.ReLU())
    if kind == "max_pool":
        return torch.nn.MaxPool2d(3, stride=2, padding=1)
    raise SystemExit(f"unknown op kind {kind!r}")


def timed(fn, repeats):
    samples = []
    for repeat in range(repeats + 2):
        start = time.perf_counter()
        fn()
        if repeat >= 2:
            samples.append((time.perf_counter() - start) * 1e3)
    return statistics.median(samples)


def main():
    repeats = int(sys.argv[1]) if len(sys.argv) > 1 else 10
    for line in sys.stdin:
        line = line.strip()
        if not line.startswith("{"):
            continue
        row = json.loads(line)
        if row.get("bench") != "ops":
            continue
        torch.set_num_threads(row.get("threads", 2))
        op = build(row["spec"]).train()
        x = torch.randn(*row["input"])
        with torch.no_grad():
            forward = timed(lambda: op(x).sum().item(), repeats)
        xg = x.clone().requires_grad_(True)
        both = timed(lambda: op(xg).sum().backward(), repeats)
        print(json.dumps({
            "bench": "ops", "backend": f"pytorch {torch.__version__}", "preset": row["preset"], "op": row["op"],
            "input": row["input"], "forward_ms": forward, "forward_backward_ms": both,
            "burn_forward_ms": row["forward_ms"], "burn_forward_backward_ms": row["forward_backward_ms"],
        }), flush=True)


if __name__ == "__main__":
    main()
