# warphop: two commands do all the setup on a fresh machine.
#   make demo   creates .venv, installs everything, runs the demo (plots in out/demo/)
#   make test   creates .venv, installs everything, checks lint and formatting (ruff), runs the test suite
#   make test-fast   the same without the tests marked slow (tests/conftest.py): under 2 minutes warm
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
SWEEP_STAMP := $(VENV)/.installed-sweep
export WARPHOP_KERNEL_CACHE := $(CURDIR)/.cache/warp

.PHONY: demo test test-fast bench install clean chromium

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --upgrade pip
	# torch first, pinned, so nothing else pulls a multi-gigabyte CUDA build
	$(BIN)/python -m pip install torch==2.13.0
	$(BIN)/python -m pip install -e ".[newton,learn,view,test]"
	touch $(STAMP)

# Ray (pyproject's extra sweep, pinned) for the test that runs a Fig. 9 sweep on a local two-worker
# Ray cluster against the sequential one; about a minute of pip, installed only for `make test`
$(SWEEP_STAMP): $(STAMP)
	$(BIN)/python -m pip install -e ".[sweep]"
	touch $(SWEEP_STAMP)

install: $(STAMP) $(SWEEP_STAMP)

demo: $(STAMP)
	$(BIN)/warphop demo --out-dir out/demo

# headless Chromium for the viewer's browser test (Debian's package; Playwright never downloads one).
# A failed install stops `make test`; WARPHOP_NO_BROWSER=1 runs the suite without it (the browser
# test then skips, and in CI, CI=true, a skip fails the run: tests/conftest.py).
chromium:
	@command -v chromium >/dev/null 2>&1 || command -v chromium-browser >/dev/null 2>&1 || \
	  [ "$$WARPHOP_NO_BROWSER" = "1" ] || \
	  (command -v apt-get >/dev/null 2>&1 && (apt-get update -qq && DEBIAN_FRONTEND=noninteractive \
	    apt-get install -y -qq chromium) >/dev/null 2>&1) || \
	  { echo "error: could not install chromium with apt-get (the viewer's browser test needs it);" \
	         "install it, or set WARPHOP_CHROMIUM, or run with WARPHOP_NO_BROWSER=1" >&2; exit 1; }

test: $(STAMP) $(SWEEP_STAMP) chromium
	$(BIN)/python -m ruff check .
	$(BIN)/python -m ruff format --check .
	$(BIN)/python -m pytest -q tests

# the fast tier: every test but those marked slow (the list SLOW_TESTS in tests/conftest.py);
# `make test` (what CI runs) stays the full suite
test-fast: $(STAMP)
	$(BIN)/python -m ruff check .
	$(BIN)/python -m ruff format --check .
	$(BIN)/python -m pytest -q -m "not slow" tests

bench: $(STAMP)
	$(BIN)/warphop bench --json

clean:
	rm -rf $(VENV) .cache out *.egg-info
