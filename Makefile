# homdisc developer targets
PYTHON ?= python
PAPER_CONFIGS := paper_si_ft paper_si_fxt paper_remark_n2 paper_remark_n2_mu_half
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

# the paper's examples; certify / simulate are added here when those commands exist
paper:
	@set -e; for c in $(PAPER_CONFIGS); do \
	  echo "== $$c"; \
	  homdisc design configs/$$c.yaml -o $(PAPER_OUT)/$$c; \
	done

clean:
	rm -rf out build dist *.egg-info .pytest_cache .ruff_cache
