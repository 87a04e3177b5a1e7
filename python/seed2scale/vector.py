"""N environments of one task stepped together in Rust threads (one EnvPool), as a Gymnasium
``VectorEnv``: no Python process per environment."""

import gymnasium
import numpy as np
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from . import _native
from .env import Seed2ScaleEnv


class Seed2ScaleVectorEnv(gymnasium.vector.VectorEnv):
    """``num_envs`` copies of a task, observations batched along a first axis.

    Autoreset is Gymnasium's default, ``NEXT_STEP``: after an environment terminates or is
    truncated, the next ``step`` resets it (its action is ignored) and returns the first
    observation of its new episode with reward 0. ``reset(options={"starts": [(x, y), ...]})``
    places each environment's object; otherwise starts are drawn from the seed (environment i
    uses ``seed + i``) uniformly over the start area.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": ["rgb_array"]}

    def __init__(self, task="cylinder-to-box", num_envs=8, obs_type="pixels_agent_pos", image_size=96, threads=None, render_mode="rgb_array"):
        # One single environment describes the spaces (and checks the arguments).
        single = Seed2ScaleEnv(task=task, obs_type=obs_type, image_size=0 if obs_type == "state" else image_size, render_mode=render_mode)
        self.num_envs = int(num_envs)
        self.single_observation_space = single.observation_space
        self.single_action_space = single.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.render_mode = render_mode
        self.obs_type = obs_type
        self.image_size = single.image_size
        self.cameras = single.cameras
        self.max_steps = single.max_steps
        self.start_area = single.start_area
        self.grid = single.grid
        self.metadata = dict(self.metadata, render_fps=single.metadata["render_fps"])
        single.close()
        self._pool = _native.Pool(task, num_envs=self.num_envs, image_size=self.image_size, threads=threads)
        self._rngs = [np.random.default_rng() for _ in range(self.num_envs)]
        self._steps = np.zeros(self.num_envs, dtype=np.int64)
        self._done = np.zeros(self.num_envs, dtype=bool)
        self._last = [None] * self.num_envs

    def _batch(self, raws):
        for i, raw in raws:
            self._last[i] = raw
        states = np.stack([np.asarray(raw["state"], dtype=np.float32) for raw in self._last])
        if self.obs_type == "state":
            return states
        size = self.image_size
        pixels = {
            name: np.stack([np.frombuffer(raw["images"][name], dtype=np.uint8).reshape(size, size, 3) for raw in self._last])
            for name in self.cameras
        }
        if self.obs_type == "pixels":
            return pixels
        if self.obs_type == "pixels_agent_pos":
            return {"pixels": pixels, "agent_pos": states}
        world = np.stack([np.asarray(raw["environment_state"], dtype=np.float32) for raw in self._last])
        return {"pixels": pixels, "agent_pos": states, "environment_state": world}

    def _draw_start(self, i):
        x_min, x_max, y_min, y_max = self.start_area
        return float(self._rngs[i].uniform(x_min, x_max)), float(self._rngs[i].uniform(y_min, y_max))

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        if seed is not None:
            seeds = seed if isinstance(seed, (list, tuple)) else [seed + i for i in range(self.num_envs)]
            self._rngs = [np.random.default_rng(s) for s in seeds]
        options = options or {}
        starts = options.get("starts")
        if starts is not None and len(starts) != self.num_envs:
            raise ValueError(f"options['starts'] holds {len(starts)} starts for {self.num_envs} environments")
        starts = [tuple(map(float, s)) for s in starts] if starts is not None else [self._draw_start(i) for i in range(self.num_envs)]
        raws = self._pool.reset([(i, x, y) for i, (x, y) in enumerate(starts)])
        self._steps[:] = 0
        self._done[:] = False
        info = {"is_success": np.zeros(self.num_envs, dtype=bool), "_is_success": np.ones(self.num_envs, dtype=bool)}
        return self._batch(list(enumerate(raws))), info

    def step(self, actions):
        actions = np.asarray(actions, dtype=np.float32).reshape(self.num_envs, -1)
        rewards = np.zeros(self.num_envs, dtype=np.float64)
        terminated = np.zeros(self.num_envs, dtype=bool)
        truncated = np.zeros(self.num_envs, dtype=bool)
        success = np.zeros(self.num_envs, dtype=bool)
        resetting = [i for i in range(self.num_envs) if self._done[i]]
        stepping = [i for i in range(self.num_envs) if not self._done[i]]
        raws = []
        if resetting:
            starts = [(i, *self._draw_start(i)) for i in resetting]
            raws += list(zip(resetting, self._pool.reset(starts)))
            self._steps[resetting] = 0
            self._done[resetting] = False
        if stepping:
            stepped = self._pool.step([(i, actions[i].tolist()) for i in stepping])
            for i, (raw, ok) in zip(stepping, stepped):
                raws.append((i, raw))
                self._steps[i] += 1
                success[i] = ok
                rewards[i] = float(ok)
                terminated[i] = ok
                truncated[i] = not ok and self._steps[i] >= self.max_steps
                self._done[i] = terminated[i] or truncated[i]
        info = {"is_success": success, "_is_success": np.ones(self.num_envs, dtype=bool)}
        return self._batch(raws), rewards, terminated, truncated, info

    def render(self):
        if self._last[0] is None or not self._last[0]["images"]:
            return None
        size = self.image_size
        return np.stack([np.frombuffer(raw["images"]["front"], dtype=np.uint8).reshape(size, size, 3) for raw in self._last])

    def close_extras(self, **kwargs):
        self._pool = None
