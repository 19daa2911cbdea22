# granflow — make help lists the targets.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
ENGINE ?= lammps
NP     ?= 1

.DEFAULT_GOAL := help
.PHONY: help setup engines demo validate validate-both test bench ssh reproduce-ssh clean

help:  ## list the targets
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | awk -F':.*## ' '{printf "  make %-14s %s\n", $$1, $$2}'

$(BIN)/granflow: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[test]'
	@touch $@

setup: $(BIN)/granflow  ## create .venv with granflow, the LAMMPS wheel and MPICH

engines:  ## install LIGGGHTS from Debian when running as root and it is missing
	@if ! command -v liggghts >/dev/null; then \
	  if [ "$$(id -u)" = 0 ]; then apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq liggghts; \
	  else echo "LIGGGHTS missing: sudo apt-get install liggghts (its tests will be skipped)"; fi; fi

demo: setup  ## the main job: validate the contact model on the embedded LAMMPS and print the table
	$(BIN)/granflow validate --engine lammps --production-dt

validate: setup  ## analytic checks on ENGINE (lammps|liggghts|both)
	$(BIN)/granflow validate --engine $(ENGINE)

validate-both: setup engines  ## analytic checks on both engines
	$(BIN)/granflow validate --engine both

test: setup engines  ## the test suite on the real engines
	$(BIN)/python -m pytest -q tests

bench: setup engines  ## engine and dump-reader throughput (writes bench/results/bench.json)
	$(BIN)/python bench/run_bench.py

ssh: setup  ## a small periodic SSH cell on ENGINE (1200 grains, 2.5 s), analysed: runs/ssh-demo
	$(BIN)/granflow new ssh-periodic -o runs/ssh-demo --engine $(ENGINE) --force \
	  --set kn=4000 --set N=1200 --set t_end=2.5
	$(BIN)/granflow run runs/ssh-demo --np 2
	$(BIN)/granflow analyze runs/ssh-demo --steady-tol 0.15

reproduce-ssh: setup engines  ## regenerate validation/ssh_periodic.md (thesis periodic runs + SSH sweep, ~30 min)
	$(BIN)/python -m granflow.validation.reproduce_ssh --work runs/reproduce-ssh

clean:  ## remove the virtual environment and caches
	rm -rf $(VENV) .pytest_cache *.egg-info
