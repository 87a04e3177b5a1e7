#!/usr/bin/env python3
"""Prints a Markdown table of finished runs that differ only in their verifier: per run, the verifier and its error rates, what
the loop admitted and how much of it truly succeeded (the simulator's outcome), and the final
collector's success on the grid and on the held-out starts with Wilson 95 % intervals.

Usage: scripts/verifier-sensitivity.py [--pooled] RUN_DIR [RUN_DIR...]

With --pooled, runs of the same verifier (several run seeds) make one row: counts summed,
intervals on the pooled episodes, each run's D listed.
"""
import json
import os
import sys

# The one Wilson interval of the scripts (scripts/results.py).
from results import rate


args = sys.argv[1:]
pooled = "--pooled" in args
runs = [a for a in args if a != "--pooled"]
results = []
for run in runs:
    report = json.load(open(os.path.join(run, "report.json")))
    config = report["config"]
    verifier = config["verifier"]
    if verifier == "noisy-oracle":
        noisy = config.get("noisy-oracle", {})
        verifier = f"noisy-oracle (FP {noisy.get('false-positive-rate', 0)}, FN {noisy.get('false-negative-rate', 0)})"
    iterations = report["iterations"]
    # Admitted rollouts that truly succeeded: the oracle admits exactly the successes; for the
    # others the report's precision per iteration says which fraction of the admitted did.
    true_admitted = 0.0
    for r in iterations:
        precision = r["verifier_precision"]
        true_admitted += r["admitted"] * (precision if precision is not None else 1.0)
    last = iterations[-1]
    grid_n = config.get("eval-episodes") or 40
    held = {h["model"]: h for h in report.get("held_out", [])}
    count = lambda h: (h["successes"], h["episodes"]) if h else None
    results.append({
        "run": os.path.basename(os.path.normpath(run)),
        "verifier": verifier,
        "admitted": sum(r["admitted"] for r in iterations),
        "rollouts": sum(r["rollouts"] for r in iterations),
        "true": round(true_admitted),
        "d": last["dataset_episodes"],
        "grid": (round(last["success_rate"] * grid_n), grid_n),
        "first": count(held.get("collector iteration 0")),
        "final": count(held.get("collector")),
    })

groups = []
for r in results:
    key = r["verifier"] if pooled else r["run"]
    if not groups or groups[-1][0] != key:
        groups.append((key, []))
    groups[-1][1].append(r)


def total(rs, field):
    if any(r[field] is None for r in rs):
        return "-"
    return rate(sum(r[field][0] for r in rs), sum(r[field][1] for r in rs))


rows = []
for _, rs in groups:
    admitted = sum(r["admitted"] for r in rs)
    precision = f"{100 * sum(r['true'] for r in rs) / admitted:.0f} %" if admitted else "-"
    name = f"{len(rs)} run seeds" if pooled else f"`{rs[0]['run']}`"
    d = ", ".join(str(r["d"]) for r in rs)
    rows.append(
        f"| {name} | {rs[0]['verifier']} | {admitted} of {sum(r['rollouts'] for r in rs)} | {precision} | "
        f"{d} | {total(rs, 'grid')} | {total(rs, 'first')} | {total(rs, 'final')} |"
    )

print("\n".join(
    [
        "| run | verifier | admitted | admitted that succeeded | D at the end | final collector, grid | iteration-0 collector, held-out | final collector, held-out |",
        "|---|---|---|---|---|---|---|---|",
        *rows,
    ]
))
