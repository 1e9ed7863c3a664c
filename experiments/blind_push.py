"""Can an insertion task be fooled by a straight push? A scripted adversary through the public env.

For each task and each cell of offsets x directions (world xy plane, 0 deg = +x, 90 deg = +y) one world:

  1. align: a proportional controller on the privileged tool point (the mean of the tips) moves it to the
     hole's axis (goal_pos, the mean of the bottoms) plus the cell's offset, 3 mm above the entrance
     (goal z + the task's depth), and the hand's yaw to the hole's; rounds of ALIGN_SECONDS repeat until every world
     is within ALIGN_TOL laterally, HEIGHT_TOL in height and YAW_TOL in yaw (or MAX_ROUNDS pass), and the
     achieved offset is recorded;
  2. push: dz = -max per step, dx = dy = dyaw = 0, for `push_seconds`. A cell seats when the env's
     metrics["success"] fires at any push step (`seated_after_s`: the first time, s into the push;
     `seated_at_end`: still at the last step).

The control rate is 30 Hz, the experts' rate: the hand moves at the same 6 cm/s as at 6 Hz, but in 2 mm
steps, so the alignment converges to 0.05 mm without overshooting, and the push runs 4 s (success needs the
seat held for the task's hold time, 0.4 s): the adversary gets every chance. Every world starts
from the same reset key, so cells differ only by their offset. Units in records: mm, degrees.

    experiments/blind_push.py [--tasks usb plug key] [--offsets 0 0.5 1 1.5 2 3] [--json FILE] [--markdown FILE]
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import subprocess
import time
from pathlib import Path

from common import setup_logging

import numpy as np

from vital_jax import spaces
from vital_jax.config import to_dict
from vital_jax.data import write_json

log = logging.getLogger("blind_push")
CONTROL_HZ, IMAGE_SIZE = 30.0, 32
DIRECTIONS = tuple(range(0, 360, 45))  # degrees
HOVER = 0.003  # m above the entrance
GAIN = 0.5  # of the remaining error per control step
ALIGN_SECONDS, MAX_ROUNDS = 1.0, 8
# Success needs the seat held (0.4 s for the insertions), and a tool resting on the rim can creep in under a
# sustained push (seen: usb 0.5 mm off along +y seats after 2.0 s); 4 s gives the adversary that time.
PUSH_SECONDS = 4.0
ALIGN_TOL, HEIGHT_TOL, YAW_TOL = 0.05e-3, 0.2e-3, 1e-3  # m laterally, m in height, rad: aligned


def push_config():
    """The EnvConfig of the benchmark: the cpu preset at 30 Hz with small images (they are not read)."""
    from vital_jax.envs import env_preset

    return dataclasses.replace(env_preset("cpu"), control_hz=CONTROL_HZ, image_size=IMAGE_SIZE)


def grid(offsets_mm, directions_deg) -> tuple[list[tuple[float, float]], np.ndarray]:
    """Cells (offset mm, direction deg), offset-major, and their xy offsets in the hole's frame (n, 2) in m."""
    cells = [(float(o), float(d)) for o in offsets_mm for d in directions_deg]
    xy = np.array([[o * np.cos(np.deg2rad(d)), o * np.sin(np.deg2rad(d))] for o, d in cells]) * 1e-3
    return cells, xy


def make_scans(env, offsets_xy: np.ndarray):
    """Returns jit-compiled (align(state) -> state after ALIGN_SECONDS, push(state, num_steps) -> (state,
    per-step outcomes with a leading time axis)) over the Batched `env`, one cell's offset (m) per world."""
    import jax
    import jax.numpy as jnp

    limit = jnp.asarray(spaces.step_limits(env.config.max_speed, env.config.max_yaw_speed, env.config.control_hz),
                        jnp.float32)
    depth, offsets = env.task.depth, jnp.asarray(offsets_xy, jnp.float32)
    push_action = jnp.tile(jnp.array([0.0, 0.0, -limit[2], 0.0]), (env.num_worlds, 1))

    def align_action(p, offset):
        """(4,): heading-frame step of the tool point towards the cell's point above the entrance, the hand's
        yaw to the hole's."""
        tool, goal, yaw = p["tool_pos"], p["goal_pos"], p["ee_pose"][3]
        off = spaces.heading_to_world(offset[0], offset[1], p["goal_yaw"])  # the cell's offset is in the hole's frame
        error = jnp.array([goal[0] + off[0], goal[1] + off[1], goal[2] + depth + HOVER]) - tool
        dx, dy = spaces.world_to_heading(error[0], error[1], yaw)
        return jnp.clip(GAIN * jnp.stack([dx, dy, error[2], p["goal_yaw"] - yaw]), -limit, limit)

    def align(state):
        def body(state, _):
            return env.step(state, jax.vmap(align_action)(state.obs["privileged"], offsets)), None
        return jax.lax.scan(body, state, length=int(round(ALIGN_SECONDS * env.config.control_hz)))[0]

    def push(state, num_steps):
        def body(state, _):
            state = env.step(state, push_action)
            p = state.obs["privileged"]
            return state, {"success": state.metrics["success"] > 0, "tool_z": p["tool_pos"][:, 2],
                           "tip_error": p["tip_errors"].max(axis=-1), "diverged": state.info["failed"]}
        return jax.lax.scan(body, state, length=num_steps)

    return jax.jit(align, donate_argnums=0), jax.jit(push, static_argnums=1, donate_argnums=0)


def align(env, align_scan, state, offsets_xy: np.ndarray):
    """Runs align rounds until every world is aligned or MAX_ROUNDS pass; returns (state, the achieved
    xy offsets (in the hole's frame) of the tool point from the axis (n, 2), their misses from the cells' (n,), the
    entrance heights (n,)), in m."""
    import jax

    for rounds in range(1, MAX_ROUNDS + 1):
        state = align_scan(state)
        p = jax.device_get(state.obs["privileged"])
        world = p["tool_pos"][:, :2] - p["goal_pos"][:, :2]
        applied = np.stack(spaces.world_to_heading(world[:, 0], world[:, 1], p["goal_yaw"]), axis=1)
        miss = np.linalg.norm(applied - offsets_xy, axis=1)
        entrance = p["goal_pos"][:, 2] + env.task.depth
        height, yaw = p["tool_pos"][:, 2] - entrance, np.abs(p["ee_pose"][:, 3] - p["goal_yaw"])
        if miss.max() < ALIGN_TOL and np.abs(height - HOVER).max() < HEIGHT_TOL and yaw.max() < YAW_TOL:
            break
    else:
        log.warning("%s: not aligned after %d rounds: see alignment_miss_mm", env.task.name, MAX_ROUNDS)
    log.info("%s: aligned in %d rounds of %.1f s (worst lateral miss %.4f mm, |yaw| <= %.4f rad, %.2f..%.2f mm "
             "above the entrance)", env.task.name, rounds, ALIGN_SECONDS, 1e3 * miss.max(), yaw.max(),
             1e3 * height.min(), 1e3 * height.max())
    return state, applied, miss, entrance


def measure(task: str, offsets_mm, directions_deg=DIRECTIONS, config=None, push_seconds: float = PUSH_SECONDS,
            seed: int = 0) -> list[dict]:
    """Runs the blind push on every cell of `task` in one batch; returns one record per cell (mm, degrees,
    seconds): the cell, applied_offset_mm, alignment_miss_mm, seated, seated_after_s (None: never),
    seated_at_end, final_error_mm (the worst tip's distance to its bottom), deepest_mm (the tool point's
    lowest height relative to the entrance, negative inside), diverged."""
    import jax
    import jax.numpy as jnp
    from vital_jax.envs import Batched, registry

    config = config or push_config()
    cells, offsets_xy = grid(offsets_mm, directions_deg)
    env = Batched(registry.load(task, config, len(cells)))
    align_scan, push = make_scans(env, offsets_xy)
    start = time.perf_counter()
    state = jax.jit(env.reset)(jnp.tile(jax.random.PRNGKey(seed), (len(cells), 1)))
    state, applied, miss, entrance = align(env, align_scan, state, offsets_xy)
    _, out = jax.device_get(push(state, int(round(push_seconds * config.control_hz))))
    log.info("%s: %d worlds, %.1f s including compilation", task, len(cells), time.perf_counter() - start)
    seated, first = out["success"].any(axis=0), (out["success"].argmax(axis=0) + 1) / config.control_hz
    return [{"task": task, "offset_mm": o, "direction_deg": d,
             "applied_offset_mm": float(1e3 * np.linalg.norm(applied[i])), "alignment_miss_mm": float(1e3 * miss[i]),
             "seated": bool(seated[i]), "seated_after_s": float(first[i]) if seated[i] else None,
             "seated_at_end": bool(out["success"][-1, i]), "final_error_mm": float(1e3 * out["tip_error"][-1, i]),
             "deepest_mm": float(1e3 * (out["tool_z"][:, i].min() - entrance[i])),
             "diverged": bool(out["diverged"][:, i].any())} for i, (o, d) in enumerate(cells)]


def table(records: list[dict]) -> tuple[list[str], list[list[str]]]:
    """Header and rows of one task's table: offset, applied offset range, one column per direction, k/n,
    deepest tool-point depth range below the entrance (mm)."""
    directions = sorted({r["direction_deg"] for r in records})
    header = ["offset mm", "applied mm", *[f"{d:g}°" for d in directions], "seated", "deepest mm"]
    rows = []
    for offset in sorted({r["offset_mm"] for r in records}):
        row = sorted((r for r in records if r["offset_mm"] == offset), key=lambda r: r["direction_deg"])
        applied, deepest = [r["applied_offset_mm"] for r in row], [r["deepest_mm"] for r in row]
        rows.append([f"{offset:g}", f"{min(applied):.2f}–{max(applied):.2f}",
                     *["seated" if r["seated"] else ("diverged" if r["diverged"] else "-") for r in row],
                     f"{sum(r['seated'] for r in row)}/{len(row)}", f"{min(deepest):.1f}…{max(deepest):.1f}"])
    return header, rows


def as_text(header, rows) -> str:
    widths = [max(len(x) for x in column) for column in zip(header, *rows)]
    return "\n".join("  ".join(x.rjust(w) for x, w in zip(line, widths)) for line in [header, *rows])


def as_markdown(header, rows) -> str:
    lines = [header, ["---"] * len(header), *rows]
    return "\n".join("| " + " | ".join(line) + " |" for line in lines)


def commit() -> str | None:
    """The short commit of the working tree, "-dirty" appended when tracked files differ from it."""
    root = Path(__file__).resolve().parents[1]
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True,
                              check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None
    return head + ("-dirty" if dirty else "")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tasks", nargs="+", default=["usb", "plug", "key"], choices=("usb", "plug", "key"))
    parser.add_argument("--offsets", type=float, nargs="+", default=[0.0, 0.5, 1.0, 1.5, 2.0, 3.0], help="mm")
    parser.add_argument("--push-seconds", type=float, default=PUSH_SECONDS)
    parser.add_argument("--seed", type=int, default=0, help="the reset key shared by every world")
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--markdown", type=Path, default=None)
    return parser


def main() -> None:
    args = build_parser().parse_args()
    setup_logging()
    config, version = push_config(), commit()
    records, sections = [], []
    for task in args.tasks:
        task_records = measure(task, args.offsets, config=config, push_seconds=args.push_seconds, seed=args.seed)
        records += task_records
        header, rows = table(task_records)
        print(f"\n{task}: straight push after aligning off the hole's axis (commit {version})\n"
              f"{as_text(header, rows)}", flush=True)
        sections.append(f"**{task}** (commit `{version}`)\n\n{as_markdown(header, rows)}\n")
    if args.json:
        write_json(args.json, {"commit": version, "env_config": to_dict(config), "push_seconds": args.push_seconds,
                               "seed": args.seed, "records": records})
        log.info("wrote %s", args.json)
    if args.markdown:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text("\n".join(sections))
        log.info("wrote %s", args.markdown)


if __name__ == "__main__":
    main()
