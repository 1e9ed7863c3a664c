# Every target installs into .venv by itself on a fresh machine.
PY := .venv/bin/python
TASK ?= usb
EPISODES ?= 32
RUN ?= runs/$(TASK)

.PHONY: install train test bench show clean

.venv/installed: pyproject.toml
	python3 -m venv .venv
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e ".[test]"
	touch .venv/installed

install: .venv/installed

# The main job. Today: expert demonstrations of TASK and the pictures of one episode.
train: install
	$(PY) experiments/collect.py --task $(TASK) --episodes $(EPISODES) --out $(RUN)/demos
	$(PY) experiments/show.py --task $(TASK) --out $(RUN)/show

test: install
	$(PY) -m pytest -q

bench: install
	$(PY) experiments/bench_env.py --task $(TASK) --json $(RUN)/bench_env.json

clean:
	rm -rf .venv runs
