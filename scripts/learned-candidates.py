#!/usr/bin/env python3
"""The learned verifier's seeds-only admission under candidate settings, on development streams.

Computes what `crates/s2s-verify/src/learned.rs` computes (grid x grid colour cells per camera,
averaged over the last tail-secs; the seeds' final look; the closest distance of a seed's
window ending before `cut` of its length; threshold = margin x that; a rollout is admitted when
its largest distance / threshold over the cameras is at most 1), from the datasets' decoded
videos, for every candidate (cut, margin), and applies the selection rule of docs/EXPERIMENTS.md
("The seeds-only admission across the three tasks"). The outcome columns are read only to count
what was admitted; the distances use the pictures alone.

Usage (the test venv's python, which has pyarrow and numpy):
  scripts/learned-candidates.py RUN:ITERATION [RUN:ITERATION ...]
RUN is a run directory: its dataset's seeds are the seeds, RUN/iterations/iter-NNN/rollouts the
rollouts.
"""
import glob
import json
import os
import subprocess
import sys

import numpy as np
import pyarrow.parquet as pq

GRID, TAIL_SECS = 8, 0.5
CUTS = [(1, 2), (3, 5), (2, 3)]
MARGINS = [0.9, 1.0, 1.1, 1.2]
# The other scale: the distance of the seeds' first window from their final look (how much the
# task changes the picture), times a share.
SHARES = [0.25, 0.3, 0.35, 0.4]
GAP = 1.1


def episodes(dataset):
    rows = []
    for path in sorted(glob.glob(os.path.join(dataset, "meta/episodes/*/*.parquet"))):
        rows += pq.read_table(path).to_pylist()
    return sorted(rows, key=lambda r: r["episode_index"])


def decode(path, width, height):
    raw = subprocess.run(["ffmpeg", "-v", "error", "-i", path, "-f", "rawvideo", "-pix_fmt", "rgb24", "-"], check=True, capture_output=True).stdout
    return np.frombuffer(raw, dtype=np.uint8).reshape(-1, height, width, 3)


def frames_of(dataset):
    """Per episode: (success, origin, [per camera: frames x cells])."""
    info = json.load(open(os.path.join(dataset, "meta/info.json")))
    fps = info["fps"]
    cameras = [k for k, v in info["features"].items() if v["dtype"] == "video"]
    videos = {}
    out = []
    for ep in episodes(dataset):
        per_camera = []
        for camera in cameras:
            chunk, file = ep[f"videos/{camera}/chunk_index"], ep[f"videos/{camera}/file_index"]
            key = (camera, chunk, file)
            if key not in videos:
                shape = info["features"][camera]["shape"]
                path = os.path.join(dataset, info["video_path"].format(video_key=camera, chunk_index=chunk, file_index=file))
                videos[key] = cells(decode(path, shape[1], shape[0]))
            start = round(ep[f"videos/{camera}/from_timestamp"] * fps)
            per_camera.append(videos[key][start:start + ep["length"]])
        out.append((bool(ep["s2s/success"]), ep["s2s/origin"], per_camera))
    return fps, out


def cells(video):
    """frames x (GRID*GRID*3) cell means in [0, 1], the cell bounds as the verifier draws them."""
    n, h, w, _ = video.shape
    out = np.zeros((n, GRID, GRID, 3))
    for cy in range(GRID):
        y0, y1 = cy * h // GRID, min(max((cy + 1) * h // GRID, cy * h // GRID + 1), h)
        for cx in range(GRID):
            x0, x1 = cx * w // GRID, min(max((cx + 1) * w // GRID, cx * w // GRID + 1), w)
            out[:, cy, cx, :] = video[:, y0:y1, x0:x1, :].reshape(n, -1, 3).mean(axis=1) / 255.0
    return out.reshape(n, -1)


def look(per_camera, start, end):
    return [c[start:end].mean(axis=0) for c in per_camera]


def distances(a, b):
    return np.array([np.sqrt(((x - y) ** 2).mean()) for x, y in zip(a, b)])


def main(specs):
    streams = []
    for spec in specs:
        run, iteration = spec.rsplit(":", 1)
        fps, seeds = frames_of(os.path.join(run, "dataset"))
        seeds = [s for s in seeds if s[1] == "seed"]
        _, rollouts = frames_of(os.path.join(run, "iterations", f"iter-{int(iteration):03}", "rollouts"))
        window = max(2, round(fps * TAIL_SECS))
        final = [np.mean([look(s[2], len(s[2][0]) - window, len(s[2][0]))[c] for s in seeds], axis=0) for c in range(len(seeds[0][2]))]
        ends = [distances(look(r[2], len(r[2][0]) - window, len(r[2][0])), final) for r in rollouts]
        nearest = {}
        for num, den in CUTS:
            best = np.full(len(final), np.inf)
            for s in seeds:
                n = len(s[2][0])
                for end in range(window, n * num // den + 1):
                    best = np.minimum(best, distances(look(s[2], end - window, end), final))
            nearest[(num, den)] = best
        start = np.mean([distances(look(s[2], 0, window), final) for s in seeds], axis=0)
        for share in SHARES:
            # Keyed like a cut, used with margin 1: threshold = share x the start distance.
            nearest[("start", share)] = share * start
        streams.append((spec, [r[0] for r in rollouts], ends, nearest))
    print("| cut | margin | " + " | ".join(f"{s[0]}: admitted successes, failures, closest failure" for s in streams) + " | qualifies |")
    print("|---|---|" + "---|" * len(streams) + "---|")
    best = None
    candidates = [((num, den), margin) for num, den in CUTS for margin in MARGINS] + [(("start", share), 1.0) for share in SHARES]
    for (num, den), margin in candidates:
        cells_, ok, admitted_successes, gap = [], True, 0, float("inf")
        for spec, truth, ends, nearest in streams:
            ratios = [float((d / (margin * nearest[(num, den)])).max()) for d in ends]
            good = sum(1 for r, t in zip(ratios, truth) if t and r <= 1.0)
            bad = sum(1 for r, t in zip(ratios, truth) if not t and r <= 1.0)
            closest = min((r for r, t in zip(ratios, truth) if not t), default=float("inf"))
            ok = ok and bad == 0 and closest >= GAP
            admitted_successes += good
            gap = min(gap, closest)
            cells_.append(f"{good}/{sum(truth)}, {bad}/{len(truth) - sum(truth)}, {closest:.2f}")
        name = f"{num}/{den} | {margin}" if num != "start" else f"start distance x {den} | -"
        print(f"| {name} | " + " | ".join(cells_) + f" | {'yes' if ok else 'no'} |")
        # Ties go to the candidate whose closest failure lies farthest from its admission.
        key = (admitted_successes, gap)
        if ok and (best is None or key > best[0]):
            best = (key, name)
    if best is None:
        print("\nno candidate qualifies: cut 2/3 and margin 0.9 stay")
    else:
        print(f"\nchosen: {best[1]} ({best[0][0]} development successes admitted)")


if __name__ == "__main__":
    if len(sys.argv) < 2:
        print(__doc__, file=sys.stderr)
        sys.exit(2)
    main(sys.argv[1:])
