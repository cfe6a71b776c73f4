# mastaim: `make demo` and `make test` do everything on a fresh machine.
PYTHON ?= $(shell command -v python3.11 || command -v python3.12 || command -v python3)
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.setup-done
PYTEST_ARGS ?=
# uv installs the locked wheels in parallel (pip takes twice as long here); pinned like everything else. The venv
# is made without pip (ensurepip is most of `python -m venv`): the interpreter's own pip puts uv into it (pip >= 22.3 has
# --python; an older one: ensurepip after all).
# Bytecode: with PYTHONDONTWRITEBYTECODE set (as here) nothing is ever cached, and every process would compile
# numpy, scipy, typer, rich ... from source again; so the set-up compiles what the project imports
# (.ci/compile-imports, on two processes), not the whole environment.
UV_VERSION := 0.13.14
# the project's own modules: cached bytecode and code-key parses (under __pycache__, ignored by git) for the
# suite's subprocesses
RUN := env -u PYTHONDONTWRITEBYTECODE

.PHONY: setup system-deps demo test test-fast test-scenarios bench lock clean

# system-deps runs every time (cheap when everything is there): Debian's libusb for open3d,
# chromium for the browser test of `mastaim serve` and gdal-bin for the GeoTIFF tests' gdalinfo (.ci/ensure-system-deps)
setup: system-deps $(STAMP)

system-deps:
	@bash .ci/ensure-system-deps

$(STAMP): pyproject.toml requirements.lock
	@test -x $(BIN)/python || $(PYTHON) -m venv --without-pip $(VENV)
	@test -x $(BIN)/uv || $(PYTHON) -m pip --python $(BIN)/python install -q --disable-pip-version-check uv==$(UV_VERSION) \
		|| { $(BIN)/python -m ensurepip > /dev/null && $(BIN)/python -m pip install -q --disable-pip-version-check uv==$(UV_VERSION); }
	$(BIN)/uv pip install --quiet --python $(BIN)/python -r requirements.lock
	$(BIN)/uv pip install --quiet --python $(BIN)/python --no-deps --no-build-isolation -e .
	$(RUN) $(BIN)/python .ci/compile-imports 0 2 & pid=$$!; $(RUN) $(BIN)/python .ci/compile-imports 1 2 && wait $$pid
	@touch $(STAMP)

demo: setup
	$(RUN) $(BIN)/mastaim demo --out out/demo

# worksteal: each worker starts on its own half of the suite in file order (a module's fixtures built once, not
# on both workers) and steals from the other when idle
test: setup
	$(RUN) $(BIN)/python -m pytest -q -n 2 --dist worksteal $(PYTEST_ARGS)

test-fast: setup
	$(RUN) $(BIN)/python -m pytest -q -n 2 --dist worksteal -m "not slow" $(PYTEST_ARGS)

test-scenarios: setup
	$(BIN)/python -m pytest -q -m scenario $(PYTEST_ARGS)

bench: setup
	$(BIN)/python benchmarks/run_all.py

lock:
	$(BIN)/uv pip freeze --python $(BIN)/python --exclude-editable | grep -v "^pip==" | grep -v '^uv==' | grep -v '^mastaim' > requirements.lock

clean:
	rm -rf $(VENV) out .pytest_cache
