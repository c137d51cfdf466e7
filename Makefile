# The two commands of the README. Both create .venv from scratch when it is missing.
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
DEMO_OUT ?= demo_session

.PHONY: demo test bench clean chromium ss

$(BIN)/python:
	@command -v $(PY) >/dev/null 2>&1 || { echo "error: $(PY) not found (blobmocap needs Python 3.11)"; exit 2; }
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(VENV)/.installed-test: $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $@

$(VENV)/.installed: $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install --quiet -e .
	touch $@

demo: $(VENV)/.installed
	$(BIN)/blobmocap demo --out $(DEMO_OUT)

# The viewer's browser tests drive Debian's chromium through Playwright (never
# `playwright install`); installed here where missing (CI runs as root on Debian).
chromium:
	@command -v chromium >/dev/null 2>&1 || { \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	    echo "installing Debian's chromium for the viewer's browser tests"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; \
	  else \
	    echo "warning: chromium not found and not root: the viewer's browser tests will skip"; \
	  fi; }

# the Ray tests check every listener with `ss -ltnp` (Debian's iproute2)
ss:
	@command -v ss >/dev/null 2>&1 || { \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq iproute2 >/dev/null; \
	  else \
	    echo "warning: ss (iproute2) not found and not root: the Ray listener test will fail"; \
	  fi; }

# with chromium present, a browser test that cannot run fails instead of skipping
test: $(VENV)/.installed-test chromium ss
	BLOBMOCAP_REQUIRE_BROWSER=$$(command -v chromium >/dev/null 2>&1 && echo 1) $(BIN)/python -m pytest -q

bench: $(VENV)/.installed-test
	$(BIN)/python bench/synth_speed.py

clean:
	rm -rf $(VENV) $(DEMO_OUT) build *.egg-info src/*.egg-info
