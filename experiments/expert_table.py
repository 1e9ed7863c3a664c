"""Prints the expert success table (markdown) from collect.py summaries.

  python experiments/expert_table.py runs/eval      # reads DIR/<task>_<setting>/summary.json
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from common import setup_logging

from vital_jax.envs import SETTINGS, TASKS


def main() -> None:
    root = Path(sys.argv[1])
    setup_logging()
    print("| task | " + " | ".join(SETTINGS) + " |")
    print("|---|" + "---|" * len(SETTINGS))
    for task in TASKS:
        cells = []
        for setting in SETTINGS:
            path = root / f"{task}_{setting}" / "summary.json"
            if path.is_file():
                s = json.loads(path.read_text())
                cells.append(f"{s['successes']}/{s['episodes']}")
            else:
                cells.append("not run")
        print(f"| {task} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
