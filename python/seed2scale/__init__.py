"""seed2scale's MuJoCo tasks as Gymnasium environments; the simulator runs in Rust.

    import gymnasium as gym
    import seed2scale  # registers the environments
    env = gym.make("seed2scale/CylinderToBox-v0", obs_type="pixels_agent_pos")
    envs = gym.make_vec("seed2scale/CylinderToBox-v0", num_envs=8, vectorization_mode="vector_entry_point")

Every built-in task is registered as ``seed2scale/<CamelCaseName>-v0``; a task of your own (a
``task.toml``) is made with :func:`make_env`.
"""

import os

# Mesa's llvmpipe rasterises on the calling thread, as the `s2s` binary has it: its own
# rasteriser threads cost more than a small frame (BENCHMARKS.md). Read when the first
# renderer is made, so it must be set before; a value the user set is kept.
os.environ.setdefault("LP_NUM_THREADS", "0")

import gymnasium  # noqa: E402

from . import _native  # noqa: E402
from .env import Seed2ScaleEnv, make_env
from .vector import Seed2ScaleVectorEnv

__all__ = ["Seed2ScaleEnv", "Seed2ScaleVectorEnv", "make_env", "ENV_IDS", "builtin_tasks", "env_id", "task_info"]


def builtin_tasks():
    """The built-in task names (as ``s2s tasks`` lists them)."""
    return list(_native.builtin_tasks())


def _env_id(task):
    return "seed2scale/" + "".join(part.capitalize() for part in task.split("-")) + "-v0"


def task_info(task):
    """What a controller or an evaluation needs of a task (a built-in name or a ``task.toml``
    path): ``name``, ``instruction``, ``control_hz``, ``max_steps``, the expert's heights and
    the gripper's opening."""
    return dict(_native.task_info(str(task)))


def env_id(task):
    """The Gymnasium id of a task: a built-in name's (``ENV_IDS``), or for a ``task.toml`` path an
    id registered on first use, ``seed2scale/<its name>-<digest of its path>-v0``."""
    task = str(task)
    if task in ENV_IDS:
        return ENV_IDS[task]
    import hashlib

    path = os.path.abspath(task)
    name = task_info(path)["name"]
    env = f"seed2scale/{''.join(c if c.isalnum() else '-' for c in name)}-{hashlib.sha1(path.encode()).hexdigest()[:8]}-v0"
    if env not in gymnasium.registry:
        gymnasium.register(id=env, entry_point="seed2scale.env:Seed2ScaleEnv", vector_entry_point="seed2scale.vector:Seed2ScaleVectorEnv", kwargs={"task": path})
    return env


#: Gymnasium id of each built-in task, e.g. ``"cylinder-to-box": "seed2scale/CylinderToBox-v0"``.
ENV_IDS = {task: _env_id(task) for task in builtin_tasks()}

for _task, _id in ENV_IDS.items():
    if _id not in gymnasium.registry:
        gymnasium.register(
            id=_id,
            entry_point="seed2scale.env:Seed2ScaleEnv",
            vector_entry_point="seed2scale.vector:Seed2ScaleVectorEnv",
            kwargs={"task": _task},
        )
