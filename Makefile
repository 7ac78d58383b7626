# Two commands for a new user:  `make demo` (set up, then run the pipeline on a bundled example)
# and `make test` (set up, then run the test suite). Everything else is a helper of those two.
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
OUT ?= out/demo

.PHONY: setup demo test models bench openapi clean serve

$(BIN)/treeskel: pyproject.toml scripts/setup.sh
	PY=$(PY) VENV=$(VENV) bash scripts/setup.sh
	touch $@

setup: $(BIN)/treeskel

models: setup
	$(BIN)/treeskel train --if-missing

EXAMPLE := examples/orchard-tree

demo: models
	$(BIN)/treeskel info $(EXAMPLE).laz
	$(BIN)/treeskel process $(EXAMPLE).laz -o $(OUT)
	$(BIN)/treeskel evaluate $(OUT)/graph.json $(EXAMPLE).truth/reference_graph.json \
		--labels $(OUT)/labels.npy --truth-labels $(EXAMPLE).truth/labels.npz \
		--skeleton-reference $(EXAMPLE).truth/skeleton.json

# One test process per core (at most 4): the worker and service tests spend most of their time waiting.
test: models
	$(BIN)/python -m pytest -q -n auto --maxprocesses 4

openapi: setup
	$(BIN)/python -m service.openapi_export openapi/openapi.json

serve: models
	bash scripts/serve-local.sh

clean:
	rm -rf $(VENV) out .pytest_cache .hypothesis
