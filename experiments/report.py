"""Writes a task's report from its run directory: report.md (success table, learning curves, a video)
and summary.json (the same numbers for machines).

  python experiments/report.py --run runs/usb [--preset cpu] [--timed]

Reads RUN/eval/<method>_<setting>.json (from eval.py), RUN/bc/metrics.jsonl, RUN/rl/metrics.jsonl (and
RUN/rlpd/metrics.jsonl when present) and, with --timed, RUN/started_at (written when `make train` began).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from common import pyplot, setup_logging

import numpy as np

from vital_jax.data import write_json


METHOD_ORDER = ("baku", "visk", "vital_bc", "vital", "visual_residual", "rlpd")
NAMES = {"vital_bc": "ViTaL-BC", "vital": "ViTaL (BC + residual RL)", "rlpd": "RLPD", "baku": "BAKU",
         "visk": "ViSk", "visual_residual": "visual BC + residual RL (no touch)"}


def read_jsonl(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()] if path.exists() else []


def rolling_success(records: list[dict], episodes: int = 16) -> list[float]:
    """Success rate over the last `episodes` finished episodes at each record (fewer at the start)."""
    done = np.cumsum([r["episodes"] for r in records])
    won = np.cumsum([r["episodes"] * r["success_rate"] for r in records])
    rates = []
    for i in range(len(records)):
        j = np.searchsorted(done, done[i] - episodes, side="right") - 1
        base_done, base_won = (done[j], won[j]) if j >= 0 else (0.0, 0.0)
        rates.append(float((won[i] - base_won) / max(done[i] - base_done, 1.0)))
    return rates


def learning_curves(run: Path, out: Path) -> Path:
    """BC loss over updates, and online success rate and return over environment steps."""
    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(14, 3.6))
    bc = [r for r in read_jsonl(run / "bc" / "metrics.jsonl") if "loss" in r]
    axes[0].plot([r["step"] for r in bc], [r["loss"] for r in bc])
    axes[0].set(title="ViTaL-BC training loss", xlabel="update", ylabel="MSE (normalised actions)", yscale="log")
    for name in ("rl", "rlpd"):
        records = read_jsonl(run / name / "metrics.jsonl")
        if not records:
            continue
        label = NAMES["vital" if name == "rl" else "rlpd"]
        steps = [r["env_steps"] for r in records]
        axes[1].plot(steps, rolling_success(records), label=label)
        axes[2].plot(steps, [r["mean_reward"] for r in records], label=label)
    axes[1].set(title="online success rate (last 16 episodes, with exploration)", xlabel="environment steps",
                ylim=(-0.02, 1.02))
    axes[2].set(title="mean reward per step", xlabel="environment steps")
    for ax in axes[1:]:
        ax.legend()
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run", type=Path, required=True)
    parser.add_argument("--preset", default="cpu", choices=("cpu", "paper"))
    parser.add_argument("--timed", action="store_true",
                        help="the pipeline ends now: its wall time is now minus RUN/started_at (else the time "
                             "already in RUN/summary.json is kept, e.g. when baselines are added later)")
    return parser


def main() -> None:
    args = build_parser().parse_args()
    log = setup_logging()
    results = [json.loads(p.read_text()) for p in sorted((args.run / "eval").glob("*.json"))]
    if not results:
        raise SystemExit(f"{args.run / 'eval'}: no evaluation results (run eval.py first)")
    task = results[0]["task"]
    started, summary = args.run / "started_at", args.run / "summary.json"
    if args.timed and started.exists():
        wall = time.time() - float(started.read_text())
    else:
        wall = json.loads(summary.read_text()).get("wall_time_s") if summary.exists() else None
    records = [{k: r[k] for k in ("method", "setting", "episodes", "successes", "success_rate")} for r in results]
    records.sort(key=lambda r: (METHOD_ORDER.index(r["method"]) if r["method"] in METHOD_ORDER else 9, r["setting"]))
    write_json(summary, {"task": task, "preset": args.preset, "wall_time_s": wall,
                                           "results": records})
    curves = learning_curves(args.run, args.run / "learning_curves.png")
    settings = sorted({r["setting"] for r in records}, key=["in_domain", "scene", "spatial", "spatial_scene",
                                                             "far"].index)
    lines = [f"# {task}: ViTaL in simulation ({args.preset} preset)", "",
             f"Wall time of the whole pipeline: {wall / 60:.1f} min." if wall else "", "",
             "| method | " + " | ".join(settings) + " |", "|---|" + "---|" * len(settings)]
    for method in dict.fromkeys(r["method"] for r in records):
        cells = []
        for setting in settings:
            match = [r for r in records if r["method"] == method and r["setting"] == setting]
            cells.append(f"{match[0]['successes']}/{match[0]['episodes']} ({100 * match[0]['success_rate']:.0f}%)"
                         if match else "-")
        lines.append(f"| {NAMES.get(method, method)} | " + " | ".join(cells) + " |")
    lines += ["", f"![learning curves]({curves.name})", ""]
    ablation = args.run / "ablation.md"  # written by experiments/ablation.py (make ablation)
    if ablation.is_file():
        lines += [ablation.read_text()]
    videos = sorted(p for p in (args.run / "video").glob("*") if p.suffix in (".mp4", ".gif"))
    if videos:  # mp4 (eval.py with PyAV) is linked, a GIF (without it) shown inline
        lines += ["Rollouts of the final policy (wrist view | tactile traces):", ""]
        lines += [f"[{v.stem}]({v.relative_to(args.run)})" if v.suffix == ".mp4" else
                  f"![{v.stem}]({v.relative_to(args.run)})" for v in videos]
    (args.run / "report.md").write_text("\n".join(lines) + "\n")
    log.info("wrote %s and %s", args.run / "report.md", args.run / "summary.json")


if __name__ == "__main__":
    main()
