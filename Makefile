# spheremap: two commands do everything on a fresh machine — `make report` and `make test`.
# Each sets itself up (a .venv with every Python dependency and the package built in release).

VENV    := .venv
PY      := $(VENV)/bin/python
DEPS    := $(VENV)/.deps-stamp
OUT     ?= report
export VIRTUAL_ENV := $(abspath $(VENV))

.PHONY: help setup gl-system build test test-rust test-python test-fast explore lint fmt report references bench fuzz wheel clean

help: ## This list.
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | sed 's/:.*## /\t/' | expand -t 14

$(DEPS): requirements-dev.txt
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -r requirements-dev.txt
	touch $@

setup: $(DEPS) build gl-system ## Create .venv, install dependencies, build the package (idempotent).
	@$(PY) -c "from spheremap.mitsuba.variant import choose_variant; print('mitsuba variant:', choose_variant())" \
		|| echo "warning: Mitsuba is not usable here; the Rust-only parts still work" >&2
	@$(PY) -c "from spheremap.gl import gl_info; print('GL reference:', gl_info()['renderer'])" \
		|| echo "warning: the GL reference renderer is not usable here (see above); the rest works" >&2

# The GL reference renderer's system libraries: libglvnd's EGL, Mesa's EGL vendor library and
# its software rasteriser llvmpipe (Debian/Ubuntu names). Installed when missing and run as
# root (CI, a container); otherwise the line to run is printed.
APT_GL := libegl1 libegl-mesa0 libgl1-mesa-dri
gl-system: ## Mesa's EGL and llvmpipe for the GL reference renderer (apt-get as root, else the line).
	@command -v dpkg-query >/dev/null || exit 0; \
	missing=$$(for p in $(APT_GL); do dpkg-query -W -f='$${Status}' $$p 2>/dev/null \
		| grep -q "install ok installed" || echo $$p; done); \
	if [ -n "$$missing" ]; then \
		if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
			apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing; \
		else \
			echo "warning: the GL reference renderer needs: sudo apt-get install" $$missing >&2; \
		fi; \
	fi

build: $(DEPS) ## Build the Rust core into .venv (release; incremental).
	$(VENV)/bin/maturin develop --release -q

test: setup test-rust test-python ## Everything: Rust and Python tests, slow ones included (what CI runs).

test-rust:
	cargo test --release -q

test-python: setup
	$(PY) -m pytest -q

test-fast: setup ## The quick subset for development (the slow tests deselected).
	$(PY) -m pytest -q -m "not slow"

explore: setup ## Property tests with fresh random cases, 10-100x more of them (minutes).
	PROPTEST_CASES=1000000 cargo test --release -q --lib proptests
	HYPOTHESIS_PROFILE=explore $(PY) -m pytest -q tests/test_properties.py

lint: $(DEPS) build ## cargo fmt/clippy, ruff, the package's layers, its types and the core's stub.
	cargo fmt --check
	cargo clippy --all-targets --features python -- -D warnings
	$(VENV)/bin/ruff check python tests benchmarks
	$(VENV)/bin/ruff format --check python tests benchmarks
	cd python && ../$(VENV)/bin/lint-imports --config ../pyproject.toml
	$(VENV)/bin/mypy
	$(PY) -m mypy.stubtest spheremap._core

fmt: $(DEPS) ## Format Rust and Python sources.
	cargo fmt
	$(VENV)/bin/ruff format python tests benchmarks
	$(VENV)/bin/ruff check --fix python tests benchmarks

report: setup ## The main job: sweep the embedded default scene and write $(OUT)/index.html.
	$(PY) -m spheremap report --out $(OUT)

references: setup ## Regenerate the stale or missing Mitsuba references (references/*.exr).
	$(PY) -m spheremap references

# Every section of BENCHMARKS.md, one after another on this machine and this commit (each
# section names both): commit first, and run it on a quiet machine (the load is recorded).
bench: setup ## Every BENCHMARKS.md section: criterion kernels, speed ratios, renders, convergence, GL, glossy.
	$(PY) benchmarks/criterion_table.py --out BENCHMARKS.md
	$(PY) benchmarks/speed.py --out BENCHMARKS.md
	$(PY) benchmarks/render_speed.py --repeats 9 --out BENCHMARKS.md
	$(PY) benchmarks/equal_error.py --out BENCHMARKS.md
	$(PY) benchmarks/render_meshes.py --out BENCHMARKS.md
	$(PY) benchmarks/vertex_error.py --out BENCHMARKS.md
	$(PY) benchmarks/stability.py --out BENCHMARKS.md
	$(PY) benchmarks/convergence.py --out BENCHMARKS.md
	$(PY) benchmarks/gl_conformance.py --out BENCHMARKS.md
	$(PY) benchmarks/glossy.py --frames 128,512 --repeats 5 --out BENCHMARKS.md

wheel: $(DEPS) ## The wheel a user installs (target/wheels/).
	$(VENV)/bin/maturin build --release -q -o target/wheels

clean: ## Remove build outputs and the report (keeps .venv).
	cargo clean
	rm -rf $(OUT) python/spheremap/*.so

FUZZ_SECONDS ?= 60
#: One target per parser of the core (fuzz/fuzz_targets/), each with its committed seeds in
#: fuzz/corpus/<target>/; new inputs a run finds go to fuzz/work/<target>/ (ignored).
FUZZ_TARGETS := read_exr read_hdr read_png read_obj read_ply
fuzz: ## Bounded fuzz runs of every file parser (EXR, HDR, PNG, OBJ, PLY), FUZZ_SECONDS each.
	@command -v cargo-fuzz >/dev/null || cargo install cargo-fuzz --locked
	@# cargo-fuzz needs nightly's -Z flags: the nightly toolchain when one is installed, else
	@# the stable one with RUSTC_BOOTSTRAP=1 (no toolchain is ever downloaded here).
	@if rustup toolchain list 2>/dev/null | grep -q '^nightly'; then tc=+nightly; \
	else tc=; export RUSTC_BOOTSTRAP=1; echo "fuzz: no nightly toolchain; stable with RUSTC_BOOTSTRAP=1"; fi; \
	cd fuzz && for t in $(FUZZ_TARGETS); do \
		mkdir -p work/$$t && echo "fuzz: $$t for $(FUZZ_SECONDS) s" && \
		cargo $$tc fuzz run $$t work/$$t corpus/$$t -- -max_total_time=$(FUZZ_SECONDS) \
			-rss_limit_mb=8192 -malloc_limit_mb=8192 -timeout=10 -print_final_stats=1 \
			|| exit 1; \
	done
