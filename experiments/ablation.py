"""What is touch worth? Collects a task's tactile-ablation results into RUN/ablation.json and RUN/ablation.md.

  python experiments/ablation.py --run runs/usb [--setting in_domain]

Reads RUN/eval/<method>_<setting>.json for the five methods, all trained on the same demonstrations
(RUN/demos): BAKU (vision), ViSk (vision + touch), ViTaL-BC (ViSk + semantic augmentation), ViTaL (ViTaL-BC +
residual RL) and visual BC + residual RL (the same residual RL on BAKU: no touch anywhere, the paper's
tactile ablation, its Table 4). `make ablation TASK=T` trains and evaluates them and calls this. A method
without its evaluation file is an error naming the file: the table never silently leaves one out.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from common import setup_logging

from vital_jax.envs.names import SETTING_NAMES


METHODS = ("baku", "visk", "vital_bc", "vital", "visual_residual")
NAMES = {"baku": "BAKU (vision)", "visk": "ViSk (vision + touch)", "vital_bc": "ViTaL-BC",
         "vital": "ViTaL (ViTaL-BC + residual RL)", "visual_residual": "visual BC + residual RL (no touch)"}


def records(run: Path, setting: str) -> list[dict]:
    """One record per method: method, setting, episodes, successes, success_rate (and the checkpoint)."""
    out = []
    for method in METHODS:
        path = run / "eval" / f"{method}_{setting}.json"
        if not path.is_file():
            raise SystemExit(f"{path}: missing (run `make ablation TASK=...` to train and evaluate {method})")
        result = json.loads(path.read_text())
        if result["method"] != method or result["setting"] != setting:
            raise SystemExit(f"{path}: holds method {result['method']!r} in {result['setting']!r}, "
                             f"expected {method!r} in {setting!r}")
        out.append({k: result[k] for k in ("method", "setting", "episodes", "successes", "success_rate",
                                           "checkpoint")})
    return out


def markdown(task: str, rows: list[dict]) -> str:
    rate = {r["method"]: r["success_rate"] for r in rows}
    lines = [f"## {task}: what touch is worth ({rows[0]['setting']}, {rows[0]['episodes']} episodes a method)", "",
             "| method | successes | success rate |", "|---|---|---|"]
    lines += [f"| {NAMES[r['method']]} | {r['successes']}/{r['episodes']} | {100 * r['success_rate']:.0f}% |"
              for r in rows]
    lines += ["", f"Touch in the residual phase (ViTaL minus visual BC + residual RL): "
              f"{100 * (rate['vital'] - rate['visual_residual']):+.0f} points; in BC (ViSk minus BAKU): "
              f"{100 * (rate['visk'] - rate['baku']):+.0f} points.", ""]
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run", type=Path, required=True)
    parser.add_argument("--setting", default="in_domain", choices=SETTING_NAMES)
    return parser


def main() -> None:
    args = build_parser().parse_args()
    from vital_jax.data import write_json

    log = setup_logging()
    rows = records(args.run, args.setting)
    task = json.loads((args.run / "eval" / f"vital_{args.setting}.json").read_text())["task"]
    write_json(args.run / "ablation.json", rows)
    (args.run / "ablation.md").write_text(markdown(task, rows))
    log.info("wrote %s and %s", args.run / "ablation.json", args.run / "ablation.md")


if __name__ == "__main__":
    main()
