"""The robot loop: observe -> `Policy.act` -> move, at the policy's control rate, logged step by step.

`run_episode` reads the tactile baseline with the arm still, then runs `steps` control steps. Every adapter
call has a timeout; an unsafe observation (`UnsafeInput`), a timeout or a device error (any exception a
device raises becomes a `HardwareError` naming it) stops the arm and ends the episode, logged with its reason —
nothing is retried, and no action is sent after a failed check. Before every move the action is checked
against the loop's own limits (`LoopConfig`: the largest step and the workspace, a box about where the
episode started, tracked from the commanded moves), and refused with a `SafetyStop` beyond them. Any other
exception (Ctrl-C, SIGTERM, a bug) stops the arm too, writes the `stop` record, and is raised again.

The log is JSONL, one record a line, flushed as it goes (a crash keeps what happened before it):
  {"event": "start", ...}      the policy, its limits, the safety and loop settings
  {"event": "warm_up", ...}    the seconds the forward pass took to compile, before the first step, and
                               the runtime that runs it (`Policy.runtime`)
  {"event": "rgbd", ...}       the optional RGB-D snapshot for the reaching phase (an .npz beside the log)
  {"event": "calibrate", ...}  each raw baseline reading, then the baseline
  {"event": "step", ...}       step, t_s, image summary (shape, per-channel mean, min, max) and frame file,
                               raw tactile (µT), tactile magnitude (µT), action, timing_ms, overrun (or
                               refused_action: the action the loop's limits stopped)
  {"event": "stop" | "end"}    why the episode ended (a stop record is written for every ending but a
                               completed one: unsafe input, a timeout, a device error, Ctrl-C, SIGTERM)
With the frames saved (`frames_dir`), `replay_log` feeds the logged observations to a policy again: the same
policy reproduces the logged actions exactly.
"""

from __future__ import annotations

import dataclasses
import json
import signal
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

import cv2
import numpy as np

from vital_jax.deploy.hardware import (AdapterTimeout, Arm, Camera, DepthCamera, HardwareError, Skin,
                                       call_with_timeout)
from vital_jax.deploy.safety import SafetyStop, UnsafeInput, tactile_magnitude
from vital_jax.spaces import heading_to_world

if TYPE_CHECKING:
    from vital_jax.deploy.policy import Policy

STOPPING = (UnsafeInput, AdapterTimeout, HardwareError)


class Terminated(BaseException):
    """SIGTERM arrived during an episode (raised in the loop so that the arm stops and the log is closed)."""


class Clock(Protocol):
    def now(self) -> float:
        """Monotonic seconds."""

    def sleep(self, seconds: float) -> None: ...


class SystemClock:
    def now(self) -> float:
        return time.monotonic()

    def sleep(self, seconds: float) -> None:
        time.sleep(max(seconds, 0.0))


@dataclasses.dataclass(frozen=True)
class LoopConfig:
    """Attributes:
      steps: control steps in an episode (60 = 10 s at 6 Hz).
      camera_timeout_s, skin_timeout_s, arm_timeout_s: the longest each adapter call may take, s.
      max_step_m, max_step_rad: the largest |dx|, |dy|, |dz| (m) and |dyaw| (rad) one move may ask for; a
        policy's actions are already clipped to its exported limits, these are the loop's own, lower ones
        (None: the export's).
      workspace_m: half extents (x, y, z, m, base frame) of the box about the episode's start pose the
        commanded tool point must stay in (the insertions move a few cm); a move that would leave it is
        refused. `XArm(boundary_mm=...)` sets the same kind of box on the controller itself (reduced mode).
    """

    steps: int = 60
    camera_timeout_s: float = 0.5
    skin_timeout_s: float = 0.5
    arm_timeout_s: float = 0.5
    max_step_m: float | None = None
    max_step_rad: float | None = None
    workspace_m: tuple[float, float, float] = (0.15, 0.15, 0.10)

    def __post_init__(self):
        if isinstance(self.steps, bool) or not isinstance(self.steps, int) or self.steps < 1:
            raise ValueError(f"LoopConfig: steps must be a positive integer, got {self.steps!r}")
        for name in ("camera_timeout_s", "skin_timeout_s", "arm_timeout_s"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and 0 < value < 60):
                raise ValueError(f"LoopConfig: {name} must be in (0, 60) s, got {value!r}")
        for name, top in (("max_step_m", 0.05), ("max_step_rad", 0.5)):
            value = getattr(self, name)
            if value is not None and not (isinstance(value, (int, float)) and 0 < value <= top):
                raise ValueError(f"LoopConfig: {name} must be in (0, {top}], got {value!r}")
        if len(self.workspace_m) != 3 or not all(isinstance(v, (int, float)) and 0 < v <= 1 for v in self.workspace_m):
            raise ValueError(f"LoopConfig: workspace_m must be three half extents in (0, 1] m, got {self.workspace_m!r}")


class _Limits:
    """The loop's check of every move before it is sent: the step limits, then the workspace box, about the
    start, of the pose the commanded moves add up to (dead reckoning, as the arm's relative moves add)."""

    def __init__(self, config: LoopConfig):
        self.config, self.pose = config, np.zeros(4)  # x, y, z (m, base frame, from the start), yaw (rad)

    def check(self, action: np.ndarray) -> None:
        c = self.config
        step = np.abs(np.asarray(action[:4], np.float64))
        if c.max_step_m is not None and step[:3].max() > c.max_step_m:
            raise SafetyStop(f"move {step[:3].max() * 1e3:.2f} mm is beyond the loop's step limit "
                             f"{c.max_step_m * 1e3:.2f} mm")
        if c.max_step_rad is not None and step[3] > c.max_step_rad:
            raise SafetyStop(f"turn {step[3]:.4f} rad is beyond the loop's step limit {c.max_step_rad:.4f} rad")
        moved = self.pose + [*heading_to_world(float(action[0]), float(action[1]), self.pose[3]), float(action[2]),
                             float(action[3])]
        outside = np.abs(moved[:3]) > np.asarray(c.workspace_m)
        if np.any(outside):
            axis = "xyz"[int(np.flatnonzero(outside)[0])]
            raise SafetyStop(f"move would take the tool to {moved[:3].round(4).tolist()} m from the start, outside "
                             f"the workspace (±{c.workspace_m} m; {axis} exceeded)")
        self.pose = moved


def _device_call(function, timeout_s: float, what: str):
    """call_with_timeout, with any exception the device raises other than the loop's own (a serial port
    unplugged, an SDK error) turned into a HardwareError naming the device."""
    try:
        return call_with_timeout(function, timeout_s, what)
    except (AdapterTimeout, HardwareError):
        raise
    except Exception as error:
        raise HardwareError(f"{what}: {type(error).__name__}: {error}") from error


def _is_rgb(image) -> bool:
    return isinstance(image, np.ndarray) and image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] == 3


def _image_summary(image) -> dict:
    """Shape, per-channel mean, min and max of a uint8 RGB image; type and shape of anything else (which the
    policy then refuses), so the record of a bad frame is still written."""
    if not _is_rgb(image) or image.size == 0:
        return {"type": type(image).__name__, "dtype": str(getattr(image, "dtype", None)),
                "shape": list(np.shape(image))}
    return {"shape": list(image.shape), "mean": image.reshape(-1, 3).mean(0).round(2).tolist(),
            "min": int(image.min()), "max": int(image.max())}


def _values(reading) -> list | str:
    """A sensor reading as JSON: its numbers (float32 values round-trip exactly), or its repr if it is not real."""
    array = np.asarray(reading)
    return array.tolist() if array.dtype.kind in "fiub" else repr(reading)


class _Log:
    def __init__(self, path: Path):
        path.parent.mkdir(parents=True, exist_ok=True)
        self.file = path.open("w")

    def write(self, record: dict) -> None:
        self.file.write(json.dumps(record) + "\n")
        self.file.flush()


def run_episode(policy: Policy, camera: Camera, skin: Skin, arm: Arm, log_path: Path,
                config: LoopConfig | None = None, clock: Clock | None = None, frames_dir: Path | None = None,
                depth_camera: DepthCamera | None = None) -> dict:
    """Runs one episode; returns {"reason": "completed" or the stopping error's class, "message", "steps"}.

    Args:
      log_path: the JSONL log to write (replaced).
      config: steps and timeouts (LoopConfig()).
      clock: the loop's time source (SystemClock; a fake one runs the loop without waiting).
      frames_dir: where to save every wrist frame as a lossless PNG (frames/00000.png, ...), for replay.
      depth_camera: an RGB-D camera whose one snapshot before the episode is saved for the reaching phase.
    """
    config, clock = config or LoopConfig(), clock or SystemClock()
    log_path = Path(log_path).resolve()
    frames_dir = None if frames_dir is None else Path(frames_dir).resolve()
    log = _Log(log_path)
    period = 1.0 / policy.control_hz
    log.write({"event": "start", "policy": str(policy.directory), "task": policy.spec["task"],
               "method": policy.config.method, "control_hz": policy.control_hz,
               "action_names": policy.spec["action"]["names"], "action_low": policy.action_low.tolist(),
               "action_high": policy.action_high.tolist(), "safety": dataclasses.asdict(policy.safety),
               "loop": dataclasses.asdict(config), "wall_time": time.time()})
    log.write({"event": "warm_up", "compile_s": round(policy.warm_up(), 3), "runtime": policy.runtime})
    step, limits = 0, _Limits(config)
    previous_handler = _on_sigterm()
    try:
        if depth_camera is not None:
            rgb, depth = _device_call(depth_camera.read, config.camera_timeout_s, "depth camera")
            snapshot = log_path.with_name(log_path.stem + "_rgbd.npz")
            np.savez_compressed(snapshot, rgb=rgb, depth=depth)
            log.write({"event": "rgbd", "file": snapshot.name, "intrinsics": depth_camera.intrinsics()})
        policy.reset()
        ready = False
        while not ready:
            reading = _device_call(skin.read, config.skin_timeout_s, "skin")
            log.write({"event": "calibrate", "tactile_raw": _values(reading)})
            ready = policy.calibrate(reading)
        log.write({"event": "calibrate", "baseline": policy.baseline.tolist()})
        if frames_dir is not None:
            frames_dir.mkdir(parents=True, exist_ok=True)
        start = clock.now()
        for step in range(config.steps):
            tick = clock.now()
            image = _device_call(camera.read, config.camera_timeout_s, "camera")
            tactile = _device_call(skin.read, config.skin_timeout_s, "skin")
            observed = clock.now()
            record = {"event": "step", "step": step, "t_s": round(tick - start, 6), "image": _image_summary(image),
                      "tactile_raw": _values(tactile)}
            if frames_dir is not None and _is_rgb(image):
                frame = frames_dir / f"{step:05d}.png"
                cv2.imwrite(str(frame), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
                # Relative to the log when beside it, so a copied run directory still replays.
                record["frame"] = str(frame.relative_to(log_path.parent) if frame.is_relative_to(log_path.parent)
                                      else frame)
            try:
                action = policy.act(image, tactile)
            except UnsafeInput:
                log.write(record)  # the observation that stopped the episode, without an action
                raise
            try:
                limits.check(action)
            except UnsafeInput:
                log.write({**record, "refused_action": action.tolist()})
                raise
            acted = clock.now()
            _device_call(lambda: arm.move(action), config.arm_timeout_s, "arm")
            moved = clock.now()
            record.update({"tactile_magnitude": round(tactile_magnitude(np.asarray(tactile) - policy.baseline), 3),
                           "action": action.tolist(),
                           "timing_ms": {name: round(1e3 * seconds, 3) for name, seconds in
                                         (("observe", observed - tick), ("act", acted - observed),
                                          ("move", moved - acted), ("step", moved - tick))},
                           "overrun": moved - tick > period})
            log.write(record)
            clock.sleep(tick + period - clock.now())
    except BaseException as error:  # any failure, Ctrl-C and bugs included, stops the arm first
        result = {"reason": type(error).__name__, "message": str(error), "steps": step}
        try:
            call_with_timeout(arm.stop, config.arm_timeout_s, "arm stop")
        except Exception as stop_error:
            result["message"] += f"; stopping the arm failed too: {stop_error}"
        log.write({"event": "stop", **result})
        log.file.close()
        if not isinstance(error, STOPPING):
            raise
        return {**result, "log": str(log_path)}
    finally:
        _restore_sigterm(previous_handler)
    result = {"reason": "completed", "message": "", "steps": config.steps}
    log.write({"event": "end", **result})
    log.file.close()
    return {**result, "log": str(log_path)}


def _on_sigterm():
    """Makes SIGTERM raise Terminated in the loop (main thread only; elsewhere signals cannot be set and the
    caller's handling stands). Returns the previous handler, or None when nothing was installed."""
    if threading.current_thread() is not threading.main_thread():
        return None

    def handler(signum, frame):
        raise Terminated(f"signal {signal.Signals(signum).name}")

    return signal.signal(signal.SIGTERM, handler)


def _restore_sigterm(previous) -> None:
    if previous is not None:
        signal.signal(signal.SIGTERM, previous)


def read_log(log_path: Path) -> list[dict]:
    return [json.loads(line) for line in Path(log_path).read_text().splitlines()]


def replay_log(policy: Policy, log_path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Feeds a logged episode (with saved frames) to `policy`: (logged actions, replayed actions), each (T, A)."""
    records = read_log(log_path)
    policy.reset()
    for record in records:
        if record["event"] == "calibrate" and "tactile_raw" in record:
            policy.calibrate(np.asarray(record["tactile_raw"], np.float32))
    logged, replayed = [], []
    for record in records:
        if record["event"] != "step" or "action" not in record:
            continue
        if "frame" not in record:
            raise ValueError(f"{log_path}: step {record['step']} has no saved frame (run with frames_dir)")
        frame = Path(record["frame"])
        frame = frame if frame.is_absolute() else Path(log_path).parent / frame
        image = cv2.cvtColor(cv2.imread(str(frame), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
        logged.append(record["action"])
        replayed.append(policy.act(image, np.asarray(record["tactile_raw"], np.float32)))
    return np.asarray(logged, np.float32), np.asarray(replayed, np.float32)
