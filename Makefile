# Two entry points: `make demo` (the main job) and `make test`. Both create .venv first.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint bench results clean

$(STAMP): pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -c constraints.txt -e '.[dev,onnx]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/mpr quickstart

test: $(STAMP)
	$(BIN)/python -m pytest -q

lint: $(STAMP)
	$(BIN)/ruff check .

bench: $(STAMP)
	$(BIN)/python benchmarks/polar_bev_projection.py

# Re-render every committed study under docs/results/<suite>/ from its results.csv, then copy
# the tables the README shows into it (scripts/embed_results.py). To publish a new study run:
#   mpr study SUITE --render-only --output studies/<name> --into docs/results/SUITE
RESULTS := $(patsubst docs/results/%/results.csv,%,$(wildcard docs/results/*/results.csv))
results: $(STAMP)
	for suite in $(RESULTS); do \
	  $(BIN)/mpr study $$suite --render-only --quiet --output docs/results/$$suite || exit 1; \
	done
	$(BIN)/python scripts/fusion_margin.py docs/results/study/results.csv \
	  --pair lrfusionpr=lidar_only,radar_only \
	  --pair lrfusionpr_db_turns=lidar_only_db_turns,radar_only_db_turns \
	  --output docs/results/study/fusion_margin.md
	# the study suite on the town of simworld seed 1 (docs/results/study/town1/README.md)
	$(BIN)/mpr study study --render-only --quiet --output docs/results/study/town1
	$(BIN)/python scripts/fusion_margin.py docs/results/study/town1/results.csv \
	  --pair lrfusionpr=lidar_only,radar_only \
	  --pair lrfusionpr_db_turns=lidar_only_db_turns,radar_only_db_turns \
	  --output docs/results/study/town1/fusion_margin.md
	$(BIN)/python scripts/embed_results.py README.md

clean:
	rm -rf $(VENV) build *.egg-info
