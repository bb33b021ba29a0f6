# Everything a fresh machine needs: a local virtual environment, the package with its test
# extras, then the command.  `make demo` runs the main job, `make test` the whole test suite
# ruff (lint and format) and mypy on the package first.
VENV   ?= .venv
PYTHON ?= python3
OUT    ?= paper-results
STAMP  := $(VENV)/.installed
PY_DIRS := src plugins tests benchmarks examples

.PHONY: setup system-libs demo paper test bench clean

setup: $(STAMP)

# Optional, Debian/Ubuntu as root (or with password-less sudo): MUMPS 5.5.1 with SCOTCH on
# OpenBLAS, which IPOPT then uses instead of the wheel's MUMPS — about twice as fast per
# 50-interval iteration (docs/design-notes.md, "MUMPS").  Without it, or anywhere
# else, the wheel's MUMPS is used (OCPKIT_MUMPS=wheel forces that).
SYSTEM_LIBS := libmumps-seq-5.5 libopenblas0-pthread
system-libs:
	@if ! command -v apt-get >/dev/null; then echo "system-libs: no apt-get; IPOPT uses the wheel's MUMPS"; \
	elif dpkg -s $(SYSTEM_LIBS) >/dev/null 2>&1; then :; \
	else SUDO=; [ "$$(id -u)" = 0 ] || SUDO="sudo -n"; \
	  $$SUDO apt-get install -y -qq --no-install-recommends $(SYSTEM_LIBS) >/dev/null 2>&1 || \
	  { $$SUDO apt-get update -qq >/dev/null 2>&1 && $$SUDO apt-get install -y -qq --no-install-recommends $(SYSTEM_LIBS) >/dev/null 2>&1; } || \
	  echo "system-libs: could not install $(SYSTEM_LIBS); IPOPT uses the wheel's MUMPS"; fi

$(STAMP): pyproject.toml
	test -x $(VENV)/bin/python || $(PYTHON) -m venv $(VENV)
	$(VENV)/bin/python -m pip install --quiet --upgrade pip
	$(VENV)/bin/python -m pip install --quiet -e '.[test,plots,studies,docs]'
	touch $(STAMP)

# The main job: the paper's three tasks (standing ×50 → straight running → curved running).
demo: setup system-libs
	$(VENV)/bin/ocpkit paper --out $(OUT)

test: setup system-libs
	$(VENV)/bin/ruff check $(PY_DIRS)
	$(VENV)/bin/ruff format --check $(PY_DIRS)
	$(VENV)/bin/mypy
	$(VENV)/bin/python -m pytest -q
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build --strict --quiet --site-dir $(VENV)/site

# Every self-contained benchmark, then docs/benchmarks.md, docs/benchmarks.json and the README's
# figures written from what they measured (benchmarks/report.py; the benchmarks that start from a
# result folder are described there).  Add the stage table of a main-job run with
# `make bench BENCH_ARGS="--paper paper-results"`; only re-read it with
# `make bench BENCH_ARGS="--reuse --only --paper paper-results"`.
BENCH_ARGS ?=
bench: setup system-libs
	nice -n 10 $(VENV)/bin/python benchmarks/report.py $(BENCH_ARGS)

clean:
	rm -rf $(VENV) results $(OUT) .pytest_cache .hypothesis
