#!/usr/bin/env python3
"""A Markdown table from `s2s verify calibrate --json` outputs: per file and pooled, the
confusion matrix at gamma, precision and recall with Wilson 95 % intervals, and AUROC.

    python3 scripts/calibration-table.py LABEL=FILE.json [LABEL=FILE.json ...]

Rows with the same label before the first '/' are pooled (e.g. "0 labels/iter 0").
"""
import json
import sys

# The same `k/n = p % [lo, hi]` Wilson 95 % cell as docs/RESULTS.md's.
from results import rate as wilson


def row(label, tp, fp, fn, tn, auroc):
    auroc = "-" if auroc is None else f"{auroc:.3f}"
    return f"| {label} | {tp} | {fp} | {fn} | {tn} | {wilson(tp, tp + fp)} | {wilson(tp, tp + fn)} | {auroc} |"


def main() -> None:
    print("| rollouts | admitted successes | admitted failures | rejected successes | rejected failures | precision | recall | AUROC |")
    print("|---|---|---|---|---|---|---|---|")
    pooled = {}
    for arg in sys.argv[1:]:
        label, path = arg.split("=", 1)
        c = json.load(open(path))["calibration"]
        counts = (c["true_positives"], c["false_positives"], c["false_negatives"], c["true_negatives"])
        print(row(label, *counts, c["auroc"]))
        group = label.split("/")[0]
        pooled[group] = [a + b for a, b in zip(pooled.get(group, [0, 0, 0, 0]), counts)]
    for group, counts in pooled.items():
        print(row(f"**{group}, pooled**", *counts, None))


if __name__ == "__main__":
    main()
