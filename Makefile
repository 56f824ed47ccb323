# evoplat: `make demo` runs a real job, `make test` runs the tests. Both bootstrap .venv.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp
PG_URL ?= postgresql+psycopg://postgres@127.0.0.1:5432/test
export EVOPLAT_TEST_POSTGRES_URL ?= $(PG_URL)

.PHONY: install demo test test-fast bench lint lock clean

$(STAMP): pyproject.toml requirements.lock
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -r requirements.lock
	$(BIN)/python -m pip install --quiet --no-deps -e .
	@touch $(STAMP)

install: $(STAMP)

# Runs jobs/quickstart.toml on SQLite (./evoplat.db) and a local Ray, then says where the
# results are and how to look at them.
demo: $(STAMP)
	$(BIN)/evoplat run jobs/quickstart.toml
	$(BIN)/evoplat report quickstart --out report-quickstart.html
	@echo "(the evoplat command is in $(BIN): '. $(BIN)/activate' puts it on your PATH)"

# The whole suite, slow end-to-end and crash tests included; Postgres must answer at
# $(PG_URL) (it is started if it is installed here but stopped).
test: $(STAMP)
	@.ci/ensure-postgres
	@.ci/ensure-browser
	@$(BIN)/python -m pytest $(PYTEST_ARGS); code=$$?; \
	  if [ $$code -eq 5 ]; then echo "pytest collected no tests"; exit 0; fi; \
	  if [ $$code -gt 128 ]; then \
	    echo "pytest was killed by signal $$((code - 128)) (SIG$$(kill -l $$((code - 128))))" \
	      "before it could print a summary; see the last test named above"; fi; \
	  exit $$code

test-fast: $(STAMP)
	$(BIN)/python -m pytest -m "not slow and not crash" $(PYTEST_ARGS)

bench: $(STAMP)
	$(BIN)/python benchmarks/arrowbot_eval.py
	$(BIN)/python benchmarks/store_rows.py
	$(BIN)/python benchmarks/platform_overhead.py
	$(BIN)/python benchmarks/time_to_result.py
	$(BIN)/python benchmarks/grn_eval.py
	$(BIN)/python benchmarks/grn_experiment.py
	$(BIN)/python benchmarks/shared_queue.py
	$(BIN)/python benchmarks/assembly_eval.py
	$(BIN)/python benchmarks/assembly_scaling.py

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy

# Re-pin the dependencies after changing pyproject.toml (commit the result).
lock:
	rm -rf .lock-venv && $(PYTHON) -m venv .lock-venv
	.lock-venv/bin/python -m pip install --quiet --upgrade pip
	.lock-venv/bin/python -m pip install --quiet -e ".[dev]"
	.lock-venv/bin/python -m pip freeze --exclude-editable | grep -v '^evoplat' > requirements.lock
	rm -rf .lock-venv

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .mypy_cache .ruff_cache
