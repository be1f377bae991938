# hybridloc — set-up, tests and the reproduction of the papers' tables.
# `make reproduce` and `make test` are all a fresh machine needs: both create .venv and install.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
# Exact versions of every dependency (pip constraints); `make lock` refreshes it.
CONSTRAINTS := constraints.txt
# The real data: $HYBRIDLOC_DATA if set, else ../shared/data next to the repository or the current directory
# (hybridloc_cli/paths.py); without it the reproduction falls back to the procedural city.
# Frames per scenario for `make reproduce`; `make reproduce-short` (CI) uses fewer.
FRAMES ?= 300
# Seeds of every drive and run (the tables give mean ± std over them); reproduce-short uses SHORT_SEEDS.
SEEDS  ?= 3
SHORT_SEEDS ?= 2
# Worker processes of the sweep's local Dask cluster (default: one per core).
WORKERS ?=
OUT    ?= results/paper

.PHONY: install test lint reproduce reproduce-short bench bench-logs lock clean

$(STAMP): pyproject.toml $(CONSTRAINTS)
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -c $(CONSTRAINTS) -e '.[dev]'
	@echo "compiling the interval Hough kernels (numba, once: about half a minute)"
	$(BIN)/python -c "from hybridloc_cli.methods.hybrid.hough import warm_up; warm_up()"
	touch $(STAMP)

install: $(STAMP)

test: $(STAMP)
	$(BIN)/python -m pytest -q -n 2

lint: $(STAMP)
	$(BIN)/ruff check hybridloc_cli tests

reproduce: $(STAMP)
	$(BIN)/hybridloc reproduce --out $(OUT) --frames $(FRAMES) --seeds $(SEEDS) $(if $(WORKERS),--workers $(WORKERS),)

reproduce-short: $(STAMP)
	$(BIN)/hybridloc reproduce --out $(OUT) --frames 20 --short --seeds $(SHORT_SEEDS) $(if $(WORKERS),--workers $(WORKERS),)

bench: $(STAMP)
	$(BIN)/hybridloc bench

# Re-resolve pyproject.toml's dependencies (newest allowed versions) in a throw-away venv and write them to
# $(CONSTRAINTS); then `make test` reinstalls .venv from it. pip / setuptools / wheel stay unpinned.
lock:
	@tmp=$$(mktemp -d) && trap 'rm -rf "$$tmp"' EXIT && \
	echo "resolving pyproject.toml in a throw-away venv ($$tmp) ..." && \
	$(PYTHON) -m venv "$$tmp/venv" && \
	"$$tmp/venv/bin/pip" install --quiet --upgrade pip && \
	"$$tmp/venv/bin/pip" install --quiet '.[dev]' && \
	{ sed -n '/^#/!q;p' $(CONSTRAINTS) 2>/dev/null; "$$tmp/venv/bin/pip" freeze --exclude hybridloc; } \
		> "$$tmp/constraints.txt" && \
	mv "$$tmp/constraints.txt" $(CONSTRAINTS) && \
	echo "wrote $(CONSTRAINTS) ($$(grep -vc '^#' $(CONSTRAINTS)) pins); now run: make test"

clean:
	rm -rf $(VENV) results/paper

# Re-measure the figures README.md and docs/*.md quote (benchmarks/check_docs.py; results/check_docs/*.json);
# fails when one no longer holds within its tolerance. Not part of `make test`; the short form is for CI.
.PHONY: check-docs check-docs-short
check-docs: $(STAMP)
	$(BIN)/python benchmarks/check_docs.py

check-docs-short: $(STAMP)
	$(BIN)/python benchmarks/check_docs.py --short

# AMCL (and more with METHODS=amcl,ekf) on every corrected laser log × seeds 0, 1, 2: results/indoor_logs.{json,md}
# and the table of docs/indoor.md (benchmarks/bench_logs.py; JOBS=2 runs two at a time, RESUME=1 keeps finished runs)
METHODS ?= amcl
JOBS    ?= 1
bench-logs: $(STAMP)
	$(BIN)/python benchmarks/bench_logs.py --seeds 0,1,2 --methods $(METHODS) --jobs $(JOBS) \
		--docs docs/indoor.md $(if $(RESUME),--resume,)
