# The two quick-start commands: `make demo` (the main job) and `make test` (the suite that proves
# behaviour, in about ten minutes); `make test-lab` runs the long lab runs beside it (-m lab), and
# `make soak` the hour-long heap soak (-m soak, by hand: not CI).
# All create the project's virtual environment in .venv on first use.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
# the suite waits on virtual boards more than it computes: three workers on CI's two cores take it
# from 21 to under 10 minutes; --dist loadfile keeps a module's board and its tests in one worker.
# In load mode (MICROCMM_TEST_LOAD=N) the busy processes hold the cores, as on a loaded lab PC, and
# the suite runs in one worker: three beside four busy processes starved the real-time twins
WORKERS ?= $(if $(MICROCMM_TEST_LOAD),1,3)
# one BLAS thread a process: the workers, their boards and daemons already fill the cores, and
# OpenBLAS's own threads (one a core by default) spin while they wait for work; every process a test
# starts inherits it
TEST_ENV := OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1

.PHONY: demo test test-lab soak bench clean

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test]'
	touch $@

demo: $(VENV)/.installed
	$(BIN)/microcmm demo --out out/demo

test: $(VENV)/.installed
	$(BIN)/ruff check host tests tools protocol firmware
	$(TEST_ENV) $(BIN)/pytest -n $(WORKERS) --dist loadfile

test-lab: $(VENV)/.installed
	$(TEST_ENV) $(BIN)/pytest -m lab

soak: $(VENV)/.installed
	$(TEST_ENV) $(BIN)/pytest -m soak -s

bench: $(VENV)/.installed
	$(BIN)/python tools/bench_kinematics.py
	$(BIN)/python tools/bench_protocol.py
	$(BIN)/python tools/bench_errors.py
	$(BIN)/python tools/bench_fits.py
	$(BIN)/python tools/bench_calibration.py
	$(BIN)/python tools/bench_firmware.py
	$(BIN)/python tools/bench_devices.py
	$(BIN)/python tools/bench_daemon.py
	$(BIN)/python tools/bench_lab.py
	$(BIN)/python tools/bench_cli.py --before 158a918
	$(BIN)/python tools/bench_ipp.py
	$(BIN)/python tools/bench_web.py

clean:
	rm -rf $(VENV) out .pytest_cache .hypothesis
