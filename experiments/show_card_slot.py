"""Does the wrist camera see where the card reader's slot is? Wrist RGB | segmentation with the slot module at
either end of its jitter across the case and in the middle (columns), the held card 15 mm above the case's
centre line and in the slot, pressed on the head, at mid read zone (rows), and how many pixels of the first
row differ between the two ends of the jitter.

  python experiments/show_card_slot.py --out docs/images/card_slot.png [--json docs/results/card_slot.json]
      [--preset cpu]

The hand is placed kinematically, the card's stripe 2.8 cm past the head: in the first row the same hand
pose in every column, so the columns differ only by where the module sits in its case (what the camera
could see of its place is the pixels that change with it: the 1.5 mm slot's line); in the second the card
is in the slot, so the hand (and the camera) moves with the module.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from common import setup_logging

import numpy as np


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", default="cpu", choices=("cpu", "paper"))
    parser.add_argument("--scale", type=int, default=4)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--json", type=Path)
    return parser


def main() -> None:
    args = build_parser().parse_args()
    import cv2
    import jax
    import jax.numpy as jnp
    from show import frame_picture
    from vital_jax.data import write_json
    from vital_jax.envs import Batched, env_preset, registry

    log = setup_logging()
    env = Batched(registry.load("card", env_preset(args.preset), 1))
    task, m = env.task, env.mj_model
    state = jax.jit(env.reset)(jax.random.split(jax.random.key(0), 1))
    forward = jax.jit(jax.vmap(env.forward))
    frame = state.obs["privileged"]["target_pos"][0]  # the case's frame
    module = m.body_mocapid[m.body(task.target_body).id]
    shift = task.target_jitter[1]
    rows, images = [], {}
    for height in (0.015, 0.0):
        frames = []
        for dy in (-shift, 0.0, shift):
            data = state.data.replace(mocap_pos=state.data.mocap_pos.at[0, module].set(frame + jnp.array([0.0, dy, 0.0])))
            data = forward(data)
            p = jax.tree.map(lambda x: x[0], jax.vmap(lambda d: task.privileged(m, d, frame))(data))
            # Above: the stripe over the case's centre line (not the module's); in: on the head's wall.
            across = -dy if height > 0 else task.slot_half_width - task.half_thickness
            goal = p["goal_pos"] + jnp.array([-0.02, across, height])
            qpos = data.qpos.at[:, env._hand_qadr[:3]].add(goal - p["tool_pos"])
            data = forward(data.replace(qpos=qpos))
            pixels = env.render(data)
            rgb, seg = np.asarray(pixels["wrist_rgb"][0]), np.asarray(pixels["wrist_seg"][0])
            images[(height, dy)] = rgb.astype(np.int16)
            frames.append(frame_picture(rgb, seg, args.scale))
        rows.append(np.concatenate(frames, axis=1))
    record = {"preset": args.preset, "jitter_m": shift, "heights_m": [0.015, 0.0]}
    diff = np.abs(images[(0.015, shift)] - images[(0.015, -shift)]).max(axis=-1)
    record["changed_px"] = {"pixels": int(np.sum(diff > 0)), "over_16": int(np.sum(diff > 16)),
                            "max": int(diff.max()), "of": int(diff.size)}
    log.info("pixels that differ between the module at -%.0f and +%.0f mm: %s", 1e3 * shift, 1e3 * shift,
             record["changed_px"])
    args.out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(args.out), np.concatenate(rows, axis=0))
    if args.json:
        write_json(args.json, record)


if __name__ == "__main__":
    main()
