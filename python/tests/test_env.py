"""The Python package against the Rust engine: Gymnasium's own checker on every built-in task,
and stepping from Python reproduces the episode the Rust side records (same start, same actions:
the same states, world states, images and success)."""

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import seed2scale
from seed2scale import _native


@pytest.mark.parametrize("task", seed2scale.builtin_tasks())
def test_gymnasium_accepts_every_builtin_task(task):
    env = gymnasium.make(seed2scale.ENV_IDS[task], image_size=32)
    check_env(env.unwrapped, skip_render_check=False)
    obs, info = env.reset(seed=3)
    assert set(obs) == {"pixels", "agent_pos"}
    assert obs["pixels"]["front"].shape == (32, 32, 3) and obs["pixels"]["front"].dtype == np.uint8
    assert obs["agent_pos"].shape == (8,) and info["is_success"] is False
    # The same seed draws the same start; a grid index picks the grid's start.
    again, info_again = env.reset(seed=3)
    assert info_again["start_xy_m"] == info["start_xy_m"]
    assert np.array_equal(again["pixels"]["wrist"], obs["pixels"]["wrist"])
    _, grid = env.reset(options={"grid_index": 5})
    assert grid["start_xy_m"] == env.unwrapped.grid[5]
    env.close()


@pytest.mark.parametrize("task", seed2scale.builtin_tasks())
def test_stepping_from_python_reproduces_the_rust_episode(task):
    env = seed2scale.make_env(task, image_size=32)
    start = env.grid[7]
    rust = _native.expert_episode(task, start[0], start[1], seed=11, image_size=32)
    assert rust["success"], "the scripted expert succeeds from a grid start"
    obs, _ = env.reset(options={"start_xy_m": start})
    terminated_at = None
    for t, action in enumerate(rust["actions"]):
        assert np.array_equal(obs["agent_pos"], np.asarray(rust["states"][t], dtype=np.float32)), f"state differs at step {t}"
        for camera in env.cameras:
            recorded = np.frombuffer(rust["images"][t][camera], dtype=np.uint8).reshape(32, 32, 3)
            assert np.array_equal(obs["pixels"][camera], recorded), f"{camera} image differs at step {t}"
        obs, reward, terminated, truncated, info = env.step(action)
        if t + 1 < len(rust["actions"]):
            assert np.array_equal(info["environment_state"], np.asarray(rust["environment_states"][t + 1], dtype=np.float32))
        if terminated and terminated_at is None:
            terminated_at = t
            assert reward == 1.0 and info["is_success"]
    assert info["is_success"] == rust["success"]
    assert terminated_at is not None, "the episode terminates once the task succeeds"


def test_bad_input_is_a_value_error_naming_it():
    with pytest.raises(ValueError, match="no-such-task"):
        seed2scale.make_env("no-such-task")
    env = seed2scale.make_env("cylinder-to-box", obs_type="state", image_size=0)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="8 values"):
        env.step(np.zeros(3))
    with pytest.raises(ValueError, match="finite"):
        env.step(np.full(8, np.nan))
    with pytest.raises(ValueError, match="obs_type"):
        seed2scale.make_env("cylinder-to-box", obs_type="depth")
