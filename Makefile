# Two entry points for a fresh machine with only Python:
#   make run   -- set up .venv and run the main job: the paper reproduction (resumable)
#   make test  -- set up .venv (with dev tools) and run the test suite
#   make quick -- the reproduction at reduced sizes (a few minutes)
#   make docs  -- the documentation site into site/ (strict)
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp
BENCH_STAMP := $(VENV)/.bench-stamp
OUT ?= results

.PHONY: run quick demo test test-cpus test-slow bench docs lint clean

$(STAMP): pyproject.toml constraints.txt
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	# torch is pinned by constraints.txt, not by the library: 2.13.0's CPU build installs from
	# this machine's disk (a looser requirement would pull a multi-GB CUDA build).
	$(BIN)/python -m pip install --quiet -c constraints.txt torch
	$(BIN)/python -m pip install --quiet -c constraints.txt -e ".[dev]"
	touch $(STAMP)

# units of work run in parallel processes, one per CPU this process may use, each with its
# share of the threads (ionocraft reproduce --executor processes)
run: $(STAMP)
	$(BIN)/ionocraft reproduce --executor processes --out $(OUT)

quick: $(STAMP)
	$(BIN)/ionocraft reproduce --quick --executor processes --out $(OUT)/quick

demo: $(STAMP)
	$(BIN)/ionocraft demo --out $(OUT)/demo

test: $(STAMP)
	$(BIN)/python -m pytest -n 2

# the bit-level claims (tests marked kernel_paths) under every CPU kernel path this host has:
# ATEN_CPU_CAPABILITY default / avx2 / avx512, 1 and 2 threads, MKL held to AVX2
test-cpus: $(STAMP)
	$(BIN)/python tests/cpu_matrix.py

test-slow: $(STAMP)
	$(BIN)/python -m pytest -n 2 -m slow

# the bench extra (pytorch_mppi), so the comparison against it is never skipped
# (without a package registry the benchmarks still run, and say the comparison was skipped)
$(BENCH_STAMP): $(STAMP)
	$(BIN)/python -m pip install --quiet -c constraints.txt -e ".[dev,bench]" \
		&& touch $(BENCH_STAMP) \
		|| echo "note: the bench extra (pytorch_mppi) did not install; its comparison is skipped"

bench: $(BENCH_STAMP)
	$(BIN)/ionocraft bench

# the documentation site (mkdocs-material), strict: a broken link or anchor, or a page left out
# of the navigation, is an error
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/python -m mypy

clean:
	rm -rf $(VENV) build site *.egg-info src/*.egg-info
