# The two Quick start commands: `make demo` and `make test`. Each creates or repairs .venv first, so a
# fresh clone needs python3 >= 3.11 with its venv module and nothing else (no ROS install, no sourcing).
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
PIP    := $(PY) -m pip --disable-pip-version-check
# A change to any of these re-runs the install.
INSTALL_INPUTS := requirements.txt requirements-dev.txt setup.py setup.cfg package.xml
# Extra pytest arguments, e.g. `make unit PYTEST_ARGS="-k packaging -x"`.
PYTEST_ARGS ?=

.PHONY: demo test lint types unit bench soak clean venv new-venv

# Tools run as `python -m`, so that a moved or copied .venv (whose scripts' #! lines point elsewhere) works.

# `venv` checks that .venv works for this checkout (tools/venv_check.py) and repairs it when not: an
# interpreter that is gone or too old, a missing tool, or an editable install of another checkout drop the
# stamp, and the stamp's recipe recreates what is needed. pip installs from the index of the user's own
# pip configuration (pip.conf, PIP_INDEX_URL).
venv:
	@$(PY) -P tools/venv_check.py >/dev/null 2>&1 || rm -f $(STAMP)
	@$(MAKE) --no-print-directory -s $(STAMP)

$(STAMP): $(INSTALL_INPUTS)
	@{ $(PY) tools/venv_check.py --interpreter-only && $(PY) -m pip --version; } >/dev/null 2>&1 || \
	  $(MAKE) --no-print-directory new-venv
	@echo "make: installing requirements-dev.txt into $(VENV) (the first time takes a few minutes)"
	$(PIP) install --quiet -r requirements-dev.txt
	$(PIP) install --quiet --no-deps --no-build-isolation -e .
	@touch $@

new-venv:
	@$(PYTHON) tools/venv_check.py --interpreter-only || { \
	  echo "make: $(PYTHON) is missing or too old; run e.g. make PYTHON=python3.12 $(MAKECMDGOALS)" >&2; exit 1; }
	@echo "make: creating $(VENV) with $(PYTHON)"
	@rm -rf $(VENV)
	@$(PYTHON) -m venv $(VENV) || { rm -rf $(VENV); \
	  echo "make: '$(PYTHON) -m venv' failed; install the venv module (Debian/Ubuntu: apt-get install python3-venv)" >&2; \
	  exit 1; }

# The main job: the paper's worst case on the five ROS nodes (lock-step, recorded), without and with the
# default compensation, then the comparison and the figures from the two bags. DDS stays on loopback.
DEMO := out/demo
demo: venv
	rm -rf $(DEMO)
	ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST $(PY) -m dc_servo_friction.cli.main run --timing lockstep --compensation none --out $(DEMO)/none
	ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST $(PY) -m dc_servo_friction.cli.main run --timing lockstep --out $(DEMO)/inverse_model
	$(PY) -m dc_servo_friction.cli.main analyze $(DEMO)/none/bag $(DEMO)/inverse_model/bag --plot $(DEMO)/plots

# `make test` runs every step even after a failure (so one run shows all problems), prints pytest's
# summary line, and exits non-zero if any step failed.
test: venv
	@failed=; for step in lint types unit; do $(MAKE) --no-print-directory $$step || failed="$$failed $$step"; done; \
	if [ -n "$$failed" ]; then echo "make test: FAILED:$$failed" >&2; exit 1; fi

lint: venv
	$(PY) -m ruff check .

types: venv
	$(PY) -m mypy

unit: venv
	$(PY) -m pytest $(PYTEST_ARGS)

bench: venv
	$(PY) benchmarks/run_all.py

# A 10-minute real-time run of all five nodes: memory, queues, recorder keeping up (writes SOAK.md);
# then 10 minutes of the composed layout (out/soak-composed.json, the README's performance table).
soak: venv
	$(PY) benchmarks/soak.py
	$(PY) benchmarks/soak_composed.py --json out/soak-composed.json

clean:
	rm -rf $(VENV) build install log out dc_servo_friction.egg-info .mypy_cache .ruff_cache .pytest_cache
