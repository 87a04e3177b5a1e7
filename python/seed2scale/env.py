"""The Gymnasium environment, with gym-aloha's and gym-pusht's conventions so that LeRobot's
observation preprocessing takes it unchanged."""

import gymnasium
import numpy as np
from gymnasium import spaces

from . import _native

OBS_TYPES = ("pixels_agent_pos", "pixels", "state", "environment_state_pixels_agent_pos")


class Seed2ScaleEnv(gymnasium.Env):
    """One seed2scale task.

    Observations (``obs_type``):
      - ``"pixels_agent_pos"``: ``{"pixels": {"front": HxWx3 uint8, "wrist": ...}, "agent_pos": float32[8]}``
      - ``"pixels"``: ``{"front": ..., "wrist": ...}``
      - ``"state"``: ``float32[8]``, the 7 joint angles (rad) and the gripper opening (m);
      - ``"environment_state_pixels_agent_pos"``: ``"pixels_agent_pos"`` plus
        ``"environment_state"``: ``float32[17]``, the simulator's ground truth (object pose, hand
        pose, target position, as ``s2s.environment_state`` in our datasets), for
        policies trained with it; a vision-only policy must not get it.
    The action is the 7 absolute joint targets (rad) and the gripper opening target (m).
    ``reset(options={"start_xy_m": [x, y]})`` puts the object there, ``{"grid_index": k}`` at the
    k-th point of the task's evaluation grid (as ``s2s eval`` orders it); otherwise the start is
    drawn uniformly over the task's start area from the reset's seed. The reward is 1 once the
    task's success predicate holds (placed, released, at rest), which also terminates the
    episode; it is truncated after the task's ``max_steps``. ``info["is_success"]`` is the
    predicate. ``render()`` returns the front camera. With ``grid_starts=True`` a reset without a
    start option uses the evaluation grid: ``reset(seed=s)`` grid point ``s`` mod its size, a
    reset without a seed the next point.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 15}

    def __init__(self, task="cylinder-to-box", obs_type="pixels_agent_pos", image_size=96, render_mode="rgb_array", grid_starts=False):
        if obs_type not in OBS_TYPES:
            raise ValueError(f"obs_type must be one of {OBS_TYPES}, got {obs_type!r}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be 'rgb_array' or None, got {render_mode!r}")
        self.task = task
        self.obs_type = obs_type
        self.render_mode = render_mode
        self.image_size = int(image_size)
        if self.image_size < 0:
            raise ValueError(f"image_size must be 0 (no cameras) or a side of at least 16 pixels, got {self.image_size}")
        self._pool = _native.Pool(task, num_envs=1, image_size=self.image_size, threads=1)
        self.metadata = dict(self.metadata, render_fps=self._pool.control_hz)
        self.instruction = self._pool.instruction
        # LeRobot's evaluation hands language-conditioned policies `task_description`.
        self.task_description = self.instruction
        self.max_steps = self._pool.max_steps
        self.cameras = list(self._pool.cameras)
        self.grid = [tuple(p) for p in self._pool.grid]
        self.start_area = self._pool.start_area
        low, high = self._pool.action_bounds
        self.action_space = spaces.Box(np.array(low, dtype=np.float32), np.array(high, dtype=np.float32), dtype=np.float32)
        state = spaces.Box(-np.inf, np.inf, shape=(8,), dtype=np.float32)
        size = self.image_size
        pixels = spaces.Dict({name: spaces.Box(0, 255, shape=(size, size, 3), dtype=np.uint8) for name in self.cameras})
        if obs_type == "state":
            self.observation_space = state
        elif obs_type == "pixels":
            self.observation_space = pixels
        elif obs_type == "pixels_agent_pos":
            self.observation_space = spaces.Dict({"pixels": pixels, "agent_pos": state})
        else:
            world = spaces.Box(-np.inf, np.inf, shape=(17,), dtype=np.float32)
            self.observation_space = spaces.Dict({"pixels": pixels, "agent_pos": state, "environment_state": world})
        self._steps = 0
        self._last = None
        self.grid_starts = bool(grid_starts)
        self._next_grid = 0

    def _convert(self, raw):
        self._last = raw
        state = np.asarray(raw["state"], dtype=np.float32)
        if self.obs_type == "state":
            return state
        size = self.image_size
        pixels = {name: np.frombuffer(raw["images"][name], dtype=np.uint8).reshape(size, size, 3).copy() for name in self.cameras}
        if self.obs_type == "pixels":
            return pixels
        if self.obs_type == "pixels_agent_pos":
            return {"pixels": pixels, "agent_pos": state}
        return {"pixels": pixels, "agent_pos": state, "environment_state": np.asarray(raw["environment_state"], dtype=np.float32)}

    def _start(self, options, seed):
        options = options or {}
        if "start_xy_m" in options:
            x, y = (float(v) for v in options["start_xy_m"])
            return x, y
        if "grid_index" in options:
            k = int(options["grid_index"])
            if not 0 <= k < len(self.grid):
                raise ValueError(f"grid_index {k} is not within 0-{len(self.grid) - 1}")
            return self.grid[k]
        if self.grid_starts:
            # Seed s starts at grid point s mod the grid's size (lerobot-eval seeds its
            # episodes consecutively, so n of them cover n consecutive grid points).
            k = seed % len(self.grid) if seed is not None else self._next_grid
            self._next_grid = (k + 1) % len(self.grid)
            return self.grid[k]
        x_min, x_max, y_min, y_max = self.start_area
        return float(self.np_random.uniform(x_min, x_max)), float(self.np_random.uniform(y_min, y_max))

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        x, y = self._start(options, seed)
        self._steps = 0
        raw = self._pool.reset([(0, x, y)])[0]
        return self._convert(raw), {"is_success": False, "start_xy_m": (x, y), "environment_state": np.asarray(raw["environment_state"], dtype=np.float32)}

    def step(self, action):
        action = np.asarray(action, dtype=np.float32).reshape(-1)
        if action.shape != self.action_space.shape:
            raise ValueError(f"an action is {self.action_space.shape[0]} values, got {action.shape[0]}")
        raw, success = self._pool.step([(0, action.tolist())])[0]
        self._steps += 1
        info = {"is_success": bool(success), "environment_state": np.asarray(raw["environment_state"], dtype=np.float32)}
        truncated = self._steps >= self.max_steps and not success
        return self._convert(raw), float(success), bool(success), truncated, info

    def render(self):
        if self._last is None or not self._last["images"]:
            return None
        size = self.image_size
        return np.frombuffer(self._last["images"]["front"], dtype=np.uint8).reshape(size, size, 3).copy()

    def close(self):
        self._pool = None


def make_env(task, **kwargs):
    """An environment of a built-in task name or of a ``task.toml`` path (same keywords as
    :class:`Seed2ScaleEnv`)."""
    return Seed2ScaleEnv(task=str(task), **kwargs)
