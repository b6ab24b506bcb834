# Two commands: `make demo` and `make test`. Both set everything up from scratch.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
PLUGIN_DIRS := $(patsubst %/pyproject.toml,%,$(wildcard plugins/*/pyproject.toml))
TEMPLATE    := examples/plugin-template
TEMPLATE_STAMP := $(VENV)/.template-installed

.PHONY: setup browser demo test benchmarks clean

$(STAMP): pyproject.toml $(addsuffix /pyproject.toml,$(PLUGIN_DIRS))
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[test,dask]' $(foreach d,$(PLUGIN_DIRS),-e ./$(d))
	touch $@

setup: $(STAMP)

# The example third-party plugin (states plugin `kmeans`) is installed for the tests only.
$(TEMPLATE_STAMP): $(STAMP) $(TEMPLATE)/pyproject.toml
	$(BIN)/python -m pip install -q -e ./$(TEMPLATE)
	touch $@

# Debian's Chromium for the browser tests (never a browser download).
browser:
	@command -v chromium >/dev/null 2>&1 || { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium; }

demo: setup
	@mkdir -p out
	@test -d out/sample || cp -r recordings/sample out/sample
	$(BIN)/h4lo check out/sample
	$(BIN)/h4lo poses out/sample
	$(BIN)/h4lo frame out/sample --checkpoints --reference "simulated building"
	$(BIN)/h4lo run out/sample --report out/report.html
	@echo "The report of the sample recording is at $(abspath out/report.html)"

test: setup $(TEMPLATE_STAMP) browser
	$(BIN)/python -m pytest -q -p no:cacheprovider tests $(addsuffix /tests,$(PLUGIN_DIRS)) $(TEMPLATE)/tests

clean:
	rm -rf out $(VENV)
