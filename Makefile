# Every target installs into .venv by itself on a fresh machine.
PY := .venv/bin/python
TASK ?= usb
EPISODES ?= 32
RUN ?= runs/$(TASK)

.PHONY: install lock paper train baselines ablation chaos test bench gpu-check blind-push show clean

# The exact versions of constraints.txt (the lock: what CI and every target here install and test); pyproject.toml
# states the compatible ranges a user's own environment may resolve instead.
.venv/installed: pyproject.toml constraints.txt
	python3 -m venv .venv
	$(PY) -m pip install -q -c constraints.txt pip setuptools
	$(PY) -m pip install -q -c constraints.txt -e ".[test]"
	touch .venv/installed

install: .venv/installed

# Re-resolves the lock from pyproject.toml's ranges in a scratch environment (then run `make test`).
lock:
	rm -rf .venv-lock && python3 -m venv .venv-lock
	.venv-lock/bin/python -m pip install -q --upgrade pip setuptools
	.venv-lock/bin/python -m pip install -q -e ".[test]"
	echo "# The tested environment: exact versions of everything make installs (regenerate: make lock)" > constraints.txt
	.venv-lock/bin/python -m pip freeze --all --exclude-editable | grep -v "^vital" >> constraints.txt
	rm -rf .venv-lock

# The main job: demonstrations -> ViTaL-BC -> residual RL (ViTaL) -> evaluation -> report. The RLPD baseline is
# in `make baselines` (or here with RL_METHODS="rl rlpd"): its ten critics make it the dearest stage on a CPU.
# Every stage resumes: finished stages are skipped (their outputs exist), training resumes from checkpoints.
PRESET ?= cpu
EVAL_EPISODES ?= 50
SETTINGS_EVAL ?= in_domain scene
RL_METHODS ?= rl
BC_SET ?=
BC_OVERRIDES := $(if $(strip $(BC_SET)),--set $(BC_SET))
EVALS := $(foreach s,$(SETTINGS_EVAL),$(RUN)/eval/vital_bc_$(s).json $(RUN)/eval/vital_$(s).json) \
         $(if $(filter rlpd,$(RL_METHODS)),$(RUN)/eval/rlpd_in_domain.json)

train: install
	@mkdir -p $(RUN) && test -f $(RUN)/started_at || date +%s > $(RUN)/started_at
	@$(MAKE) --no-print-directory $(RUN)/report.md

$(RUN)/demos_30hz/metadata.json:
	$(PY) experiments/collect.py --task $(TASK) --episodes $(EPISODES) --preset $(PRESET) --out $(RUN)/demos_30hz \
	    $(if $(strip $(WRIST_CROP)),--wrist-crop $(WRIST_CROP))

$(RUN)/demos/metadata.json: $(RUN)/demos_30hz/metadata.json
	$(PY) experiments/subsample.py --data $(RUN)/demos_30hz --hz 6 --out $(RUN)/demos

$(RUN)/bc/done: $(RUN)/demos/metadata.json
	$(PY) experiments/train_bc.py --task $(TASK) --method vital_bc --preset $(PRESET) --data $(RUN)/demos --out $(RUN)/bc \
	    $(BC_OVERRIDES)
	touch $@

$(RUN)/rl/done: $(RUN)/bc/done
	$(PY) experiments/train_rl.py --task $(TASK) --method vital --preset $(PRESET) --bc $(RUN)/bc --out $(RUN)/rl
	touch $@

$(RUN)/rlpd/done: $(RUN)/bc/done
	$(PY) experiments/train_rl.py --task $(TASK) --method rlpd --preset $(PRESET) --bc $(RUN)/bc --out $(RUN)/rlpd
	touch $@

$(RUN)/eval/vital_bc_%.json: $(RUN)/bc/done
	$(PY) experiments/eval.py --run $(RUN)/bc --setting $* --episodes $(EVAL_EPISODES) --json $@

$(RUN)/eval/vital_%.json: $(RUN)/rl/done
	$(PY) experiments/eval.py --run $(RUN)/rl --setting $* --episodes $(EVAL_EPISODES) --json $@ \
	    $(if $(filter in_domain,$*),--video $(RUN)/video)

$(RUN)/eval/rlpd_%.json: $(RUN)/rlpd/done
	$(PY) experiments/eval.py --run $(RUN)/rlpd --setting $* --episodes $(EVAL_EPISODES) --json $@

# The paper's baselines beside ViTaL (its Table 1): BAKU (vision only) and ViSk (vision + touch), trained on the
# same demonstrations and evaluated in the same settings, and RLPD (RL from scratch on the same features, with
# half-demonstration batches) in-domain; `make baselines` adds them to the report.
BASELINES := baku visk
define baseline_rules
$(RUN)/$(1)/done: $(RUN)/demos/metadata.json
	$(PY) experiments/train_bc.py --task $(TASK) --method $(1) --preset $(PRESET) --data $(RUN)/demos --out $(RUN)/$(1) \
	    $(BC_OVERRIDES)
	touch $$@

$(RUN)/eval/$(1)_%.json: $(RUN)/$(1)/done
	$(PY) experiments/eval.py --run $(RUN)/$(1) --setting $$* --episodes $(EVAL_EPISODES) --json $$@
endef
$(foreach method,$(BASELINES),$(eval $(call baseline_rules,$(method))))
BASELINE_EVALS := $(foreach m,$(BASELINES),$(foreach s,$(SETTINGS_EVAL),$(RUN)/eval/$(m)_$(s).json))

baselines: install
	@$(MAKE) --no-print-directory $(BASELINE_EVALS) $(RUN)/eval/rlpd_in_domain.json \
	    $(foreach s,$(SETTINGS_EVAL),$(RUN)/eval/vital_bc_$(s).json)
	$(PY) experiments/report.py --run $(RUN) --preset $(PRESET)

# What touch is worth (README, "Touch"): BAKU, ViSk, ViTaL-BC, ViTaL and the same residual RL on BAKU (no touch
# anywhere), in-domain, on the same demonstrations; RUN/ablation.json and RUN/ablation.md, added to the report.
$(RUN)/rl_visual/done: $(RUN)/baku/done
	$(PY) experiments/train_rl.py --task $(TASK) --method vital --preset $(PRESET) --bc $(RUN)/baku --out $(RUN)/rl_visual
	touch $@

$(RUN)/eval/visual_residual_%.json: $(RUN)/rl_visual/done
	$(PY) experiments/eval.py --run $(RUN)/rl_visual --setting $* --episodes $(EVAL_EPISODES) --json $@

ABLATION_EVALS := $(foreach m,baku visk vital_bc vital visual_residual,$(RUN)/eval/$(m)_in_domain.json)

ablation: install
	@mkdir -p $(RUN)
	@$(MAKE) --no-print-directory $(ABLATION_EVALS)
	$(PY) experiments/ablation.py --run $(RUN)
	$(PY) experiments/report.py --run $(RUN) --preset $(PRESET)

# The paper's Tables 1-5 (README, "The paper's tables"): every task, 3 seeds, resumable (run it again after an
# interruption: what is done is skipped); limit it with TASKS=, SEEDS=, TABLES=, METHODS=; writes
# runs/paper/tables.md. RESULTS=DIR keeps the small results (evaluations, online curves, tables) there instead:
# a committed DIR resumes the sweep on a machine without its runs.
TASKS ?= usb plug key card pick
SEEDS ?= 0 1 2
TABLES ?= 1 2 3 4 5
METHODS ?=
RESULTS ?=
AGAINST ?=
paper: install
	$(PY) experiments/paper_tables.py --out runs/paper --preset $(PRESET) --tasks $(TASKS) --seeds $(SEEDS) \
	    --tables $(TABLES) --episodes $(EVAL_EPISODES) $(if $(strip $(METHODS)),--rows $(METHODS)) \
	    $(if $(strip $(RESULTS)),--results $(RESULTS)) $(if $(strip $(WRIST_CROP)),--wrist-crop $(WRIST_CROP)) \
	    $(if $(strip $(AGAINST)),--against $(AGAINST))

$(RUN)/report.md: $(EVALS)
	$(PY) experiments/report.py --run $(RUN) --preset $(PRESET) --timed
	@echo "report: $(RUN)/report.md  summary: $(RUN)/summary.json"

# Two workers (pytest-xdist), each test file whole on one (its module fixtures compile once): the suite is
# mostly single-threaded XLA compiles, which one process leaves the second core idle for.
test: install
	$(PY) -m pytest -q -n 2 --dist loadfile

bench: install
	$(PY) experiments/bench_env.py --task $(TASK) --json $(RUN)/bench_env.json

# On a machine with an NVIDIA GPU: the CUDA extra, the jit step tests on the GPU, benchmarks at GPU sizes (about
# 10 minutes; README, "Devices: one mesh, one code path"). Untested so far: no GPU has been lent to this project.
gpu-check: install
	bash experiments/gpu_check.sh runs/gpu_check

# Can a straight push seat a tool from off the hole's axis? (README, "Physics")
blind-push: install
	$(PY) experiments/blind_push.py --tasks usb plug key --json runs/blind_push.json --markdown runs/blind_push.md

# The chaos run (README, "Reliability"): train_bc.py, then train_rl.py on its result, each SIGKILLed at 5 random
# moments and resumed by the same command, on 4 pick demonstrations and small networks (minutes, not hours).
CHAOS := runs/chaos
CHAOS_BC := model.image_size=16 model.encoder_width=4 model.stage_sizes=1,1 model.hidden=16 model.layers=1 \
            model.heads=2 model.transformer_width=16 model.chunk=4 batch_size=4 eval_every=0 iterations=200 \
            checkpoint_every=10 log_every=5
CHAOS_RL := num_worlds=2 warmup_steps=2 actor_warmup_steps=4 critic_hidden=16,16 actor_hidden=16 batch_size=8 \
            utd=2 log_every=1 env_steps=200 checkpoint_every=4

chaos: install
	@test -f $(CHAOS)/demos/metadata.json || { \
	    $(PY) experiments/collect.py --task pick --episodes 4 --preset cpu --out $(CHAOS)/demos_30hz && \
	    $(PY) experiments/subsample.py --data $(CHAOS)/demos_30hz --hz 6 --out $(CHAOS)/demos; }
	rm -rf $(CHAOS)/bc $(CHAOS)/rl
	$(PY) experiments/chaos.py --trainer bc --task pick --data $(CHAOS)/demos --out $(CHAOS)/bc \
	    --json $(CHAOS)/chaos_bc.json --set $(CHAOS_BC)
	$(PY) experiments/chaos.py --trainer rl --task pick --bc $(CHAOS)/bc/killed --out $(CHAOS)/rl \
	    --json $(CHAOS)/chaos_rl.json --set $(CHAOS_RL)

clean:
	rm -rf .venv runs
