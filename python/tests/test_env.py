"""The Python package against the Rust engine: Gymnasium's own checker on every built-in task,
and stepping from Python reproduces the episode the Rust side records (same start, same actions:
the same states, world states, images and success)."""

from pathlib import Path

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


def test_the_vector_env_steps_like_single_envs_and_autoresets():
    starts = [(0.45, -0.2), (0.5, -0.1), (0.6, -0.05)]
    envs = gymnasium.make_vec("seed2scale/CylinderToBox-v0", num_envs=3, vectorization_mode="vector_entry_point", image_size=24)
    assert envs.observation_space["pixels"]["front"].shape == (3, 24, 24, 3)
    singles = [seed2scale.make_env("cylinder-to-box", image_size=24) for _ in starts]
    obs, info = envs.reset(seed=0, options={"starts": starts})
    single_obs = [env.reset(options={"start_xy_m": s})[0] for env, s in zip(singles, starts)]
    rng = np.random.default_rng(4)
    low, high = envs.single_action_space.low, envs.single_action_space.high
    home = single_obs[0]["agent_pos"]
    for _ in range(5):
        actions = np.clip(home + rng.normal(0, 0.05, size=(3, 8)).astype(np.float32), low, high)
        obs, rewards, terminated, truncated, info = envs.step(actions)
        single_obs = [env.step(a)[0] for env, a in zip(singles, actions)]
        for i in range(3):
            assert np.array_equal(obs["agent_pos"][i], single_obs[i]["agent_pos"])
            assert np.array_equal(obs["pixels"]["wrist"][i], single_obs[i]["pixels"]["wrist"])
        assert info["is_success"].shape == (3,) and not terminated.any()
    # Truncation at the task's limit, then the next step resets that environment (NEXT_STEP).
    envs.unwrapped._steps[1] = envs.unwrapped.max_steps - 1
    _, _, terminated, truncated, _ = envs.step(actions)
    assert list(truncated) == [False, True, False]
    obs, rewards, _, truncated, _ = envs.step(actions)
    assert rewards[1] == 0.0 and not truncated[1] and envs.unwrapped._steps[1] == 0
    envs.close()


def test_grid_starts_and_the_world_state_observation():
    env = seed2scale.make_env("cylinder-to-box", obs_type="environment_state_pixels_agent_pos", image_size=16, grid_starts=True)
    check_env(env, skip_render_check=True)
    obs, info = env.reset(seed=41)
    assert info["start_xy_m"] == env.grid[1], "seed 41 is grid point 41 mod 40"
    assert obs["environment_state"].shape == (17,)
    assert np.array_equal(obs["environment_state"], info["environment_state"])
    # The object starts where the grid says (the first two world-state values are its x, y).
    assert np.allclose(obs["environment_state"][:2], env.grid[1], atol=1e-6)
    _, info = env.reset()
    assert info["start_xy_m"] == env.grid[2], "a reset without a seed takes the next grid point"


def test_a_task_toml_path_gets_its_own_gymnasium_id_and_length():
    path = Path(__file__).resolve().parents[2] / "assets" / "tasks" / "can-stacking" / "task.toml"
    env_id = seed2scale.env_id(path)
    assert env_id.startswith("seed2scale/can-stacking-") and env_id == seed2scale.env_id(str(path))
    assert seed2scale.env_id("cylinder-to-box") == seed2scale.ENV_IDS["cylinder-to-box"]
    env = gymnasium.make(env_id, image_size=16)
    assert env.unwrapped.max_steps == seed2scale.task_info(path)["max_steps"] == 200
    env.close()
    assert seed2scale.task_info("cylinder-to-box")["max_steps"] == 190
    with pytest.raises(ValueError):
        seed2scale.env_id(path.parent / "no-such-task.toml")
