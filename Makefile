# granflow — make help lists the targets.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
ENGINE ?= lammps
NP     ?= 1

.DEFAULT_GOAL := help
.PHONY: help setup engines wheel-check demo validate validate-both test test-fast bench bench-omp ssh open reproduce-ssh reproduce-open reproduce-open-heap reproduce-avalanche reproduce-drum drum validate-pairs clean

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
	  if [ "$$(id -u)" = 0 ]; then apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends liggghts openmpi-bin; \
	  else echo "LIGGGHTS missing: sudo apt-get install --no-install-recommends liggghts (its tests will be skipped)"; fi; fi

wheel-check:  ## build the sdist and a wheel from it, install it in a fresh venv, run granflow from outside the tree
	bash .ci/wheel_smoke.sh $(PYTHON)

demo: setup  ## the main job: validate the contact model on the embedded LAMMPS and print the table
	$(BIN)/granflow validate --engine lammps --production-dt

validate: setup  ## analytic checks on ENGINE (lammps|liggghts|both)
	$(BIN)/granflow validate --engine $(ENGINE)

validate-both: setup engines  ## analytic checks on both engines
	$(BIN)/granflow validate --engine both

test: setup engines  ## the test suite on the real engines
	$(BIN)/python -m pytest -q tests

test-fast: setup  ## the fast lane: every test that starts no engine (under a minute)
	$(BIN)/python -m pytest -q -m "not engine" tests

bench: setup engines  ## engine and dump-reader throughput (writes bench/results/bench.json)
	$(BIN)/pip install -q -e '.[bench]'
	$(BIN)/python bench/run_bench.py

bench-omp: setup  ## LAMMPS OpenMP (1 rank x 2 threads) against 2 MPI ranks; needs a quiet machine
	$(BIN)/python bench/run_bench.py --no-dump --engines lammps --ranks 1,2 --omp 2 --repeat 3 --steps 3000

ssh: setup  ## a small periodic SSH cell on ENGINE (1200 grains, 2.5 s), analysed: runs/ssh-demo
	$(BIN)/granflow new ssh-periodic -o runs/ssh-demo --engine $(ENGINE) --force \
	  --set kn=4000 --set e_n=0.4 --set N=1200 --set t_end=2.5
	$(BIN)/granflow run runs/ssh-demo --np 2
	$(BIN)/granflow analyze runs/ssh-demo --steady-tol 0.15

open: setup  ## a small open inclined channel on ENGINE (inflow, heap growth, outflow; ~2 min), analysed: runs/open-demo
	$(BIN)/granflow new ssh-open -o runs/open-demo --engine $(ENGINE) --force \
	  --set W=4d --set L=24d --set H=30d --set jet_height=22d --set jet_length=6d \
	  --set Q=4000 --set t_end=2 --set dump_dt=0.05 --set steady_tol=0.1
	$(BIN)/granflow run runs/open-demo --np $(NP)
	$(BIN)/granflow analyze runs/open-demo

drum: setup  ## a small rotating drum on ENGINE (~350 grains, R = 2.4 cm, one rotation; ~30 s), analysed: runs/drum-demo
	$(BIN)/granflow new drum -o runs/drum-demo --engine $(ENGINE) --force \
	  --set drum_radius=2.4cm --set drum_length=9.6cm --set fill_fraction=0.35 --set t_settle=0.2 --set t_end=2 --set dump_dt=0.05
	$(BIN)/granflow run runs/drum-demo --np 1
	$(BIN)/granflow analyze runs/drum-demo

validate-pairs: setup engines  ## per-pair contacts of two species (Annex A): e_n and t_c of SS, SL, LL, S-wall, L-wall on both engines
	$(BIN)/granflow validate pairs --engine both

reproduce-open: setup  ## regenerate validation/ssh_open.md (open W = 5d run at Q = 9000/s + its periodic equivalent)
	$(BIN)/python -m granflow.validation.reproduce_open --work runs/reproduce-open --np 2

reproduce-open-heap: setup  ## regenerate validation/ssh_open_heap.md (theta = 38°, L = 120d and 200d from pre-built heaps, ~2 h on 2 cores)
	$(BIN)/python -m granflow.validation.reproduce_open_heap --work runs/reproduce-open --np 2

reproduce-avalanche: setup  ## regenerate validation/avalanche.md (2D runout alpha, beta vs N, ~10 min)
	$(BIN)/python -m granflow.validation.reproduce_avalanche --work runs/reproduce-avalanche

reproduce-drum: setup engines  ## regenerate validation/drum.json (drum rows; REUSE="RUN_DIR ..." analyses finished runs, else ~35 min of runs)
	$(BIN)/python -m granflow.validation.reproduce_drum --work runs/reproduce-drum --small $(if $(REUSE),--reuse $(REUSE))

reproduce-ssh: setup engines  ## regenerate validation/ssh_periodic.md (thesis periodic runs + SSH sweep, ~30 min)
	$(BIN)/python -m granflow.validation.reproduce_ssh --work runs/reproduce-ssh

.PHONY: reproduce-rheology
reproduce-rheology: setup engines  ## regenerate validation/rheology.json + rheology_mu_of_I.png (SSH slope sweep with contact dumps, coarse-grained; ~25 min on 1 rank)
	$(BIN)/python -m granflow.validation.reproduce_rheology --work runs/reproduce-rheology --np 1

.PHONY: reproduce-ssh-equation
reproduce-ssh-equation: setup engines  ## regenerate validation/ssh_equation.json + .png (W = 4-12d x 3 slopes, mu_i/mu_w per interface definition, Q ~ W^alpha; ~25 min, 2 runs of 1 rank)
	nice -n 10 $(BIN)/python -m granflow.validation.reproduce_ssh_equation --work runs/reproduce-ssh-equation -j 2

.PHONY: reproduce reproduce-all
reproduce: setup  ## regenerate validation/reproductions.json/.md (thesis vs ours, one table) from the result files
	$(BIN)/python -m granflow.validation.reproductions

reproduce-all: reproduce-open reproduce-open-heap reproduce-avalanche reproduce-ssh  ## rerun the reproductions' own commands (hours), then the table
	$(BIN)/python -m granflow.validation.reproduce_supported --engine lammps --L 100d --work runs/reproduce-supported
	mkdir -p runs && $(BIN)/granflow validate sound-speed sound-speed-undamped --engine both --json > runs/newton-checks.json
	$(BIN)/python -m granflow.validation.reproductions --newton-checks runs/newton-checks.json

clean:  ## remove the virtual environment and caches
	rm -rf $(VENV) .pytest_cache *.egg-info

# --- campaigns: parameter sweeps, run here or on Slurm (granflow sweep/launch/status/collect)
SWEEP      ?= sweeps/newton-column-en-N.toml
CAMPAIGN   ?= runs/campaigns/$(basename $(notdir $(SWEEP)))
JOBS       ?= 2
SLURM_DIR  ?= /tmp/granflow-slurm
SLURM_ARGS ?=
.PHONY: sweep campaign campaign-status cluster cluster-up cluster-down

sweep: setup  ## write SWEEP's run directories into CAMPAIGN (again: adds only missing points)
	$(BIN)/granflow sweep $(SWEEP) -o $(CAMPAIGN)

campaign: sweep  ## SWEEP here: sweep, launch --local (JOBS at a time), collect results.csv
	$(BIN)/granflow launch $(CAMPAIGN) --local -j $(JOBS)
	$(BIN)/granflow collect $(CAMPAIGN)

campaign-status: setup  ## state of every run of CAMPAIGN (run.json and Slurm)
	$(BIN)/granflow status $(CAMPAIGN)

cluster: sweep  ## SWEEP on Slurm: sweep, launch --slurm, wait, collect (no Slurm answering: a local one)
	@rc=0; \
	if [ -z "$${SLURM_CONF:-}" ] && ! sinfo >/dev/null 2>&1; then \
	  eval "$$(cluster/local_slurm.sh $(SLURM_DIR))" || exit 1; \
	  trap 'cluster/local_slurm.sh stop $(SLURM_DIR)' EXIT; \
	fi; \
	$(BIN)/granflow launch $(CAMPAIGN) --slurm --wait $(SLURM_ARGS) || rc=$$?; \
	$(BIN)/granflow collect $(CAMPAIGN) || rc=$$?; \
	exit $$rc

cluster-up:  ## start a single-node Slurm on loopback in SLURM_DIR (as root: installs the packages)
	@cluster/local_slurm.sh $(SLURM_DIR)
	@echo "then: export SLURM_CONF=$(SLURM_DIR)/slurm.conf  (stop: make cluster-down)"

cluster-down:  ## stop the local Slurm started by cluster-up (its daemons, by PID)
	cluster/local_slurm.sh stop $(SLURM_DIR)
