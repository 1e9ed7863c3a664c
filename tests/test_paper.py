"""`make paper` without training: the plan the tables need, a resumed execution that skips what is done and
names what failed, the tables' statistics against closed forms, and the claims read from evaluations."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))
import paper_tables  # noqa: E402
from common import setup_logging  # noqa: E402


def test_the_plan_trains_what_the_tables_need_before_it_is_used(tmp_path):
    jobs = paper_tables.plan(tmp_path, ["usb"], [0, 1], [4], "cpu", 50)
    names = [j.name for j in jobs]
    # each method's evaluations right after its training, the BC runs before the residuals that start from them
    assert names[:4] == ["usb: demonstrations", "usb: baku seeds 0 1",
                         "usb: eval baku seeds 0 1 in_domain spatial_scene", "usb: visk seeds 0 1"]
    assert [n for n in names if "eval" not in n] == [
        "usb: demonstrations", "usb: baku seeds 0 1", "usb: visk seeds 0 1", "usb: vital_bc seeds 0 1",
        "usb: baku_semantic seeds 0 1", "usb: vital seeds 0 1", "usb: visual_residual seeds 0 1"]
    assert "usb: rlpd seed 0" not in names and "usb: localiser" not in names  # Table 4 needs neither
    visual = next(j for j in jobs if j.name == "usb: visual_residual seeds 0 1")  # both in one process
    command = visual.commands[0]
    assert arguments(command, "--bc") == [str(tmp_path / "usb" / "baku")]  # its seeds' bases: no touch anywhere
    assert arguments(command, "--method") == ["vital"] and arguments(command, "--seeds") == ["0", "1"]
    assert visual.markers == tuple(tmp_path / "usb" / "visual_residual" / f"seed{s}" / "done" for s in (0, 1))
    evals = [j for j in jobs if j.kind == "eval"]
    # 4 in-domain methods + 4 spatial_scene methods, 2 seeds each: one process per method (6 of them) for its
    # seeds and settings, every one after the runs it reads.
    assert len(evals) == 6 and sum(len(j.outputs) for j in evals) == 16
    for job in evals:
        method = job.name.split()[2]
        assert names.index(job.name) > names.index(f"usb: {method} seeds 0 1")
    assert all(o.parent == tmp_path / "usb" / "eval" for j in evals for o in j.outputs)

    crop = paper_tables.plan(tmp_path / "crop", ["usb"], [0], [4], "cpu", 50, wrist_crop=(0.5, 0.125))[0]
    assert arguments(crop.commands[0], "--wrist-crop") == ["0.5", "0.125"]
    assert "--wrist-crop" not in jobs[0].commands[0]
    metadata = tmp_path / "crop" / "usb" / "demos" / "metadata.json"
    metadata.parent.mkdir(parents=True)
    metadata.write_text(json.dumps({"env": {"wrist_crop": [1.0, 0.0]}}))  # demonstrations of the whole frame
    with pytest.raises(ValueError, match="wrist_crop"):
        paper_tables.plan(tmp_path / "crop", ["usb"], [0], [4], "cpu", 50, wrist_crop=(0.5, 0.125))
    assert paper_tables.plan(tmp_path / "crop", ["usb"], [0], [4], "cpu", 50)[0].done()  # the preset's crop

    def baku_eval():
        job = next(j for j in paper_tables.plan(tmp_path, ["usb"], [0, 1], [4], "cpu", 50)
                   if j.name.startswith("usb: eval baku seeds"))
        return job, {flag: arguments(job.commands[0], flag) for flag in ("--run", "--setting", "--json")}

    job, args = baku_eval()
    assert args["--run"] == [str(tmp_path / "usb" / "baku" / f"seed{s}") for s in (0, 1)]
    assert args["--setting"] == ["in_domain", "spatial_scene"]
    assert args["--json"] == [str(tmp_path / "usb" / "eval" / f"baku_seed{s}_{{setting}}.json") for s in (0, 1)]
    job.outputs[0].parent.mkdir(parents=True)
    for path in job.outputs:  # seed 0 done: the plan made again evaluates seed 1 alone
        if "seed0" in path.name:
            path.write_text("{}")
    again, args = baku_eval()
    assert args["--run"] == [str(tmp_path / "usb" / "baku" / "seed1")] and again.outputs == job.outputs
    (tmp_path / "usb" / "eval" / "baku_seed1_in_domain.json").write_text("{}")  # then spatial_scene alone
    again, args = baku_eval()
    assert args["--setting"] == ["spatial_scene"] and not again.done()
    far = [j.name for j in paper_tables.plan(tmp_path, ["card"], [0], [5], "cpu", 10)]
    learned = [n for n in far if n.endswith("far learned")]
    assert len(learned) == 3 and all(far.index(n) > far.index("card: localiser") for n in learned)
    # --rows: only those cells, with the BC run a residual starts from
    only = [j.name for j in paper_tables.plan(tmp_path / "m", ["usb"], [1, 2], [1, 2], "cpu", 50, ["vital"])]
    assert only == ["usb: demonstrations", "usb: vital_bc seeds 1 2", "usb: vital seeds 1 2",
                    "usb: eval vital seeds 1 2 in_domain scene spatial"]


def arguments(command, flag: str) -> list[str]:
    """The values of `flag` in a command: the words after it up to the next flag."""
    words = list(command[command.index(flag) + 1:])
    return words[:next((i for i, w in enumerate(words) if w.startswith("--")), len(words))]


def fake_run(calls, fail=None):
    """Stands in for subprocess.run: eval commands write their JSON (6 of 10 successes), trainers do nothing
    (the executor writes their markers); a command containing `fail` exits 3."""
    def run(command, stdout, stderr):
        calls.append(command)
        if fail and fail in command:
            return subprocess.CompletedProcess(command, 3)
        if "--json" in command:  # eval.py: one file per run and setting
            for template in arguments(command, "--json"):
                for setting in arguments(command, "--setting"):
                    path = Path(template.replace("{setting}", setting))
                    path.parent.mkdir(parents=True, exist_ok=True)
                    path.write_text(json.dumps({"episodes": 10, "successes": 6}))
        if any(c.endswith("subsample.py") for c in command):
            out = Path(command[command.index("--out") + 1])
            out.mkdir(parents=True, exist_ok=True)
            (out / "metadata.json").write_text("{}")
        return subprocess.CompletedProcess(command, 0)
    return run


def test_execution_resumes_skipping_what_is_done_and_names_a_failure(tmp_path):
    log = setup_logging()
    jobs = paper_tables.plan(tmp_path, ["pick"], [0], [1], "cpu", 10)
    calls = []
    with pytest.raises(SystemExit, match=r"pick: vital seeds 0: exit status 3; its output: .*pick_vital_seeds_0\.log"):
        paper_tables.execute(jobs, tmp_path / "logs", log, fake_run(calls, fail="--bc"))
    ran = len(calls)
    assert (tmp_path / "pick" / "vital_bc" / "seed0" / "done").exists()
    assert not (tmp_path / "pick" / "vital" / "seed0" / "done").exists()
    calls.clear()
    jobs = paper_tables.plan(tmp_path, ["pick"], [0], [1], "cpu", 10)  # the command run again
    paper_tables.execute(jobs, tmp_path / "logs", log, fake_run(calls))
    assert not any(c[1].endswith(("collect.py", "train_bc.py")) for c in calls)  # done before: skipped
    assert sum(c[1].endswith("train_rl.py") for c in calls) == 2 and ran >= 5  # vital (redone) and rlpd
    assert all(j.done() for j in jobs)
    calls.clear()
    paper_tables.execute(jobs, tmp_path / "logs", log, fake_run(calls))
    assert calls == []
    rows = paper_tables.records(tmp_path, ["pick"], [0], [1])
    assert sorted(r["method"] for r in rows) == sorted(paper_tables.BASELINES + ("vital",))
    assert all((r["table"], r["setting"], r["episodes"], r["successes"]) == (1, "in_domain", 10, 6) for r in rows)


def test_a_sweep_with_its_results_kept_resumes_without_its_runs(tmp_path):
    """Results kept (committed) from a sweep whose runs are gone: nothing is trained again until a result is
    missing, and then only the chain that makes it: the trainer of that cell and the BC run it starts from."""
    log, kept = setup_logging(), tmp_path / "kept"
    first = paper_tables.plan(tmp_path / "gone", ["pick"], [0, 1], [1], "cpu", 10, results=kept)
    paper_tables.execute(first, tmp_path / "logs", log, fake_run([]))
    paper_tables.keep_online(tmp_path / "gone", kept, ["pick"], [0, 1])
    assert not paper_tables.online_path(kept, "pick", "vital", 0).exists()  # the fake trainers log no metrics
    for method, seed in [("vital", 0), ("vital", 1), ("rlpd", 0), ("rlpd", 1)]:
        paper_tables.write_json(paper_tables.online_path(kept, "pick", method, seed),
                                {"env_steps": [80], "episodes": [1], "success_rate": [1.0]})

    def todo(out):
        calls = []
        jobs = paper_tables.plan(out, ["pick"], [0, 1], [1], "cpu", 10, results=kept)
        paper_tables.execute(jobs, out / "logs", log, fake_run(calls))
        return [j.name for j in jobs if j.outputs and not any(p.exists() for p in j.outputs)], calls

    assert todo(tmp_path / "fresh") == ([], [])  # every cell and curve is in: no demonstrations, no training
    paper_tables.eval_path(kept, "pick", "vital", 1, "in_domain", None).unlink()
    paper_tables.online_path(kept, "pick", "rlpd", 0).unlink()
    calls = todo(tmp_path / "again")[1]
    trained = [(c[1].split("/")[-1], arguments(c, "--method"), arguments(c, "--seeds")) for c in calls
               if c[1].endswith(("train_bc.py", "train_rl.py"))]
    # ViTaL seed 1 for its evaluation, RLPD seed 0 for its curve; both on ViTaL-BC's seeds 0 and 1, once
    assert trained == [("train_bc.py", ["vital_bc"], ["0", "1"]), ("train_rl.py", ["vital"], ["1"]),
                       ("train_rl.py", ["rlpd"], ["0"])]
    evaluated = [arguments(c, "--run") for c in calls if c[1].endswith("eval.py")]
    assert evaluated == [[str(tmp_path / "again" / "pick" / "vital" / "seed1")]]
    assert any(c[1].endswith("collect.py") for c in calls)
    assert todo(tmp_path / "again")[1] == []


def test_wilson_interval_matches_its_closed_forms():
    z2 = 1.959964 ** 2
    assert paper_tables.wilson(0, 10) == pytest.approx((0.0, z2 / (10 + z2)))
    assert paper_tables.wilson(10, 10) == pytest.approx((10 / (10 + z2), 1.0))
    low, high = paper_tables.wilson(25, 50)
    assert (low, high) == pytest.approx((0.3664, 0.6336), abs=1e-4)  # the textbook 25/50 interval


def rows_for(table, task, setting, rates, seeds=(0, 1, 2)):
    return [{"table": table, "task": task, "method": m, "setting": setting, "reach": None, "seed": s,
             "episodes": 50, "successes": k} for m, ks in rates.items() for s, k in zip(seeds, ks)]


def test_tables_and_claims_read_the_records():
    rows = rows_for(4, "usb", "in_domain", {"vital": (45, 40, 35), "visual_residual": (5, 10, 0),
                                            "baku": (1, 2, 3), "visk": (2, 2, 2)})
    rows += rows_for(4, "plug", "in_domain", {"vital": (10, 10, 10), "visual_residual": (10, 10, 10)})
    stats = paper_tables.summary([r for r in rows if r["method"] == "vital" and r["task"] == "usb"])
    assert (stats["mean"], stats["min"], stats["max"], stats["seeds"]) == pytest.approx((0.8, 0.7, 0.9, 3))
    claims = paper_tables.claims(rows)
    assert claims[1].startswith("(2)") and "**mixed**" in claims[1] and "usb +70" in claims[1] and "plug +0" in claims[1]
    assert "not measured yet" in claims[0] and "not measured yet" in claims[3]
    rows += rows_for(4, "usb", "spatial_scene", {"vital_bc": (5, 5, 5), "visk": (0, 0, 0), "baku_semantic": (1, 1, 1),
                                                 "baku": (1, 1, 1)})
    assert "usb (ViSk) +10, usb (BAKU) +0 points" in paper_tables.claims(rows)[2]  # each comparison named
    text = paper_tables.markdown(rows, [4], ["usb", "plug"])
    assert "| method | plug | usb |" in text  # the paper's column order, only the tasks asked for
    assert "| ViTaL | paper 9/10 · ours 20% (20-20; CI 14-27; 3 seeds) | paper 9/10 · ours 80% (70-90; CI" in text
    assert "| BAKU + semantic aug. | paper 4.7/10 · ours not run | paper 2.3/10 · ours 2% (2-2; CI" in text


def test_eval_of_several_runs_and_settings_needs_a_json_name_for_each():
    """eval.py evaluates several runs and settings in one process (the sweep's eval jobs), one JSON each: a
    --json without {setting}, or fewer files than runs, would write several results to one file, and is
    refused before any work."""
    command = [sys.executable, str(Path(paper_tables.__file__).with_name("eval.py")), "--run", "nowhere",
               "--setting", "in_domain", "scene"]
    done = subprocess.run(command + ["--json", "out.json"], capture_output=True, text=True)
    assert done.returncode == 2 and "--json out.json: with several settings it must contain {setting}" in done.stderr
    done = subprocess.run(command[:-1] + ["in_domain"], capture_output=True, text=True)
    assert done.returncode == 2 and "a setting named twice" in done.stderr
    runs = command[:3] + ["a", "b"] + command[4:]  # two runs, one --json: whose would it be?
    done = subprocess.run(runs + ["--json", "a_{setting}.json"], capture_output=True, text=True)
    assert done.returncode == 2 and "--json: 1 files for 2 runs; give one per --run" in done.stderr


def test_online_curves_pool_the_episodes_of_a_window_and_runs_are_set_against_their_base(tmp_path):
    records = [{"env_steps": 80 * (i + 1), "episodes": e, "success_rate": r}
               for i, (e, r) in enumerate([(0, 0.0), (2, 0.5), (1, 1.0), (0, 0.0), (3, 0.0)])]
    steps, rates = paper_tables.windowed_success(records, window=2)
    # windows (0,1): 1 of 2; (1,2): 2 of 3; (2,3): 1 of 1; (3,4): 0 of 3
    assert steps == [160, 240, 320, 400] and rates == pytest.approx([0.5, 2 / 3, 1.0, 0.0])
    assert paper_tables.windowed_success([{"env_steps": 80, "episodes": 0, "success_rate": 0.0}] * 3, 2) == ([], [])
    rows = [{"table": 1, "task": "usb", "method": m, "setting": "in_domain", "reach": None, "seed": s,
             "episodes": 50, "successes": n} for m, s, n in [("vital", 0, 15), ("vital_bc", 0, 10), ("vital", 1, 4),
                                                              ("vital_bc", 1, 6), ("baku", 0, 10)]]
    assert paper_tables.against_base(rows) == [
        "ViTaL on ViTaL-BC, usb: seed 0 30% vs 20% (+10), seed 1 8% vs 12% (-4)"]
    # The online dips: per residual seed with metrics, the lowest windowed point, the last, and its base's rate.
    # The online records of each finished RL run are kept beside the evaluations (a run still training, or
    # one that never finished, has none kept), and the dips read them there, without the runs.
    runs, kept = tmp_path / "runs", tmp_path / "results"
    for method, seed, window_rates in [("vital", 0, [(2, 0.5), (2, 0.0), (4, 0.25)]), ("vital", 1, [(1, 1.0)]),
                                       ("visual_residual", 1, [(4, 0.5), (4, 0.0)]), ("vital", 2, [(4, 0.5)])]:
        (runs / "usb" / method / f"seed{seed}").mkdir(parents=True)
        (runs / "usb" / method / f"seed{seed}" / "metrics.jsonl").write_text("".join(
            json.dumps({"env_steps": 800 * (i + 1), "episodes": e, "success_rate": r, "critic_loss": 1.0}) + "\n"
            for i, (e, r) in enumerate([(0, 0.0)] * (paper_tables.CURVE_WINDOW - 1) + window_rates))
            + json.dumps({"env_steps": 0, "eval_success": 0.5}) + "\n")  # not an online record
        if seed != 2:
            (runs / "usb" / method / f"seed{seed}" / "done").write_text("{}")
    paper_tables.keep_online(runs, kept, ["usb", "plug"], [0, 1, 2])
    online = json.loads(paper_tables.online_path(kept, "usb", "vital", 0).read_text())
    assert sorted(online) == ["env_steps", "episodes", "success_rate"] and len(online["episodes"]) == 22
    assert not paper_tables.online_path(kept, "usb", "vital", 2).exists()
    for name, successes in [("vital_bc_seed0", 10), ("baku_seed1", 26), ("vital_bc_seed1_scene", 40)]:
        setting = "" if name.endswith("scene") else "_in_domain"  # a scene evaluation is not the base's rate
        path = kept / "usb" / "eval" / f"{name}{setting}.json"
        path.write_text(json.dumps({"episodes": 50, "successes": successes}))
    # ViTaL seed 0's windows end at records 20, 21, 22: 1 of 2, 1 of 4, 2 of 8 successes; seed 1 has no base
    # evaluated in-domain; the visual residual's base is BAKU's seed 1 (windows: 2 of 4, then 2 of 8)
    assert paper_tables.online_dips(kept, ["usb", "plug"], [0, 1, 2]) == [
        "ViTaL, usb seed 0: lowest 25% at 16.8k env steps, last 25% at 17.6k; its base, ViTaL-BC, evaluated 20%",
        "ViTaL, usb seed 1: lowest 100% at 16.0k env steps, last 100% at 16.0k",
        "visual BC + residual RL, usb seed 1: lowest 25% at 16.8k env steps, last 25% at 16.8k; its base, BAKU, "
        "evaluated 52%"]


def test_residual_and_base_are_paired_start_by_start_with_an_exact_sign_test(tmp_path):
    # Closed forms: 8 wins against 3 is 2 * (C(11,0) + C(11,1) + C(11,2) + C(11,3)) / 2^11; no discordant
    # pair is no evidence either way; the two-sided p never exceeds 1.
    assert paper_tables.sign_test(8, 3) == pytest.approx(2 * (1 + 11 + 55 + 165) / 2048)
    assert paper_tables.sign_test(0, 0) == 1.0 and paper_tables.sign_test(5, 5) == 1.0
    assert paper_tables.sign_test(10, 0) == pytest.approx(2 / 1024)
    # Outcomes: eval.py's own list, else read off the lengths (failures run the full 91 steps) when that
    # reading gives back the count; a success at the last step makes it ambiguous.
    assert paper_tables.outcomes({"episodes": 3, "successes": 1, "success": [False, True, False]}) == [0, 1, 0]
    assert paper_tables.outcomes({"episodes": 3, "successes": 1, "lengths": [91, 40, 91]}) == [0, 1, 0]
    assert paper_tables.outcomes({"episodes": 2, "successes": 2, "lengths": [30, 40]}) == [1, 1]
    assert paper_tables.outcomes({"episodes": 3, "successes": 2, "lengths": [91, 40, 91]}) is None
    assert paper_tables.outcomes({"episodes": 3, "successes": 1}) is None
    rows = [{"table": 1, "task": "usb", "method": m, "setting": "in_domain", "reach": None, "seed": s,
             "episodes": 4, "successes": sum(o), "outcomes": o}
            for m, s, o in [("vital", 0, [1, 1, 0, 0]), ("vital_bc", 0, [0, 1, 1, 0]),
                            ("vital", 1, [1, 1, 1, 0]), ("vital_bc", 1, [0, 0, 0, 0])]]
    assert paper_tables.against_base(rows) == [
        "ViTaL on ViTaL-BC, usb: seed 0 50% vs 50% (+0; 1 starts only it, 1 only the base, p = 1.00), "
        "seed 1 75% vs 0% (+75; 3 starts only it, 0 only the base, p = 0.25); seeds pooled: 4 vs 1, p = 0.38"]
    # The README's generated block is replaced between its markers, and a README without them is refused.
    readme = tmp_path / "README.md"
    readme.write_text(f"intro\n{paper_tables.README_BEGIN}\nold\n{paper_tables.README_END}\noutro\n")
    text = paper_tables.per_task(rows, ["usb"])
    assert "| ViTaL | 62 % (50–75) |" in text and "| ViTaL-BC | 25 % (0–50) |" in text
    paper_tables.splice_readme(readme, text)
    assert readme.read_text() == f"intro\n{paper_tables.README_BEGIN}\n{text}{paper_tables.README_END}\noutro\n"
    readme.write_text("no markers\n")
    with pytest.raises(SystemExit, match="no .* block to regenerate"):
        paper_tables.splice_readme(readme, text)


def test_a_sweep_is_set_against_another_start_by_start_over_the_seeds_both_have(tmp_path):
    def record(method, seed, outcomes, setting="in_domain", reach=None, table=1):
        return {"table": table, "task": "usb", "method": method, "setting": setting, "reach": reach, "seed": seed,
                "episodes": len(outcomes), "successes": sum(outcomes), "outcomes": outcomes}

    ours = [record("vital", 0, [1, 1, 0, 0]), record("vital", 1, [1, 1, 1, 0]), record("vital", 2, [1, 1, 1, 1]),
            record("vital", 0, [1, 1, 0, 0], table=4),  # Table 4 shares Table 1's evaluation: counted once
            record("vital", 0, [0, 1], "far", "learned"), record("baku", 0, [1, 0])]
    theirs = [record("vital", 0, [0, 1, 0, 0]), record("vital", 1, [0, 0, 0, 1]),  # no seed 2: left out
              {**record("vital", 0, [1, 0], "far", "learned"), "outcomes": None}]  # rates only
    assert paper_tables.against(ours, theirs) == [
        # seed 0: won 1 (the first start), lost 0; seed 1: won 3, lost 1; pooled 4 / 1: p = 2 (1 + 5) / 32
        "usb ViTaL in_domain: 5/8 against 2/8 (seeds 0 1); starts won 4, lost 1, p = 0.38 (seed 0 1/0, "
        "seed 1 3/1)",
        "usb ViTaL far (learned): 1/2 against 1/2 (seeds 0)"]
    assert paper_tables.sign_test(4, 1) == pytest.approx(2 * 6 / 32)
    assert paper_tables.against(ours, []) == []
    good = tmp_path / "tables.json"
    good.write_text(json.dumps(theirs))
    assert paper_tables.read_records(good) == theirs
    for text, match in [("{not json", "cannot read it as JSON"), (json.dumps({"task": "usb"}), "not a tables.json"),
                        (json.dumps([{"task": "usb", "seed": 0}]), "not a tables.json")]:
        good.write_text(text)
        with pytest.raises(ValueError, match=f"--against .*tables.json: {match}"):
            paper_tables.read_records(good)


def test_perturb_refuses_bad_axes_and_a_bad_noise_before_any_work(tmp_path):
    """experiments/perturb.py names what is wrong: axes other than x, y, z and a noise std <= 0, before it
    loads anything (and writes nothing)."""
    command = [sys.executable, str(Path(paper_tables.__file__).with_name("perturb.py")), "--json",
               str(tmp_path / "p.json")]
    done = subprocess.run(command + ["--run", "x", "--noise-axes", "xw"], capture_output=True, text=True)
    assert done.returncode == 2 and "--noise-axes 'xw': name some of x, y, z" in done.stderr
    done = subprocess.run(command + ["--run", "x", "--noise-mm", "0.2", "0"], capture_output=True, text=True)
    assert done.returncode == 2 and "--noise-mm: each std must be > 0" in done.stderr
    assert not (tmp_path / "p.json").exists()


def test_a_method_no_chosen_table_has_is_refused(tmp_path):
    done = subprocess.run([sys.executable, paper_tables.__file__, "--out", str(tmp_path), "--tables", "4",
                           "--rows", "vital", "rlpd", "--plan"], capture_output=True, text=True)
    assert done.returncode == 2 and "--rows rlpd: no cell of tables 4 on usb plug key card pick" in done.stderr
    assert not any(tmp_path.iterdir())


def test_rl_seeds_in_one_process_are_checked_before_any_work(tmp_path):
    """train_rl.py --seeds (the sweep's RL jobs) refuses repeated seeds, a --set seed= beside them, a seed
    whose BC run is missing, naming it, and a --seed-batch under 1."""
    command = [sys.executable, str(Path(paper_tables.__file__).with_name("train_rl.py")), "--task", "usb",
               "--bc", str(tmp_path), "--out", str(tmp_path / "rl"), "--seeds"]
    (tmp_path / "seed0").mkdir()
    (tmp_path / "seed0" / "config.json").write_text("{}")
    for seeds, message in [(["0", "0"], "give distinct, non-negative seeds"),
                           (["0", "--set", "seed=1"], "--seeds and --set seed=...: give one of them"),
                           (["0", "1"], f"--seeds: no BC run at {tmp_path / 'seed1'}"),
                           (["0", "--seed-batch", "0"], "--seed-batch 0: at least 1, with --seeds")]:
        done = subprocess.run(command + seeds, capture_output=True, text=True)
        assert done.returncode == 2 and message in done.stderr, (seeds, done.stderr)


def test_time_left_scales_the_first_estimate_by_fresh_jobs_only(tmp_path, monkeypatch):
    """A resumed job finishes early, so its time must not shrink the estimate; a fresh job's does scale it,
    by its estimate taken before it ran (counting the seeds it was to train), for the jobs of its kind."""
    clock = [0.0]
    monkeypatch.setattr(paper_tables.time, "time", lambda: clock[0])
    jobs = [paper_tables.Job(name, kind, (("train", name),), tuple(tmp_path / name / f"seed{s}" for s in (0, 1)))
            for name, kind in (("a", "bc"), ("b", "bc"), ("c", "bc"), ("d", "eval"), ("e", "eval"))]

    def run(command, stdout, stderr):
        # b: half its estimate of 2 x 300 s; d: 3 times its 2 x 30 s
        clock[0] += {"a": 6.0, "b": 300.0, "c": 0.0, "d": 180.0, "e": 0.0}[command[1]]
        for p in next(j for j in jobs if j.name == command[1]).outputs:
            p.mkdir(parents=True)
        return subprocess.CompletedProcess(command, 0)

    (tmp_path / "logs").mkdir()
    (tmp_path / "logs" / "a.log").write_text("an earlier attempt\n")  # a was interrupted before
    messages = []

    class Log:
        def info(self, text, *args):
            messages.append(text % args)

    paper_tables.execute(jobs, tmp_path / "logs", Log(), run)
    lefts = [m for m in messages if m.startswith("[")]
    # a: 3 x 10 + 2 x 1 min; b: the same less a's 10, nothing measured yet; c: the bc jobs at half, the
    # evaluations at the pooled half too (5 + 1); d: c (0 s) brought bc to 300 of 1200 s; e: its kind's 3 x 1
    assert lefts == ["[1/5] a (about 32 min left)", "[2/5] b (about 22 min left)", "[3/5] c (about 6 min left)",
                     "[4/5] d (about 0 min left)", "[5/5] e (about 3 min left)"]


def test_landing_record_reads_heights_lateral_and_touch_from_a_hand_made_episode():
    """A block lifted 30 mm then dropped back (pick's failure): its highest, last and lowest height over the
    goal, and the lateral offset at the first touched observation, as written out by hand."""
    import landing
    z = np.array([-50.0, -50.0, -35.0, -20.0, -35.0, -49.0]) * 1e-3  # over the goal, which is at z = 0
    tool = np.stack([np.full(6, 0.003), np.full(6, 0.004), z], axis=1)
    goal = np.zeros((6, 3))
    touch = np.zeros((6, 3))
    touch[2:, 0] = 1.0  # touched from observation 2
    touch[3, 1] = -0.002
    record = landing.episode_record(np.full((6, 2), -7.0), touch, tool, goal, False)
    assert record["touched_at"] == 2 and record["success"] is False
    assert record["lateral_at_touch_mm"] == pytest.approx(5.0)  # the 3-4-5 offset
    assert record["search_mm"] == pytest.approx(2.0) and record["peak_uT"] == pytest.approx(7.0)
    heights = (record["min_height_mm"], record["max_height_mm"], record["final_height_mm"])
    assert heights == pytest.approx((-50, -20, -49))


def test_the_press_governor_lifts_only_a_hard_press_on_the_rim():
    """landing.py's diagnostic: on the rim (the tool point above the entrance, the task's depth over the goal
    less 1 mm) and above the threshold, dz becomes 0.5 mm per threshold above it, at most 1 mm; anywhere else
    the policy's own action, whole."""
    import landing
    import jax.numpy as jnp

    def act(params, obs, state):  # a policy that always pushes down and sideways
        return jnp.asarray([0.001, -0.002, -0.0015, 0.01]), state + 1

    governed, _, _ = landing.governed(act, None, None, 25.0, depth=0.012)

    def obs(height_mm, reading):
        return {"tactile": jnp.zeros(15).at[4].set(-reading),
                "privileged": {"tool_pos": jnp.asarray([0.0, 0.0, 0.1 + height_mm / 1e3]),
                               "goal_pos": jnp.asarray([0.0, 0.0, 0.1])}}

    for height, reading, dz in [(12.0, 50.0, 0.0005), (11.5, 35.0, 0.0002), (12.0, 200.0, 0.001),  # rim, pressed
                                (12.0, 20.0, -0.0015), (10.0, 150.0, -0.0015)]:  # light; in the hole (pushing home)
        action, state = governed(None, obs(height, reading), 0)
        np.testing.assert_allclose(np.asarray(action), [0.001, -0.002, dz, 0.01], rtol=1e-5, atol=1e-9)
        assert state == 1
