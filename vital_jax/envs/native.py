"""MuJoCo C as a physics backend of the env (`EnvConfig.impl = "native"`), inside jit-compiled programs.

On a CPU the MJX backends run the insertion worlds 30-40x slower than the C engine on the same MJCF (README,
"Throughput"). This module steps a batch of worlds with MuJoCo C on a pool of threads, one
`jax.pure_callback` per control step for the whole batch (`vmap_method="broadcast_all"`: under the env's
`jax.vmap` the callback receives every world at once), so the rollout, evaluation and online-RL loops stay
single compiled programs; the tactile model, rewards and success read the returned poses exactly as they read MJX's.
`NativeRenderer` runs the MJX-Warp batch renderer on those poses from the host, each thread its slice of the worlds
(Warp runs a CPU kernel on one core; called from here the cameras use every core, as the physics does).

The env state stays pure: `NativeData` holds everything MuJoCo's step depends on (time, qpos, qvel, act,
qacc_warmstart, ctrl, mocap poses) and the poses the env reads (body, geom, site and camera frames), with
MJX's shapes and MJX's timing (after a step the frames are those computed at its start, as in `mjx.step`).
The callback loads each world into a scratch `MjData` (one a world, the worlds split in contiguous slices over
the threads), runs the control step's physics steps with the env's own controller (`core.move_target`, the same
function the MJX path traces, here on numpy over a thread's slice at once), and writes the worlds back: nothing
persists between calls but scratch memory (the first physics step reads the hand's frame from the state passed
in, not from the scratch). Between control steps the state is float32, as MJX's.

MuJoCo's automatic reset of a diverged world (it would silently restart it from qpos0) is disabled, so a
blown-up world comes back non-finite and the env marks it failed, as on MJX.
"""

from __future__ import annotations

import concurrent.futures
import copy
import os
import threading
from typing import Callable

import jax
import jax.numpy as jnp
import mujoco
import mujoco.mjx.third_party.mujoco_warp as mjwarp
import numpy as np
from flax import struct

STATE_FIELDS = ("time", "qpos", "qvel", "act", "qacc_warmstart", "ctrl", "mocap_pos", "mocap_quat")
FRAME_FIELDS = ("xpos", "xquat", "xmat", "geom_xpos", "geom_xmat", "site_xpos", "site_xmat", "cam_xpos", "cam_xmat",
                "light_xpos", "light_xdir")
FIELDS = STATE_FIELDS + FRAME_FIELDS


@struct.dataclass
class NativeData:
    """One world's MuJoCo state and frames, as jax arrays (a batch: a leading axis on every leaf).

    Shapes as mjx.Data's: time (), qpos (nq,), qvel (nv,), act (na,), qacc_warmstart (nv,), ctrl (nu,),
    mocap_pos (nmocap, 3), mocap_quat (nmocap, 4), xpos (nbody, 3), xquat (nbody, 4), xmat (nbody, 3, 3),
    geom_, site_, cam_ xpos (n, 3) / xmat (n, 3, 3), and light_xpos / light_xdir (nlight, 3) (the key light hangs
    from a mocap body that a scene setting turns)."""

    time: jax.Array
    qpos: jax.Array
    qvel: jax.Array
    act: jax.Array
    qacc_warmstart: jax.Array
    ctrl: jax.Array
    mocap_pos: jax.Array
    mocap_quat: jax.Array
    xpos: jax.Array
    xquat: jax.Array
    xmat: jax.Array
    geom_xpos: jax.Array
    geom_xmat: jax.Array
    site_xpos: jax.Array
    site_xmat: jax.Array
    cam_xpos: jax.Array
    cam_xmat: jax.Array
    light_xpos: jax.Array
    light_xdir: jax.Array

    def where(self, done: jax.Array, other: NativeData) -> NativeData:
        """`other` where `done`, else self (mjx.Data.where's meaning)."""
        return jax.tree.map(lambda x, y: jnp.where(done, x, y), other, self)


def _shapes(model: mujoco.MjModel) -> dict[str, tuple[int, ...]]:
    """The mjx shape of one world's fields."""
    data = mujoco.MjData(model)
    values = {f: np.asarray(getattr(data, f)) for f in FIELDS}
    return {f: (v.shape[0], 3, 3) if f.endswith("xmat") else v.shape for f, v in values.items()}


def world_slices(worlds: int, threads: int) -> list[list[int]]:
    """The world indices split into at most `threads` contiguous, non-empty slices (one a thread)."""
    slices = [list(range(t * worlds // threads, (t + 1) * worlds // threads)) for t in range(threads)]
    return [s for s in slices if s]


def run_sliced(pool: concurrent.futures.ThreadPoolExecutor | None, work: Callable, slices: list) -> None:
    """Calls work(slice) for every slice, one a thread of `pool` (inline without a pool or with one slice)."""
    if pool is None or len(slices) < 2:
        for s in slices:
            work(s)
    else:
        list(pool.map(work, slices))


class NativePhysics:
    """Steps batches of worlds of one MjModel with MuJoCo C on `threads` threads (default: every core).

    `controller(target, measured, delta) -> target` (numpy, (worlds, 4) each) moves the hands' Cartesian targets
    one physics step; `joint_offset` (4,) turns a target into the hand's actuator setpoints (target - offset);
    `ee_site` and `yaw_qadr` say where the measured hand pose (x, y, z, yaw) is read."""

    def __init__(self, model: mujoco.MjModel, *, substeps: int, controller: Callable, joint_offset: np.ndarray,
                 ee_site: int, yaw_qadr: int, threads: int | None = None):
        self.model = copy.copy(model)
        # A diverged world must come back non-finite (the env fails it), not silently restarted from qpos0.
        self.model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_AUTORESET
        self.substeps, self.controller = substeps, controller
        self.joint_offset = np.asarray(joint_offset, np.float64)
        self.ee_site, self.yaw_qadr = ee_site, yaw_qadr
        self.threads = threads or os.cpu_count() or 1
        self._scratch: list[mujoco.MjData] = []
        # XLA may run independent callbacks at once; the scratch memory serves one at a time.
        self._lock = threading.Lock()
        self._pool = concurrent.futures.ThreadPoolExecutor(self.threads) if self.threads > 1 else None
        self._shapes = _shapes(self.model)

    # ---- jax side -------------------------------------------------------------------------------------------

    def make_data(self, rest: mujoco.MjData) -> NativeData:
        """A world at `rest`'s state and frames (host MjData), as NativeData."""
        return NativeData(**{f: jnp.asarray(np.asarray(getattr(rest, f), np.float32).reshape(self._shapes[f]))
                             for f in FIELDS})

    def forward(self, data: NativeData) -> NativeData:
        """The frames of `data`'s state (mj_forward); the state is unchanged."""
        frames = jax.pure_callback(self._forward_host, self._frame_shapes(data), *self._state(data),
                                   vmap_method="broadcast_all")
        return data.replace(**dict(zip(FRAME_FIELDS, frames)))

    def control_step(self, data: NativeData, ee_target: jax.Array, world_delta: jax.Array):
        """One control step's `substeps` physics steps, the hand's target moved by the controller each step
        towards `ee_target + world_delta`; returns (data, the final target)."""
        out_shapes = (*self._state_shapes(data), *self._frame_shapes(data),
                      jax.ShapeDtypeStruct(ee_target.shape, jnp.float32))
        # The hand as the state's frames measured it (MuJoCo's frames in a scratch MjData are another world's).
        measured_xyz = data.site_xpos[..., self.ee_site, :]
        *fields, target = jax.pure_callback(self._step_host, out_shapes, *self._state(data), measured_xyz,
                                            ee_target, world_delta, vmap_method="broadcast_all")
        return data.replace(**dict(zip(FIELDS, fields))), target

    def _state(self, data: NativeData) -> list[jax.Array]:
        return [getattr(data, f) for f in STATE_FIELDS]

    def _state_shapes(self, data: NativeData):
        return [jax.ShapeDtypeStruct(getattr(data, f).shape, jnp.float32) for f in STATE_FIELDS]

    def _frame_shapes(self, data: NativeData):
        batch = data.qpos.shape[:-1]
        return [jax.ShapeDtypeStruct(batch + self._shapes[f], jnp.float32) for f in FRAME_FIELDS]

    # ---- host side ------------------------------------------------------------------------------------------

    def _datas(self, worlds: int) -> list[mujoco.MjData]:
        """One scratch MjData a world (made once; its arena is touched only as far as contacts need)."""
        while len(self._scratch) < worlds:
            self._scratch.append(mujoco.MjData(self.model))
        return self._scratch[:worlds]

    def _run(self, work: Callable[[list[int]], None], worlds: int) -> None:
        """Calls work(world indices) on contiguous slices of the worlds, one a thread (MuJoCo releases the GIL
        while it steps)."""
        run_sliced(self._pool, work, world_slices(worlds, self.threads))

    def _host_state(self, arrays) -> tuple[dict[str, np.ndarray], tuple[int, ...]]:
        """The state fields as float64 arrays with one leading world axis, and the batch shape."""
        batch = np.shape(arrays[STATE_FIELDS.index("qpos")])[:-1]
        worlds = int(np.prod(batch))
        return {f: np.asarray(a, np.float64).reshape((worlds,) + self._shapes[f])
                for f, a in zip(STATE_FIELDS, arrays)}, batch

    def _load(self, d: mujoco.MjData, state: dict[str, np.ndarray], world: int) -> None:
        d.time = float(state["time"][world])
        for f in STATE_FIELDS[1:]:  # after "time"
            getattr(d, f)[...] = state[f][world]

    def _frames(self, d: mujoco.MjData, out: dict[str, np.ndarray], world: int) -> None:
        for f in FRAME_FIELDS:
            out[f][world] = np.asarray(getattr(d, f)).reshape(self._shapes[f])

    def _alloc(self, fields, worlds: int) -> dict[str, np.ndarray]:
        return {f: np.empty((worlds,) + self._shapes[f], np.float32) for f in fields}

    def _forward_host(self, *arrays):
        with self._lock:
            return self._forward_locked(*arrays)

    def _step_host(self, *arrays):
        with self._lock:
            return self._step_locked(*arrays)

    def _forward_locked(self, *arrays):
        state, batch = self._host_state(arrays)
        worlds = state["qpos"].shape[0]
        out = self._alloc(FRAME_FIELDS, worlds)
        datas = self._datas(worlds)

        def work(slice_):
            for world in slice_:
                d = datas[world]
                self._load(d, state, world)
                mujoco.mj_forward(self.model, d)
                self._frames(d, out, world)

        self._run(work, worlds)
        return tuple(out[f].reshape(batch + self._shapes[f]) for f in FRAME_FIELDS)

    def _step_locked(self, *arrays):
        state, batch = self._host_state(arrays[:len(STATE_FIELDS)])
        measured_xyz = np.asarray(arrays[-3], np.float64).reshape(-1, 3)
        ee_target = np.asarray(arrays[-2], np.float64).reshape(-1, 4)
        step_delta = np.asarray(arrays[-1], np.float64).reshape(-1, 4) / self.substeps
        worlds = ee_target.shape[0]
        out = {**self._alloc(FIELDS, worlds), "target": np.empty((worlds, 4), np.float32)}
        datas, ee, yaw = self._datas(worlds), self.ee_site, self.yaw_qadr

        def work(slice_):
            mine = [datas[w] for w in slice_]
            for world, d in zip(slice_, mine):
                self._load(d, state, world)
                d.site_xpos[ee] = measured_xyz[world]  # recomputed by the first mj_step, read before it
            # Views into each world's buffers, made once: the hand's measured position and yaw, its setpoints.
            hand = [(d.site_xpos[ee], d.qpos[yaw:yaw + 1], d.ctrl[:4]) for d in mine]
            target, delta = ee_target[slice_], step_delta[slice_]
            measured = np.empty_like(target)
            step, model = mujoco.mj_step, self.model
            for _ in range(self.substeps):  # the controller on the slice's worlds at once, then one step each
                for j, (xyz, heading, _) in enumerate(hand):
                    measured[j, :3] = xyz
                    measured[j, 3:] = heading
                target = self.controller(target, measured, delta)
                setpoints = target - self.joint_offset
                for j, d in enumerate(mine):
                    hand[j][2][:] = setpoints[j]
                    step(model, d)
            for world, d in zip(slice_, mine):
                for f in STATE_FIELDS:
                    out[f][world] = d.time if f == "time" else getattr(d, f)
                self._frames(d, out, world)
            out["target"][slice_] = target

        self._run(work, worlds)
        return (*(out[f].reshape(batch + self._shapes[f]) for f in FIELDS), out["target"].reshape(batch + (4,)))


RENDER_INPUTS = ("geom_xpos", "geom_xmat", "cam_xpos", "cam_xmat", "light_xpos", "light_xdir")


class NativeRenderer:
    """The MJX-Warp batch renderer (mujoco_warp's `refit_bvh` + `render`) on a batch of native worlds, from the host.

    Warp runs a CPU kernel on one core, and the renderer is most of a camera step's cost (README, "Throughput"), so
    here each of `threads` threads renders a contiguous slice of the `num_worlds` worlds in a render context of its
    own (Warp releases the GIL while a kernel runs). Same kernels and options as `mjx.create_render_context` +
    `mjx.render_with_segmentation`, so the same images; `context_options` are mujoco_warp.create_render_context's
    keyword arguments. The poses come from NativeData (RENDER_INPUTS), one `jax.pure_callback` a batch."""

    def __init__(self, model: mujoco.MjModel, num_worlds: int, threads: int, **context_options):
        self.num_worlds = num_worlds
        self._model = mjwarp.put_model(model)
        self._slices = world_slices(num_worlds, threads)
        rest = mujoco.MjData(model)
        mujoco.mj_forward(model, rest)
        self._datas = [mjwarp.put_data(model, rest, nworld=len(s)) for s in self._slices]
        self.contexts = [mjwarp.create_render_context(model, nworld=len(s), **context_options)
                         for s in self._slices]
        self._pool = concurrent.futures.ThreadPoolExecutor(len(self._slices)) if len(self._slices) > 1 else None
        self._lock = threading.Lock()
        first = self.contexts[0]
        self._widths = {"rgb": first.rgb_data.shape[1], "depth": first.depth_data.shape[1],
                        "seg": first.seg_data.shape[1]}
        for index in range(len(self._slices)):  # compile (or load) the kernels once, before threads share them
            self._render_slice(index)

    def render(self, data: NativeData) -> tuple[jax.Array, jax.Array, jax.Array]:
        """Renders a batch of `num_worlds` worlds (leading axis). Returns Warp's packed outputs over the active
        cameras' pixels, one row a world: rgb uint32 (B, P_rgb) as 0xRRGGBB, depth float32 (B, P_depth) in metres
        along the optical axis, and the geom id int32 (B, P_seg) seen by each pixel (-1: none)."""
        batch = data.qpos.shape[:-1]
        if batch != (self.num_worlds,):
            raise ValueError(f"render: got worlds of batch shape {batch}, the renderer is built for "
                             f"({self.num_worlds},)")
        out = (jax.ShapeDtypeStruct(batch + (self._widths["rgb"],), jnp.uint32),
               jax.ShapeDtypeStruct(batch + (self._widths["depth"],), jnp.float32),
               jax.ShapeDtypeStruct(batch + (self._widths["seg"],), jnp.int32))
        return jax.pure_callback(self._render_host, out, *(getattr(data, f) for f in RENDER_INPUTS))

    def _render_slice(self, index: int) -> None:
        mjwarp.refit_bvh(self._model, self._datas[index], self.contexts[index])
        mjwarp.render(self._model, self._datas[index], self.contexts[index])

    def _render_host(self, *poses):
        with self._lock:
            rgb = np.empty((self.num_worlds, self._widths["rgb"]), np.uint32)
            depth = np.empty((self.num_worlds, self._widths["depth"]), np.float32)
            seg = np.empty((self.num_worlds, self._widths["seg"]), np.int32)

            def work(index):
                worlds = slice(self._slices[index][0], self._slices[index][-1] + 1)
                d, rc = self._datas[index], self.contexts[index]
                for field, pose in zip(RENDER_INPUTS, poses):
                    target = getattr(d, field).numpy()  # a view of the Warp array's host memory
                    target[...] = np.asarray(pose[worlds]).reshape(target.shape)
                self._render_slice(index)
                rgb[worlds], depth[worlds] = rc.rgb_data.numpy(), rc.depth_data.numpy()
                seg[worlds] = rc.seg_data.numpy()[..., 0]  # (geom id, object type) pairs: the id

            run_sliced(self._pool, work, list(range(len(self._slices))))
            return rgb, depth, seg
