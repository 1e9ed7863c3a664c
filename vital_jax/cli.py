"""`vital <command> [args]`: the entry scripts of `experiments/` as one console command.

Every script in `experiments/` (but its shared `common.py`) is a command, its name with `-` for `_`
(`vital train-bc --help` is `python experiments/train_bc.py --help`), so the installed package and a checkout
run the same code with the same flags. The scripts ship inside the package (`vital_jax/experiments` is the
checkout's `experiments/`, as `vital_jax/assets` is its `assets/`), so a non-editable install has them too.
"""

from __future__ import annotations

import argparse
import ast
import importlib.util
import runpy
import sys
from pathlib import Path

EXPERIMENTS = Path(__file__).resolve().parent / "experiments"
NOT_COMMANDS = ("common",)  # helpers the scripts share, not an entry point


def commands() -> dict[str, Path]:
    """Command name -> script path, sorted by name."""
    scripts = sorted(p for p in EXPERIMENTS.glob("*.py") if p.stem not in NOT_COMMANDS and not p.stem.startswith("_"))
    return {p.stem.replace("_", "-"): p for p in scripts}


def summary(script: Path) -> str:
    """The first line of the script's module docstring (read, not run: nothing heavy is imported)."""
    doc = ast.get_docstring(ast.parse(script.read_text()))
    return doc.strip().splitlines()[0] if doc else ""


def _beside(script: Path) -> None:
    """Puts the scripts' directory on sys.path: they import `common` beside them."""
    if str(script.parent) not in sys.path:
        sys.path.insert(0, str(script.parent))


def parser(name: str) -> argparse.ArgumentParser:
    """The argument parser of command `name` (its script's `build_parser()`), built without running the script.
    Building it imports no JAX: every script parses its arguments before it loads what does the work."""
    script = commands()[name]
    _beside(script)
    spec = importlib.util.spec_from_file_location(f"vital_jax_command_{script.stem}", script)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up while the script runs
    spec.loader.exec_module(module)
    return module.build_parser()


def usage() -> str:
    lines = ["usage: vital <command> [args]   (vital <command> --help for its flags)", "", "commands:"]
    width = max(len(name) for name in commands())
    lines += [f"  {name:<{width}}  {summary(path)}" for name, path in commands().items()]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] in ("-h", "--help"):
        print(usage())
        return
    name, *rest = argv
    known = commands()
    if name not in known:
        raise SystemExit(f"vital: unknown command {name!r}\n\n{usage()}")
    script = known[name]
    sys.argv = [f"vital {name}", *rest]
    _beside(script)
    runpy.run_path(str(script), run_name="__main__")


if __name__ == "__main__":
    main()
