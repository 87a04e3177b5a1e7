"""Loads a dataset seed2scale wrote with lerobot's own LeRobotDataset and decodes frames from
every camera of every episode (first, middle and last frame).

Usage: HF_HUB_OFFLINE=1 python lerobot_load.py DATASET_DIR
"""
import json
import sys

from lerobot.datasets.lerobot_dataset import LeRobotDataset


def main(root):
    dataset = LeRobotDataset("seed2scale/local", root=root)
    cameras = dataset.meta.camera_keys
    decoded = 0
    summary = []
    for episode in range(dataset.meta.total_episodes):
        start = dataset.meta.episodes[episode]["dataset_from_index"]
        end = dataset.meta.episodes[episode]["dataset_to_index"]
        for index in sorted({start, (start + end) // 2, end - 1}):
            item = dataset[index]
            assert int(item["episode_index"]) == episode, (item["episode_index"], episode)
            for key in cameras:
                frame = item[key]
                assert tuple(frame.shape) == (3, dataset.meta.shapes[key][0], dataset.meta.shapes[key][1]), frame.shape
                assert 0.0 <= float(frame.min()) and float(frame.max()) <= 1.0
                assert float(frame.std()) > 0.0, "decoded frame is flat"
                decoded += 1
        summary.append({"episode": episode, "length": end - start, "task": dataset.meta.episodes[episode]["tasks"][0]})
    print(json.dumps({
        "lerobot_total_episodes": dataset.meta.total_episodes,
        "lerobot_total_frames": dataset.meta.total_frames,
        "len": len(dataset),
        "fps": dataset.fps,
        "cameras": cameras,
        "decoded_frames": decoded,
        "state_shape": list(dataset[0]["observation.state"].shape),
        "environment_state_shape": next((list(dataset[0][k].shape) for k in ("s2s.environment_state", "observation.environment_state") if k in dataset[0]), None),
        "episodes": summary,
    }, indent=1))


if __name__ == "__main__":
    main(sys.argv[1])
