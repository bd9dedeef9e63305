# The two set-up commands of the README are `make run` and `make test`; both create .venv first.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp

.PHONY: install run test bench lint clean

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -e '.[dev]'
	@$(BIN)/python -c "import open3d" 2>/dev/null || { \
	  echo "open3d cannot load: install the system library libusb-1.0-0 (apt-get install libusb-1.0-0)"; exit 1; }
	@touch $(STAMP)

install: $(STAMP)

run: install
	$(BIN)/shotcrete serve

test: install
	$(BIN)/python -m pytest -q tests

bench: install
	$(BIN)/python tests/benchmarks/run_all.py

lint: install
	$(BIN)/ruff check daemon drivers tests
	$(BIN)/mypy daemon drivers

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .mypy_cache .ruff_cache
