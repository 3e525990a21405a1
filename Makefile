# homdisc developer targets
PYTHON ?= python
HOMDISC ?= homdisc
PAPER_CONFIGS ?= $(basename $(notdir $(wildcard configs/paper_*.yaml)))
PAPER_OUT ?= out/paper

.PHONY: install test test-all lint bench bench-kstar paper docs-outputs clean

install:
	$(PYTHON) -m pip install -e ".[dev]"

test:
	$(PYTHON) -m pytest

# include the tests marked slow
test-all:
	$(PYTHON) -m pytest -m ""

lint:
	ruff check homdisc_cli tests benchmarks docs/regenerate.py

bench:
	$(PYTHON) benchmarks/bench.py
	$(PYTHON) benchmarks/bench_export.py

# the k > 1 proof's branch and bound on a paper_si_fxt sub-box, 1 and 2 workers, and the
# proven share of the whole domain in 8 000 boxes (about 5 minutes)
bench-kstar:
	$(PYTHON) benchmarks/kstar_subbox.py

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

# re-run every command of docs/tutorial.md and rewrite its quoted outputs from the real
# ones (about 6 minutes; lines it cannot match are listed for a hand edit); the slow test
# tests/test_tutorial.py fails when the tutorial and the real outputs differ
docs-outputs:
	$(PYTHON) docs/regenerate.py

clean:
	rm -rf out build dist *.egg-info .pytest_cache .ruff_cache
