# slip-envs: `make demo` and `make test` each build .venv when it is missing.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: venv demo test bench fuzz limits install-check clean

venv: $(STAMP)

$(STAMP): pyproject.toml constraints.txt
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -c constraints.txt -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(PY) train.py --demo

test: $(STAMP)
	$(PY) -m pytest -q

bench: $(STAMP)
	$(PY) benchmarks/bench_stride.py

# seeded fuzz over every model and mode (tools/fuzz; `make fuzz FUZZ_ARGS="--quick"`)
fuzz: $(STAMP)
	$(PY) tools/fuzz $(FUZZ_ARGS)

# what the analytic designs can and cannot do (README "Learned vs analytic"): the raised
# family's return/robustness frontier of SLIP and SLIPPER, with the full preset's models
# when runs/full has them, and the hopper's survival ceiling by dynamic programming (~6 min)
FULL   ?= runs/full
LIMITS ?= runs/limits
limits: $(STAMP)
	$(PY) -m slip_envs.agents.frontier --env SLIP-v0 --out $(LIMITS) \
	    --model $(wildcard $(FULL)/SLIP-v0/*/*)
	$(PY) -m slip_envs.agents.frontier --env SLIPPER-v0 --out $(LIMITS) \
	    --model $(wildcard $(FULL)/SLIPPER-v0/*/*)
	$(PY) -m slip_envs.agents.hopper_ceiling --out $(LIMITS) \
	    --model $(wildcard $(FULL)/Hopper-v0/*/*)

# fresh venvs outside the repo: the core install (no torch) and [train] with the console script
install-check:
	tools/check_install.sh

# clean removes build products only: trained models and reports under runs/ are users'
# results and stay (delete them by hand)
clean:
	rm -rf $(VENV) build *.egg-info
