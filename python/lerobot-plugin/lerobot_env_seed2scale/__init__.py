"""`--env.type=seed2scale` for lerobot-eval and lerobot-train.

    lerobot-eval --env.type=seed2scale --env.task=cylinder-to-box --policy.path=OUTPUT/checkpoints/last/pretrained_model

`task` is a built-in task name (``cylinder-to-box``, ``chip-to-basket``, ``can-stacking``) or a
path to a ``task.toml`` of your own; the episode length and fps are the task's own unless given.
Observations follow gym-aloha's keys: ``pixels/front`` and ``pixels/wrist`` become
``observation.images.front`` and ``...wrist``, ``agent_pos`` becomes ``observation.state``, as
in the datasets ``s2s run`` writes. Those datasets also hold the simulator's ground truth (the
object's and the hand's poses, the target) as ``s2s.environment_state``, a name lerobot does not
hand its policies, so a policy trained on them sees the cameras and the robot's state only and is
evaluated here without extra flags. A privileged dataset (``s2s data world-state DIR --out NEW
--as observation``) holds it as ``observation.environment_state``, which lerobot's policies take
as an input (ACT does); evaluate such a policy with ``--env.environment_state=true`` (the
environment then hands it the same 17 values), and say so: it is not a vision-only policy.
"""

from dataclasses import dataclass, field

import seed2scale  # noqa: F401  (registers the Gymnasium ids)
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_IMAGES, OBS_STATE

CAMERAS = ("front", "wrist")


@EnvConfig.register_subclass("seed2scale")
@dataclass
class Seed2ScaleEnvConfig(EnvConfig):
    task: str | None = "cylinder-to-box"
    # None: the task's control rate and time limit (can-stacking runs 200 steps, the others 190).
    fps: int | None = None
    episode_length: int | None = None
    image_size: int = 96
    environment_state: bool = False
    # Episode k of lerobot-eval (seeded consecutively from --seed) starts at grid point
    # (seed + k) mod 40, the starts `s2s eval` uses; false: uniform over the start area.
    grid_starts: bool = True
    features: dict[str, PolicyFeature] = field(default_factory=lambda: {ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(8,))})
    features_map: dict[str, str] = field(
        default_factory=lambda: {
            ACTION: ACTION,
            "agent_pos": OBS_STATE,
            "environment_state": OBS_ENV_STATE,
            **{f"pixels/{camera}": f"{OBS_IMAGES}.{camera}" for camera in CAMERAS},
        }
    )

    def __post_init__(self):
        info = seed2scale.task_info(self.task)
        if self.fps is None:
            self.fps = int(info["control_hz"])
        if self.episode_length is None:
            self.episode_length = int(info["max_steps"])
        self.features["agent_pos"] = PolicyFeature(type=FeatureType.STATE, shape=(8,))
        for camera in CAMERAS:
            self.features[f"pixels/{camera}"] = PolicyFeature(type=FeatureType.VISUAL, shape=(self.image_size, self.image_size, 3))
        if self.environment_state:
            self.features["environment_state"] = PolicyFeature(type=FeatureType.ENV, shape=(17,))

    @property
    def package_name(self) -> str:
        return "seed2scale"

    @property
    def gym_id(self) -> str:
        return seed2scale.env_id(self.task)

    @property
    def gym_kwargs(self) -> dict:
        obs_type = "environment_state_pixels_agent_pos" if self.environment_state else "pixels_agent_pos"
        return {"obs_type": obs_type, "image_size": self.image_size, "grid_starts": self.grid_starts, "max_episode_steps": self.episode_length}
