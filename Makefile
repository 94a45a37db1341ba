# reachnav: `make demo` runs the whole pipeline on the demo config, `make test` runs the tests,
# `make study` the paper's comparison at laptop scale.
# All three install what they need first (a .venv, the EGL libraries for headless rendering, CPU torch).
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
export PYOPENGL_PLATFORM := egl

.PHONY: install test fuzz demo study study-calibrated bench lint clean

install: $(STAMP)

$(STAMP): pyproject.toml
	@dpkg -s libegl1 libgl1-mesa-dri >/dev/null 2>&1 || { \
	  echo "installing the EGL libraries for headless rendering"; \
	  $(SUDO) apt-get update -qq && $(SUDO) apt-get install -y -qq libegl1 libgl1-mesa-dri >/dev/null; }
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	# torch first, pinned: a bare `torch` requirement would pull a multi-GB CUDA build
	$(BIN)/pip install -q torch==2.13.0
	$(BIN)/pip install -q -e '.[dev,dask]'
	touch $(STAMP)

test: install
	# includes tests/test_fuzz.py under the 'bounded' hypothesis profile (400 examples a test);
	# the statistics say how many each property-based test tried
	$(BIN)/pytest -n 2 --dist loadfile --hypothesis-show-statistics tests

fuzz: install
	# the property-based suite under the release profile (10,000 examples a test), with counts
	REACHNAV_HYPOTHESIS_PROFILE=fuzz $(BIN)/pytest tests/test_fuzz.py --hypothesis-show-statistics

demo: install
	$(BIN)/reachnav --config configs/demo.yaml --workspace workspace/demo run

study: install
	# the paper's comparison at laptop scale (configs/study.yaml: three arms, three replicates
	# each, one DAgger round per network, 210 held-out tasks in three buildings) on two
	# single-threaded workers (two trainings side by side); `run` prints each stage's time
	$(BIN)/reachnav --config configs/study.yaml --workspace workspace/study --workers 2 run

study-calibrated: install
	# the study's fourth arm in its workspace (after `make study`): the disturbance bound measured
	# from the ReachabilityCost networks' errors, the calibrated expert's data and networks, and
	# an evaluation of both reachability arms on the study's tasks
	$(BIN)/reachnav --config configs/study.yaml --workspace workspace/study --workers 2 \
		--set 'generate.experts=[reachability,reachability-calibrated]' \
		--set 'evaluate.agents=[wayptnav-reachability,wayptnav-reachability-calibrated]' run

bench: install
	# the bench extra brings hj_reachability (JAX on the CPU), the second method the solver is compared with
	$(BIN)/pip install -q -e '.[dev,dask,bench]'
	$(BIN)/python bench/run_all.py

lint: install
	$(BIN)/ruff check reachnav_cli pipelines tests bench
	$(BIN)/ruff format --check reachnav_cli pipelines tests bench

clean:
	rm -rf $(VENV) workspace pipelines/__pycache__/kernels
