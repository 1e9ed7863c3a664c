"""Run directories: RUN/config.json (the run's record), RUN/stats.json, RUN/metrics.jsonl, RUN/checkpoints/.

Every training command (BC, RL, the localiser) writes one. A checkpoint holds named pytrees (an agent's
whole state: parameters, optimiser state, step, rng, normalisation); it is restored against an abstract
template built from RUN/config.json, so a run directory describes itself and nothing has to be remembered
from the training command. Paths a record names (the dataset, the BC run under an RL run) are stored
relative to the run directory (`relative_path`, `resolve_path`), so a tree of runs can be moved or copied
elsewhere and still loads. Simulator-free: the deploy side reads runs too.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import time
from pathlib import Path

import jax
import orbax.checkpoint as ocp

from vital_jax import parallel


class Checkpointer:
    """Saves and restores an agent state under RUN/checkpoints (synchronously: the state's buffers are
    donated to the next update, so the copy to disk must be complete before it runs)."""

    def __init__(self, run_dir: Path, max_to_keep: int = 2):
        options = ocp.CheckpointManagerOptions(max_to_keep=max_to_keep, create=True,
                                               enable_async_checkpointing=False)
        directory = Path(run_dir).resolve() / "checkpoints"
        # A save killed midway leaves Orbax's temporary directory; it is never a checkpoint, so it goes. With
        # several processes Orbax writes once, from the first, and so this cleaning.
        for torn in directory.glob(f"*{TMP_MARKER}*") if directory.is_dir() and parallel.is_main() else ():
            shutil.rmtree(torn, ignore_errors=True)
        self.manager = ocp.CheckpointManager(directory, options=options)

    def latest_step(self) -> int | None:
        return self.manager.latest_step()

    def drop_after(self, step: int) -> None:
        """Deletes the checkpoints after `step` (a resume that redoes them)."""
        for later in [s for s in self.manager.all_steps() if s > step]:
            self.manager.delete(later)

    def save(self, step: int, items: dict) -> None:
        """Saves named pytrees (e.g. {"state": ...}, or the RL learner beside its actor alone)."""
        args = ocp.args.Composite(**{name: ocp.args.StandardSave(tree) for name, tree in items.items()})
        self.manager.save(step, args=args, force=True)

    def restore(self, templates: dict, step: int | None = None) -> dict:
        """The named pytrees saved at `step` (default: the latest), shaped like `templates` (arrays or
        jax.ShapeDtypeStruct leaves); any subset of the saved names. Restored replicated over the mesh's
        devices, so a checkpoint written on N devices restores on one and the other way round."""
        step = self.latest_step() if step is None else step
        if step is None:
            raise FileNotFoundError(f"{self.manager.directory}: no checkpoint to restore")
        replicated = parallel.replicated()  # on this run's mesh, whatever devices wrote it
        args = ocp.args.Composite(**{
            name: ocp.args.StandardRestore(jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype,
                                                                                      sharding=replicated), tree))
            for name, tree in templates.items()})
        restored = self.manager.restore(step, args=args)
        return {name: restored[name] for name in templates}

    def close(self) -> None:
        self.manager.close()


TMP_MARKER = "orbax-checkpoint-tmp"


class RunMismatch(ValueError):
    """A run directory that already holds a different run (resuming must repeat the same arguments)."""


def relative_path(run_dir: Path, path: Path) -> str:
    """`path` as the record of the run at `run_dir` stores it: relative to the run directory."""
    return os.path.relpath(Path(path).resolve(), Path(run_dir).resolve())


def resolve_path(run_dir: Path, stored: str) -> Path:
    """A path stored in the record of the run at `run_dir` (relative to it, or absolute), resolved."""
    return (Path(run_dir) / stored).resolve()


def read_run_json(run_dir: Path, name: str) -> dict:
    """RUN/<name> (config.json, stats.json, ...); FileNotFoundError naming the run when it is missing."""
    path = Path(run_dir) / name
    if not path.is_file():
        raise FileNotFoundError(f"{path}: not found — is {run_dir} a run directory?")
    return json.loads(path.read_text())


def start_run(run_dir: Path, record: dict, identity: tuple[str, ...], stats_from: Path) -> None:
    """Writes RUN/config.json (`record`) and copies `stats_from` to RUN/stats.json, or, when the run exists,
    checks that its `identity` keys match `record` (a resumed run must be the same run): RunMismatch if not.
    Only the first process of a multi-process run writes (every process checks)."""
    run_dir = Path(run_dir)
    path = run_dir / "config.json"
    if path.exists():
        existing = json.loads(path.read_text())
        if any(existing.get(key) != record[key] for key in identity):
            differ = [key for key in identity if existing.get(key) != record[key]]
            raise RunMismatch(f"{run_dir} holds a run with a different {', '.join(differ)}; choose another --out "
                              f"or the same arguments to resume it")
        return
    if not parallel.is_main():
        return
    run_dir.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(record, indent=2) + "\n")
    shutil.copy(stats_from, run_dir / "stats.json")


def truncate_metrics(path: Path, key: str, last: int) -> None:
    """Drops the records of RUN/metrics.jsonl whose `key` (step, iteration) is past `last`: a resumed run
    recomputes them from the checkpoint at `last`. The first process's work in a multi-process run."""
    path = Path(path)
    if not path.exists() or not parallel.is_main():
        return
    lines = path.read_text().splitlines()
    records = []
    for number, line in enumerate(lines, 1):
        try:
            records.append((json.loads(line), line))
        except json.JSONDecodeError:
            if number < len(lines):  # only the last line can be torn (a write cut short by a kill)
                raise ValueError(f"{path}: line {number} is not JSON: {line[:80]!r}") from None
    kept = [line for record, line in records if record[key] <= last]
    path.write_text("".join(line + "\n" for line in kept))


WANDB_MODES = ("offline", "online")


def wandb_run(run_dir: Path, step_key: str):
    """The W&B run `MetricsLog` also logs to, or None when VITAL_WANDB is unset or empty. A mode other than
    WANDB_MODES, or wandb missing, is an error rather than a run logged nowhere."""
    mode = os.environ.get("VITAL_WANDB", "")
    if not mode:
        return None
    if mode not in WANDB_MODES:
        raise ValueError(f"VITAL_WANDB={mode!r}: expected one of {WANDB_MODES} (or unset)")
    try:
        import wandb
    except ImportError:
        raise RuntimeError(f"VITAL_WANDB={mode} but wandb is not installed: pip install -e '.[wandb]'") from None
    id_path = run_dir / "wandb_id"
    run_id = id_path.read_text().strip() if id_path.is_file() else secrets.token_hex(4)
    id_path.parent.mkdir(parents=True, exist_ok=True)
    id_path.write_text(run_id + "\n")
    config_path = run_dir / "config.json"
    config = json.loads(config_path.read_text()) if config_path.is_file() else {}
    # create_new: BC trains several seeds in one process, each its own run.
    run = wandb.init(project=os.environ.get("WANDB_PROJECT", "vital_jax"), name=run_dir.name, id=run_id,
                     resume="allow", dir=str(run_dir), mode=mode, config=config, reinit="create_new")
    run.define_metric(step_key)
    run.define_metric("*", step_metric=step_key)
    return run


class MetricsLog:
    """A run's metrics as RUN/metrics.jsonl (one JSON record per line) and the same numbers as TensorBoard
    scalars in RUN/tensorboard/ (tensorboardX event files, no TensorFlow: `tensorboard --logdir runs`).

    Opened at `last`, the step of the checkpoint a run resumes from: the records past it are dropped from the
    JSONL (`truncate_metrics`) and purged in TensorBoard (a session start at step last + 1, which hides the
    earlier events from that step on), since the resumed run writes them again. `step_key` names a record's
    step field ("step", "iteration"). `write=False` (a process other than the first) writes nothing.

    With `VITAL_WANDB=offline` (or `online`) in the environment and `wandb` installed (the `wandb` extra), the
    same records also go to a Weights & Biases run kept in RUN/wandb/ (offline: `wandb sync RUN/wandb/offline-*`
    uploads it later), named after the run directory, with RUN/config.json as its config, in the project
    `WANDB_PROJECT` (default "vital_jax"). Its id is kept in RUN/wandb_id, so a resumed run goes on in the same
    W&B run; the records a resume writes again appear twice there (W&B cannot purge), each at its own step.
    """

    def __init__(self, run_dir: Path, step_key: str, last: int = 0, write: bool = True):
        from tensorboardX import SummaryWriter

        self.step_key, self.path = step_key, Path(run_dir) / "metrics.jsonl"
        self.file = self.board = self.wandb = None
        if write:
            self.wandb = wandb_run(Path(run_dir), step_key)
            truncate_metrics(self.path, step_key, last)
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.file = self.path.open("a")
            # A file per opening (its name: the second, then the nanosecond): a resume in the same second
            # as the run before it must not write over that run's file.
            self.board = SummaryWriter(str(Path(run_dir) / "tensorboard"), purge_step=last + 1 if last else None,
                                       flush_secs=30, filename_suffix=f".{time.time_ns()}")

    def write(self, record: dict) -> None:
        """Appends `record`, and its numbers as scalars at its step, tagged by name and the record's string values
        (`eval_success_rate/scene`); flushed, so a kill loses at most this record."""
        if self.file is None:
            return
        self.file.write(json.dumps(record) + "\n")
        self.file.flush()
        step = int(record[self.step_key])
        groups = [v for v in record.values() if isinstance(v, str)]  # e.g. an evaluation's setting
        scalars = {"/".join([name, *groups]): value for name, value in record.items()
                   if name != self.step_key and isinstance(value, (int, float)) and not isinstance(value, bool)}
        for tag, value in scalars.items():
            self.board.add_scalar(tag, value, step)
        if self.wandb is not None:
            self.wandb.log({self.step_key: step, **scalars})

    def close(self) -> None:
        if self.file is not None:
            self.file.close()
            self.board.close()
        if self.wandb is not None:
            self.wandb.finish()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
