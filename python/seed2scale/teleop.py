"""Record seed demonstrations with the keyboard, in a window, as the dataset ``s2s run --seeds``
takes:

    python -m seed2scale.teleop --task cylinder-to-box --out my-seeds

Needs pygame (``pip install pygame``) and a display. The window shows the front and wrist
cameras. Keys (held keys move the hand; speed with ``--speed``):

  arrows    move the hand over the table (up/down: away from/towards the robot's base, along x;
            left/right: along y)
  w / s     raise / lower the hand
  space     close / open the gripper
  enter     end the episode: kept if the task succeeded (or with --keep-failures)
  backspace discard the episode and start it again
  escape    save what was kept and quit

Episodes start with the object at the task's seed starts (the centres of the start area's
quadrants, as the expert's seeds), one after another, until ``--episodes`` are kept. Nothing is
written until the end: the dataset appears whole at ``--out``, or not at all.
"""

import argparse
import os
import sys

import numpy as np

from . import _native



def seed_starts(task):
    """The centres of the task's start area's quadrants (the engine's default seed starts)."""
    x_min, x_max, y_min, y_max = _native.Pool(task, num_envs=1, image_size=0).start_area
    lerp = lambda a, b, t: a + (b - a) * t
    return [(lerp(x_min, x_max, fx), lerp(y_min, y_max, fy)) for fy in (0.25, 0.75) for fx in (0.25, 0.75)]


class Teleop:
    """The hand's position and gripper from key presses, turned into joint targets by the arm's
    inverse kinematics. Independent of the window, so that it can be driven without one."""

    def __init__(self, task, speed_m_s=0.15):
        self.arm = _native.Arm(task)
        self.info = _native.task_info(task)
        self.step_m = speed_m_s / float(self.info["control_hz"])

    def reset(self, observation):
        world = observation["environment_state"]
        self.hand = np.array(world[7:10], dtype=np.float64)
        self.joints = [float(v) for v in observation["state"][:7]]
        self.closed = False

    def toggle_gripper(self):
        self.closed = not self.closed

    def action(self, held):
        """The action for one control step with the keys in ``held`` down."""
        d = self.step_m
        moves = {"up": (d, 0, 0), "down": (-d, 0, 0), "left": (0, d, 0), "right": (0, -d, 0), "w": (0, 0, d), "s": (0, 0, -d)}
        for key in held:
            if key in moves:
                self.hand = self.hand + np.array(moves[key])
        self.hand[2] = max(self.hand[2], float(self.info["grasp_height_m"]) - 0.01)
        self.joints = self.arm.solve(self.joints, [float(v) for v in self.hand], 50)
        return [*self.joints, 0.0 if self.closed else float(self.info["gripper_open_m"])]


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m seed2scale.teleop", description="Record seed demonstrations with the keyboard.")
    parser.add_argument("--task", default="cylinder-to-box", help="a built-in task name or a task.toml path")
    parser.add_argument("--out", required=True, help="the dataset directory to write (must not exist)")
    parser.add_argument("--episodes", type=int, default=4, help="episodes to keep (default 4, as the paper)")
    parser.add_argument("--image-size", type=int, default=96, help="the cameras' side in pixels: the run's image-size (default 96)")
    parser.add_argument("--speed", type=float, default=0.15, help="the hand's speed while a key is held, m/s (default 0.15)")
    parser.add_argument("--scale", type=int, default=4, help="window pixels per camera pixel (default 4)")
    parser.add_argument("--keep-failures", action="store_true", help="keep an ended episode even if the task did not succeed")
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error(f"--episodes must be at least 1, got {args.episodes}")
    if not 0.01 <= args.speed <= 1.0:
        parser.error(f"--speed must be within 0.01-1 m/s, got {args.speed}")
    if not 16 <= args.image_size <= 480:
        parser.error(f"--image-size must be within 16-480 pixels, got {args.image_size}")
    if not 1 <= args.scale <= 16:
        parser.error(f"--scale must be within 1-16, got {args.scale}")
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    try:
        import pygame
    except ImportError:
        sys.exit("error: the teleoperation window needs pygame: pip install pygame")
    try:
        recorder = _native.Recorder(args.task, args.out, image_size=args.image_size)
    except ValueError as e:
        # Bad input, as argparse's own errors: one line, exit 2.
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
    teleop = Teleop(args.task, args.speed)
    starts = seed_starts(args.task)
    pygame.init()
    size = args.image_size * args.scale
    screen = pygame.display.set_mode((2 * size, size + 24))
    pygame.display.set_caption(f"seed2scale teleop: {teleop.info['instruction']}")
    font = pygame.font.Font(None, 22)
    clock = pygame.time.Clock()
    names = {pygame.K_UP: "up", pygame.K_DOWN: "down", pygame.K_LEFT: "left", pygame.K_RIGHT: "right", pygame.K_w: "w", pygame.K_s: "s"}
    held = set()
    start_index = 0
    observation = recorder.reset(*starts[0])
    teleop.reset(observation)
    success = False
    steps = 0
    quit_asked = False
    while not quit_asked and recorder.episodes < args.episodes:
        ended = None
        for event in pygame.event.get():
            if event.type == pygame.QUIT:
                quit_asked = True
            elif event.type == pygame.KEYDOWN:
                if event.key in names:
                    held.add(names[event.key])
                elif event.key == pygame.K_SPACE:
                    teleop.toggle_gripper()
                elif event.key == pygame.K_RETURN:
                    ended = "end"
                elif event.key == pygame.K_BACKSPACE:
                    ended = "discard"
                elif event.key == pygame.K_ESCAPE:
                    quit_asked = True
            elif event.type == pygame.KEYUP and event.key in names:
                held.discard(names[event.key])
        if quit_asked:
            break
        if steps >= teleop.info["max_steps"] and ended is None:
            ended = "end"
        if ended is not None:
            keep = ended == "end" and (success or args.keep_failures)
            _, done = recorder.end_episode(keep=keep)
            print(f"episode {'kept' if keep else 'discarded'} ({steps} steps, {'succeeded' if done else 'not succeeded'}); {recorder.episodes} of {args.episodes} kept", flush=True)
            if keep:
                start_index += 1
            if recorder.episodes < args.episodes:
                observation = recorder.reset(*starts[start_index % len(starts)])
                teleop.reset(observation)
                success, steps = False, 0
            continue
        observation, success = recorder.step(teleop.action(held))
        steps += 1
        for i, camera in enumerate(("front", "wrist")):
            pixels = np.frombuffer(observation["images"][camera], dtype=np.uint8).reshape(args.image_size, args.image_size, 3)
            surface = pygame.surfarray.make_surface(np.ascontiguousarray(pixels.transpose(1, 0, 2)))
            screen.blit(pygame.transform.scale(surface, (size, size)), (i * size, 0))
        status = f"episode {recorder.episodes + 1}/{args.episodes}  step {steps}/{teleop.info['max_steps']}  gripper {'closed' if teleop.closed else 'open'}  {'SUCCESS' if success else ''}"
        screen.fill((0, 0, 0), (0, size, 2 * size, 24))
        screen.blit(font.render(status, True, (255, 255, 255)), (6, size + 4))
        pygame.display.flip()
        clock.tick(teleop.info["control_hz"])
    pygame.quit()
    try:
        recorder.end_episode(keep=False)
    except ValueError:
        pass
    if recorder.episodes == 0:
        sys.exit("error: no episode was kept: nothing written")
    path = recorder.save()
    print(f"wrote {recorder.episodes} episodes to {path}", flush=True)


if __name__ == "__main__":
    main()
