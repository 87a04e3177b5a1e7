"""Independent check of a dataset seed2scale wrote, with pyarrow and ffprobe (not our code).

Usage: python check_dataset.py DATASET_DIR
Prints one JSON object and exits non-zero if anything is off.
"""
import glob
import json
import os
import subprocess
import sys

import pyarrow as pa
import pyarrow.parquet as pq


def main(root):
    problems = []
    info = json.load(open(os.path.join(root, "meta/info.json")))
    if info["codebase_version"] != "v3.0":
        problems.append(f"codebase_version {info['codebase_version']}")
    data = pq.read_table(sorted(glob.glob(os.path.join(root, "data/*/*.parquet"))))
    episodes = pq.read_table(sorted(glob.glob(os.path.join(root, "meta/episodes/*/*.parquet"))))
    tasks = pq.read_table(os.path.join(root, "meta/tasks.parquet"))
    vectors = ["observation.state", "action"] + [n for n in ("s2s.environment_state", "observation.environment_state") if n in info["features"]]
    for name in vectors:
        field = data.schema.field(name)
        if not pa.types.is_fixed_size_list(field.type) or field.type.value_type != pa.float32():
            problems.append(f"{name} is {field.type}, expected fixed_size_list<float>")
        elif field.type.list_size != info["features"][name]["shape"][0]:
            problems.append(f"{name} has {field.type.list_size} values, info says {info['features'][name]['shape']}")
    for name in ("frame_index", "episode_index", "index", "task_index"):
        if data.schema.field(name).type != pa.int64():
            problems.append(f"{name} is {data.schema.field(name).type}")
    if data.schema.field("timestamp").type != pa.float32():
        problems.append("timestamp is not float32")
    if data.num_rows != info["total_frames"]:
        problems.append(f"{data.num_rows} data rows, info says {info['total_frames']}")
    if episodes.num_rows != info["total_episodes"]:
        problems.append(f"{episodes.num_rows} episode rows, info says {info['total_episodes']}")
    if tasks.num_rows != info["total_tasks"]:
        problems.append(f"{tasks.num_rows} tasks, info says {info['total_tasks']}")
    if data.column("index").to_pylist() != list(range(data.num_rows)):
        problems.append("index is not 0..N in file order")
    pandas_meta = json.loads(tasks.schema.metadata[b"pandas"])
    if pandas_meta["index_columns"] != ["task"]:
        problems.append("tasks.parquet does not index by task")
    rows = episodes.to_pylist()
    cameras = [k for k, v in info["features"].items() if v["dtype"] == "video"]
    frames_per_video = {}
    for row in rows:
        for key in cameras:
            path = info["video_path"].format(
                video_key=key,
                chunk_index=row[f"videos/{key}/chunk_index"],
                file_index=row[f"videos/{key}/file_index"],
            )
            frames_per_video[path] = frames_per_video.get(path, 0) + row["length"]
    video_frames = {}
    for path, expected in frames_per_video.items():
        out = subprocess.run(
            ["ffprobe", "-v", "error", "-select_streams", "v:0", "-count_frames",
             "-show_entries", "stream=nb_read_frames,codec_name,pix_fmt,width,height", "-of", "json",
             os.path.join(root, path)],
            capture_output=True, text=True, check=True)
        stream = json.loads(out.stdout)["streams"][0]
        video_frames[path] = int(stream["nb_read_frames"])
        if int(stream["nb_read_frames"]) != expected:
            problems.append(f"{path}: {stream['nb_read_frames']} frames, episodes need {expected}")
        if stream["pix_fmt"] != "yuv420p":
            problems.append(f"{path}: pix_fmt {stream['pix_fmt']}")
    print(json.dumps({
        "episodes": episodes.num_rows,
        "frames": data.num_rows,
        "tasks": tasks.column("task").to_pylist(),
        "video_frames": video_frames,
        "s2s_columns": sorted(c for c in episodes.column_names if c.startswith("s2s/")),
        "problems": problems,
    }))
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
