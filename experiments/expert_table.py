"""Prints the expert success table (markdown) from collect.py summaries.

  python experiments/expert_table.py --root runs/eval    # reads DIR/<task>_<setting>/summary.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from common import setup_logging

from vital_jax.envs.names import SETTING_NAMES, TASKS


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--root", type=Path, required=True, help="the directory of collect.py runs, DIR/<task>_<setting>/")
    return parser


def main() -> None:
    root = build_parser().parse_args().root
    setup_logging()
    print("| task | " + " | ".join(SETTING_NAMES) + " |")
    print("|---|" + "---|" * len(SETTING_NAMES))
    for task in TASKS:
        cells = []
        for setting in SETTING_NAMES:
            path = root / f"{task}_{setting}" / "summary.json"
            if path.is_file():
                s = json.loads(path.read_text())
                cells.append(f"{s['successes']}/{s['episodes']}")
            else:
                cells.append("not run")
        print(f"| {task} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
