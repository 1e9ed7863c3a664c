"""Trains the learned localiser of a task on randomised third-person renders and reports its held-out error.

  python experiments/train_localiser.py --task usb --out runs/usb/localiser [--scenes 2048] [--steps 1500] \
      [--set localiser.width=48 learning_rate=1e-3 ...] [--seed 0]

Renders --scenes resets at random target positions over the mat (half in the `far` setting's configuration,
the hand far away, half in `spatial_scene`'s, the hand above the target; both with the cluttered scenes:
distractors, textured table and backdrop, turned key light), holds out a share of them, trains the heatmap
network (`vital_jax.reach.learned`) on the rest, and reports the held-out error — and the error on the `far`
setting itself, its five evaluation positions — in pixels and in mm after deprojection with the rendered
depth, against the true aim point (the target's top centre; `vital_jax.reach.execute`).

Writes RUN/config.json, RUN/checkpoints/ (what `LearnedLocaliser.load(RUN)` reads), RUN/metrics.jsonl,
RUN/summary.json and RUN/heldout.png (held-out views: true point green, prediction red).
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path
from typing import TYPE_CHECKING

from common import setup_logging

import numpy as np

if TYPE_CHECKING:
    from vital_jax.envs import Batched

from vital_jax import config as config_io
from vital_jax.envs.names import TASKS
from vital_jax.reach.config import LocaliserConfig, TrainConfig

RENDER_WORLDS = 256  # worlds per batched reset while rendering the scenes
FAR_SCENES = 256  # resets of the `far` setting itself for the second report
LOG_EVERY = 100
SHEET_IMAGES = 16
SHEET_SCALE = 3


def render(task: str, config: TrainConfig, log) -> tuple[dict, dict, Batched]:
    """(training scenes, far-setting scenes, the far env): `execute.render_scenes` dicts at the localiser's
    image size."""
    import jax
    from vital_jax import parallel
    from vital_jax.envs import Batched, env_preset, registry
    from vital_jax.envs.core import VisuotactileEnv
    from vital_jax.envs.tasks import make_task
    from vital_jax.reach import execute

    # The wrist camera renders too (every env has one); at 16 px it costs next to nothing.
    env_config = dataclasses.replace(env_preset("cpu"), image_size=16,
                                     third_person_size=config.localiser.image_size)
    rng = np.random.default_rng(config.seed)
    key = jax.random.PRNGKey(config.seed)
    per_start = -(-config.scenes // 2)
    devices = parallel.mesh().size
    worlds = min(RENDER_WORLDS, -(-per_start // devices) * devices)  # the worlds split over the mesh
    parts = []
    for base in ("far", "spatial_scene"):
        setting = execute.random_position_setting(base, 16 * config.scenes, rng)  # ~continuous positions
        env = Batched(VisuotactileEnv(make_task(task), env_config, worlds, setting))
        key, k_render = jax.random.split(key)
        parts.append(execute.render_scenes(env, k_render, -(-per_start // worlds)))
        log.info("rendered %d %s scenes", len(parts[-1]["pixel"]), setting.name)
    scenes = {name: np.concatenate([part[name] for part in parts]) for name in parts[0]}
    far_env = Batched(registry.load(task, env_config, min(RENDER_WORLDS, FAR_SCENES), "far"))
    far = execute.render_scenes(far_env, jax.random.fold_in(key, 1), -(-FAR_SCENES // far_env.num_worlds))
    return {name: value[: 2 * per_start] for name, value in scenes.items()}, far, far_env


def errors(env: Batched, config: LocaliserConfig, params, scenes: dict) -> tuple[dict, np.ndarray]:
    """(statistics of the network's pixel and deprojected errors on `scenes`, its pixels (N, 2))."""

    from vital_jax.reach import execute, learned

    pixels, confidence = learned.predict_batched(config, params, scenes["third_rgb"])
    pixel_error = np.linalg.norm(pixels - scenes["pixel"], axis=1)
    points, _ = execute.deproject_pixels(env, pixels, scenes["third_depth"])
    mm = 1000.0 * np.linalg.norm(points - scenes["aim_point"], axis=1)
    floor_points, _ = execute.deproject_pixels(env, scenes["pixel"], scenes["third_depth"])
    floor_mm = 1000.0 * np.linalg.norm(floor_points - scenes["aim_point"], axis=1)
    no_depth = ~np.isfinite(mm)
    mm = np.where(no_depth, np.inf, mm)  # nothing behind the pixel: as far off as can be

    def stats(values):
        return {"median": float(np.median(values)), "p90": float(np.percentile(values, 90))}

    return {"scenes": len(pixels), "pixel_error_px": stats(pixel_error), "error_mm": stats(mm),
            "no_depth": int(no_depth.sum()), "true_pixel_error_mm": stats(floor_mm[np.isfinite(floor_mm)]),
            "within_1px": float(np.mean(pixel_error <= 1.0)), "confidence": stats(confidence),
            "found_rate": float(np.mean(confidence >= config.min_confidence))}, pixels


def contact_sheet(scenes: dict, pixels: np.ndarray, path: Path) -> None:
    """Held-out views, upscaled, with the true pixel (green circle) and the prediction (red cross)."""
    import cv2

    tiles = []
    for rgb, truth, guess in zip(scenes["third_rgb"][:SHEET_IMAGES], scenes["pixel"], pixels):
        tile = cv2.resize(rgb[..., ::-1], None, fx=SHEET_SCALE, fy=SHEET_SCALE, interpolation=cv2.INTER_NEAREST)
        cv2.circle(tile, tuple(int(round(c * SHEET_SCALE)) for c in truth), 6, (0, 220, 0), 1)
        cv2.drawMarker(tile, tuple(int(round(c * SHEET_SCALE)) for c in guess), (0, 0, 255), cv2.MARKER_CROSS, 9, 1)
        tiles.append(tile)
    rows = [np.concatenate(tiles[i: i + 8], axis=1) for i in range(0, len(tiles), 8)]
    cv2.imwrite(str(path), np.concatenate(rows))


def build_parser() -> argparse.ArgumentParser:
    fields = config_io.describe(TrainConfig(localiser=LocaliserConfig(task="usb")))
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="--set fields (TrainConfig; localiser.task follows --task):\n" + fields)
    parser.add_argument("--task", required=True, choices=TASKS)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--scenes", type=int, default=None, help="rendered scenes (default: TrainConfig's)")
    parser.add_argument("--steps", type=int, default=None, help="training updates (default: TrainConfig's)")
    parser.add_argument("--seed", type=int, default=None)
    parser.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE", help="TrainConfig overrides")
    return parser


def main() -> None:
    args = build_parser().parse_args()
    import jax
    from vital_jax.data import write_json
    from vital_jax.models import param_count
    from vital_jax.reach import learned
    from vital_jax.runs import MetricsLog

    log = setup_logging()
    config = learned.TrainConfig(localiser=learned.LocaliserConfig(task=args.task))
    config = config_io.override(config, args.set)
    flags = {"scenes": args.scenes, "steps": args.steps, "seed": args.seed}
    config = dataclasses.replace(config, **{k: v for k, v in flags.items() if v is not None})
    if config.localiser.task != args.task:
        raise SystemExit(f"--set localiser.task={config.localiser.task} contradicts --task {args.task}")
    if (args.out / "checkpoints").exists():
        raise SystemExit(f"{args.out} already holds a trained localiser: choose another --out or remove it")
    started = time.time()

    scenes, far, env = render(args.task, config, log)
    render_s = time.time() - started
    order = np.random.default_rng(config.seed).permutation(len(scenes["pixel"]))
    held = max(1, int(round(config.heldout_fraction * len(order))))
    heldout = {name: value[order[:held]] for name, value in scenes.items()}
    train = {name: value[order[held:]] for name, value in scenes.items()}
    log.info("%d training and %d held-out scenes at %d px in %.0f s", len(train["pixel"]), held,
             config.localiser.image_size, render_s)

    state = learned.init(jax.random.PRNGKey(config.seed), config)
    log.info("heatmap network: %d parameters", param_count(state.params))
    state, rgb, pixels = learned.place_training(config, state, train["third_rgb"], train["pixel"].astype(np.float32))
    args.out.mkdir(parents=True, exist_ok=True)
    train_started = time.time()
    with MetricsLog(args.out, "step") as metrics_log:  # metrics.jsonl and TensorBoard; a new run starts empty
        for step in range(1, config.steps + 1):
            state, metrics = learned.train_step(config, state, rgb, pixels)
            if step % LOG_EVERY == 0 or step == config.steps:
                record = {"step": step, **{k: float(v) for k, v in jax.device_get(metrics).items()}}
                metrics_log.write(record)
                log.info("step %d: loss %.3f (cross-entropy %.3f, offset L1 %.3f cells)", step, record["loss"],
                         record["cross_entropy"], record["offset_l1"])
    train_s = time.time() - train_started

    results = {"heldout": None, "far": None}
    for name, split in (("heldout", heldout), ("far", far)):
        results[name], predicted = errors(env, config.localiser, state.params, split)
        if name == "heldout":
            contact_sheet(split, predicted, args.out / "heldout.png")
    learned.save(args.out, state.params, config.localiser, {"task": args.task, "train": config_io.to_dict(config)})
    total_s = time.time() - started
    summary = {"task": args.task, "image_size": config.localiser.image_size,
               "training_scenes": len(train["pixel"]), **results,
               "seconds": {"render": round(render_s, 1), "train": round(train_s, 1), "total": round(total_s, 1)},
               "train_images_per_s": round(config.steps * config.batch_size / train_s, 1),
               "parameters": param_count(state.params)}
    write_json(args.out / "summary.json", summary)
    for name, result in results.items():
        log.info("%s (%d scenes): pixel error median %.2f px, p90 %.2f px; %.1f mm, p90 %.1f mm (true pixel: "
                 "%.1f mm); found %.0f %%", name, result["scenes"], result["pixel_error_px"]["median"],
                 result["pixel_error_px"]["p90"], result["error_mm"]["median"], result["error_mm"]["p90"],
                 result["true_pixel_error_mm"]["median"], 100 * result["found_rate"])
    log.info("wrote %s in %.0f s (training %.0f s)", args.out, total_s, train_s)


if __name__ == "__main__":
    main()
