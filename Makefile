# gkpca: the two set-up commands are `make demo` and `make test` (see README.md).
PY ?= python3
VENV := .venv
VPY := $(VENV)/bin/python
PIP := $(VENV)/bin/pip
STAMP := $(VENV)/.deps-stamp
export VIRTUAL_ENV := $(abspath $(VENV))

.PHONY: demo test test-rust test-python lint build bench clean

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(PIP) install --quiet --upgrade pip
	$(PIP) install --quiet "maturin>=1.14,<2" "numpy>=1.22" "pytest>=8" "hypothesis>=6.100" \
		"matplotlib>=3.6" "scikit-learn>=1.3" "scipy>=1.10" "ruff>=0.6" "mypy>=1.10"
	touch $(STAMP)

build: $(STAMP)
	$(VENV)/bin/maturin develop --release --quiet

demo: build
	mkdir -p out
	$(VPY) -m gkpca demo -o out/demo.gif $(ARGS)

test-rust:
	cargo test --workspace --release

test-python: build
	$(VPY) -m pytest -q

lint: $(STAMP)
	cargo fmt --all -- --check
	cargo clippy --workspace --all-targets --release -- -D warnings
	$(VENV)/bin/ruff check python tests bench
	$(VENV)/bin/ruff format --check python tests bench
	$(VPY) -m mypy.stubtest gkpca._core

test: build test-rust test-python lint

# BENCH_ARGS=--quick skips greedy selection at N = 1M.
bench: build
	$(VPY) bench/run.py $(BENCH_ARGS)
	$(VPY) bench/run.py --update-readme

clean:
	rm -rf $(VENV) target
