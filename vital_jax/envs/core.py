"""One simulated visuotactile world: `reset(rng) -> State`, `step(state, action) -> State`.

The world is pure and jit-able; batching, episode length and auto-reset are wrappers (`wrappers.py`).
A control step reads top to bottom like the robot:

  1. sanitise the action (non-finite values are zeroed and counted), clip it to the per-step maximum,
  2. turn the relative end-effector delta from the EE heading frame (the hand's yaw) into the world,
  3. over `substeps` physics steps, move the Cartesian target by an equal share of it per step (never more
     than `max_lead` ahead of the measured hand) and track it with the hand's position actuators,
  4. mark a world whose simulation diverged as failed (its last finite state is kept),
  5. read the AnySkin pad and render the wrist camera, compute reward and success.

Units: metres, radians, seconds; tactile in µT after the per-reset baseline is subtracted.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct
from mujoco import mjx
from mujoco.mjx.third_party.mujoco_warp._src.types import OverflowType
from mujoco.mjx.warp import render_context as mjx_render_context

import warp as wp

from vital_jax import parallel, spaces
from vital_jax.images import WHOLE_FRAME, crop_fraction
from vital_jax.envs import tactile

# Warp logs every kernel module it loads; keep warnings, drop the chatter.
wp.config.log_level = max(wp.config.log_level, wp.LOG_WARNING)
from vital_jax.envs.native import NativePhysics, NativeRenderer
from vital_jax.envs.settings import FAR_START, Setting, get_setting
from vital_jax.envs.tasks import Task
from vital_jax.envs.world import HIDDEN, build_model, fixture_bodies, semantic_table

HAND_JOINTS = ("hand/hand_x", "hand/hand_y", "hand/hand_z", "hand/hand_yaw")
SKIN_JOINTS = tuple(f"hand/{name}" for name in tactile.SKIN_JOINTS)
FINGER_JOINTS = ("hand/left_finger", "hand/right_finger")
IMPLS = ("auto", "native", "warp", "jax")


def resolve_impl(impl: str) -> str:
    """The physics backend `impl` names: "auto" (the `cpu` preset) is "native", MuJoCo C, the fastest on a CPU and
    faithful for every task (the card since its world asks for 8 solver iterations: README, "Physics")."""
    if impl not in IMPLS:
        raise ValueError(f"EnvConfig.impl must be one of {IMPLS}, got {impl!r}")
    return "native" if impl == "auto" else impl


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """Everything that shapes a world. Fresh instances come from `env_preset`; override with `replace`.

    Attributes:
      impl: physics backend: "warp" (MJX on MuJoCo Warp; the default, and the path for accelerators), "jax"
        (MJX in pure JAX), "native" (MuJoCo C on every CPU core through a callback, `native.py`: the
        fastest on a CPU, README "Throughput") or "auto" (the `cpu` preset: native; `resolve_impl`).
        `VisuotactileEnv.impl` is the backend it resolved to.
      image_size: side of the square wrist images, pixels.
      supersample: rays per pixel side (1: one ray through each pixel's centre). With k > 1 every camera is
        ray cast at k x image side and each pixel's RGB is the mean of its k x k rays: a camera's pixel
        integrates the light over its area, and on the robot the policy's image is a 640 x 480 frame
        averaged down (`cv2.INTER_AREA`, `deploy.policy`), while one ray a pixel point-samples the scene, so
        an edge a pixel wide jumps a whole pixel as the hand moves a fraction of one. Segmentation and depth
        keep one ray a pixel, the one nearest its centre (at even k half a fine pixel off it). The ray cast
        costs k**2 times as much.
      third_person_size: side of the square third-person RGB-D images, pixels; 0 renders none.
      render_depth: also return `wrist_depth` (metres along the optical axis). Off by default: no policy reads
        it. The third-person camera is RGB-D whenever it is on (the localiser deprojects its pixels).
      control_hz: control rate; 6 for policies (as on the robot), 30 for experts.
      max_speed: largest end-effector speed an action may ask for, m/s per axis; the per-step maximum
        translation is max_speed / control_hz (`vital_jax.spaces.step_limits`).
      max_yaw_speed: largest yaw rate, rad/s.
      max_lead: the Cartesian target never leads the measured hand by more than this, metres (anti-windup,
        checked at every physics step: a blocked tool presses with at most kp * max_lead = 30 kN/m x 1.2 mm
        = 36 N, hand.xml's servo gain). The servo trails a moving setpoint by about 11.5 ms of its motion, so
        the lead also caps the hand's speed near max_lead / 11.5 ms (10 cm/s at 1.2 mm, above max_speed).
      max_yaw_lead: the same for the yaw, rad (kp 20 N m/rad x 0.12 rad = 2.4 N m).
      max_force_z: the largest force the hand's z servo exerts, N, up or down (its actuator's force range);
        0: none but the lead's 36 N. A force-limited z is how compliant and force-controlled arms insert
        (the xArm's force mode with its wrist sensor), and it keeps a press inside what the skin measures:
        the pad's shear joint reaches its stop at 2500 N/m x 2 mm = 5 N, past which a harder push reads
        the same. Off in both presets (README "Physics": what a 3 N limit does to the experts and to cloned
        policies).
      wrist_crop: (side, down): the part of the wrist camera's frame its image shows, a square `side` times
        the frame's side, centred `down` times the frame's side below the frame's centre; (1, 0) is the whole
        frame. The camera's rays go only through that square (MuJoCo's sensor-size and principal-point
        intrinsics), so a crop costs what the whole frame does at `image_size` and packs its pixels more
        densely where the target is: in the 84-degree wrist frame the tool tip and the hole take its lower
        middle (rows 0.36-0.83, columns 0.36-0.64 of the frame over the usb demonstrations; (0.5, 0.125) keeps
        rows 0.375-0.875 and columns 0.25-0.75), and the upper
        third is fingers and backdrop. On the robot the bridge crops the same square of its camera's frame
        (`vital_jax.images.square_resize`). Off in both presets (README "Using the simulator"; what it does for the
        policies: "What the 128 px gain is not").
      workspace_low, workspace_high: bounds of the target, world frame, metres.
      gripper_open, gripper_closed: finger joint targets, metres.
      success_bonus: reward on success; dense_scale: weight of the negative L1 tool-goal distance (1/m).
      tactile: sensor noise and drift.
      naconmax_per_world, njmax: contact and constraint buffers (warp); 0 sizes them from the model's
        contact pairs (12 contacts a pair, for box-box with margin; 4 pyramid rows a contact; limits; equalities).
      max_qvel: a world whose |qvel| exceeds this (or becomes non-finite) has diverged.
    """

    impl: str = "warp"
    image_size: int = 128
    supersample: int = 1
    third_person_size: int = 0
    render_depth: bool = False
    control_hz: float = 6.0
    max_speed: float = 0.06
    max_yaw_speed: float = 0.5
    max_lead: float = 0.0012
    max_yaw_lead: float = 0.12
    max_force_z: float = 0.0
    wrist_crop: tuple[float, float] = WHOLE_FRAME
    workspace_low: tuple[float, float, float] = (-0.45, -0.45, 0.085)
    workspace_high: tuple[float, float, float] = (0.45, 0.45, 0.45)
    gripper_open: float = 0.03
    gripper_closed: float = 0.0
    success_bonus: float = 10.0
    dense_scale: float = 10.0
    tactile: tactile.TactileConfig = tactile.TactileConfig()
    naconmax_per_world: int = 0
    njmax: int = 0
    max_qvel: float = 100.0


def env_preset(name: str) -> EnvConfig:
    """Returns a fresh EnvConfig: "cpu" (64 px wrist images, MuJoCo C physics: the fastest backend on a CPU,
    README "Throughput"; `resolve_impl`) or "paper" (128 px, as in the paper, MJX-Warp: the
    accelerator path)."""
    if name == "cpu":
        return EnvConfig(impl="auto", image_size=64)
    if name == "paper":
        return EnvConfig(image_size=128)
    raise ValueError(f"unknown env preset {name!r}; known: cpu, paper")


def _crop_camera(m: mujoco.MjModel, camera: str, crop) -> None:
    """Points `camera`'s rays through the square `crop` = (side, down) of its frame (`EnvConfig.wrist_crop`).

    At unit focal length the frame spans 2 tan(fovy / 2) on a side. The crop is a sensor `side` times that,
    its centre shifted `down` times that below the optical axis: in MuJoCo's intrinsics (MuJoCo C and Warp
    alike) a principal-point offset cy > 0 moves the view down."""
    side, down = crop_fraction(crop)  # ValueError naming wrist_crop
    cam = m.camera(camera).id
    full = 2.0 * np.tan(0.5 * np.deg2rad(m.cam_fovy[cam]))
    m.cam_sensorsize[cam] = (side * full, side * full)
    m.cam_intrinsic[cam] = (1.0, 1.0, 0.0, down * full)


def move_target(target, measured, delta, lead, low, high, xp):
    """The hand's Cartesian target (x, y, z, yaw; world frame) moved by `delta`, kept within `lead` of the
    `measured` hand (anti-windup) and inside [low, high] (the workspace). `xp` is jax.numpy (MJX, traced) or
    numpy (the native backend's host loop): one controller for every backend."""
    return xp.clip(xp.clip(target + delta, measured - lead, measured + lead), low, high)


@struct.dataclass
class State:
    """One world (or a batch, with a leading axis on every leaf).

    `obs` holds tactile float32 (15,), touch float32 (4,) (the touch memory, `spaces.touch_memory_update`:
    touched, then the executed relative moves since, m), privileged (a dict of float32 poses, never given to
    policies by default) and, once rendered by the batch, wrist_rgb uint8 (H, W, 3), wrist_seg int32 (H, W)
    and wrist_depth float32 (H, W). info holds terminated / truncated / failed flags, the Cartesian target,
    the tactile baseline and drift, the step count, `held_steps` (how many control steps in a row have ended
    with the task's success condition holding: the hold timer), `executed` (the last action as applied,
    clipped to the step limits) and the world's rng."""

    data: mjx.Data
    obs: dict[str, Any]
    reward: jax.Array
    done: jax.Array
    metrics: dict[str, jax.Array]
    info: dict[str, Any]


class VisuotactileEnv:
    """A task's world on the backend `impl` resolves to (MuJoCo C or MJX). `num_worlds` is the batch the renderer is built for (vmap over exactly that)."""

    def __init__(self, task: Task, config: EnvConfig, num_worlds: int = 1, setting: Setting | None = None):
        self.impl = resolve_impl(config.impl)
        self.setting = setting or get_setting("in_domain")
        self.task = dataclasses.replace(task, world=dataclasses.replace(task.world, scenes=self.setting.scenes))
        if not isinstance(config.supersample, int) or config.supersample < 1:
            raise ValueError(f"EnvConfig.supersample must be a whole number >= 1, got {config.supersample!r}")
        self.config, self.num_worlds = config, num_worlds
        self.mj_model = build_model(self.task.world)
        m = self.mj_model
        if config.max_force_z:
            if not (np.isfinite(config.max_force_z) and config.max_force_z > 0):
                raise ValueError(f"EnvConfig.max_force_z must be a force > 0 N (or 0: unlimited), "
                                 f"got {config.max_force_z!r}")
            z = m.actuator("hand/hand_z").id
            m.actuator_forcelimited[z] = 1
            m.actuator_forcerange[z] = (-config.max_force_z, config.max_force_z)
        if tuple(config.wrist_crop) != WHOLE_FRAME:  # the whole frame keeps its field-of-view rays, bit for bit
            _crop_camera(m, "hand/wrist", config.wrist_crop)
        self.substeps = int(round(1.0 / (config.control_hz * m.opt.timestep)))
        if abs(self.substeps * m.opt.timestep * config.control_hz - 1.0) > 1e-3:
            raise ValueError(f"control_hz={config.control_hz} is not a whole number of {m.opt.timestep:.5f} s steps")
        self.ctrl_dt = self.substeps * m.opt.timestep
        self.action_size = 5 if task.gripper_action else 4
        self._hand_qadr = np.array([m.joint(j).qposadr[0] for j in HAND_JOINTS])
        self._skin_qadr = np.array([m.joint(j).qposadr[0] for j in SKIN_JOINTS])
        self._hand_origin = m.body("hand/hand").pos.copy()
        self._ee_site = m.site("hand/ee").id
        self._target_body = self.task.target_body
        self._fixtures = fixture_bodies(m, self.task.target_body)
        self._semantic = jnp.asarray(semantic_table(m))
        self._finger_start = self._finger_start_target()
        self._rest = mujoco.MjData(m)  # the settled start pose, with all derived quantities (host side)
        self._rest.qpos[:] = self._settled_qpos()
        mujoco.mj_forward(m, self._rest)
        self._init_qpos = jnp.asarray(self._rest.qpos)
        # From the task's start site to the ee site at rest (hand at yaw 0), m.
        self._start_site_to_ee = self._rest.site_xpos[self._ee_site] - self._site_or_body_pos(task.start_site)
        self._lead = np.array([config.max_lead] * 3 + [config.max_yaw_lead])
        self._target_low = np.array([*config.workspace_low, -np.pi])
        self._target_high = np.array([*config.workspace_high, np.pi])
        self._joint_offset = np.array([*self._hand_origin, 0.0])
        self.native = None
        if self.impl == "native":
            self.native = NativePhysics(
                m, substeps=self.substeps, joint_offset=self._joint_offset, ee_site=self._ee_site,
                yaw_qadr=int(self._hand_qadr[3]),
                controller=lambda target, measured, delta: move_target(
                    target, measured, delta, self._lead, self._target_low, self._target_high, np))
        # MJX's arrays on this process's own device: its default is the first process's, and the programs close
        # over the model (parallel.local_device).
        self._device = parallel.local_device()
        self.mjx_model = mjx.put_model(m, self._device, impl="warp" if self.impl == "native" else self.impl)
        if self.impl != "jax":
            # The solver runs a fixed, small iteration budget on purpose (speed): do not print when it is used up.
            self.mjx_model = self.mjx_model.tree_replace(
                {"opt._impl.warn_overflow": int(OverflowType.ALL) & ~int(OverflowType.ITERATIONS)})
        # Observation prefix and image side of each rendered camera.
        self._cameras = {"hand/wrist": ("wrist", config.image_size)}
        if config.third_person_size > 0:
            self._cameras["third_person"] = ("third", config.third_person_size)
        active = [m.camera(i).name for i in range(m.ncam) if m.camera(i).name in self._cameras]  # model order
        sizes = [self._cameras[name][1] for name in active]
        # The renderer's options (mujoco_warp.create_render_context's keywords), whichever backend calls it. The
        # emission and per-light ambient terms are compiled in only when a material glows or a light has an
        # ambient colour: both are zero in these worlds, so dropping them changes no pixel.
        self.render_options = dict(
            cam_res=[(size * config.supersample,) * 2 for size in sizes], use_textures=True, use_shadows=False,
            render_rgb=True, render_depth=config.render_depth or config.third_person_size > 0, render_seg=True,
            cam_active=[m.camera(i).name in self._cameras for i in range(m.ncam)], enabled_geom_groups=[0, 1, 2],
            enable_emission=bool(np.any(m.mat_emission > 0)),
            enable_per_light_ambient=bool(np.any(m.light_ambient > 0)))
        if self.native is not None:  # the same renderer from the host, over the physics' threads (native.py)
            self._renderer = NativeRenderer(m, num_worlds, self.native.threads, **self.render_options)
            warp_rc = self._renderer.contexts[0]
        else:
            # The renderer runs on Warp only: pure JAX needs a Warp model of its own.
            self._render_model = mjx.put_model(m, self._device, impl="warp") if self.impl == "jax" else self.mjx_model
            self._render_context = mjx.create_render_context(mjm=m, nworld=num_worlds, **self.render_options)
            warp_rc = mjx_render_context.get(self._render_context.pytree())
        self._pixel_adr = {name: {kind: int(getattr(warp_rc, f"{kind}_adr").numpy()[active.index(name)])
                                  for kind in ("rgb", "seg", "depth")} for name in self._cameras}

    def _site_or_body_pos(self, name: str) -> np.ndarray:
        m = self.mj_model
        if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, name) >= 0:
            return self._rest.site_xpos[m.site(name).id].copy()
        return self._rest.xpos[m.body(name).id].copy()

    def offset_below_ee(self, body: str) -> float:
        """Height (m) of the ee site above a hand body's origin at rest (e.g. "hand/skin_pad")."""
        return float(self._rest.site_xpos[self._ee_site][2] - self._rest.xpos[self.mj_model.body(body).id][2])

    def intrinsics(self, camera: str = "hand/wrist") -> dict[str, float]:
        """Pinhole intrinsics of a rendered camera in pixels: fx, fy, cx, cy, width, height (square pixels;
        the principal point at the image centre, pixel (0, 0)'s centre at (0.5, 0.5))."""
        size = self._cameras[camera][1]
        m, cam = self.mj_model, self.mj_model.camera(camera).id
        if m.cam_sensorsize[cam][1] > 0:  # a cropped camera (`_crop_camera`): focal length and principal point
            (width, height), (fx, fy, cx, cy) = (map(float, m.cam_sensorsize[cam]), map(float, m.cam_intrinsic[cam]))
            return {"fx": size * fx / width, "fy": size * fy / height, "cx": size * (0.5 - cx / width),
                    "cy": size * (0.5 - cy / height), "width": size, "height": size}
        focal = 0.5 * size / np.tan(0.5 * np.deg2rad(m.cam_fovy[cam]))
        return {"fx": focal, "fy": focal, "cx": 0.5 * size, "cy": 0.5 * size, "width": size, "height": size}

    def third_person_calibration(self) -> dict:
        """Intrinsics and the 4x4 camera-to-world extrinsics of the fixed third-person camera, in the OpenCV /
        RealSense camera frame (x right, y down, z forward; MuJoCo's camera looks along its -z with y up)."""
        if "third_person" not in self._cameras:
            raise ValueError("the third-person camera is off: set EnvConfig.third_person_size > 0")
        rest = self._rest
        camera = self.mj_model.camera("third_person").id
        extrinsics = np.eye(4)
        extrinsics[:3, :3] = rest.cam_xmat[camera].reshape(3, 3) @ np.diag([1.0, -1.0, -1.0])
        extrinsics[:3, 3] = rest.cam_xpos[camera]
        return {"intrinsics": self.intrinsics("third_person"), "extrinsics": extrinsics.tolist()}

    # ---- construction helpers (host side, once) -------------------------------------------------------------

    def _settled_qpos(self) -> np.ndarray:
        """qpos with the fingers at their start and the skin sagged under the tool's weight (MuJoCo C)."""
        m = self.mj_model
        d = mujoco.MjData(m)
        d.ctrl[m.actuator("hand/gripper").id] = self._finger_start
        for adr in (m.joint(j).qposadr[0] for j in FINGER_JOINTS):
            d.qpos[adr] = self._finger_start
        for _ in range(int(1.0 / m.opt.timestep)):
            mujoco.mj_step(m, d)
        qpos = d.qpos.copy()
        qpos[self._hand_qadr] = 0.0
        return qpos

    def _finger_start_target(self) -> float:
        """Finger joint target at reset (m): closed on the held tool's width, or the task's gripper command."""
        if self.task.grip_width <= 0.0:
            return float(self._gripper_target(self.task.gripper_start))
        m = self.mj_model
        d = mujoco.MjData(m)
        mujoco.mj_kinematics(m, d)
        pad = m.geom("hand/skin_pad").id
        face = d.geom_xpos[pad][1] - m.geom_size[pad][1] - d.xpos[m.body("hand/hand").id][1]  # closed: pad face y
        return max(0.0, 0.5 * self.task.grip_width - face)

    def _gripper_target(self, command):
        """Finger joint target (m) for a gripper command in [0 (open), 1 (closed)]."""
        c = self.config
        return c.gripper_open + (c.gripper_closed - c.gripper_open) * command

    # ---- the world ------------------------------------------------------------------------------------------

    def reset(self, rng: jax.Array) -> State:
        """Returns a new world of the setting: a target position and a scene drawn from it, and the hand at
        a random point of the start region (the task's, around the target; or the far one)."""
        rng, k_place, k_scene, k_pos, k_yaw, k_base, k_obs = jax.random.split(rng, 7)
        setting = self.setting
        target_xy = jnp.asarray(setting.target_xy)[jax.random.randint(k_place, (), 0, len(setting.target_xy))]
        target = jnp.asarray(self.task.world.target_pos).at[:2].set(target_xy)
        if setting.far_start:
            centre, half = (jnp.asarray(v) for v in FAR_START)
        else:
            centre = target + jnp.asarray(self.task.start_offset) + jnp.asarray(self._start_site_to_ee)
            half = jnp.asarray(self.task.start_half_extent)
        ee = centre + jax.random.uniform(k_pos, (3,), minval=-half, maxval=half)
        yaw = jax.random.uniform(k_yaw, (), minval=-self.task.start_yaw, maxval=self.task.start_yaw)
        ee_target = jnp.concatenate([ee, yaw[None]])
        qpos = self._init_qpos.at[self._hand_qadr].set(self._joint_targets(ee_target))
        data = self._make_data(qpos, ee_target)
        data = self.forward(self._place_scene(data, target, k_scene))
        drift = jnp.zeros(spaces.TACTILE_DIM, jnp.float32)
        skin = qpos[self._skin_qadr]
        readings = jax.vmap(lambda k: tactile.read(k, skin, drift, self.config.tactile))(
            jax.random.split(k_base, self.config.tactile.num_baseline_readings))
        tool_pos = self.task.privileged(self.mj_model, data, target)["tool_pos"]
        info = {"rng": rng, "ee_target": ee_target, "target_pos": target, "tool_pos": tool_pos,
                "tactile_baseline": tactile.baseline(readings), "tactile_drift": drift, "terminated": jnp.array(False), "truncated": jnp.array(False),
                "failed": jnp.array(False), "steps": jnp.array(0, jnp.int32), "held_steps": jnp.array(0, jnp.int32),
                "executed": jnp.zeros(4, jnp.float32)}
        metrics = {"success": jnp.array(0.0), "reward_success": jnp.array(0.0), "reward_distance": jnp.array(0.0),
                   "bad_actions": jnp.array(0.0), "diverged": jnp.array(0.0)}
        obs = {"touch": jnp.zeros(spaces.TOUCH_MEMORY_DIM, jnp.float32)}  # nothing felt before the episode
        state = State(data=data, obs=obs, reward=jnp.array(0.0), done=jnp.array(False), metrics=metrics, info=info)
        return self._score(state, k_obs)

    def step(self, state: State, action: jax.Array) -> State:
        """Applies one relative EE action (dx, dy, dz in m, dyaw in rad[, gripper in 0..1]) for 1/control_hz s."""
        if action.shape != (self.action_size,):
            raise ValueError(f"action must have shape ({self.action_size},) for task {self.task.name!r}, "
                             f"got {action.shape}")
        c = self.config
        bad = ~jnp.all(jnp.isfinite(action))
        action = jnp.where(bad, 0.0, action)
        max_step = jnp.asarray(spaces.step_limits(c.max_speed, c.max_yaw_speed, c.control_hz), jnp.float32)
        delta = jnp.clip(action[:4], -max_step, max_step)
        target = state.info["ee_target"]
        world_delta = jnp.array([*spaces.heading_to_world(delta[0], delta[1], target[3]), delta[2], delta[3]])
        ctrl = state.data.ctrl
        if self.task.gripper_action:
            ctrl = ctrl.at[4].set(self._gripper_target(jnp.clip(action[4], 0.0, 1.0)))

        def substep(_, carry):
            # As a Cartesian controller interpolates its setpoint: the target moves by an equal share of the
            # delta each physics step, never leading the measured hand by more than the lead (anti-windup).
            data, target = carry
            target = move_target(target, self.ee_pose(data), world_delta / self.substeps, self._lead,
                                 self._target_low, self._target_high, jnp)
            data = data.replace(ctrl=data.ctrl.at[:4].set(self._joint_targets(target)))
            return mjx.step(self.mjx_model, data), target

        if self.native is not None:  # the same controller and steps, in MuJoCo C (native.py)
            data, ee_target = self.native.control_step(state.data.replace(ctrl=ctrl), target, world_delta)
        else:
            data, ee_target = jax.lax.fori_loop(0, self.substeps, substep, (state.data.replace(ctrl=ctrl), target))
        diverged = ~(jnp.all(jnp.isfinite(data.qpos)) & jnp.all(jnp.abs(data.qvel) < c.max_qvel))
        data = data.where(diverged, state.data)
        rng, k_drift, k_obs = jax.random.split(state.info["rng"], 3)
        info = {**state.info, "rng": rng, "ee_target": ee_target, "failed": state.info["failed"] | diverged,
                "steps": state.info["steps"] + 1, "executed": delta,
                "tactile_drift": tactile.drift_step(k_drift, state.info["tactile_drift"], self.ctrl_dt, c.tactile)}
        metrics = {**state.metrics, "bad_actions": state.metrics["bad_actions"] + bad,
                   "diverged": state.metrics["diverged"] + diverged}
        return self._score(state.replace(data=data, info=info, metrics=metrics), k_obs)

    # ---- pieces ---------------------------------------------------------------------------------------------

    def forward(self, data):
        """data with the frames (body, geom, site, camera poses) of its state, on the env's backend."""
        return self.native.forward(data) if self.native is not None else mjx.forward(self.mjx_model, data)

    def _make_data(self, qpos: jax.Array, ee_target: jax.Array):
        if self.native is not None:
            data = self.native.make_data(self._rest)
        elif self.impl == "warp":
            contacts = self.config.naconmax_per_world or 12 * self.mj_model.npair
            njmax = self.config.njmax or 4 * contacts + 2 * self.mj_model.njnt + 8 * self.mj_model.neq
            data = mjx.make_data(self.mj_model, self._device, impl="warp", naconmax=contacts * self.num_worlds,
                                 njmax=njmax)
        else:
            data = mjx.make_data(self.mj_model, self._device, impl="jax")
        ctrl = jnp.zeros(self.mj_model.nu).at[:4].set(self._joint_targets(ee_target))
        ctrl = ctrl.at[4].set(self._finger_start)
        return data.replace(qpos=qpos, ctrl=ctrl)

    def _place_scene(self, data: mjx.Data, target: jax.Array, rng: jax.Array) -> mjx.Data:
        """Moves the target's frame to `target` (world, m): its fixtures there, the target itself offset
        within them by the task's jitter; and shows one of the setting's scenes (if any)."""
        m = self.mj_model
        k_scene, k_shift, k_turn = jax.random.split(rng, 3)
        mocap_pos, mocap_quat, qpos = data.mocap_pos, data.mocap_quat, data.qpos
        for fixture in self._fixtures:
            mocap_pos = mocap_pos.at[m.body_mocapid[m.body(fixture).id]].set(target)
        if self.task.world.target_mocap:
            *shift, turn = self.task.target_jitter
            offset = jax.random.uniform(k_shift, (2,), minval=-jnp.array(shift), maxval=jnp.array(shift))
            yaw = jax.random.uniform(k_turn, (), minval=-turn, maxval=turn)
            target_id = m.body_mocapid[m.body(self._target_body).id]
            mocap_pos = mocap_pos.at[target_id].set(target.at[:2].add(offset))
            mocap_quat = mocap_quat.at[target_id].set(jnp.array([jnp.cos(yaw / 2), 0.0, 0.0, jnp.sin(yaw / 2)]))
        else:  # a loose target: its free joint's position, keeping its height above the target frame
            adr = m.joint(m.body(self._target_body).jntadr[0]).qposadr[0]
            rest_xy = self._init_qpos[adr: adr + 2] - jnp.asarray(self.task.world.target_pos[:2])
            qpos = qpos.at[adr: adr + 2].set(target[:2] + rest_xy)
        scenes = self.setting.scenes
        if scenes:
            shown = jax.random.randint(k_scene, (), 0, len(scenes))
            for index in range(len(scenes)):
                cover = m.body_mocapid[m.body(f"scene{index}/cover").id]
                clutter = m.body_mocapid[m.body(f"scene{index}/clutter").id]
                visible = shown == index
                mocap_pos = mocap_pos.at[cover].set(jnp.where(visible, jnp.zeros(3), jnp.asarray(HIDDEN)))
                mocap_pos = mocap_pos.at[clutter].set(
                    jnp.where(visible, target.at[2].set(0.0), jnp.asarray(HIDDEN)))
            quats = jnp.asarray(np.stack([v.light_quat() for v in scenes]))
            mocap_quat = mocap_quat.at[m.body_mocapid[m.body("light_rig").id]].set(quats[shown])
        return data.replace(mocap_pos=mocap_pos, mocap_quat=mocap_quat, qpos=qpos)

    def _joint_targets(self, ee_target: jax.Array) -> jax.Array:
        """Hand joint targets from an EE target (x, y, z, yaw) in the world frame."""
        return ee_target - jnp.asarray(self._joint_offset)

    def ee_pose(self, data: mjx.Data) -> jax.Array:
        """Measured EE pose (x, y, z in m, yaw in rad), world frame."""
        return jnp.concatenate([data.site_xpos[self._ee_site], data.qpos[self._hand_qadr[3:]]])

    def _score(self, state: State, rng: jax.Array) -> State:
        """Reads the skin and the privileged poses, and scores the state (the cameras come from `render`)."""
        c = self.config
        data = state.data
        raw = tactile.read(rng, data.qpos[self._skin_qadr], state.info["tactile_drift"], c.tactile)
        privileged = self.task.privileged(self.mj_model, data, state.info["target_pos"])
        privileged = {**privileged, "ee_pose": self.ee_pose(data)}
        tool_vel = (privileged["tool_pos"] - state.info["tool_pos"]) / self.ctrl_dt
        privileged = {**privileged, "tool_vel": tool_vel}
        # Success: the task's condition (seated, swiped, lifted) has held at the end of hold_steps control steps
        # in a row, i.e. for at least the task's hold_seconds, and completes the task there (the card's read ends
        # as its trailing end passes the head); info["held_steps"] counts the run.
        holds = self.task.holds(self.mj_model, data, privileged, self.ctrl_dt)
        held_steps = jnp.where(holds, state.info["held_steps"] + 1, 0).astype(jnp.int32)
        success = ((held_steps >= self.task.hold_steps(self.ctrl_dt))
                   & self.task.completes(self.mj_model, data, privileged, self.ctrl_dt))
        reward = spaces.reward_terms(privileged["tool_pos"], privileged["goal_pos"], success, c.success_bonus,
                                     c.dense_scale)
        reading = (raw - state.info["tactile_baseline"]).astype(jnp.float32)
        touch = spaces.touch_memory_update(state.obs["touch"], reading, state.info["executed"])
        obs = {**state.obs, "tactile": reading, "touch": touch,
               "privileged": jax.tree.map(lambda x: x.astype(jnp.float32), privileged)}
        terminated = success | state.info["failed"]
        info = {**state.info, "terminated": terminated, "tool_pos": privileged["tool_pos"], "held_steps": held_steps}
        metrics = {**state.metrics, "success": success.astype(jnp.float32), **reward}
        return state.replace(obs=obs, reward=reward["reward_success"] + reward["reward_distance"], done=terminated,
                             info=info, metrics=metrics)

    def render(self, data: mjx.Data) -> dict[str, jax.Array]:
        """Renders the cameras of a batch of `num_worlds` worlds (data with a leading batch axis).

        Returns, for the wrist camera (prefix `wrist_`) and, with third_person_size > 0, the fixed
        third-person camera (prefix `third_`): `_rgb` uint8 (B, H, W, 3), `_seg` int32 Semantic classes
        (B, H, W) and, with render_depth (always for the third-person camera), `_depth` float32 (B, H, W) in metres along the optical axis. The
        Warp renderer owns per-world buffers sized at construction, so it runs on the whole batch outside
        `jax.vmap` (the `Batched` wrapper calls it); on native it runs from the host, over the physics' threads
        (`native.NativeRenderer`: the same images).
        """
        if self.native is not None:
            rgb, depth, geom = self._renderer.render(data)
        else:
            render_data = data if self.impl == "warp" else self._to_render_data(data)
            rc = self._render_context.pytree()
            render_data = mjx.refit_bvh(self._render_model, render_data, rc)
            rgb, depth, seg, _ = mjx.render_with_segmentation(self._render_model, render_data, rc)
            geom = seg[..., 0]
        out, k = {}, self.config.supersample
        for camera, (prefix, size) in self._cameras.items():
            fine, adr = size * k, self._pixel_adr[camera]

            def pixels(buffer, kind):
                return buffer[:, adr[kind]: adr[kind] + fine * fine].reshape(-1, fine, fine)

            packed = pixels(rgb, "rgb")
            channels = jnp.stack([(packed >> 16) & 0xFF, (packed >> 8) & 0xFF, packed & 0xFF], axis=-1)
            if k > 1:  # each pixel the mean of its k x k rays, rounded to the nearest level
                blocks = channels.reshape(-1, size, k, size, k, 3).astype(jnp.float32)
                channels = jnp.round(blocks.mean(axis=(2, 4)))
            out[f"{prefix}_rgb"] = channels.astype(jnp.uint8)
            centre = (slice(None), slice(k // 2, None, k), slice(k // 2, None, k))  # one ray a pixel
            geom_ids = pixels(geom, "seg")[centre]
            out[f"{prefix}_seg"] = self._semantic[jnp.where(geom_ids < 0, self.mj_model.ngeom, geom_ids)]
            if self.config.render_depth or prefix == "third":
                out[f"{prefix}_depth"] = pixels(depth, "depth")[centre]
        return out

    def _to_render_data(self, data: mjx.Data) -> mjx.Data:
        """A batch of Warp Data carrying the poses of a batch of pure-JAX Data (the renderer runs on Warp only).

        Pure-JAX Data holds no light poses, so the lights are drawn where they rest: on this backend a scene
        setting's turned key light is not shown (MJX-Warp and native render it).
        """
        lights = {"light_xpos": jnp.asarray(self._rest.light_xpos), "light_xdir": jnp.asarray(self._rest.light_xdir)}
        fields = ("qpos", "xpos", "xmat", "xquat", "geom_xpos", "geom_xmat", "cam_xpos", "cam_xmat", "site_xpos",
                  "site_xmat")

        def one(world):
            warp = mjx.make_data(self.mj_model, self._device, impl="warp", naconmax=self.num_worlds, njmax=1)
            warp = warp.replace(**{f: getattr(world, f) for f in fields})
            return warp.tree_replace({f"_impl.{k}": v for k, v in lights.items()})

        return jax.vmap(one)(data)
