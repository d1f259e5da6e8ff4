# sampi: the two commands of the README are `make demo` and `make test`.
VENV ?= .venv
PY := $(VENV)/bin/python
EXTRAS ?= warp,nmpc,dev,sim,rotorpy,vehicle,cluster,logs

.PHONY: demo test test-fast lint clean
$(VENV)/.installed: pyproject.toml
	python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[$(EXTRAS)]'
	touch $@

demo: $(VENV)/.installed
	$(VENV)/bin/sampi run scenarios/circle_wind.yaml --out reports/runs/demo --force

lint: $(VENV)/.installed
	$(VENV)/bin/ruff check .
	$(VENV)/bin/mypy harness controller cli.py

# unit tests, then the regression gate (fixtures/baselines/ci.json; exit 1 on a regression), then
# the integration tests, so that the log closes on pytest's summary line
test: lint
	$(VENV)/bin/pytest tests/unit
	rm -rf reports/gate && $(VENV)/bin/sampi gate --out reports/gate/ci --junit reports/gate/junit.xml
	$(VENV)/bin/pytest tests/integration

test-fast: $(VENV)/.installed
	$(VENV)/bin/pytest tests/unit

clean:
	rm -rf $(VENV) reports/runs
