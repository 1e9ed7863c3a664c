"""The paper's Tables 1-5 in simulation: trains and evaluates everything they need, resumably, then writes them.

  python experiments/paper_tables.py --out runs/paper [--results DIR] [--tasks usb plug] [--seeds 0 1 2]
      [--tables 1 4] [--rows vital_bc vital] [--preset cpu] [--episodes 50] [--plan]
  (make paper TASKS="usb" SEEDS="0 1 2" TABLES="1 4" METHODS="vital_bc vital" RESULTS=DIR)

Per task, under OUT/TASK/: `demos/` (32 expert demonstrations, 6 Hz; one set for every seed, as in the
paper), `METHOD/seedS/` (BC: baku, visk, vital_bc, baku_semantic, each seed a whole run and all of a
method's seeds in one train_bc.py process; RL: vital and rlpd on vital_bc's seed S, visual_residual on
baku's), `localiser/`, and `eval/METHOD_seedS_SETTING[_REACH].json` (eval.py, 50 episodes from its own
seed: starts no demonstration saw) and `eval/METHOD_seedS_online.json` (an RL run's online episodes, for
its curve); with --results DIR, `DIR/TASK/eval/` holds those instead, and the tables, while the runs stay
in OUT. Only the jobs the chosen tables need are planned. A job is done when its outputs exist (a
trainer's `done` marker is written after it exits cleanly; a killed trainer resumes from its checkpoint
when the command runs again), and a trainer is not needed once every result it feeds is in: the small
results of a sweep, kept (committed), resume it on a machine that has none of its runs. The plan runs in
order (per task: the demonstrations, the localiser, then each method's training followed by its
evaluations), printing each job with the time left estimated from the jobs finished so far. Then (in the
results' directory) tables.json (one record per table, task, method, setting and seed: `episodes`,
`successes`, `outcomes` — each episode's success in the order of the starts every method shares, or null),
tables.md (the paper's numbers beside ours: the mean over seeds, the min-max and a 95 % Wilson interval
over the pooled episodes) with the paper's four claims tested and each residual set against its base start
by start, results.md (the same compactly, a table per task; with --readme FILE also spliced into FILE's
generated block, as the README's results section is), and curves.png (online success per seed of ViTaL
and RLPD). --report writes them from what exists and runs nothing. --against OTHER/tables.json (another
sweep's, e.g. another world's) also writes against.md: each cell both hold, over the seeds both evaluated,
ours against theirs start by start (`against`).
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import math
import subprocess
import sys
import time
from pathlib import Path

from common import check_seeds, setup_logging

from vital_jax.data import write_json
from vital_jax.envs.names import TASKS

HERE = Path(__file__).resolve().parent
INSERTIONS = ("plug", "usb", "card", "key")  # the paper's column order
BASELINES = ("baku", "visk", "rlpd", "vital_bc")
# table -> (tasks, [(method, setting, reach)]); Table 4's semantic rows are averaged by the paper "across three
# unseen object positions with background distractors": our spatial_scene.
TABLES = {
    1: (("plug", "usb", "card", "key", "pick"), [(m, "in_domain", None) for m in BASELINES + ("vital",)]),
    2: (INSERTIONS, [(m, s, None) for s in ("spatial", "scene") for m in BASELINES + ("vital",)]),
    3: (INSERTIONS, [(m, "spatial_scene", None) for m in BASELINES + ("vital",)]),
    4: (("plug", "usb", "card"), [(m, "in_domain", None) for m in ("baku", "visk", "visual_residual", "vital")]
        + [(m, "spatial_scene", None) for m in ("baku", "baku_semantic", "visk", "vital_bc")]),
    5: (("plug", "usb", "card"), [(m, "far", r) for r in ("learned", "oracle") for m in ("visk", "vital_bc", "vital")]),
}
# The paper's results (successes, trials), by table, method, setting and task.
PAPER = {
    1: {"baku": {"in_domain": dict(plug=(4, 10), usb=(4, 10), card=(1, 10), key=(5, 10), pick=(10, 10))},
        "visk": {"in_domain": dict(plug=(7, 10), usb=(3, 10), card=(4, 10), key=(5, 10), pick=(10, 10))},
        "rlpd": {"in_domain": dict(plug=(3, 10), usb=(0, 10), card=(2, 10), key=(1, 10), pick=(10, 10))},
        "vital_bc": {"in_domain": dict(plug=(7, 10), usb=(4, 10), card=(5, 10), key=(5, 10), pick=(10, 10))},
        "vital": {"in_domain": dict(plug=(9, 10), usb=(9, 10), card=(10, 10), key=(9, 10), pick=(10, 10))}},
    2: {"baku": {"spatial": dict(plug=(15, 30), usb=(5, 30), card=(7, 30), key=(11, 30)),
                 "scene": dict(plug=(0, 30), usb=(0, 30), card=(0, 30), key=(0, 30))},
        "visk": {"spatial": dict(plug=(19, 30), usb=(6, 30), card=(15, 30), key=(14, 30)),
                 "scene": dict(plug=(0, 30), usb=(0, 30), card=(0, 30), key=(0, 30))},
        "rlpd": {"spatial": dict(plug=(5, 30), usb=(0, 30), card=(3, 30), key=(2, 30)),
                 "scene": dict(plug=(0, 30), usb=(0, 30), card=(0, 30), key=(0, 30))},
        "vital_bc": {"spatial": dict(plug=(21, 30), usb=(10, 30), card=(16, 30), key=(12, 30)),
                     "scene": dict(plug=(24, 30), usb=(8, 30), card=(13, 30), key=(17, 30))},
        "vital": {"spatial": dict(plug=(28, 30), usb=(24, 30), card=(28, 30), key=(22, 30)),
                  "scene": dict(plug=(27, 30), usb=(23, 30), card=(25, 30), key=(24, 30))}},
    3: {"baku": {"spatial_scene": dict(plug=(0, 30), usb=(0, 30), card=(0, 30), key=(0, 30))},
        "visk": {"spatial_scene": dict(plug=(0, 30), usb=(0, 30), card=(0, 30), key=(0, 30))},
        "rlpd": {"spatial_scene": dict(plug=(0, 30), usb=(0, 30), card=(0, 30), key=(0, 30))},
        # The paper prints 13/10 for ViTaL-BC on the key, a typo; shown as printed.
        "vital_bc": {"spatial_scene": dict(plug=(24, 30), usb=(9, 30), card=(19, 30), key=(13, 10))},
        "vital": {"spatial_scene": dict(plug=(29, 30), usb=(25, 30), card=(27, 30), key=(27, 30))}},
    4: {"baku": {"in_domain": dict(plug=(4, 10), usb=(4, 10), card=(1, 10)),
                 "spatial_scene": dict(plug=(0, 10), usb=(0, 10), card=(0, 10))},
        "visk": {"in_domain": dict(plug=(7, 10), usb=(3, 10), card=(4, 10)),
                 "spatial_scene": dict(plug=(0, 10), usb=(0, 10), card=(0, 10))},
        "visual_residual": {"in_domain": dict(plug=(9, 10), usb=(7, 10), card=(0, 10))},
        "vital": {"in_domain": dict(plug=(9, 10), usb=(9, 10), card=(10, 10))},
        "baku_semantic": {"spatial_scene": dict(plug=(4.7, 10), usb=(2.3, 10), card=(0.7, 10))},
        "vital_bc": {"spatial_scene": dict(plug=(8.3, 10), usb=(3, 10), card=(6.3, 10))}},
    5: {"visk": {"far": dict(plug=(0, 25), usb=(0, 25), card=(0, 25))},
        "vital_bc": {"far": dict(plug=(16, 25), usb=(9, 25), card=(13, 25))},
        "vital": {"far": dict(plug=(21, 25), usb=(16, 25), card=(19, 25))}},
}
NAMES = {"baku": "BAKU", "visk": "ViSk", "rlpd": "RLPD", "vital_bc": "ViTaL-BC", "vital": "ViTaL",
         "visual_residual": "visual BC + residual RL", "baku_semantic": "BAKU + semantic aug."}
BC_METHODS = ("baku", "visk", "vital_bc", "baku_semantic")
RL_BASE = {"vital": "vital_bc", "rlpd": "vital_bc", "visual_residual": "baku"}  # RL method -> its BC run
RL_METHODS = ("vital", "visual_residual", "rlpd")  # in the order they train
# Seconds each kind of job takes with the cpu preset on a 2-core machine, per seed trained or setting
# evaluated (the stages of `make train`, README): the first estimate; once jobs finish, the estimate is
# scaled by how long they actually took.
ESTIMATE_S = {"demos": 90, "bc": 300, "rl": 200, "rlpd": 500, "localiser": 300, "eval": 30, "eval_far": 60}


@dataclasses.dataclass(frozen=True)
class Job:
    """One command of the plan: done when every path of `outputs` exists; `markers` are written after the
    command exits cleanly (trainers resume from their checkpoints, so a marker says a run is finished)."""

    name: str
    kind: str
    commands: tuple[tuple[str, ...], ...]  # run in order, each must succeed
    outputs: tuple[Path, ...]
    markers: tuple[Path, ...] = ()
    seeds: tuple[int, ...] = ()  # an evaluation's: the seeds it evaluates

    def done(self) -> bool:
        return all(p.exists() for p in self.outputs)

    @property
    def estimate_s(self) -> float:
        # per seed still to train, per run and setting still to evaluate
        return ESTIMATE_S[self.kind] * max(1, sum(not p.exists() for p in self.outputs))


def check_crop(metadata: Path, preset: str, wrist_crop) -> None:
    """ValueError if the demonstrations at `metadata` (if any) were recorded with another wrist crop than the
    sweep asks for (`wrist_crop`, or the preset's when None)."""
    if not metadata.exists():
        return
    from vital_jax.envs.core import env_preset  # light enough here: only when demonstrations exist
    from vital_jax.images import WHOLE_FRAME
    want = tuple(env_preset(preset).wrist_crop if wrist_crop is None else map(float, wrist_crop))
    have = tuple(json.loads(metadata.read_text()).get("env", {}).get("wrist_crop", WHOLE_FRAME))
    if have != want:
        raise ValueError(f"{metadata.parent}: demonstrations recorded with wrist_crop {have}, this sweep asks for "
                         f"{want}; give the sweep another --out")


def script(name: str, *args) -> tuple[str, ...]:
    return (sys.executable, str(HERE / f"{name}.py"), *map(str, args))


def cells(tables, tasks) -> list[tuple[int, str, str, str, str | None]]:
    """(table, task, method, setting, reach) for every cell of the chosen tables on the chosen tasks."""
    return [(t, task, method, setting, reach) for t in tables for task in TABLES[t][0] if task in tasks
            for method, setting, reach in TABLES[t][1]]


def eval_path(out: Path, task: str, method: str, seed: int, setting: str, reach: str | None) -> Path:
    return out / task / "eval" / f"{method}_seed{seed}_{setting}{'_' + reach if reach else ''}.json"


def online_path(results: Path, task: str, method: str, seed: int) -> Path:
    """An RL run's online episodes, kept beside its evaluations (`keep_online`): what its curve is drawn from."""
    return results / task / "eval" / f"{method}_seed{seed}_online.json"


def plan(out: Path, tasks, seeds, tables, preset: str, episodes: int, methods=None, results: Path | None = None,
         wrist_crop=None) -> list[Job]:
    """The jobs the chosen tables need, in an order that respects their dependencies; with `methods`, only the
    cells of those methods (and the BC runs their residuals start from). Runs go to `out`, the small results
    (evaluations, online curves) to `results` (default: `out`). `wrist_crop` (side, down): the demonstrations'
    `EnvConfig.wrist_crop` (None: the preset's), which every run trained on them and its evaluations inherit;
    demonstrations already in `out` with another crop are refused (ValueError), not mixed in.

    A trainer is planned for the seeds whose run is not finished and still feeds a result that is missing: one
    of its evaluations, its online curve (RL), or an RL run that starts from it (BC); the demonstrations while
    a BC seed is to train, the localiser while an evaluation with it is missing. So a sweep whose results were
    kept (committed) resumes on a machine without its runs, training only what its missing cells need."""
    results = out if results is None else results
    needed = [c for c in cells(tables, tasks) if methods is None or c[2] in methods]
    jobs = []
    for task in [t for t in TASKS if t in {c[1] for c in needed}]:
        root = out / task
        methods = {c[2] for c in needed if c[1] == task}
        bc_methods = [m for m in BC_METHODS if m in methods | {RL_BASE[r] for r in methods if r in RL_BASE}]
        rl_methods = [m for m in RL_METHODS if m in methods]
        # One evaluation process per method and localiser: it loads each seed's policy once and evaluates the
        # settings whose results are missing, each setting's rollout compiled once for all the seeds (the
        # cells two tables share are evaluated once).
        groups: dict[tuple[str, str | None], list[str]] = {}
        for _, _, method, setting, reach in sorted({c for c in needed if c[1] == task}, key=str):
            if setting not in groups.setdefault((method, reach), []):
                groups[(method, reach)].append(setting)
        evals = {key: eval_job(out, task, *key, settings, seeds, episodes, results) for key, settings in groups.items()}
        assert {m for m, _ in groups} <= set(bc_methods + rl_methods), f"{task}: cells of a method no job trains"

        def to_train(method, feeds):
            """The seeds of `method` whose run is not finished and feeds a missing result (`feeds(seed)`)."""
            unevaluated = {s for (m, _), job in evals.items() if m == method and not job.done() for s in job.seeds}
            return [s for s in seeds
                    if not (root / method / f"seed{s}" / "done").exists() and (s in unevaluated or feeds(s))]

        train = {m: to_train(m, lambda s, m=m: not online_path(results, task, m, s).exists()) for m in rl_methods}
        train |= {b: to_train(b, lambda s, b=b: any(s in train[r] for r in rl_methods if RL_BASE[r] == b))
                  for b in bc_methods}
        demos = root / "demos"
        check_crop(demos / "metadata.json", preset, wrist_crop)
        crop = () if wrist_crop is None else ("--wrist-crop", *wrist_crop)
        jobs.append(Job(f"{task}: demonstrations", "demos", (
            script("collect", "--task", task, "--episodes", 32, "--preset", preset, "--out", root / "demos_30hz",
                   *crop),
            script("subsample", "--data", root / "demos_30hz", "--hz", 6, "--out", demos)),
            (demos / "metadata.json",) if any(train[b] for b in bc_methods) else ()))
        if any(reach == "learned" for _, reach in evals):
            localiser = root / "localiser"
            wanted = any(not job.done() for (_, reach), job in evals.items() if reach == "learned")
            # train_localiser.py does not resume (5 minutes): a killed one starts over.
            jobs.append(Job(f"{task}: localiser", "localiser", (("rm", "-rf", str(localiser)),
                                                                 script("train_localiser", "--task", task, "--out",
                                                                        localiser)),
                            (localiser / "done",) if wanted else (), (localiser / "done",)))
        # Each method's evaluations right after its training (the BC runs first: the residuals start from
        # them), so a sweep stopped part of the way through a task has already tabled what it trained. A trainer
        # with no seed to train is planned as done (nothing it feeds is missing).
        for method in bc_methods + rl_methods:
            todo = train[method]
            markers = tuple(root / method / f"seed{s}" / "done" for s in todo)
            name = f"{task}: {method} seeds {' '.join(map(str, todo or seeds))}"
            if method in BC_METHODS:
                # No evaluations during training: the tables' own (after it) are what the runs are judged by.
                jobs.append(Job(name, "bc",
                                (script("train_bc", "--task", task, "--method", method, "--preset", preset, "--data",
                                        demos, "--out", root / method, "--seeds", *(todo or seeds),
                                        "--set", "eval_every=0"),), markers, markers))
            else:
                # All seeds of a method in one train_rl.py --seeds process, each on its base's seed: one compiled
                # iteration vmapped over them (train_rl.py --seed-batch, default all).
                jobs.append(Job(name, "rlpd" if method == "rlpd" else "rl",
                                (script("train_rl", "--task", task, "--method", "rlpd" if method == "rlpd" else "vital",
                                        "--preset", preset, "--bc", root / RL_BASE[method], "--out", root / method,
                                        "--seeds", *(todo or seeds)),), markers, markers))
            jobs += [job for (m, _), job in sorted(evals.items(), key=str) if m == method]
    return jobs


def eval_job(out: Path, task: str, method: str, reach: str | None, settings: list[str], seeds, episodes: int,
             results: Path | None = None) -> Job:
    """One eval.py process for a method's seeds in `settings` (with a localiser: `reach`), of the seeds and
    settings whose results (under `results`, default `out`) are missing (all of them when none is)."""
    root, results = out / task, out if results is None else results
    paths = {(seed, s): eval_path(results, task, method, seed, s, reach) for seed in seeds for s in settings}
    missing = [key for key, path in paths.items() if not path.exists()] or list(paths)
    todo_seeds = sorted({seed for seed, _ in missing})
    todo = [s for s in settings if any(setting == s for _, setting in missing)]
    extra = (("--reach", reach) + (("--localiser", root / "localiser") if reach == "learned" else ())) if reach else ()
    return Job(f"{task}: eval {method} seeds {' '.join(map(str, todo_seeds))} {' '.join(todo)}"
               f"{' ' + reach if reach else ''}", "eval_far" if reach else "eval",
               (script("eval", "--run", *(root / method / f"seed{seed}" for seed in todo_seeds), "--setting", *todo,
                       "--episodes", episodes, "--json",
                       *(eval_path(results, task, method, seed, "{setting}", reach) for seed in todo_seeds), *extra),),
               tuple(paths.values()), seeds=tuple(todo_seeds))


def execute(jobs: list[Job], log_dir: Path, log, run=subprocess.run, after=lambda job: None) -> None:
    """Runs the jobs not done, in order, each with its output in log_dir; stops at the first failure, naming
    the job and its log. Prints progress and the estimated time left: the first estimate of each job scaled by
    how long the jobs of its kind run from their start took against theirs (before one has run, all kinds
    pooled; a resumed job's time is left out: it finishes early); calls `after(job)` when a job is done."""
    log_dir.mkdir(parents=True, exist_ok=True)
    todo = [j for j in jobs if not j.done()]
    log.info("%d of %d jobs done; %d to run, about %.0f min by the first estimate", len(jobs) - len(todo),
             len(jobs), len(todo), sum(j.estimate_s for j in todo) / 60)
    spent, estimated = {}, {}  # per kind of job: seconds taken, and the first estimate of them

    def ratio(kind):  # this kind's own, or all kinds' pooled before one of it has run
        if kind in spent:
            return spent[kind] / estimated[kind]
        return sum(spent.values()) / sum(estimated.values()) if spent else 1.0

    for index, job in enumerate(todo):
        left = sum(j.estimate_s * ratio(j.kind) for j in todo[index:])
        log.info("[%d/%d] %s (about %.0f min left)", index + 1, len(todo), job.name, left / 60)
        path = log_dir / (job.name.replace(": ", "_").replace(" ", "_") + ".log")
        resumed = path.exists()  # an earlier attempt ran part of it: its time says nothing of the estimate
        expected = job.estimate_s  # before it runs: the estimate counts the outputs still missing
        started = time.time()
        with path.open("a") as output:
            for command in job.commands:
                result = run(list(command), stdout=output, stderr=subprocess.STDOUT)
                if result.returncode != 0:
                    raise SystemExit(f"{job.name}: exit status {result.returncode}; its output: {path}")
        for marker in job.markers:
            marker.parent.mkdir(parents=True, exist_ok=True)
            marker.write_text(json.dumps({"finished": time.time()}))
        if not job.done():
            missing = [str(p) for p in job.outputs if not p.exists()]
            raise SystemExit(f"{job.name}: finished but did not write {missing}; its output: {path}")
        if not resumed:
            spent[job.kind] = spent.get(job.kind, 0.0) + time.time() - started
            estimated[job.kind] = estimated.get(job.kind, 0.0) + expected
        log.info("%s: done in %.1f min", job.name, (time.time() - started) / 60)
        after(job)


def records(results: Path, tasks, seeds, tables) -> list[dict]:
    """One record per table, task, method, setting (reach) and seed whose evaluation exists."""
    rows = []
    for table, task, method, setting, reach in cells(tables, tasks):
        for seed in seeds:
            path = eval_path(results, task, method, seed, setting, reach)
            if path.exists():
                result = json.loads(path.read_text())
                rows.append({"table": table, "task": task, "method": method, "setting": setting, "reach": reach,
                             "seed": seed, "episodes": int(result["episodes"]), "successes": int(result["successes"]),
                             "outcomes": outcomes(result)})
    return rows


def outcomes(result: dict) -> list[int] | None:
    """Each episode's success (1/0) in the order of eval.py's starts: its `success` list, or for a JSON written
    before eval.py kept one, read off the lengths (an episode is cut at its first success, so the failures are
    the full length) where that reading gives back the count of successes (it cannot when one succeeded at the
    last step: then None, and the run is compared by its rate alone)."""
    if "success" in result:
        return [int(bool(s)) for s in result["success"]]
    lengths = result.get("lengths") or []
    if len(lengths) != int(result["episodes"]):
        return None
    if int(result["successes"]) == len(lengths):
        return [1] * len(lengths)
    read = [int(n < max(lengths)) for n in lengths]
    return read if sum(read) == int(result["successes"]) else None


def sign_test(wins: int, losses: int) -> float:
    """The exact two-sided sign test (McNemar's exact test) of `wins` against `losses` discordant pairs: the
    chance of a split at least this uneven if either side were as likely to win each pair."""
    n = wins + losses
    tail = sum(math.comb(n, k) for k in range(min(wins, losses) + 1)) / 2 ** n
    return min(1.0, 2 * tail)


def paired(ours: list[int] | None, base: list[int] | None) -> tuple[int, int] | None:
    """(starts only `ours` succeeded from, starts only `base` did), or None where the outcomes are not known
    for both or not of the same starts."""
    if ours is None or base is None or len(ours) != len(base):
        return None
    return sum(a > b for a, b in zip(ours, base)), sum(a < b for a, b in zip(ours, base))


def wilson(successes: int, trials: int, z: float = 1.959964) -> tuple[float, float]:
    """The 95 % Wilson score interval of a success rate (a closed form; sound at 0 and n successes)."""
    if trials == 0:
        return 0.0, 1.0
    p = successes / trials
    centre = (p + z * z / (2 * trials)) / (1 + z * z / trials)
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / (1 + z * z / trials)
    return max(0.0, centre - half), min(1.0, centre + half)


def summary(rows: list[dict]) -> dict | None:
    """mean over seeds, min, max (rates) and the Wilson interval of the pooled episodes; None if no rows."""
    if not rows:
        return None
    rates = [r["successes"] / r["episodes"] for r in rows]
    low, high = wilson(sum(r["successes"] for r in rows), sum(r["episodes"] for r in rows))
    return {"mean": sum(rates) / len(rates), "min": min(rates), "max": max(rates), "low": low, "high": high,
            "seeds": len(rows)}


def cell_text(stats: dict | None) -> str:
    if stats is None:
        return "not run"
    return (f"{100 * stats['mean']:.0f}% ({100 * stats['min']:.0f}-{100 * stats['max']:.0f}; "
            f"CI {100 * stats['low']:.0f}-{100 * stats['high']:.0f}; {stats['seeds']} seeds)")


def evaluations(rows, **where) -> list[dict]:
    """The rows matching `where`, one per evaluation (task, method, setting, reach, seed): an evaluation two
    tables share counts once."""
    unique = {(r["task"], r["method"], r["setting"], r["reach"], r["seed"]): r for r in rows
              if all(r[k] == v for k, v in where.items())}
    return list(unique.values())


def rate(rows, **where) -> float | None:
    """Mean success rate over seeds of the evaluations matching `where`."""
    stats = summary(evaluations(rows, **where))
    return None if stats is None else stats["mean"]


def markdown(rows: list[dict], tables, tasks, dips: list[str] = ()) -> str:
    """tables.md: the chosen tables, the claims, each residual against its base and `dips` (`online_dips`)."""
    lines = ["# The paper's tables in simulation", "",
             "Each cell: the paper's result (x/n), then ours: the mean success rate over seeds (min-max over "
             "seeds; a 95 % Wilson interval over the pooled episodes; how many seeds).", ""]
    for table in tables:
        table_tasks = [t for t in TABLES[table][0] if t in tasks]
        columns = list(dict.fromkeys((s, r) for _, s, r in TABLES[table][1]))  # in the table's order, deterministic
        lines += [f"## Table {table}", ""]
        for setting, reach in columns:
            methods = [m for m, s, r in TABLES[table][1] if (s, r) == (setting, reach)]
            lines += [f"**{setting}{' (' + reach + ' localiser)' if reach else ''}**", "",
                      "| method | " + " | ".join(table_tasks) + " |", "|---" * (len(table_tasks) + 1) + "|"]
            for method in methods:
                cells_ = []
                for task in table_tasks:
                    paper = PAPER[table].get(method, {}).get(setting, {}).get(task)
                    ours = summary([r for r in rows if (r["table"], r["task"], r["method"], r["setting"],
                                                        r["reach"]) == (table, task, method, setting, reach)])
                    cells_.append(f"paper {paper[0]:g}/{paper[1]} · ours {cell_text(ours)}" if paper
                                  else f"ours {cell_text(ours)}")
                lines.append(f"| {NAMES[method]} | " + " | ".join(cells_) + " |")
            lines.append("")
    lines += ["## The paper's four claims", ""] + [f"- {c}" for c in claims(rows)] + [""]
    lines += ["## Residual RL against its base policy, per seed (in_domain)", "",
              "The tables issue's item 5 asks for the residual to end at or above its base in every seed. Both "
              "are evaluated from the same starts, so beside the rates: the starts only the residual succeeded "
              "from, those only its base did, and the exact sign test's two-sided p of that split (small: the "
              "difference is unlikely to be the episodes' luck).", ""]
    lines += [f"- {line}" for line in against_base(rows)] + [""]
    if dips:
        lines += [DIPS_HEAD, ""] + [f"- {line}" for line in dips] + [""]
    return "\n".join(lines)


def against_base(rows: list[dict]) -> list[str]:
    """Per task and seed: each residual method's in-domain rate minus its base BC's (RL_BASE), in points, and,
    where both have per-episode outcomes, the starts only one of them succeeded from with the sign test's p
    (the evaluations share their starts, so this pairs them start by start: sharper than the rates'
    difference); then the seeds pooled."""
    out = []
    for method in ("vital", "visual_residual"):
        for task in sorted({r["task"] for r in rows}):
            gaps, pooled = [], [0, 0]
            for seed in sorted({r["seed"] for r in rows}):
                found = {m: evaluations(rows, task=task, method=m, setting="in_domain", seed=seed)
                         for m in (method, RL_BASE[method])}
                if not (found[method] and found[RL_BASE[method]]):
                    continue
                ours, base = found[method][0], found[RL_BASE[method]][0]
                a, b = ours["successes"] / ours["episodes"], base["successes"] / base["episodes"]
                text = f"seed {seed} {100 * a:.0f}% vs {100 * b:.0f}% ({100 * (a - b):+.0f}"
                pairs = paired(ours.get("outcomes"), base.get("outcomes"))
                if pairs is not None:
                    pooled = [pooled[0] + pairs[0], pooled[1] + pairs[1]]
                    text += f"; {pairs[0]} starts only it, {pairs[1]} only the base, p = {sign_test(*pairs):.2f}"
                gaps.append(text + ")")
            if gaps:
                line = f"{NAMES[method]} on {NAMES[RL_BASE[method]]}, {task}: " + ", ".join(gaps)
                if len(gaps) > 1 and sum(pooled):
                    line += f"; seeds pooled: {pooled[0]} vs {pooled[1]}, p = {sign_test(*pooled):.2f}"
                out.append(line)
    return out or ["not measured yet"]


def against(rows: list[dict], other: list[dict]) -> list[str]:
    """Each cell (task, method, setting, reach) of `rows` that `other` (another sweep's tables.json records)
    also has, over the seeds both evaluated: our pooled successes against theirs and, where both kept each
    episode's outcome from the same starts, the starts only ours succeeded from, those only theirs did and the
    sign test's p, pooled and per seed (won/lost). A cell with no seed in common is left out."""
    theirs = {(r["task"], r["method"], r["setting"], r["reach"], r["seed"]): r for r in other}
    cells_ = sorted({(r["task"], r["method"], r["setting"], r["reach"]) for r in rows},
                    key=lambda c: (c[0], c[1], SETTINGS.index(c[2:])))  # per task and method, the tables' order
    out = []
    for task, method, setting, reach in cells_:
        pairs = [(ours, theirs[key]) for ours in evaluations(rows, task=task, method=method, setting=setting,
                                                             reach=reach)
                 if (key := (task, method, setting, reach, ours["seed"])) in theirs]
        if not pairs:
            continue
        pairs.sort(key=lambda pair: pair[0]["seed"])
        pooled = [f"{sum(pair[side]['successes'] for pair in pairs)}/{sum(pair[side]['episodes'] for pair in pairs)}"
                  for side in (0, 1)]
        text = (f"{task} {NAMES[method]} {setting}{' (' + reach + ')' if reach else ''}: {pooled[0]} against "
                f"{pooled[1]} (seeds {' '.join(str(a['seed']) for a, _ in pairs)})")
        split = [paired(a.get("outcomes"), b.get("outcomes")) for a, b in pairs]
        if all(s is not None for s in split):
            won, lost = sum(s[0] for s in split), sum(s[1] for s in split)
            text += (f"; starts won {won}, lost {lost}, p = {sign_test(won, lost):.2g} ("
                     + ", ".join(f"seed {a['seed']} {s[0]}/{s[1]}" for (a, _), s in zip(pairs, split)) + ")")
        out.append(text)
    return out


def read_records(path: Path) -> list[dict]:
    """A tables.json's records, checked for the fields `against` reads (a ValueError names the file and what
    is wrong)."""
    try:
        rows = json.loads(path.read_text())
    except (OSError, ValueError) as error:
        raise ValueError(f"--against {path}: cannot read it as JSON ({error})") from None
    fields = ("task", "method", "setting", "reach", "seed", "episodes", "successes")
    if not isinstance(rows, list) or not all(isinstance(r, dict) and all(f in r for f in fields) for r in rows):
        raise ValueError(f"--against {path}: not a tables.json (a list of records with {', '.join(fields)})")
    return rows


def verdict(gaps: list[float], held: float, mixed: float) -> str:
    """held: the mean gap >= `held` and no task below `mixed`; mixed: some task >= `held` or the mean >= `mixed`."""
    mean = sum(gaps) / len(gaps)
    if mean >= held and min(gaps) >= mixed:
        return "held"
    return "mixed" if max(gaps) >= held or mean >= mixed else "not held"


def claims(rows: list[dict]) -> list[str]:
    """The paper's four claims against our records, each held / mixed / not held (`verdict`) with its gaps in
    points of success rate per task, or not measured yet. Thresholds (held, mixed): claims 1 and 2 (30, 10),
    claim 3 (20, 0), claim 4 — far minus in-domain — (-20, -30)."""
    out = []
    tasks = sorted({r["task"] for r in rows})

    def gaps(pairs):
        found = [(task, a, b) for task in tasks for a, b in [pairs(task)] if a is not None and b is not None]
        return [(task, 100 * (a - b)) for task, a, b in found]

    def line(text, found, held, mixed):
        if not found:
            return f"{text}: not measured yet"
        return (f"{text}: **{verdict([g for _, g in found], held, mixed)}** — "
                + ", ".join(f"{task} {g:+.0f}" for task, g in found) + " points")

    def best_baseline(task, setting):
        rates = [rate(rows, task=task, method=m, setting=setting) for m in BASELINES]
        rates = [r for r in rates if r is not None]
        return max(rates) if rates else None

    found = gaps(lambda t: (rate(rows, task=t, method="vital", setting="scene"), best_baseline(t, "scene")))
    out.append(line("(1) ViTaL beats the best baseline by >= 40 points in unseen scenes (Table 2, scene)",
                    found, 30, 10))
    found = gaps(lambda t: (rate(rows, task=t, method="vital", setting="in_domain"),
                            rate(rows, task=t, method="visual_residual", setting="in_domain")))
    out.append(line("(2) removing touch costs about 40 points (Table 4: ViTaL minus visual BC + residual RL)",
                    found, 30, 10))
    found = [(f"{task} (ViSk)", g) for task, g in gaps(lambda t: (
        rate(rows, task=t, method="vital_bc", setting="spatial_scene"),
        rate(rows, task=t, method="visk", setting="spatial_scene")))]
    found += [(f"{task} (BAKU)", g) for task, g in gaps(lambda t: (
        rate(rows, task=t, method="baku_semantic", setting="spatial_scene"),
        rate(rows, task=t, method="baku", setting="spatial_scene")))]
    out.append(line("(3) semantic augmentation is what survives scene changes (Table 4: with minus without, "
                    "ViSk then BAKU)", found, 20, 0))
    found = gaps(lambda t: (rate(rows, task=t, method="vital", setting="far", reach="learned"),
                            rate(rows, task=t, method="vital", setting="in_domain")))
    out.append(line("(4) reaching + the local policy generalises to novel positions (Table 5: ViTaL far with "
                    "the learned localiser minus ViTaL in-domain; held within 20 points)", found, -20, -30))
    return out


CURVE_WINDOW = 20  # metrics records (of 10 iterations each in the cpu preset) per point of the online curves


def windowed_success(records_: list[dict], window: int = CURVE_WINDOW) -> tuple[list[int], list[float]]:
    """(env steps, online success rate) of an RL run's metrics: the episodes that ended in the last `window`
    records, pooled (a record's own rate rests on the 0-3 episodes that ended in it); points from the first
    full window on."""
    steps, rates = [], []
    for end in range(window, len(records_) + 1):
        chunk = records_[end - window:end]
        episodes = sum(r["episodes"] for r in chunk)
        if episodes:
            steps.append(chunk[-1]["env_steps"])
            rates.append(sum(r["episodes"] * r["success_rate"] for r in chunk) / episodes)
    return steps, rates


def base_rate(results: Path, task: str, seed: int, method: str = "vital_bc") -> float | None:
    """A BC method's (ViTaL-BC's) evaluated in-domain success rate for this task and seed, None if it has not
    been evaluated."""
    path = eval_path(results, task, method, seed, "in_domain", None)
    if not path.exists():
        return None
    result = json.loads(path.read_text())
    return result["successes"] / result["episodes"]


ONLINE_FIELDS = ("env_steps", "episodes", "success_rate")


def keep_online(out: Path, results: Path, tasks, seeds) -> None:
    """Writes each finished RL run's online episodes (the records of its metrics.jsonl that count them, with
    the fields a curve needs: a few kB) to `online_path` where they are not there yet, so that the curves and
    the dips outlive the run directory."""
    for task, method, seed in itertools.product(tasks, RL_METHODS, seeds):
        run, path = out / task / method / f"seed{seed}", online_path(results, task, method, seed)
        if (run / "done").exists() and (run / "metrics.jsonl").exists() and not path.exists():
            rows = [r for r in map(json.loads, (run / "metrics.jsonl").read_text().splitlines()) if "success_rate" in r]
            write_json(path, {field: [r[field] for r in rows] for field in ONLINE_FIELDS})


def online_records(results: Path, task: str, method: str, seed: int) -> list[dict]:
    """An RL run's kept online records (`keep_online`); [] where none were kept."""
    path = online_path(results, task, method, seed)
    if not path.exists():
        return []
    kept = json.loads(path.read_text())
    return [dict(zip(ONLINE_FIELDS, values)) for values in zip(*(kept[field] for field in ONLINE_FIELDS))]


def online_dips(results: Path, tasks, seeds) -> list[str]:
    """Item 5's "no collapse far below the base on the way", per seed of each residual (ViTaL on ViTaL-BC, the
    visual residual on BAKU) whose online records were kept: the lowest point of its online curve
    (`windowed_success`) and where it lies, its last point, and its base's evaluated in-domain rate. The online
    episodes explore and the evaluation does not; noise of the exploration's size alone costs the usb and plug
    bases half their successes or more (README, "What the residual changes"), so a dip below the base is a
    collapse only where it lies far below what that noise explains."""
    lines = []
    for task, method, seed in itertools.product(tasks, ("vital", "visual_residual"), seeds):
        steps, rates = windowed_success(online_records(results, task, method, seed))
        if not rates:
            continue
        low = rates.index(min(rates))
        text = (f"{NAMES[method]}, {task} seed {seed}: lowest {100 * rates[low]:.0f}% at {steps[low] / 1000:.1f}k "
                f"env steps, last {100 * rates[-1]:.0f}% at {steps[-1] / 1000:.1f}k")
        base = base_rate(results, task, seed, RL_BASE[method])
        if base is not None:
            text += f"; its base, {NAMES[RL_BASE[method]]}, evaluated {100 * base:.0f}%"
        lines.append(text)
    return lines


DIPS_HEAD = ("The residuals' online success on the way (item 5's collapse; windows of {} iterations, with the "
             "exploration noise, beside its base's deterministic evaluation):".format(CURVE_WINDOW * 10))


def curves(results: Path, tasks, seeds, path: Path) -> bool:
    """Online success rate per seed of ViTaL and RLPD (from their kept online records, pooled over windows of
    episodes: `windowed_success`), beside each seed's base policy, ViTaL-BC, evaluated in-domain (dashed;
    the online episodes explore, the evaluation does not); False if no RL run's records are kept yet."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    runs = [(task, method, seed, online_records(results, task, method, seed))
            for task in tasks for method in ("vital", "rlpd") for seed in seeds]
    runs = [r for r in runs if r[3]]
    if not runs:
        return False
    shown = sorted({r[0] for r in runs})
    figure, axes = plt.subplots(1, len(shown), figsize=(5 * len(shown), 3.5), squeeze=False)
    for axis, task in zip(axes[0], shown):
        for _, method, seed, online in [r for r in runs if r[0] == task]:
            axis.plot(*windowed_success(online), color="C0" if method == "vital" else "C1",
                      alpha=0.5 + 0.15 * seed, label=f"{NAMES[method]} seed {seed}")
        for seed in seeds:
            base = base_rate(results, task, seed)
            if base is not None:
                axis.axhline(base, color="C2", linestyle="--",
                             alpha=0.5 + 0.15 * seed, label=f"ViTaL-BC seed {seed}, evaluated")
        axis.set(title=task, xlabel="environment steps",
                 ylabel=f"online success (last {CURVE_WINDOW * 10} iterations)", ylim=(0, 1))
        axis.legend(fontsize=7)
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    plt.close(figure)
    return True


SETTINGS = (("in_domain", None), ("spatial", None), ("scene", None), ("spatial_scene", None), ("far", "oracle"),
            ("far", "learned"))
README_BEGIN = "<!-- paper_tables.py --readme: begin (generated from tables.json; edits here are overwritten) -->"
README_END = "<!-- paper_tables.py --readme: end -->"


def per_task(rows: list[dict], tasks, dips: list[str] = ()) -> str:
    """The measured cells compactly, one table per task (methods by settings, each cell the mean over seeds
    with the min-max when there are several), then the claims and the residuals against their bases: what
    the README's results section shows (`--readme`); then `dips` (`online_dips`)."""
    lines = []
    for task in [t for t in tasks if any(r["task"] == t for r in rows)]:
        mine = [r for r in rows if r["task"] == task]
        columns = [c for c in SETTINGS if any((r["setting"], r["reach"]) == c for r in mine)]
        seeds = sorted({r["seed"] for r in mine})
        lines += [f"**{task}** (seeds {', '.join(map(str, seeds))}; {mine[0]['episodes']} episodes a cell and seed)",
                  "", "| method | " + " | ".join(s + (f" ({r})" if r else "") for s, r in columns) + " |",
                  "|---" * (len(columns) + 1) + "|"]
        for method in NAMES:
            cells_ = []
            for setting, reach in columns:
                stats = summary(evaluations(mine, method=method, setting=setting, reach=reach))
                cells_.append("—" if stats is None else f"{100 * stats['mean']:.0f} %" + (
                    f" ({100 * stats['min']:.0f}–{100 * stats['max']:.0f})" if stats["seeds"] > 1 else ""))
            if any(c != "—" for c in cells_):
                lines.append(f"| {NAMES[method]} | " + " | ".join(cells_) + " |")
        lines.append("")
    lines += ["The paper's four claims:", ""] + [f"- {c}" for c in claims(rows)] + [""]
    lines += ["Residual RL against its base, in-domain, from the same starts (item 5 of the tables issue):", ""]
    lines += [f"- {line}" for line in against_base(rows)]
    if dips:
        lines += ["", DIPS_HEAD, ""] + [f"- {line}" for line in dips]
    return "\n".join(lines) + "\n"


def splice_readme(path: Path, text: str) -> None:
    """Replaces what lies between README_BEGIN and README_END in `path` by `text`; both markers must be there."""
    readme = path.read_text()
    if README_BEGIN not in readme or README_END not in readme:
        raise SystemExit(f"--readme {path}: no {README_BEGIN!r} ... {README_END!r} block to regenerate")
    head, rest = readme.split(README_BEGIN, 1)
    path.write_text(head + README_BEGIN + "\n" + text + README_END + rest.split(README_END, 1)[1])


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("runs/paper"), help="the runs (checkpoints) and logs")
    parser.add_argument("--results", type=Path, default=None,
                        help="the small results: evaluations, online curves, the tables (default: --out); a "
                             "committed one resumes the sweep on a machine without its runs")
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=TASKS)
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--tables", nargs="+", type=int, default=sorted(TABLES), choices=sorted(TABLES))
    parser.add_argument("--rows", nargs="+", default=None, choices=sorted(NAMES),
                        help="run only these rows' cells (the tables' methods, visual_residual among them: not a "
                             "trainer's --method) and the BC runs they start from; the tables read every row")
    parser.add_argument("--preset", default="cpu", choices=("cpu", "paper"))
    parser.add_argument("--episodes", type=int, default=50, help="evaluation episodes per cell and seed")
    parser.add_argument("--wrist-crop", type=float, nargs=2, default=None, metavar=("SIDE", "DOWN"),
                        help="record the demonstrations with this EnvConfig.wrist_crop (default: the preset's)")
    parser.add_argument("--plan", action="store_true", help="print the jobs and what is done, run nothing")
    parser.add_argument("--report", action="store_true",
                        help="write the tables, curves and results from the evaluations so far, run nothing")
    parser.add_argument("--against", type=Path, default=None, metavar="TABLES_JSON",
                        help="also write against.md: each cell against another sweep's (its tables.json), start "
                             "by start")
    parser.add_argument("--readme", type=Path, default=None,
                        help="also regenerate this README's results block (between its paper_tables.py markers)")
    return parser


def main() -> None:
    parser = build_parser()
    args = parser.parse_args()
    check_seeds(parser, args.seeds)
    if args.episodes < 1:
        raise SystemExit(f"--episodes must be >= 1, got {args.episodes}")
    unused = sorted(set(args.rows or ()) - {c[2] for c in cells(args.tables, args.tasks)})
    if unused:
        parser.error(f"--rows {' '.join(unused)}: no cell of tables {' '.join(map(str, args.tables))} on "
                     f"{' '.join(args.tasks)} has it")
    log = setup_logging()
    results = args.out if args.results is None else args.results
    keep_online(args.out, results, args.tasks, args.seeds)  # runs that finished before their curve was kept
    try:
        other = None if args.against is None else read_records(args.against)
        jobs = plan(args.out, args.tasks, args.seeds, args.tables, args.preset, args.episodes, args.rows, results,
                    args.wrist_crop)
    except ValueError as error:
        parser.error(str(error))
    if args.plan:
        for job in jobs:
            print(f"{'done' if job.done() else 'todo'}  {job.name}")
        todo = [j for j in jobs if not j.done()]
        print(f"{len(todo)} of {len(jobs)} jobs to run, about {sum(j.estimate_s for j in todo) / 3600:.1f} h "
              f"by the first estimate (the cpu preset on 2 cores)")
        return

    def write_tables(job=None) -> None:
        """The tables from every evaluation so far (after each job: a stopped sweep leaves its results)."""
        keep_online(args.out, results, args.tasks, args.seeds)
        rows = records(results, args.tasks, args.seeds, args.tables)
        dips = online_dips(results, args.tasks, args.seeds)
        write_json(results / "tables.json", rows)
        (results / "tables.md").write_text(markdown(rows, args.tables, args.tasks, dips))
        compact = per_task(rows, args.tasks, dips)
        (results / "results.md").write_text(compact)
        if args.readme is not None:
            splice_readme(args.readme, compact)
        if other is not None:
            (results / "against.md").write_text(
                f"# This sweep's cells against {args.against}'s\n\nOurs against theirs over the seeds both "
                "evaluated; where both kept each episode's outcome (the same starts), the starts only ours "
                "succeeded from (won), only theirs (lost), and the exact sign test's two-sided p.\n\n"
                + "".join(f"- {line}\n" for line in against(rows, other)))
        if (job is None or job.kind in ("rl", "rlpd")) and curves(results, args.tasks, args.seeds,
                                                                 results / "curves.png"):
            log.info("wrote %s", results / "curves.png")

    if not args.report:
        execute(jobs, args.out / "logs", log, after=write_tables)
    write_tables()
    log.info("wrote %s, %s and %s%s%s", results / "tables.md", results / "tables.json", results / "results.md",
             f" and {args.readme}'s results" if args.readme else "",
             f" and {results / 'against.md'}" if other is not None else "")


if __name__ == "__main__":
    main()
