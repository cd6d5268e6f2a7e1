# gkpca: the two set-up commands are `make demo` and `make test` (see README.md).
PY ?= python3
VENV := .venv
VPY := $(VENV)/bin/python
PIP := $(VENV)/bin/pip
STAMP := $(VENV)/.deps-stamp
export VIRTUAL_ENV := $(abspath $(VENV))

.PHONY: demo test test-rust test-python lint build bench clean wheel docs tools fuzz

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(PIP) install --quiet --upgrade pip
	$(PIP) install --quiet "maturin>=1.14,<2" "numpy>=1.22" "pytest>=8" "hypothesis>=6.100" \
		"matplotlib>=3.6" "scikit-learn>=1.3" "scipy>=1.10" "ruff>=0.6" "mypy>=1.10" \
		"dask[distributed]>=2023.1"
	touch $(STAMP)

# Release-tooling for `make wheel` and `make docs` (and their tests): zig as the linker of a
# manylinux2014 (glibc 2.17) wheel, auditwheel to check it, pdoc for the API reference,
# pandas for the set_output tests.
TOOLS := $(VENV)/.tools-stamp
$(TOOLS): $(STAMP)
	$(PIP) install --quiet "ziglang>=0.13" "auditwheel>=6" "pdoc>=15" "pandas>=2"
	touch $(TOOLS)

tools: $(TOOLS)

build: $(STAMP)
	$(VENV)/bin/maturin develop --release --quiet

demo: build
	mkdir -p out
	$(VPY) -m gkpca demo -o out/demo.gif $(ARGS)

test-rust:
	cargo test --workspace --release

test-python: build $(TOOLS)
	$(VPY) -m pytest -q

lint: $(STAMP)
	cargo fmt --all -- --check
	cargo clippy --workspace --all-targets --release -- -D warnings
	$(VENV)/bin/ruff check python tests bench
	$(VENV)/bin/ruff format --check python tests bench
	$(VPY) -m mypy.stubtest gkpca._core
	$(VPY) tools/module_graph.py

test: build test-rust test-python lint

# BENCH_ARGS=--quick skips greedy selection at N = 1M.
bench: build
	$(VPY) bench/run.py $(BENCH_ARGS)
	$(VPY) bench/run.py --update-readme

# The release wheel: abi3, manylinux_2_17 (glibc >= 2.17) through zig, stripped.
WHEEL_DIR ?= dist
wheel: $(TOOLS)
	PATH="$(abspath $(VENV))/bin:$$PATH" $(VENV)/bin/maturin build --release --zig --compatibility manylinux2014 --strip --quiet -o $(WHEEL_DIR)

# API reference from the docstrings (pdoc, numpy docstrings; see docs/api.md) into out/api.
DOCS_DIR ?= out/api
docs: build $(TOOLS)
	$(VPY) docs/build_api.py -o $(DOCS_DIR)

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
