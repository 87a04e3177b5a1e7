#!/usr/bin/env python3
"""A Markdown table from `s2s verify calibrate --json` outputs: per file and pooled, the
confusion matrix at gamma, precision and recall with Wilson 95 % intervals, and AUROC.

    python3 scripts/calibration-table.py LABEL=FILE.json [LABEL=FILE.json ...]

Rows with the same label before the first '/' are pooled (e.g. "0 labels/iter 0").
"""
import json
import math
import sys


def wilson(k: int, n: int) -> str:
    if n == 0:
        return "-"
    z = 1.959964
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return f"{k}/{n} = {100 * p:.1f} % [{max(0.0, 100 * (centre - half)):.1f}, {min(100.0, 100 * (centre + half)):.1f}]"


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
