# Two commands do all the set-up on a fresh machine: `make demo` and `make test`.
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
OUT     ?= out

.PHONY: demo test venv lint bench clean importers docs mutation

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[test,studies,docs,peers]"
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(BIN)/billiard-unfolding simulate --out $(OUT)/paper_example.csv --figure $(OUT)/paper_example.png
	$(BIN)/billiard-unfolding verify --json $(OUT)/claims.json
	$(BIN)/billiard-unfolding fmu build --out $(OUT)/fmu
	$(BIN)/billiard-unfolding sweep toolkit/billiard_unfolding/studies/example_sweep.toml --out $(OUT)/sweep
	$(BIN)/billiard-unfolding compare --out $(OUT)/compare    # the default set of docs/guide/studies.md
	$(BIN)/billiard-unfolding reproduce --out $(OUT)/paper

test: $(STAMP)
	@$(MAKE) --no-print-directory importers || echo "warning: 'make importers' failed; the importer tests will be skipped"
	$(BIN)/python -m pytest -q

lint: $(STAMP)
	$(BIN)/ruff check toolkit tests derivations paper_repro bench mutation docs

bench: $(STAMP)
	$(BIN)/python bench/bench_simulate.py
	$(BIN)/python bench/bench_hybrid_engine.py
	$(BIN)/python bench/bench_sweep.py
	$(BIN)/python bench/bench_exact_grids.py
	$(BIN)/python bench/bench_sampled.py
	$(BIN)/python bench/bench_peers.py

# Mutation testing of the numeric core with cosmic-ray (slow, not in CI; docs/guide/mutation.md):
# `make mutation` runs every module of mutation/modules.toml, `make mutation MODULE=exact` one
# (MODULE="table torus" several), and prints the score table; survivors: build/mutation/<module>/.
MODULE ?=
$(VENV)/.mutation: $(STAMP)
	$(BIN)/python -m pip install --quiet -e ".[mutation]"
	touch $@

mutation: $(VENV)/.mutation
	$(BIN)/python mutation/run.py $(MODULE)

# The documentation site (Sphinx) into docs/_build/html, warnings as errors; the example
# gallery is executed during the build (make docs SPHINXOPTS="-D plot_gallery=0" skips it).
SPHINXOPTS ?=
docs: $(STAMP)
	$(BIN)/python -m sphinx -W --keep-going -b html $(SPHINXOPTS) docs docs/_build/html
	@echo "open docs/_build/html/index.html"

clean:
	rm -rf $(OUT) build .pytest_cache docs/_build docs/generated docs/auto_examples docs/sg_execution_times.rst

# Other FMU importers, used by tests/test_fmu.py (idempotent; cached per user, outside the
# checkout, so that a fresh clone on the same machine reuses them: fmi-sim takes ~5 min to build)
TOOLS ?= $(HOME)/.cache/billiard-unfolding/tools
export BILLIARD_TOOLS := $(abspath $(TOOLS))
importers: $(TOOLS)/fmutool/.installed $(TOOLS)/fmi-sim/bin/fmi-sim $(TOOLS)/maestro/.installed

$(TOOLS)/fmutool/.installed:
	$(PY) -m venv $(TOOLS)/fmutool
	$(TOOLS)/fmutool/bin/python -m pip install --quiet "fmu-manipulation-toolbox==2.0"
	touch $@

$(TOOLS)/fmi-sim/bin/fmi-sim:
	dpkg -s libclang-dev >/dev/null 2>&1 || (apt-get update -qq && apt-get install -y -qq libclang-dev)
	cargo install --locked fmi-sim --root $(TOOLS)/fmi-sim

$(TOOLS)/maestro/.installed: tests/importers/maestro/pom.xml
	mkdir -p $(TOOLS)/maestro
	mvn -q -B -f tests/importers/maestro/pom.xml dependency:copy-dependencies -Dmdep.prependGroupId=true \
	    -DoutputDirectory=$(abspath $(TOOLS))/maestro/lib
	touch $@
