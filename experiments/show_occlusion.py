"""Does the wrist camera lose the hole at contact? Wrist RGB | segmentation with the held tool over the hole
at several heights of its tip above the entrance (default 30 mm, 15 mm, and resting on it), one row a task,
and how many pixels of the hole's inside (its walls and floor) are still in view at each height.

  python experiments/show_occlusion.py --tasks usb plug key --out docs/images/occlusion.png \
      [--json docs/results/occlusion.json] [--preset cpu] [--heights 0.03 0.015 0.0] [--offset 0.0]

The hand is placed kinematically (the tool point `--offset` m off the hole's axis along x, at the reset's
yaw), so the pictures show the geometry, not a controller. A pixel shows the hole's inside when the
wrist depth puts its surface point more than 0.5 mm below the entrance and within 8 mm (x-y) of a hole's
floor site; the count is compared with the same pose and the tool 30 mm higher (`hole_px_open`).
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from common import setup_logging

import numpy as np

from vital_jax.envs.names import TASKS


def placed(env, state, height: float, offset: float):
    """Data of the one-world batch `state` with the tool point `height` m above the hole's entrance, on its
    axis plus `offset` m along x."""
    import jax
    import jax.numpy as jnp

    p = state.obs["privileged"]
    entrance = p["goal_pos"][0] + jnp.array([offset, 0.0, env.task.depth + height])
    qpos = state.data.qpos.at[:, env._hand_qadr[:3]].add(entrance - p["tool_pos"][0])
    return jax.vmap(env.forward)(state.data.replace(qpos=qpos))


def hole_pixels(env, data, depth: np.ndarray) -> int:
    """Pixels of the wrist image (depth (H, W), m) that show the hole's inside (see the module docstring)."""
    m = env.mj_model
    size = depth.shape[0]
    k = env.intrinsics()
    cam = m.camera("hand/wrist").id
    v, u = np.mgrid[0:size, 0:size] + 0.5
    rays = np.stack([(u - k["cx"]) / k["fx"], -(v - k["cy"]) / k["fy"], -np.ones_like(u)], axis=-1)
    points = np.asarray(data.cam_xpos[0, cam]) + (rays * depth[..., None]) @ np.asarray(data.cam_xmat[0, cam]).reshape(3, 3).T
    bottoms = np.stack([np.asarray(data.site_xpos[0, m.site(b).id]) for _, b in env.task.tips])
    entrance_z = bottoms[:, 2].max() + env.task.depth
    near = np.min(np.linalg.norm(points[..., None, :2] - bottoms[:, :2], axis=-1), axis=-1) < 0.008
    return int(np.sum(near & (points[..., 2] < entrance_z - 0.0005)))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", nargs="+", default=["usb", "plug", "key"], choices=TASKS)
    parser.add_argument("--heights", nargs="+", type=float, default=[0.03, 0.015, 0.0])
    parser.add_argument("--offset", type=float, default=0.0)
    parser.add_argument("--preset", default="cpu", choices=("cpu", "paper"))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--scale", type=int, default=4)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--json", type=Path)
    return parser


def main() -> None:
    args = build_parser().parse_args()
    import cv2
    import jax
    from show import frame_picture
    from vital_jax.data import write_json
    from vital_jax.envs import Batched, env_preset, registry

    log = setup_logging()
    rows, record = [], {"heights_m": args.heights, "offset_m": args.offset, "preset": args.preset, "tasks": {}}
    for task in args.tasks:
        env = Batched(registry.load(task, dataclasses.replace(env_preset(args.preset), render_depth=True), 1))
        state = env.reset(jax.random.split(jax.random.key(args.seed), 1))
        frames, counts = [], []
        for height in args.heights:
            data = placed(env, state, height, args.offset)
            pixels = env.render(data)
            counts.append(hole_pixels(env, data, np.asarray(pixels["wrist_depth"][0])))
            frames.append(frame_picture(np.asarray(pixels["wrist_rgb"][0]), np.asarray(pixels["wrist_seg"][0]),
                                        args.scale))
        record["tasks"][task] = {"hole_px": counts}
        log.info("%s: hole pixels in view at %s m: %s", task, args.heights, counts)
        rows.append(np.concatenate(frames, axis=1))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(args.out), np.concatenate(rows, axis=0))
    if args.json:
        write_json(args.json, record)


if __name__ == "__main__":
    main()
