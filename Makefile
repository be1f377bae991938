# hybridloc — set-up, tests and the reproduction of the papers' tables.
# `make reproduce` and `make test` are all a fresh machine needs: both create .venv and install.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
# The real data: $HYBRIDLOC_DATA if set, else ../shared/data next to the repository (hybridloc_cli/paths.py);
# without it the reproduction falls back to the procedural city.
# Frames per scenario for `make reproduce`; `make reproduce-short` (CI) uses fewer.
FRAMES ?= 300
OUT    ?= results/paper

.PHONY: install test lint reproduce reproduce-short bench bench-logs clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev]'
	@echo "compiling the interval Hough kernels (numba, once: about half a minute)"
	$(BIN)/python -c "from hybridloc_cli.methods.hybrid.hough import warm_up; warm_up()"
	touch $(STAMP)

install: $(STAMP)

test: $(STAMP)
	$(BIN)/python -m pytest -q -n 2

lint: $(STAMP)
	$(BIN)/ruff check hybridloc_cli tests

reproduce: $(STAMP)
	$(BIN)/hybridloc reproduce --out $(OUT) --frames $(FRAMES)

reproduce-short: $(STAMP)
	$(BIN)/hybridloc reproduce --out $(OUT) --frames 20 --short

bench: $(STAMP)
	$(BIN)/hybridloc bench

clean:
	rm -rf $(VENV) results/paper

# AMCL (and more with METHODS=amcl,ekf) on every corrected laser log × seeds 0, 1, 2: results/indoor_logs.{json,md}
# and the table of docs/indoor.md (benchmarks/bench_logs.py; JOBS=2 runs two at a time, RESUME=1 keeps finished runs)
METHODS ?= amcl
JOBS    ?= 1
bench-logs: $(STAMP)
	$(BIN)/python benchmarks/bench_logs.py --seeds 0,1,2 --methods $(METHODS) --jobs $(JOBS) \
		--docs docs/indoor.md $(if $(RESUME),--resume,)
