"""Throughput of the simulated worlds: control steps per second, and where the time goes.

For each physics backend (`impl`: "native", "warp", "jax"), batch size and wrist-image resolution this builds the env
once, jit-compiles `Batched(env).reset` / `.step`, and measures

  * compile_s: wall time of the first reset plus the first step (mostly compilation),
  * steps_per_s: control steps per second summed over the batch (batch * N / seconds) for N steps of a fixed
    action (a slow downward move of the hand, nothing else), waiting for the observation after the last one.

Rows with resolution 0 time the same steps without the camera: `jax.vmap(env.step)` does physics, tactile
and reward only, so the gap to the rendered rows is the cost of rendering. Rows with backend "mujoco_c" run
the same MJCF in plain MuJoCo C, physics alone, with the same control sequence and no env around it (the
ceiling the "native" backend is measured against): an `mujoco.mj_step` loop on one MjData, and
`mujoco.rollout` over a batch of 64 with 2 threads. Every record carries `devices`: the mesh
the worlds are split over (`--host-devices N` forces N CPU host devices). A "matmul" record gives this machine's
fp32 peak (a 2048^3 jit-compiled matmul, best of a few) to quote the throughput against. Every record carries
the 1-minute load average when it was taken (`load_1m`): this machine is shared, so compare rows of one run.

With `--render-profile`, each native rendered row is followed by a "render profile" record: where one batched
render's time goes (`render_profile`), as CPU time of one thread, which other jobs' load barely changes.

    experiments/bench_env.py --task usb --json runs/usb/bench_env.json [--batches 1 16 64]
        [--resolutions 64 128] [--impls native warp jax] [--steps 50] [--control-hz 6] [--render-profile]
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import json
import os
import platform
import time
from pathlib import Path

from common import MATMUL_SIZE, add_device_arguments, matmul_gflops, timed, use_host_devices

import numpy as np

from vital_jax.envs.names import TASKS


DOWN = 0.002  # m per control step (12 mm/s at 6 Hz): over 50 steps the plug reaches the hub and touches it
NATIVE_BATCH, NATIVE_THREADS = 64, 2


def repeated(step, num_steps: int):
    """state -> `step` applied num_steps times."""
    def run(state):
        for _ in range(num_steps):
            state = step(state)
        return state
    return run


def fixed_action(env) -> np.ndarray:
    """The benchmark's action: down by DOWN, no other motion, the gripper (if any) held at its start command."""
    action = np.zeros(env.action_size, np.float32)
    action[2] = -DOWN
    if env.action_size == 5:
        action[4] = env.task.gripper_start
    return action


def bench_mjx(env, num_steps: int, render: bool):
    """Times one env over its env.num_worlds worlds; returns (the last state, a partial record)."""
    import jax
    import jax.numpy as jnp
    from vital_jax import parallel
    from vital_jax.envs import Batched

    if render:
        batched = Batched(env)
        reset, step = jax.jit(batched.reset), jax.jit(batched.step)
    else:  # the worlds split over the mesh as Batched splits them
        reset, step = (jax.jit(parallel.split(jax.vmap(f))) for f in (env.reset, env.step))
    n = env.num_worlds
    actions = jnp.tile(jnp.asarray(fixed_action(env)), (n, 1))
    state, reset_s = timed(reset, jax.random.split(jax.random.key(0), n))
    state, step_s = timed(step, state, actions)
    state, seconds = timed(repeated(lambda s: step(s, actions), num_steps), state)
    return state, {"backend": env.impl, "mode": "render" if render else "physics", "batch": n,
                   "resolution": env.config.image_size if render else 0, "compile_s": reset_s + step_s,
                   "steps_per_s": n * num_steps / seconds}


def bench_mujoco_c(env, state, num_steps: int) -> list[dict]:
    """Plain MuJoCo C on env.mj_model from world 0 of `state`, with the control sequence of `fixed_action`."""
    import mujoco.rollout

    m, substeps = env.mj_model, env.substeps
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:], d.ctrl[:] = (np.asarray(x[0]) for x in (state.data.qpos, state.data.qvel, state.data.ctrl))
    mujoco.mj_forward(m, d)
    d_ctrl = np.zeros(m.nu)
    d_ctrl[:3] = fixed_action(env)[:3]  # the hand's joint targets move with the EE target (no xy or yaw motion)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    start = np.empty(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, d, start, spec)
    controls = d.ctrl + d_ctrl * (1 + np.arange(num_steps * substeps) // substeps)[:, None]

    def control_step(d):
        d.ctrl += d_ctrl
        mujoco.mj_step(m, d, nstep=substeps)
        return d

    _, loop_s = timed(repeated(control_step, num_steps), d)
    with mujoco.rollout.Rollout(nthread=NATIVE_THREADS) as pool:
        datas = [mujoco.MjData(m) for _ in range(NATIVE_THREADS)]
        _, rollout_s = timed(pool.rollout, m, datas, np.tile(start, (NATIVE_BATCH, 1)), controls[None])
    return [{"backend": "mujoco_c", "mode": "mj_step loop", "batch": 1, "resolution": 0, "compile_s": None,
             "steps_per_s": num_steps / loop_s, "threads": 1},
            {"backend": "mujoco_c", "mode": "rollout", "batch": NATIVE_BATCH, "resolution": 0, "compile_s": None,
             "steps_per_s": NATIVE_BATCH * num_steps / rollout_s, "threads": NATIVE_THREADS}]


def render_profile(env, state, repeats: int = 5) -> dict:
    """Where one batched render of the wrist camera goes, with the env's render options: the CPU time of one
    thread (ms, median of `repeats`) for mujoco_warp's BVH refit, the ray cast alone (a context that renders only
    the segmentation: one ray a pixel, no shading), the whole render (ray cast and shading), and the whole render
    without the specular term, over all env.num_worlds worlds on one core; plus what the renderer sees: the geoms
    in its BVH, lights, shadows, textures, and each geom's share of the wrist pixels."""
    import mujoco.mjx.third_party.mujoco_warp as mjwarp
    from vital_jax.envs.native import RENDER_INPUTS

    m, n = env.mj_model, env.num_worlds
    model, data = mjwarp.put_model(m), mjwarp.put_data(m, env._rest, nworld=n)
    for field in RENDER_INPUTS:
        target = getattr(data, field).numpy()
        target[...] = np.asarray(getattr(state.data, field)).reshape(target.shape)
    options = env.render_options
    contexts = {"render": options, "ray_cast": {**options, "render_rgb": False},
                "render_no_specular": {**options, "enable_specular": False}}
    contexts = {name: mjwarp.create_render_context(m, nworld=n, **kw) for name, kw in contexts.items()}

    def cpu_ms(fn) -> float:
        fn()  # compiles (or loads) the kernels
        times = []
        for _ in range(repeats):
            start = time.thread_time()
            fn()
            times.append(time.thread_time() - start)
        return 1e3 * float(np.median(times))

    record = {"refit_cpu_ms": cpu_ms(lambda: mjwarp.refit_bvh(model, data, contexts["render"]))}
    for name, rc in contexts.items():
        record[f"{name}_cpu_ms"] = cpu_ms(lambda: (mjwarp.refit_bvh(model, data, rc), mjwarp.render(model, data, rc)))
    record["shading_cpu_ms"] = record["render_cpu_ms"] - record["ray_cast_cpu_ms"]
    record["specular_cpu_ms"] = record["render_cpu_ms"] - record["render_no_specular_cpu_ms"]
    full = contexts["render"]
    wrist = int(full.seg_adr.numpy()[[m.camera(i).name for i in range(m.ncam)
                                      if options["cam_active"][i]].index("hand/wrist")])
    size = env.config.image_size
    geoms = full.seg_data.numpy()[:, wrist: wrist + size * size, 0]
    share = np.bincount(geoms.ravel() + 1, minlength=m.ngeom + 1) / geoms.size
    record["wrist_pixel_share"] = {("none" if g < 0 else m.geom(g).name): float(share[g + 1])
                                   for g in range(-1, m.ngeom)}
    record.update(bvh_geoms=int(full.bvh_ngeom), lights=int(m.nlight), shadows=bool(options["use_shadows"]),
                  textures=int(m.ntex))
    return {"backend": env.impl, "mode": "render profile", "batch": n, "resolution": size, "compile_s": None,
            "steps_per_s": None, **record}


def print_row(r: dict) -> None:
    if r["mode"] == "render profile":
        print(f"{r['backend']:>7} {'profile':>13} {r['batch']:>6} {r['resolution']:>5}   CPU ms of one thread: "
              f"refit {r['refit_cpu_ms']:.1f}, ray cast {r['ray_cast_cpu_ms']:.1f}, shading {r['shading_cpu_ms']:.1f} "
              f"(specular {r['specular_cpu_ms']:.1f}), whole render {r['render_cpu_ms']:.1f}", flush=True)
        return
    compile_s = "-" if r["compile_s"] is None else f"{r['compile_s']:.1f}"
    print(f"{r['backend']:>7} {r['mode']:>13} {r['batch']:>6} {r['resolution']:>5} {r['steps_per_s']:>12.1f} "
          f"{compile_s:>10}", flush=True)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", default="usb", choices=TASKS)
    parser.add_argument("--json", type=Path, required=True, help="output file: a JSON list of records")
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 16, 64])
    parser.add_argument("--resolutions", type=int, nargs="+", default=[64, 128], help="wrist image side, pixels")
    parser.add_argument("--impls", nargs="+", default=["native", "warp", "jax"],
                        choices=["native", "warp", "jax"])
    parser.add_argument("--steps", type=int, default=50, help="timed control steps per configuration")
    parser.add_argument("--control-hz", type=float, default=6.0)
    parser.add_argument("--render-profile", action="store_true",
                        help="after each native rendered row, record where a batched render's time goes")
    add_device_arguments(parser)
    return parser


def main() -> None:
    args = build_parser().parse_args()
    import jax
    import mujoco.rollout
    from vital_jax.envs import env_preset, registry

    use_host_devices(args)

    device = jax.devices()[0]
    common = {"task": args.task, "control_hz": args.control_hz, "steps": args.steps, "cpu_count": os.cpu_count(),
              "jax_version": jax.__version__, "mujoco_version": mujoco.__version__,
              "jax_device": device.device_kind, "devices": jax.device_count(), "platform": platform.platform()}
    records = []

    def add(record: dict, substeps: int) -> None:
        records.append({**record, **common, "physics_steps_per_control_step": substeps, "load_1m": os.getloadavg()[0]})
        print_row(record)

    print(f"{'backend':>7} {'mode':>13} {'batch':>6} {'res':>5} {'steps_per_s':>12} {'compile_s':>10}")
    for impl in args.impls:
        for batch in args.batches:
            for res in [0, *args.resolutions]:  # 0: physics only, built at the smallest resolution
                config = dataclasses.replace(env_preset("cpu"), impl=impl, image_size=res or min(args.resolutions),
                                             control_hz=args.control_hz)
                env = registry.load(args.task, config, batch)
                state, record = bench_mjx(env, args.steps, render=res > 0)
                add(record, env.substeps)
                if args.render_profile and res > 0 and env.impl == "native":
                    add(render_profile(env, state), env.substeps)
                if not any(r["backend"] == "mujoco_c" for r in records):
                    for reference in bench_mujoco_c(env, state, args.steps):
                        add(reference, env.substeps)
                del env, state
                gc.collect()
                jax.clear_caches()

    gflops = matmul_gflops()
    records.append({"backend": "matmul", "gflops": gflops, "size": MATMUL_SIZE, "dtype": "float32", **common,
                    "load_1m": os.getloadavg()[0]})
    print(f"fp32 {MATMUL_SIZE}^3 matmul: {gflops:.1f} GFLOP/s on {device.device_kind} ({os.cpu_count()} CPUs)")

    out = Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(records, indent=1))


if __name__ == "__main__":
    main()
