# The two commands of the README:  make demo  (main job)  and  make test  (test suite).
# Both do all the set-up first (tools/setup_env.sh, idempotent).
# make results: the one command that writes the committed results/ (tools/regenerate_results.py;
# RESULTS_ARGS="--with-heavy" adds the benchmark scripts, "--quick --out /tmp/r" checks the script).
VENV := .venv
PY := $(VENV)/bin/python
OUT ?= out/demo
# test processes (pytest-xdist; a test module stays in one process, so its fixtures run once)
JOBS ?= 2

.PHONY: setup demo test certify results
RESULTS_ARGS ?=
setup:
	@bash tools/setup_env.sh

demo: setup
	$(VENV)/bin/thrust-nmpc run 1 --out $(OUT)

certify: setup
	$(VENV)/bin/thrust-nmpc certify scenarios/table_iii_nmpc_t.toml
	$(VENV)/bin/thrust-nmpc certify scenarios/table_iv_u_nmpc.toml

test: setup
	$(PY) -m pytest -q -n $(JOBS) --dist loadfile

results: setup
	$(PY) tools/regenerate_results.py $(RESULTS_ARGS)
