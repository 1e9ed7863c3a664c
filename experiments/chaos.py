"""Chaos: a real trainer process SIGKILLed at random moments, resumed each time by the same command.

  python experiments/chaos.py --trainer bc --task pick --data DIR --out runs/chaos_bc [--kills 5] [--seed 0]
      [--set iterations=200 ...] [--json docs/results/chaos_bc.json]
  python experiments/chaos.py --trainer rl --task pick --bc RUN --out runs/chaos_rl [--kills 5] [--set ...]

First the trainer runs once uninterrupted (OUT/whole), timing its training phase (from its first metrics line
to its exit). Then the same command on OUT/killed is killed at `--kills` moments drawn uniformly from that
phase (mid-step, mid-save or mid-write), each resumed by the same command, and run once more to completion. Checked:
- bc: the killed run's loss record and final parameters equal the uninterrupted run's, bit for bit;
- rl: its metrics are contiguous (every iteration logged once, in order), and every resume's seam — the
  replay row before the checkpoint it resumed from — ends the episode in every world (a cut, not a
  termination), so no n-step window runs from one episode into the fresh one after the resume.
The JSON report lists each kill (the delay, the last logged step, the checkpoint it resumed from) and the
checks; the exit status is 1 if a check failed.
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

from common import setup_logging

import numpy as np

from vital_jax import config as config_io
from vital_jax.agents.config import BC_METHODS, RL_METHODS, rl_preset
from vital_jax.envs.names import TASKS

ROOT = Path(__file__).resolve().parents[1]


def checkpoint_steps(run_dir: Path) -> list[int]:
    """The finished checkpoints of a run (Orbax writes into a temporary directory and renames it when done)."""
    directory = Path(run_dir) / "checkpoints"
    return sorted(int(p.name) for p in directory.iterdir() if p.name.isdigit()) if directory.is_dir() else []


def logged_steps(run_dir: Path, key: str, having: str | None = None) -> list[int]:
    """The `key` (step, iteration) of every whole line of RUN/metrics.jsonl (a torn last line is skipped);
    with `having`, only of the records that have that field (the training records, not the validations)."""
    path = Path(run_dir) / "metrics.jsonl"
    steps = []
    for line in path.read_text().splitlines() if path.exists() else []:
        try:
            record = json.loads(line)
        except json.JSONDecodeError:
            continue
        if having is None or having in record:
            steps.append(record[key])
    return steps


def launch(command: list[str], log: Path) -> subprocess.Popen:
    """Starts `command` with its output appended to `log` (a file, not a pipe: a pipe nobody reads fills up
    with progress bars and blocks the trainer)."""
    Path(log).parent.mkdir(parents=True, exist_ok=True)
    with Path(log).open("a") as stream:
        return subprocess.Popen(command, stdout=stream, stderr=subprocess.STDOUT)


def failed(command: list[str], process: subprocess.Popen, log: Path) -> RuntimeError:
    tail = Path(log).read_text()[-3000:]
    return RuntimeError(f"{' '.join(command)} failed ({process.returncode}); the end of {log}:\n{tail}")


def run_killed(command: list[str], log: Path, ready, delay: float, timeout: float = 600.0) -> bool:
    """Starts `command` (output to `log`), waits until `ready()` is true, then `delay` seconds, and SIGKILLs it.
    Returns True if it was killed, False if it exited first with status 0 (another status raises)."""
    process = launch(command, log)
    try:
        deadline = time.monotonic() + timeout
        while not ready():
            if process.poll() is not None:
                break
            if time.monotonic() > deadline:
                raise TimeoutError(f"{' '.join(command)}: not ready within {timeout:.0f} s")
            time.sleep(0.005)
        end = time.monotonic() + delay
        while process.poll() is None and time.monotonic() < end:
            time.sleep(0.001)
        if process.poll() is None:
            process.send_signal(signal.SIGKILL)
            process.wait()
            return True
        if process.returncode != 0:
            raise failed(command, process, log)
        return False
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()


def trainer_command(args, out: Path) -> list[str]:
    script = ROOT / "experiments" / ("train_bc.py" if args.trainer == "bc" else "train_rl.py")
    command = [sys.executable, str(script), "--task", args.task, "--preset", args.preset, "--out", str(out)]
    if args.trainer == "bc":
        command += ["--method", args.method or "visk", "--data", str(args.data), "--eval-setting"]
    else:
        command += ["--method", args.method or "vital", "--bc", str(args.bc)]
    return command + ["--set", *args.set]


def whole_run(command: list[str], out: Path, key: str) -> float:
    """Runs `command` to completion; returns the seconds from its first metrics line to its exit."""
    log = out.with_name(out.name + ".log")
    process = launch(command, log)
    first = None
    while process.poll() is None:
        if first is None and logged_steps(out, key):
            first = time.monotonic()
        time.sleep(0.005)
    if process.returncode != 0:
        raise failed(command, process, log)
    if first is None:
        raise RuntimeError(f"{out}: the run logged nothing (raise the iterations)")
    return time.monotonic() - first


def chaos(command: list[str], out: Path, key: str, kills: int, phase: float, rng) -> list[dict]:
    """Kills `command` (on run `out`) at `kills` moments drawn uniformly from its training phase (`phase` seconds
    uninterrupted), then lets it finish. Each resumed process is killed once it has logged past where the last
    one got, after the gap between this moment and the last: every attempt makes progress."""
    moments = np.sort(rng.uniform(0.0, phase, kills))
    log = out.with_name(out.name + ".log")
    records = []
    for gap in np.diff(moments, prepend=0.0):
        before = len(logged_steps(out, key))
        resumed_from = (checkpoint_steps(out) or [0])[-1]
        delay = float(gap)
        killed = run_killed(command, log, lambda: len(logged_steps(out, key)) > before, delay)
        if not killed:
            break  # finished inside the delay: the remaining kills would land after the end
        steps = logged_steps(out, key)
        records.append({"delay_s": delay, "resumed_from": resumed_from, "last_logged": steps[-1] if steps else None,
                        "checkpoint_after": (checkpoint_steps(out) or [0])[-1]})
    finish = launch(command, log)
    if finish.wait() != 0:
        raise failed(command, finish, log)
    return records


def check_bc(out: Path) -> dict:
    import jax

    from vital_jax.agents import bc

    read = [(out / name / "metrics.jsonl").read_text().splitlines() for name in ("whole", "killed")]
    whole, killed = ([json.loads(line) for line in lines] for lines in read)
    losses_equal = [(r["step"], r["loss"]) for r in whole] == [(r["step"], r["loss"]) for r in killed]
    params = [bc.load(out / name)[1] for name in ("whole", "killed")]
    params_equal = all(jax.tree.leaves(jax.tree.map(np.array_equal, *params)))
    return {"losses_equal": losses_equal, "params_equal": params_equal, "ok": losses_equal and params_equal}


def check_rl(args, out: Path, kills: list[dict]) -> dict:
    """The killed run's metrics and seams; its replay read back by resuming the finished run (no iteration left)."""
    from vital_jax.train import train_rl

    config = config_io.override(rl_preset(args.preset, args.method or "vital"), args.set)
    iterations = -(-config.env_steps // config.num_worlds)
    logged = logged_steps(out / "killed", "iteration", having="mean_reward")
    expected = list(range(config.log_every, iterations + 1, config.log_every))
    expected += [iterations] if not expected or expected[-1] != iterations else []
    _, replay = train_rl(config, args.task, args.bc, out / "killed")
    done, terminated = (np.asarray(replay.data[k])[: int(replay.size)] for k in ("done", "terminated"))
    # A resume from checkpoint c cuts row c - 1; one from the last checkpoint resumes nothing (and the read-back
    # above cut the last row itself), so it is no seam to check.
    seams = sorted({k["checkpoint_after"] for k in kills if 0 < k["checkpoint_after"] < iterations})
    cut = [bool(done[s - 1].all() and not terminated[s - 1].any()) for s in seams]
    contiguous = logged == expected
    other_ends = int(np.delete(done.any(axis=1), [s - 1 for s in seams] + [iterations - 1]).sum())
    return {"iterations": iterations, "metrics_contiguous": contiguous, "seams": seams, "seams_cut": cut,
            "other_rows_with_an_episode_end": other_ends, "replay_rows": int(replay.size),
            "ok": contiguous and all(cut) and int(replay.size) == iterations}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--trainer", required=True, choices=("bc", "rl"))
    parser.add_argument("--task", default="pick", choices=TASKS)
    parser.add_argument("--method", default=None, choices=BC_METHODS + RL_METHODS, help="default: visk (bc), vital (rl)")
    parser.add_argument("--preset", default="cpu", choices=("cpu", "paper"))
    parser.add_argument("--data", type=Path, help="the dataset (bc)")
    parser.add_argument("--bc", type=Path, help="the BC run (rl)")
    parser.add_argument("--out", type=Path, required=True, help="holds OUT/whole and OUT/killed; must not exist")
    parser.add_argument("--kills", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE", help="the trainer's overrides")
    parser.add_argument("--json", type=Path, default=None)
    return parser


def main() -> None:
    parser = build_parser()
    args = parser.parse_args()
    if (args.trainer == "bc") != (args.data is not None) or (args.trainer == "rl") != (args.bc is not None):
        parser.error("--trainer bc needs --data (and no --bc); --trainer rl needs --bc (and no --data)")
    if args.kills < 1:
        parser.error(f"--kills {args.kills}: at least one kill")
    if args.out.exists():
        parser.error(f"--out {args.out} exists: a chaos run starts from nothing")
    log = setup_logging()
    key = "step" if args.trainer == "bc" else "iteration"
    phase = whole_run(trainer_command(args, args.out / "whole"), args.out / "whole", key)
    log.info("uninterrupted run: %.1f s of training", phase)
    kills = chaos(trainer_command(args, args.out / "killed"), args.out / "killed", key, args.kills, phase,
                  np.random.default_rng(args.seed))
    checks = check_bc(args.out) if args.trainer == "bc" else check_rl(args, args.out, kills)
    report = {"trainer": args.trainer, "task": args.task, "overrides": args.set, "training_phase_s": phase,
              "kills": kills, **checks}
    log.info("%d kills; %s", len(kills), json.dumps(checks))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=1) + "\n")
    sys.exit(0 if checks["ok"] and len(kills) == args.kills else 1)


if __name__ == "__main__":
    main()
