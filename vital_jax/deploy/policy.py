"""The numpy bridge to a real robot: `Policy.load(DIR)`, `reset()`, `calibrate(tactile)`, `act(image, tactile)`.

One episode on the robot:

    policy = Policy.load("exports/usb")
    policy.reset()
    while not policy.calibrate(skin.read()):   # the arm still, the skin free: the first 5 readings
        pass
    for _ in range(steps):
        action = policy.act(camera.read(), skin.read())   # float32 (A,), clipped to the exported limits
        arm.move(action)

What the bridge does at each `act`, in this order, before anything reaches the network:
  1. checks the image (uint8 (H, W, 3), at least the training size) and the raw tactile reading (float (15,),
     finite, within the sensor's range), and that neither repeats exactly for too long (a frozen stream);
  2. subtracts the tactile baseline and stops on contact above `SafetyConfig.max_tactile_magnitude`, and
     updates the touch memory (`vital_jax.spaces.touch_memory_update`) from the reading and the action it
     returned last, as the simulator does from the executed action;
  3. centre-crops the image to a square (and, for a policy trained on `EnvConfig.wrist_crop`, to that square
     of it) and resizes it to the training size with cv2.INTER_AREA — what the
     dataset pipeline does to real recordings (`vital_jax.images.square_resize`) and what
     `load_dataset` does to simulator frames (square already) when the model's size differs;
  4. runs the one compiled step of the simulator evaluation's actor (`vital_jax.policy.load.make_actor`:
     `bc_actor`, i.e. `bc_chunk` -> `temporal_ensemble`; or, for an RL export, `residual_actor`: the same base
     plus the residual offset) — through one of three runtimes (`RUNTIMES`): the export's ONNX graph run by
     onnxruntime (`vital_jax.deploy.onnx_act`), its ahead-of-time jax.export artefact (`vital_jax.deploy.aot`),
     or the actor traced and jit-compiled at load — with the ensembling buffer kept between calls;
  5. checks the action is finite and clips it to the exported per-step limits.
A failed check raises an `UnsafeInput` (a ValueError) and leaves the ensembling state untouched.

Why a separate `calibrate` instead of `act` collecting the baseline: the baseline must be taken with the skin
free and the arm still, as the simulator takes it at reset and the original robot code does. An `act` that
returned a placeholder action during those readings would have to invent one — and "zero" is not "stay" for
absolute dims (gripper 0 = open would drop a held plug). So the robot loop reads the baseline explicitly
before the first move, and `act` refuses (NotCalibrated) until it is set.
"""

from __future__ import annotations

import functools
import importlib.util
import time
from pathlib import Path

import cv2
import jax
import numpy as np

from vital_jax import config as config_io
from vital_jax import spaces
from vital_jax.agents import bc, residual
from vital_jax.data import Normaliser
from vital_jax.deploy.aot import load_act, observation_example
from vital_jax.deploy.format import ExportError, load_params, read_policy_json
from vital_jax.deploy.names import RUNTIMES
from vital_jax.deploy.onnx_act import INTRA_OP_THREADS, load_onnx_act
from vital_jax.deploy.safety import (BadObservation, NotCalibrated, RepeatDetector, SafetyConfig, SafetyStop,
                                     check_image, check_tactile, tactile_magnitude)
from vital_jax.images import WHOLE_FRAME, crop_fraction, square_resize
from vital_jax.policy.load import make_actor

# How `act` runs the network. "jit" needs no artefact: it traces the actor at load.
# The default is the first of these that the export holds and this machine can run. On a CPU, onnxruntime beat
# XLA's program at the median and in the tail (README, "Deploying on the robot"); elsewhere the jax.export
# artefact runs on the accelerator, and onnxruntime would run on the CPU.
PREFERRED = {"cpu": ("onnx", "jax.export", "jit")}
PREFERRED_ELSEWHERE = ("jax.export", "onnx", "jit")
# The policy.json parameters entry that names each runtime's artefact.
ARTEFACTS = {"jax.export": "act", "onnx": "act_onnx"}


class Policy:
    """An exported policy, loaded for inference on numpy observations (see the module docstring).

    Attributes:
      spec: the policy.json contents.
      config: the BCConfig the network was trained with.
      safety: the SafetyConfig in force.
      action_low, action_high: float32 (A,), the per-step limits every action is clipped to (data units:
        m, rad, 0..1 gripper, at `control_hz`).
      runtime: what runs the network, one of `RUNTIMES`.
      threads: onnxruntime's intra-op threads (the "onnx" runtime only; default `onnx_act.INTRA_OP_THREADS`).
    """

    def __init__(self, spec: dict, config: bc.BCConfig, params, normaliser: Normaliser,
                 safety: SafetyConfig | None = None, directory: Path | None = None, residual_actor_params=None,
                 runtime: str | None = None, threads: int | None = None):
        self.spec, self.config, self.directory = spec, config, directory
        self.safety = safety or SafetyConfig()
        self.action_low = np.asarray(spec["action"]["low"], np.float32)
        self.action_high = np.asarray(spec["action"]["high"], np.float32)
        self.baseline_readings = int(spec["observation"]["tactile"]["baseline_readings"])
        try:  # exports from before the crop show the whole frame
            self.wrist_crop = crop_fraction(spec["observation"]["wrist_rgb"].get("crop", WHOLE_FRAME))
        except (TypeError, ValueError) as error:
            raise ExportError(f"{directory}: observation.wrist_rgb.crop: {error}") from None
        # An RL export is the final ViTaL (or RLPD) policy: base + residual, as the simulator evaluates it.
        rl_config = (config_io.from_dict(residual.RLConfig, spec["residual"]["config"]) if "residual" in spec
                     else None)
        act, self._init_ensemble, params = make_actor(config, params, normaliser, rl_config, residual_actor_params,
                                                      spec["ensemble"]["enabled"], spec["ensemble"]["m"])
        if rl_config is not None and not np.allclose(np.asarray(params[1].offset_scale),
                                                     spec["residual"]["offset_scale"]):
            raise ExportError(f"{directory}: residual offset_scale disagrees with the normalisation statistics")
        self.runtime = self._choose_runtime(runtime)
        if threads is not None and (self.runtime != "onnx" or isinstance(threads, bool) or not isinstance(threads, int)
                                    or threads < 1):
            raise ValueError(f"Policy: threads must be a positive int and only goes with runtime 'onnx', got "
                             f"threads={threads!r} for runtime {self.runtime!r}")
        self.threads = INTRA_OP_THREADS if threads is None and self.runtime == "onnx" else threads
        self._step = self._load_step(act, params)
        self._image_repeats = RepeatDetector("camera", self.safety.max_identical, self.safety.stale_window)
        self._tactile_repeats = RepeatDetector("skin", self.safety.max_identical, self.safety.stale_window)
        self.reset()

    def _choose_runtime(self, runtime: str | None) -> str:
        """`runtime`, checked against what the export holds; None: the first of PREFERRED for this platform
        that the export holds and, for "onnx", that finds onnxruntime installed."""
        held = [r for r in RUNTIMES if r == "jit" or (self.directory is not None
                                                       and self.spec["parameters"].get(ARTEFACTS[r]))]
        if runtime is None:
            runnable = [r for r in PREFERRED.get(jax.default_backend(), PREFERRED_ELSEWHERE) if r in held
                        and (r != "onnx" or importlib.util.find_spec("onnxruntime") is not None)]
            return runnable[0]
        if runtime not in RUNTIMES:
            raise ValueError(f"Policy: runtime must be one of {RUNTIMES}, got {runtime!r}")
        if runtime not in held:
            raise ExportError(f"{self.directory}: no {runtime} artefact (policy.json field "
                              f"parameters.{ARTEFACTS[runtime]}); export it again, or choose one of {held}")
        return runtime

    def _load_step(self, act, params):
        """`step(observation, ensemble) -> (action, ensemble)`: the actor on the policy's parameters, as
        `self.runtime` runs it (no Python model code is traced for the two artefacts)."""
        example = observation_example(self.config.model), self._init_ensemble(None)
        if self.runtime == "onnx":
            return load_onnx_act(self.directory / self.spec["parameters"][ARTEFACTS["onnx"]], params, *example,
                                 threads=self.threads)
        if self.runtime == "jax.export":
            act = load_act(self.directory / self.spec["parameters"][ARTEFACTS["jax.export"]], params, *example)
        else:
            act = jax.jit(act)
        return functools.partial(act, jax.device_put(params))

    @classmethod
    def load(cls, directory: Path, safety: SafetyConfig | None = None, runtime: str | None = None,
             threads: int | None = None) -> "Policy":
        """Reads an exported policy directory (`vital_jax.deploy.format`); ExportError names what is wrong.
        `runtime`: one of RUNTIMES (default: as `PREFERRED` orders them for this machine); `threads`:
        onnxruntime's intra-op threads, for the "onnx" runtime only."""
        directory = Path(directory)
        spec = read_policy_json(directory)
        try:
            config = config_io.from_dict(bc.BCConfig, spec["bc"])
        except (TypeError, ValueError) as error:
            raise ExportError(f"{directory / 'policy.json'}: field 'bc' is not a valid BCConfig ({error})") from None
        normaliser = Normaliser.from_stats(spec["normalisation"])
        template = jax.eval_shape(lambda: bc.init(jax.random.PRNGKey(0), config, normaliser)).params
        params = load_params(directory / spec["parameters"]["base"], template)
        actor = None
        if "residual" in spec:
            rl_config = config_io.from_dict(residual.RLConfig, spec["residual"]["config"])
            feature_dim = config.model.feature_dim
            actor_template = jax.eval_shape(lambda: residual.init(jax.random.PRNGKey(0), rl_config, feature_dim,
                                                                  config.model.action_dim).actor)
            actor = load_params(directory / spec["parameters"]["residual"], actor_template)
        return cls(spec, config, params, normaliser, safety, directory, actor, runtime, threads)

    @property
    def control_hz(self) -> float:
        return float(self.spec["control_hz"])

    @property
    def image_size(self) -> int:
        return self.config.model.image_size

    @property
    def tactile_dim(self) -> int:
        return self.config.model.tactile_dim

    @property
    def baseline(self) -> np.ndarray | None:
        """float32 (15,) µT, the tactile baseline of this episode, or None before calibration."""
        return self._baseline

    def warm_up(self) -> float:
        """Compiles the forward pass on a blank observation and returns the seconds it took, leaving the episode's
        state as it is: the robot loop calls it before an episode, so no control step pays for compilation."""
        start = time.perf_counter()
        blank = {k: np.zeros(v.shape, v.dtype) for k, v in observation_example(self.config.model).items()}
        jax.block_until_ready(self._step(blank, self._ensemble))
        return time.perf_counter() - start

    def reset(self) -> None:
        """Starts an episode: forgets the ensembled predictions, the tactile baseline, the touch memory and the
        repeat counts."""
        self._ensemble = self._init_ensemble(None)
        self._touch = np.zeros(spaces.TOUCH_MEMORY_DIM, np.float32)
        self._last_action = np.zeros(self.config.model.action_dim, np.float32)
        self._calibration: list[np.ndarray] = []
        self._baseline = None
        self._image_repeats.reset()
        self._tactile_repeats.reset()

    def calibrate(self, tactile: np.ndarray) -> bool:
        """Adds one raw skin reading (15,) µT to the baseline; True once `baseline_readings` readings (5) are in
        and the baseline is their per-axis median (`vital_jax.spaces.tactile_baseline`, as in the simulator)."""
        if self._baseline is not None:
            raise RuntimeError("the tactile baseline is already set; call reset() to take a new one")
        reading = self._check_tactile(tactile)
        self._calibration.append(reading)
        if len(self._calibration) == self.baseline_readings:
            self._baseline = spaces.tactile_baseline(np.stack(self._calibration)).astype(np.float32)
        return self._baseline is not None

    def act(self, image: np.ndarray, tactile: np.ndarray | None = None) -> np.ndarray:
        """The action to execute now: float32 (A,) in data units (dx, dy, dz m and dyaw rad in the EE heading
        frame, then absolute dims such as the gripper 0 open .. 1 closed), clipped to the exported limits.

        Args:
          image: uint8 (H, W, 3) RGB wrist image of any resolution with min(H, W) >= the training size.
          tactile: the raw AnySkin reading (15,) µT; required when the policy uses touch (ViSk, ViTaL), and
            still checked (and the contact limit enforced) when given to a policy that does not.
        Raises:
          UnsafeInput (BadObservation, StaleSensor, NotCalibrated, SafetyStop): no action is returned.
        """
        image = check_image(image, int(np.ceil(self.image_size / self.wrist_crop[0])))
        self._image_repeats.update(image)
        if tactile is None:
            if self.config.model.use_tactile:
                raise BadObservation(f"this {self.config.method} policy needs the tactile reading")
            delta = np.zeros(self.tactile_dim, np.float32)
        else:
            reading = self._check_tactile(tactile)
            if self._baseline is None:
                raise NotCalibrated(f"call calibrate() with {self.baseline_readings} readings after reset(), "
                                    f"before act() ({len(self._calibration)} so far)")
            delta = reading - self._baseline
            magnitude = tactile_magnitude(delta)
            if magnitude > self.safety.max_tactile_magnitude:
                raise SafetyStop(f"tactile magnitude {magnitude:.1f} µT exceeds the limit "
                                 f"{self.safety.max_tactile_magnitude:g} µT")
        wrist_rgb = square_resize(image[None], self.image_size, cv2.INTER_AREA, self.wrist_crop)[0]
        touch = spaces.touch_memory_update(self._touch, delta, self._last_action).astype(np.float32)
        action, ensemble = self._step({"wrist_rgb": wrist_rgb, "tactile": delta, "touch": touch}, self._ensemble)
        action = np.asarray(action)
        if not np.all(np.isfinite(action)):
            raise SafetyStop(f"the policy produced a non-finite action {action.tolist()}; reset() before going on")
        action = np.clip(action, self.action_low, self.action_high).astype(np.float32)
        self._ensemble, self._touch, self._last_action = ensemble, touch, action
        return action

    def _check_tactile(self, tactile) -> np.ndarray:
        reading = check_tactile(tactile, self.tactile_dim, self.safety.max_raw_tactile)
        self._tactile_repeats.update(reading)
        return reading
