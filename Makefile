# dcmotor_ros: `make demo` and `make test` work on a fresh machine with Python 3.11 and make.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test check bench lint docs clean clean-cache

$(STAMP): requirements.txt requirements-test.txt setup.py package.xml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -r requirements.txt -r requirements-test.txt
	$(BIN)/python -m pip install --quiet --no-deps -e .
	touch $(STAMP)

# The tuner is not told what config/rigs/sticky.yaml holds: it identifies the rig from live
# experiments, tunes the identified model, verifies live (docs/calibrated.md).
demo: $(STAMP)
	rm -rf out/demo
	$(BIN)/dcmotor hil --mode calibrated --sim-params config/rigs/sticky.yaml --out out/demo
	@echo "results in out/demo/: report.md (nominal vs identified parameters, fit %, model-vs-live gap per round, what the nominal model's gains cost), response.png, model_vs_hil.png, results.json, pid_controller.yaml, bag/"

# Both tiers run on every core (pytest-xdist, a test file per worker at a time, each worker in a
# ROS domain of its own): one worker more than the CPUs, since a worker waits on its node
# processes part of the time (docs/benchmarks.md, The test suite); TEST_WORKERS=0 runs them in
# this process.
TEST_WORKERS ?= $(shell echo $$(( $$(nproc) + 1 )))
XDIST = $(if $(filter 0,$(TEST_WORKERS)),,-n $(TEST_WORKERS) --dist loadfile)

test: $(STAMP)
	$(BIN)/python -m pytest test $(XDIST)

# The fast tier: everything that starts no ROS node process and is not marked slow (the core,
# CLI parsing, docs sync, linters).
check: $(STAMP)
	$(BIN)/python -m pytest test -m "not ros and not slow" $(XDIST)

bench: $(STAMP)
	$(BIN)/python bench/bench_simulate.py

docs: $(STAMP)
	$(BIN)/python tools/docgen.py

lint: $(STAMP)
	$(BIN)/python -m pytest test/test_flake8.py test/test_pep257.py

clean-cache:
	find dcmotor_ros -name "*.nbi" -o -name "*.nbc" | xargs rm -f

clean:
	rm -rf $(VENV) build install log .pytest_cache
