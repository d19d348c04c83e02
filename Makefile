# Two commands do all set-up on a fresh machine with Python 3.11:
#   make run    -> creates .venv when missing, installs the package, runs the main job into out/
#   make test   -> the same set-up with the test extras, then the test suite
PYTHON ?= python3
VENV   ?= .venv
PY      = $(VENV)/bin/python
STAMP_RUN  = $(VENV)/.installed-run
STAMP_TEST = $(VENV)/.installed-test

.PHONY: run test bench lint clean chromium docs

$(PY):
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip

$(STAMP_RUN): pyproject.toml | $(PY)
	$(PY) -m pip install --quiet -e ".[data]"
	touch $@

$(STAMP_TEST): pyproject.toml | $(PY)
	$(PY) -m pip install --quiet -e ".[test,dev]"
	touch $@ $(STAMP_RUN)

run: $(STAMP_RUN)
	$(VENV)/bin/maglev reproduce --out out

# the report test renders report.html in a real browser: Debian's chromium, installed
# where it is missing (as root, or through sudo)
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)
chromium:
	@command -v chromium >/dev/null 2>&1 || command -v chromium-browser >/dev/null 2>&1 || \
	  { echo "installing Debian's chromium (for the report's browser test) ..."; \
	    $(SUDO) apt-get update -q && \
	    DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -q \
	      chromium >/dev/null; }

# the suite on every core (pytest-xdist; a test's own processes and threads come on top),
# then the tests of the real-time bench's nodes, one at a time (marked realtime: held to
# deadlines, they do not share this 2-core machine with another worker's tests)
test: $(STAMP_TEST) chromium
	$(PY) -m pytest -q -n auto --dist worksteal -m "not realtime"
	$(PY) -m pytest -q -m realtime

bench: $(STAMP_RUN)
	$(PY) -m pip install --quiet -e ".[bench]"
	$(PY) benchmarks/bench_engine.py
	$(PY) benchmarks/bench_canbus.py
	$(PY) benchmarks/controller_table.py
	$(PY) benchmarks/bench_case1.py
	$(PY) benchmarks/bench_sweep.py --case1
	$(PY) benchmarks/bench_floor.py
	$(PY) benchmarks/bench_realtime.py

docs: $(STAMP_TEST)
	$(VENV)/bin/mkdocs build --strict -d site
	@echo "the documentation site is in site/ (open site/index.html)"

lint: $(STAMP_TEST)
	$(VENV)/bin/ruff check src tests benchmarks

clean:
	rm -rf out build *.egg-info src/*.egg-info .pytest_cache
