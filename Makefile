# The two Quick start commands: `make demo` and `make test`. Each creates or repairs .venv first, so a
# fresh clone needs python3 >= 3.11 and nothing else (no apt step, no sourcing).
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

# Tools run as `python -m`, so that a moved or copied .venv (whose scripts' #! lines point elsewhere) works;
# `python -P` keeps the working directory off sys.path, so the health check sees what the venv imports.

# `venv` checks that .venv works for this checkout and repairs it when not: an interpreter that is gone or
# older than 3.11, a missing tool, or an editable install of another checkout drop the stamp, and the
# stamp's recipe recreates what is needed.
define VENV_HEALTH
import importlib.util, os, sys
assert sys.version_info >= (3, 11)
for name in ("pip", "pytest", "ruff", "mypy", "colcon_core", "rclpy"):
    assert importlib.util.find_spec(name), name
spec = importlib.util.find_spec("dc_servo_friction")
assert spec and spec.origin and os.path.samefile(os.path.dirname(spec.origin), "dc_servo_friction")
endef
export VENV_HEALTH

# pip for a venv made --without-pip (Debian/Ubuntu python3 without python3-venv has no ensurepip): the
# wheel of the version pinned in requirements-dev.txt, from the package index, checked against its sha256,
# installs itself.
define BOOTSTRAP_PIP
import hashlib, json, os, pathlib, re, subprocess, sys, tempfile, urllib.request
version = re.search(r"^pip==(\S+)", pathlib.Path("requirements-dev.txt").read_text(), re.M).group(1)
name = f"pip-{version}-py3-none-any.whl"
index = os.environ.get("PIP_INDEX_URL", "https://pypi.org/simple").rstrip("/") + "/pip/"
request = urllib.request.Request(index, headers={"Accept": "application/vnd.pypi.simple.v1+json"})
entry = next(f for f in json.load(urllib.request.urlopen(request, timeout=60))["files"] if f["filename"] == name)
data = urllib.request.urlopen(entry["url"], timeout=300).read()
if hashlib.sha256(data).hexdigest() != entry["hashes"]["sha256"]:
    sys.exit(f"{name}: sha256 does not match the index")
with tempfile.TemporaryDirectory() as tmp:
    wheel = pathlib.Path(tmp, name)
    wheel.write_bytes(data)
    subprocess.check_call([sys.executable, f"{wheel}/pip", "install", "--quiet", "--no-index", str(wheel)])
endef
export BOOTSTRAP_PIP

venv:
	@$(PY) -P -c "$$VENV_HEALTH" >/dev/null 2>&1 || rm -f $(STAMP)
	@$(MAKE) --no-print-directory -s $(STAMP)

$(STAMP): $(INSTALL_INPUTS)
	@$(PY) -c 'import sys; sys.exit(sys.version_info < (3, 11))' >/dev/null 2>&1 || $(MAKE) --no-print-directory new-venv
	@$(PY) -m pip --version >/dev/null 2>&1 || { echo "make: bootstrapping pip into $(VENV)"; $(PY) -c "$$BOOTSTRAP_PIP"; }
	@echo "make: installing requirements-dev.txt into $(VENV) (the first time takes a few minutes)"
	$(PIP) install --quiet -r requirements-dev.txt
	$(PIP) install --quiet --no-deps --no-build-isolation -e .
	@touch $@

new-venv:
	@$(PYTHON) -c 'import sys; sys.exit(sys.version_info < (3, 11))' || { \
	  echo "make: $(PYTHON) is missing or older than 3.11; run e.g. make PYTHON=python3.12 $(MAKECMDGOALS)" >&2; exit 1; }
	@echo "make: creating $(VENV) with $(PYTHON)"
	@rm -rf $(VENV)
	@$(PYTHON) -m venv $(VENV) || { \
	  echo "make: no ensurepip in $(PYTHON); creating $(VENV) without pip"; \
	  rm -rf $(VENV) && $(PYTHON) -m venv --without-pip $(VENV); }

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

# A 10-minute real-time run of all five nodes: memory, queues, recorder keeping up (writes SOAK.md).
soak: venv
	$(PY) benchmarks/soak.py

clean:
	rm -rf $(VENV) build install log out dc_servo_friction.egg-info .mypy_cache .ruff_cache .pytest_cache
