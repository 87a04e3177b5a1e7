#!/usr/bin/env python3
"""Writes a labels file (JSON lines {"episode_index": N, "success": bool}) for the first N
episodes of a rollouts dataset, from the outcome the simulator recorded (`s2s/success`).

The marks stand in for a person's: experiments that use them say so, and how many. Needs
pyarrow (the test venv of scripts/setup.sh --test has it).

    python3 scripts/labels-from-outcomes.py RUN/iterations/iter-000/rollouts 16 > labels.jsonl
"""
import glob
import json
import sys

import pyarrow.parquet as pq


def main() -> None:
    if len(sys.argv) != 3:
        sys.exit("usage: labels-from-outcomes.py ROLLOUTS_DATASET N")
    root, count = sys.argv[1], int(sys.argv[2])
    rows = []
    for path in sorted(glob.glob(f"{root}/meta/episodes/chunk-*/file-*.parquet")):
        table = pq.read_table(path, columns=["episode_index", "s2s/success"]).to_pydict()
        rows.extend(zip(table["episode_index"], table["s2s/success"]))
    rows.sort()
    if len(rows) < count:
        sys.exit(f"{root} has {len(rows)} episodes, fewer than {count}")
    for index, success in rows[:count]:
        print(json.dumps({"episode_index": index, "success": bool(success)}))


if __name__ == "__main__":
    main()
