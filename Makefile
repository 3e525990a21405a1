# homdisc developer targets
PYTHON ?= python
HOMDISC ?= homdisc
PAPER_CONFIGS ?= $(basename $(notdir $(wildcard configs/paper_*.yaml)))
PAPER_OUT ?= out/paper

.PHONY: install test test-all lint bench paper clean

install:
	$(PYTHON) -m pip install -e ".[dev]"

test:
	$(PYTHON) -m pytest

# include the tests marked slow
test-all:
	$(PYTHON) -m pytest -m ""

lint:
	ruff check homdisc_cli tests

bench:
	$(PYTHON) benchmarks/bench.py
	$(PYTHON) benchmarks/bench_export.py

# the paper's examples (configs/paper_*.yaml): design, certify, simulate each into
# $(PAPER_OUT)/<config>/; stops at the first failing command (exit 1 = a certificate
# does not hold, 2 = bad input)
paper:
	@set -e; for c in $(PAPER_CONFIGS); do \
	  echo "== $$c"; \
	  $(HOMDISC) design configs/$$c.yaml -o $(PAPER_OUT)/$$c; \
	  $(HOMDISC) certify configs/$$c.yaml -o $(PAPER_OUT)/$$c --no-progress; \
	  $(HOMDISC) simulate configs/$$c.yaml -o $(PAPER_OUT)/$$c; \
	done

clean:
	rm -rf out build dist *.egg-info .pytest_cache .ruff_cache
