# The two commands of the README:  make demo  (main job)  and  make test  (test suite).
# Both do all the set-up first (tools/setup_env.sh, idempotent).
VENV := .venv
PY := $(VENV)/bin/python
OUT ?= out/demo
# test processes (pytest-xdist; a test module stays in one process, so its fixtures run once)
JOBS ?= 2

.PHONY: setup demo test certify
setup:
	@bash tools/setup_env.sh

demo: setup
	$(VENV)/bin/thrust-nmpc run 1 --out $(OUT)

certify: setup
	$(VENV)/bin/thrust-nmpc certify scenarios/table_iii_nmpc_t.toml
	$(VENV)/bin/thrust-nmpc certify scenarios/table_iv_u_nmpc.toml

test: setup
	$(PY) -m pytest -q -n $(JOBS) --dist loadfile
