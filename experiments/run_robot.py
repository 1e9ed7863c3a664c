"""Runs an exported policy on the robot: wrist camera + AnySkin -> Policy.act -> xArm, at the policy's rate (6 Hz).

  python experiments/run_robot.py --policy exports/usb --camera 0 --skin /dev/ttyACM0 --arm 192.168.1.200 \
      --out runs/robot/usb_000 [--steps 60] [--realsense] [--max-tactile 400]
  python experiments/run_robot.py --policy exports/usb --out runs/robot/dry --fake      # no hardware
  python experiments/run_robot.py --policy exports/usb --replay runs/robot/usb_000/episode.jsonl

Before the first move the arm stands still while the first 5 skin readings give the tactile baseline: start
with the skin free of contact. Any unsafe observation (bad shape or values, a frozen or looping sensor,
contact above --max-tactile µT), a move beyond --max-step-mm or out of the --workspace box about the start,
adapter timeout, device error, Ctrl-C or SIGTERM stops the arm and ends the episode with a `stop` record;
--boundary-mm also sets a TCP boundary on the arm controller itself (reduced mode). Bad limits are refused. OUT/episode.jsonl logs
every step (observation summary, raw tactile, action, timing) and OUT/frames/ every wrist frame, so --replay
can feed the episode to the policy again. --fake replaces the devices with vital_jax.deploy.fakes (the skin is
a fake board speaking the AnySkin protocol on a pseudo-terminal, read by the real `anyskin` reader).
The devices need the robot extra: pip install -e ".[robot]".
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from common import setup_logging

import numpy as np

from vital_jax.deploy.hardware import MAX_SPEED_MM_S
from vital_jax.deploy.loop import LoopConfig, replay_log, run_episode
from vital_jax.deploy.names import RUNTIMES
from vital_jax.deploy.safety import SafetyConfig

if TYPE_CHECKING:
    from vital_jax.deploy import Policy


def arm_speed_mm_s(policy: Policy) -> float:
    """The speed at which the largest per-step translation the policy may command ends within one period."""
    largest = np.max(np.maximum(np.abs(policy.action_low[:3]), np.abs(policy.action_high[:3])))
    return float(largest) * 1000.0 * policy.control_hz


def _devices(args, policy: Policy, stack: contextlib.ExitStack):
    """(camera, skin, arm, depth camera or None), each closed when `stack` closes."""
    from vital_jax.deploy import fakes
    from vital_jax.deploy.hardware import AnySkin, OpenCVCamera, RealSense, XArm

    if args.fake:
        height = max(2 * policy.image_size, 96)
        camera = fakes.FakeCamera(height, height * 4 // 3)
        board = fakes.AnySkinDevice()
        stack.callback(board.close)
        skin = AnySkin(board.port, timeout_s=args.timeout)
        arm = fakes.FakeArm()
        depth = fakes.FakeDepthCamera() if args.realsense else None
    else:
        if args.arm is None:
            raise SystemExit("--arm IP is required (or --fake for a dry run)")
        camera = OpenCVCamera(int(args.camera) if args.camera.isdigit() else args.camera)
        skin = AnySkin(args.skin, timeout_s=args.timeout)
        arm = XArm(args.arm, speed_mm_s=args.arm_speed or arm_speed_mm_s(policy),
                   boundary_mm=None if args.boundary_mm is None else tuple(args.boundary_mm))
        depth = RealSense() if args.realsense else None
    for device in (camera, skin, arm, depth):
        if device is not None:
            stack.callback(device.close)
    return camera, skin, arm, depth


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", type=Path, required=True, help="an exported policy directory (export.py)")
    parser.add_argument("--runtime", choices=RUNTIMES, default=None,
                        help="what runs the network (default: onnx on a CPU when the export has it, else jax.export)")
    parser.add_argument("--out", type=Path, help="where to write episode.jsonl and frames/")
    parser.add_argument("--steps", type=int, default=LoopConfig.steps, help="control steps in the episode")
    parser.add_argument("--camera", default="0", help="cv2.VideoCapture device index or path")
    parser.add_argument("--skin", default="/dev/ttyACM0", help="the AnySkin board's serial port")
    parser.add_argument("--arm", help="the xArm controller's IP address")
    parser.add_argument("--arm-speed", type=float, help="mm/s (default: one period for the largest step)")
    parser.add_argument("--max-step-mm", type=float, help="refuse a move longer than this per axis, mm (default: the "
                        "export's limits)")
    parser.add_argument("--workspace", type=float, nargs=3, default=LoopConfig.workspace_m, metavar=("X", "Y", "Z"),
                        help="half extents (m) of the box about the start pose the tool must stay in")
    parser.add_argument("--boundary-mm", type=float, nargs=6,
                        metavar=("XMAX", "XMIN", "YMAX", "YMIN", "ZMAX", "ZMIN"),
                        help="the arm controller's own TCP boundary (reduced mode), base frame, mm")
    parser.add_argument("--realsense", action="store_true", help="save one RGB-D snapshot for the reaching phase")
    parser.add_argument("--max-tactile", type=float, default=SafetyConfig.max_tactile_magnitude,
                        help="µT: stop above this baseline-subtracted |B| (all 15 values)")
    parser.add_argument("--max-identical", type=int, default=SafetyConfig.max_identical,
                        help="stop after this many bit-identical readings of a sensor in a row")
    parser.add_argument("--timeout", type=float, default=LoopConfig.camera_timeout_s,
                        help="s: the longest any device call may take")
    parser.add_argument("--frames", action=argparse.BooleanOptionalAction, default=True,
                        help="save every wrist frame (PNG) for --replay")
    parser.add_argument("--fake", action="store_true", help="fake devices: a dry run without hardware")
    parser.add_argument("--replay", type=Path, help="an episode.jsonl to feed to the policy again")
    return parser


def main(argv: list[str] | None = None, clock=None) -> dict:
    """Parses `argv` (sys.argv by default) and runs one episode (or a replay); returns its summary.
    `clock` replaces the real-time clock (tests run the loop without waiting)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    from vital_jax.deploy import Policy

    if args.arm_speed is not None and not 0 < args.arm_speed <= MAX_SPEED_MM_S:
        parser.error(f"--arm-speed must be in (0, {MAX_SPEED_MM_S:g}] mm/s, got {args.arm_speed}")
    try:
        safety = SafetyConfig(max_tactile_magnitude=args.max_tactile, max_identical=args.max_identical)
        config = LoopConfig(steps=args.steps, camera_timeout_s=args.timeout, skin_timeout_s=args.timeout,
                            arm_timeout_s=args.timeout, workspace_m=tuple(args.workspace),
                            max_step_m=None if args.max_step_mm is None else args.max_step_mm / 1000.0)
    except ValueError as error:
        parser.error(str(error))
    log = setup_logging()
    policy = Policy.load(args.policy, safety, args.runtime)
    log.info("policy %s runs on %s", args.policy, policy.runtime)
    if args.replay:
        logged, replayed = replay_log(policy, args.replay)
        difference = float(np.max(np.abs(logged - replayed))) if len(logged) else 0.0
        log.info("replayed %d steps of %s: largest action difference %.3g", len(logged), args.replay, difference)
        return {"steps": len(logged), "max_difference": difference}
    if args.out is None:
        parser.error("--out is required to run an episode")
    with contextlib.ExitStack() as stack:
        camera, skin, arm, depth = _devices(args, policy, stack)
        result = run_episode(policy, camera, skin, arm, args.out / "episode.jsonl", config, clock,
                             args.out / "frames" if args.frames else None, depth)
    log.info("episode %s after %d steps%s; wrote %s", result["reason"], result["steps"],
             f" ({result['message']})" if result["message"] else "", result["log"])
    return result


if __name__ == "__main__":
    sys.exit(0 if main().get("reason", "completed") == "completed" else 1)
