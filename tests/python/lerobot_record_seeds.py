"""Writes seeds with lerobot's own writer (LeRobotDataset.create, add_frame, save_episode,
finalize): 4 episodes recorded in our Gymnasium environment, stepped with the engine's scripted
expert's actions, at the task's quadrant centres. The opt-in lerobot test then starts
`s2s run --seeds` from it.

Usage (the lerobot venv's python): lerobot_record_seeds.py OUT_DIR IMAGE_SIZE
"""
import sys

import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset

import seed2scale
from seed2scale import _native

TASK = "cylinder-to-box"


def main():
    out, size = sys.argv[1], int(sys.argv[2])
    info = seed2scale.task_info(TASK)
    features = {f"observation.images.{camera}": {"dtype": "video", "shape": (size, size, 3), "names": ["height", "width", "channels"]} for camera in info["cameras"]}
    features["observation.state"] = {"dtype": "float32", "shape": (len(info["state_names"]),), "names": info["state_names"]}
    features["s2s.environment_state"] = {"dtype": "float32", "shape": (len(info["environment_state_names"]),), "names": info["environment_state_names"]}
    features["action"] = {"dtype": "float32", "shape": (len(info["action_names"]),), "names": info["action_names"]}
    dataset = LeRobotDataset.create(repo_id="local/lerobot-seeds", fps=info["control_hz"], root=out, robot_type="s2s_arm", features=features, use_videos=True)
    env = seed2scale.make_env(TASK, obs_type="environment_state_pixels_agent_pos", image_size=size)
    x_min, x_max, y_min, y_max = env.start_area
    for k, (fx, fy) in enumerate([(0.25, 0.25), (0.75, 0.25), (0.25, 0.75), (0.75, 0.75)]):
        start = (x_min + (x_max - x_min) * fx, y_min + (y_max - y_min) * fy)
        actions = _native.expert_episode(TASK, start[0], start[1], seed=k, image_size=0)["actions"]
        obs, _ = env.reset(options={"start_xy_m": start})
        for action in actions:
            frame = {f"observation.images.{camera}": obs["pixels"][camera] for camera in info["cameras"]}
            frame["observation.state"] = obs["agent_pos"]
            frame["s2s.environment_state"] = obs["environment_state"]
            frame["action"] = np.asarray(action, dtype=np.float32)
            frame["task"] = info["instruction"]
            dataset.add_frame(frame)
            obs, _, terminated, truncated, _ = env.step(action)
        dataset.save_episode()
    dataset.finalize()
    print(dataset.meta.total_episodes)


if __name__ == "__main__":
    main()
