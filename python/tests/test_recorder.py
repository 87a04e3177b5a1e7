"""Seeds recorded from Python: the recorder writes a dataset that `s2s data check` passes and
`s2s run --seeds` starts the loop from; the human-like controller succeeds without the expert;
the keyboard front-end records under a virtual X server with synthetic key presses."""

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from seed2scale import _native
from seed2scale.recorder import HumanlikeController, Recorder, record

S2S = os.environ.get("S2S_BIN", "")


def s2s(*args, check=True):
    assert S2S and os.access(S2S, os.X_OK), f"S2S_BIN={S2S!r} is not the s2s binary (scripts/test-python.sh sets it)"
    result = subprocess.run([S2S, *args], capture_output=True, text=True)
    if check:
        assert result.returncode == 0, f"s2s {args}: {result.stderr}"
    return result


def frames_of(dataset):
    tables = [pq.read_table(p) for p in sorted(Path(dataset).glob("data/chunk-*/file-*.parquet"))]
    return {name: sum((t.column(name).to_pylist() for t in tables), []) for name in ("episode_index", "action", "s2s.environment_state")}


def test_the_humanlike_controller_records_seeds_that_start_a_run(tmp_path):
    out = tmp_path / "seeds"
    starts = [(0.47, -0.19), (0.55, -0.09)]
    summary = record("cylinder-to-box", HumanlikeController("cylinder-to-box", seed=1), out, starts, image_size=32)
    assert [s["success"] for s in summary] == [True, True], summary
    check = json.loads(s2s("data", "check", str(out), "--json").stdout)
    assert check["problems"] == [], check
    info = json.loads(s2s("data", "info", str(out), "--json").stdout)
    assert info["episodes"] == 2 and info["origins"] == {"seed": 2}, info
    # Not the expert: its own timing (each episode its own length) and a path that bows.
    frames = frames_of(out)
    lengths = [frames["episode_index"].count(e) for e in (0, 1)]
    assert lengths == [s["steps"] for s in summary] and lengths[0] != lengths[1], lengths
    # Every recorded start replays exactly (the recorder keeps the simulator's start state).
    replay = json.loads(s2s("replay", "--data", str(out), "--json").stdout)
    assert (replay["replayable"], replay["successes"], replay["lost_successes"]) == (2, 2, 0), replay
    config = tmp_path / "run.toml"
    config.write_text("iterations = 1\ntrain-steps = 2\nbatch-size = 2\nenvs = 1\nimage-size = 32\neval-episodes = 1\nheld-out-episodes = 0\n[target]\nenabled = false\n")
    run = tmp_path / "run"
    s2s("run", "--quiet", "--config", str(config), "--seeds", str(out), "--out", str(run))
    assert frames_of(run / "dataset")["action"] == frames["action"], "D(0) is not the recorded seeds"
    # At another image size the same seeds are refused, in one line, before anything is made.
    config.write_text(config.read_text().replace("image-size = 32", "image-size = 48"))
    refused = s2s("run", "--quiet", "--config", str(config), "--seeds", str(out), "--out", str(tmp_path / "refused"), check=False)
    assert refused.returncode == 2 and len(refused.stderr.strip().splitlines()) == 1 and "its images are 32x32" in refused.stderr, refused.stderr
    assert not (tmp_path / "refused").exists()


def test_the_recorder_refuses_misuse_and_writes_nothing_partial(tmp_path):
    out = tmp_path / "seeds"
    recorder = Recorder("cylinder-to-box", str(out), image_size=32)
    with pytest.raises(ValueError, match="reset"):
        recorder.step([0.0] * 8)
    obs = recorder.reset(0.5, -0.15)
    with pytest.raises(ValueError, match="8 finite values"):
        recorder.step([0.0] * 7)
    with pytest.raises(ValueError, match="8 finite values"):
        recorder.step([float("nan")] * 8)
    with pytest.raises(ValueError, match="end_episode"):
        recorder.reset(0.5, -0.15)
    with pytest.raises(ValueError, match="end_episode"):
        recorder.save()
    assert recorder.end_episode(keep=False) == (0, False)
    with pytest.raises(ValueError, match="nothing to save"):
        recorder.save()
    assert not out.exists()
    recorder.reset(0.5, -0.15)
    recorder.step([*obs["state"][:7], 0.08])
    assert recorder.end_episode()[0] == 1
    assert Path(recorder.save()) == out and (out / "meta" / "info.json").is_file()
    with pytest.raises(ValueError, match="exists"):
        Recorder("cylinder-to-box", str(out), image_size=32)
    with pytest.raises(ValueError):
        _native.Arm("cylinder-to-box").solve([0.0] * 6, [0.5, 0.0, 0.2])


def test_the_keyboard_front_end_records_under_xvfb(tmp_path):
    for tool in ("Xvfb", "xdotool"):
        assert shutil.which(tool), f"{tool} is missing: scripts/setup.sh --test installs it"
    display = ":%d" % (90 + os.getpid() % 100)
    xvfb = subprocess.Popen(["Xvfb", display, "-screen", "0", "640x480x24", "-nolisten", "tcp"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    out = tmp_path / "teleop"
    env = dict(os.environ, DISPLAY=display, SDL_VIDEODRIVER="x11", SDL_AUDIODRIVER="dummy")
    try:
        deadline = time.time() + 20
        while not Path(f"/tmp/.X11-unix/X{display[1:]}").exists():
            assert time.time() < deadline, "Xvfb did not start"
            time.sleep(0.1)
        teleop = subprocess.Popen(
            [sys.executable, "-m", "seed2scale.teleop", "--task", "cylinder-to-box", "--out", str(out), "--episodes", "1", "--image-size", "32", "--scale", "2", "--keep-failures"],
            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )
        # The only window on this fresh display is the teleop's (SDL's title is not WM_NAME).
        found = subprocess.run(["xdotool", "search", "--sync", "--class", "."], env=env, capture_output=True, text=True, timeout=60)
        window = found.stdout.split()[0]
        xdo = lambda *args: subprocess.run(["xdotool", *args], env=env, check=True, timeout=30)
        xdo("mousemove", "--window", window, "10", "10")
        xdo("windowfocus", "--sync", window)
        # Raise the hand for about a second, close the gripper, end the episode.
        xdo("keydown", "w")
        time.sleep(1.0)
        xdo("keyup", "w")
        xdo("key", "space")
        time.sleep(0.5)
        xdo("key", "Return")
        stdout, stderr = teleop.communicate(timeout=60)
    finally:
        if teleop.poll() is None:
            teleop.kill()
        xvfb.kill()
    assert teleop.returncode == 0, stderr
    assert "wrote 1 episodes" in stdout, stdout
    check = json.loads(s2s("data", "check", str(out), "--json").stdout)
    assert check["problems"] == [], check
    frames = frames_of(out)
    world = np.asarray(frames["s2s.environment_state"])
    gripper = [a[7] for a in frames["action"]]
    assert world[:, 9].max() > world[0, 9] + 0.03, "holding w did not raise the hand"
    assert gripper[0] > 0.0 and gripper[-1] == 0.0, "space did not close the gripper"
