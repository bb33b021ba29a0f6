# Everything a fresh machine needs: a local virtual environment, the package with its test
# extras, then the command.  `make demo` runs the main job, `make test` the whole test suite.
VENV   ?= .venv
PYTHON ?= python3
OUT    ?= paper-results
STAMP  := $(VENV)/.installed

.PHONY: setup demo paper test bench clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(VENV)/bin/python || $(PYTHON) -m venv $(VENV)
	$(VENV)/bin/python -m pip install --quiet --upgrade pip
	$(VENV)/bin/python -m pip install --quiet -e '.[test,plots,studies,docs]'
	touch $(STAMP)

# The main job: the paper's three tasks (standing ×50 → straight running → curved running).
demo: setup
	$(VENV)/bin/ocpkit paper --out $(OUT)

test: setup
	$(VENV)/bin/python -m pytest -q
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build --strict --quiet --site-dir $(VENV)/site

# The self-contained benchmarks; the others take a result folder or a task (see their docstrings:
# coarse_from_standing, ipopt_split, option_sweep, solve_variant).
BENCH := skeleton runmad_model tasks moco_2d
bench: setup
	for b in $(BENCH); do $(VENV)/bin/python benchmarks/$$b.py || exit 1; done

clean:
	rm -rf $(VENV) results $(OUT) .pytest_cache .hypothesis
