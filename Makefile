# Two commands do everything on a fresh machine:
#   make demo   -> runs the default scenario (crs_fig7, the paper's experiment), writes out/demo/
#                  (playback.html, plots, summary.json)
#   make test   -> runs the test suite (ruff + pytest, notebooks included)
# Developer tool, not run by CI:
#   make mutation -> mutation testing (mutmut) of the danger index, virtual forces and effective
#                    mass, each module with its own test file; prints killed / total per module
#                    (tools/mutation_report.py; MUTATION_ARGS="--module danger --survivors")
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
MUTATION_STAMP := $(VENV)/.installed-mutation

.PHONY: demo paper test lint mutation clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/drake-safety run diagrams/crs_fig7.yaml --out out/demo

paper: $(STAMP)
	$(BIN)/drake-safety paper --out out/paper

lint: $(STAMP)
	$(BIN)/ruff check .

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q -n auto --dist loadfile $(PYTEST_ARGS); rc=$$?; \
	  if [ $$rc -eq 5 ]; then echo "pytest: no tests collected"; exit 0; fi; exit $$rc

$(MUTATION_STAMP): $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[mutation]'
	touch $(MUTATION_STAMP)

mutation: $(MUTATION_STAMP)
	$(BIN)/python tools/mutation_report.py $(MUTATION_ARGS)

clean:
	rm -rf out
