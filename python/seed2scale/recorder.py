"""Record seed demonstrations in a seed2scale task and write them as the LeRobotDataset that
``s2s run --seeds DIR`` starts the loop from.

    from seed2scale.recorder import record, HumanlikeController
    record("cylinder-to-box", HumanlikeController("cylinder-to-box", seed=0), "my-seeds",
           starts=[(0.45, -0.2), (0.57, -0.2), (0.45, -0.08), (0.57, -0.08)], image_size=96)

Any controller works: a callable from the observation (the dict of :class:`Recorder`) to an
action (7 joint targets in rad, then the gripper opening target in m), or ``None`` when it is
done; an optional ``reset(observation)`` method is called at each episode's start. A person at a
keyboard drives the same recorder through ``python -m seed2scale.teleop``.

The recorder writes with the engine's own writer: each frame's cameras, state, world state and
action, the simulator's state at each start (``s2s replay`` repeats the episodes exactly) and its
outcome. Only episodes that succeeded are kept unless ``keep_failures`` is set, since seeds are
demonstrations of the task done (``s2s run --seeds`` refuses an episode recorded as failed).
"""

import math

import numpy as np

from . import _native

Recorder = _native.Recorder
Arm = _native.Arm

# Where the 7-value slices of the world state sit (``s2s.environment_state``).
OBJECT_POSITION = slice(0, 3)
TCP_POSITION = slice(7, 10)
TARGET_POSITION = slice(14, 17)


def record(task, controller, out, starts, image_size=96, keep_failures=False, max_attempts=None):
    """Records one episode per start in ``starts`` (``(x, y)`` of the object, m) with
    ``controller`` and writes the kept ones to ``out`` (a new directory). An episode that fails
    is tried again from the same start, up to ``max_attempts`` times in all (default 3), unless
    ``keep_failures``. Returns a list of ``{"start_xy_m", "steps", "success", "attempts"}``."""
    if not starts:
        raise ValueError("starts is empty: give at least one (x, y) start")
    if not 16 <= int(image_size) <= 480:
        raise ValueError(f"image_size must be within 16-480 pixels, got {image_size}")
    max_attempts = 3 if max_attempts is None else int(max_attempts)
    if max_attempts < 1:
        raise ValueError(f"max_attempts must be at least 1, got {max_attempts}")
    recorder = Recorder(str(task), str(out), image_size=int(image_size))
    info = _native.task_info(str(task))
    summary = []
    for x, y in starts:
        for attempt in range(1, max_attempts + 1):
            observation = recorder.reset(float(x), float(y))
            if hasattr(controller, "reset"):
                controller.reset(observation)
            # The recorder reports whether the task's predicate has held at some step so far.
            success = False
            for _ in range(info["max_steps"]):
                action = controller(observation)
                if action is None:
                    break
                observation, success = recorder.step([float(v) for v in action])
            steps, success = recorder.end_episode(keep=success or keep_failures)
            if success or keep_failures:
                break
        summary.append({"start_xy_m": (float(x), float(y)), "steps": steps, "success": success, "attempts": attempt})
    if recorder.episodes == 0:
        raise RuntimeError(f"no episode succeeded from {len(starts)} starts in {max_attempts} attempts each: nothing to save")
    recorder.save()
    return summary


class HumanlikeController:
    """A scripted stand-in for a person: closed loop, with its own timing, hesitation, a
    curved approach, hand tremor and corrections, unlike the engine's open-loop expert.

    It sees where the object and the target are from the world state (``environment_state``)
    at every step, as a person sees them, and moves the hand there through the arm's inverse
    kinematics. Per episode (from ``seed``) it draws its hand speed (0.16-0.3 m/s), a sideways
    bow of its approach and carry paths (up to 6 cm), pauses before grasping and before releasing
    (0.15-0.6 s), how long it takes to close and open the hand, and an Ornstein-Uhlenbeck tremor
    (about 2 mm). If the object has not risen with the hand after the lift, it opens, backs off and
    grasps again (at most twice). It returns ``None`` after it has let go and held still.
    """

    def __init__(self, task, seed=0):
        self.task = str(task)
        self.info = _native.task_info(self.task)
        self.arm = Arm(self.task)
        self.hz = float(self.info["control_hz"])
        self.rng = np.random.default_rng(seed)

    def reset(self, observation):
        rng = self.rng
        self.speed = rng.uniform(0.16, 0.3)
        self.bow = rng.uniform(-0.06, 0.06, size=2)
        self.pauses = {"grasp": rng.uniform(0.15, 0.6), "release": rng.uniform(0.15, 0.6)}
        self.close_secs = rng.uniform(0.35, 0.6)
        self.open_secs = rng.uniform(0.25, 0.45)
        self.tremor = np.zeros(3)
        self.joints = [float(v) for v in observation["state"][:7]]
        world = np.asarray(observation["environment_state"], dtype=np.float64)
        self.hand = world[TCP_POSITION].copy()
        self.gripper = float(self.info["gripper_open_m"])
        self.regrasps = 0
        self._phases(world, first=True)

    def _phases(self, world, first=False):
        """The plan from where the hand is: phase name, goal (a function of the world), bow."""
        info = self.info
        grasp_z, lift_z = info["grasp_height_m"], info["lift_height_m"]
        above = lambda w: np.array([*w[OBJECT_POSITION][:2], grasp_z + 0.1])
        at = lambda w: np.array([*w[OBJECT_POSITION][:2], grasp_z])
        self.start_object_z = float(world[OBJECT_POSITION][2])
        self.plan = [
            ("reach", above, True),
            ("pause", "grasp", False),
            ("descend", at, False),
            ("close", None, False),
            ("lift", lambda w: np.array([*self.grasp_xy, lift_z]), False),
            ("check", None, False),
            ("carry", lambda w: np.array([*w[TARGET_POSITION][:2], lift_z]), True),
            ("pause", "release", False),
            ("lower", lambda w: w[TARGET_POSITION] + np.array([0.0, 0.0, info["release_height_m"]]), False),
            ("open", None, False),
            ("retreat", lambda w: np.array([*w[TARGET_POSITION][:2], lift_z]), False),
            ("hold", None, False),
        ]
        self.phase = 0
        self.phase_steps = 0
        self.leg_start = self.hand.copy()
        self.grasp_xy = world[OBJECT_POSITION][:2].copy()

    def _advance(self, world):
        self.phase += 1
        self.phase_steps = 0
        self.leg_start = self.hand.copy()
        if self.phase < len(self.plan) and self.plan[self.phase][0] == "lift":
            self.grasp_xy = self.hand[:2].copy()

    def __call__(self, observation):
        world = np.asarray(observation["environment_state"], dtype=np.float64)
        if self.phase >= len(self.plan):
            return None
        name, goal, bowed = self.plan[self.phase]
        self.phase_steps += 1
        step_secs = self.phase_steps / self.hz
        open_m = float(self.info["gripper_open_m"])
        if name == "pause":
            if step_secs >= self.pauses[goal]:
                self._advance(world)
        elif name == "close":
            self.gripper = max(0.0, open_m * (1.0 - step_secs / self.close_secs))
            if step_secs >= self.close_secs + 0.2:
                self._advance(world)
        elif name == "open":
            self.gripper = min(open_m, open_m * step_secs / self.open_secs)
            if step_secs >= self.open_secs + 0.2:
                self._advance(world)
        elif name == "check":
            if world[OBJECT_POSITION][2] > self.start_object_z + 0.02:
                self._advance(world)
            elif self.regrasps < 2:
                # It slipped or was missed: open, go back above it, try again.
                self.regrasps += 1
                self.gripper = open_m
                self._phases(world)
            else:
                self.phase = len(self.plan) - 1
        elif name == "hold":
            if step_secs >= 0.8:
                self.phase = len(self.plan)
        else:
            target = goal(world)
            if bowed:
                # A bow sideways that is largest half-way along the leg and gone at its end.
                total = np.linalg.norm(target - self.leg_start) + 1e-9
                left = np.linalg.norm(target - self.hand)
                s = min(1.0, max(0.0, 1.0 - left / total))
                target = target + np.array([*self.bow, 0.0]) * math.sin(math.pi * s)
            speed = self.speed * (0.6 if name in ("descend", "lower") else 1.0)
            delta = target - self.hand
            distance = float(np.linalg.norm(delta))
            step = speed / self.hz
            # Slow down near the goal as a hand does.
            step = min(step, max(distance * 0.5, 0.003))
            self.hand = target.copy() if distance <= step else self.hand + delta / distance * step
            if np.linalg.norm(goal(world) - self.hand) < 0.005:
                self._advance(world)
        # Tremor: an Ornstein-Uhlenbeck process around the intended path, none while grasping.
        scale = 0.0 if name in ("close", "descend", "lower", "open") else 1.0
        self.tremor += -0.3 * self.tremor + self.rng.normal(0.0, 0.0008, size=3)
        commanded = self.hand + scale * self.tremor
        self.joints = self.arm.solve(self.joints, [float(v) for v in commanded], 50)
        return [*self.joints, self.gripper]
