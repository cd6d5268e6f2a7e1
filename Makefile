# gkpca: the two set-up commands are `make demo` and `make test` (see README.md).
PY ?= python3
VENV := .venv
VPY := $(VENV)/bin/python
PIP := $(VENV)/bin/pip
STAMP := $(VENV)/.deps-stamp
export VIRTUAL_ENV := $(abspath $(VENV))

.PHONY: demo test test-rust test-python lint build bench clean fuzz

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(PIP) install --quiet --upgrade pip
	$(PIP) install --quiet "maturin>=1.14,<2" "numpy>=1.22" "pytest>=8" "hypothesis>=6.100" \
		"matplotlib>=3.6" "scikit-learn>=1.3" "ruff>=0.6" "mypy>=1.10"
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

# Fuzzing, outside `make test` (which replays a short fixed corpus): the engine's model-file and
# .npy readers (proptest, then a FUZZ_SECONDS campaign per reader), the BVH/ASF/AMC readers and
# gkpca.load (a FUZZ_SECONDS campaign per reader, then the hypothesis profile "fuzz" with
# FUZZ_EXAMPLES examples per reader). Each prints cases, valid results, clean errors, crashes
# and hangs. About 6 x FUZZ_SECONDS plus a few minutes.
FUZZ_SECONDS ?= 60
FUZZ_EXAMPLES ?= 3000
PROPTEST_CASES ?= 5000
fuzz: build
	PROPTEST_CASES=$(PROPTEST_CASES) cargo test --release -p gkpca --test fuzz_readers
	FUZZ_SECONDS=$(FUZZ_SECONDS) cargo test --release -p gkpca --test fuzz_readers -- \
		--ignored --nocapture campaign
	FUZZ_SECONDS=$(FUZZ_SECONDS) $(VPY) tests/fuzz_campaign.py
	GKPCA_FUZZ_PROFILE=fuzz FUZZ_EXAMPLES=$(FUZZ_EXAMPLES) $(VPY) -m pytest -q \
		tests/test_fuzz_readers.py

clean:
	rm -rf $(VENV) target
