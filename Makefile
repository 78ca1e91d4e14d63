# libcgp developer entry points. `make demo` and `make test` set up everything that is missing first.
SHELL := /bin/bash
.DEFAULT_GOAL := help

VENV      := .venv
PY        := $(VENV)/bin/python
BUILD     := build
ASAN      := build-asan
FUZZB     := build-fuzz
FUZZ_SECONDS ?= 20
PY_FUZZ_SECONDS ?= 45
PY_FUZZ_SEED ?= 1
BENCHB    := build-bench
RUNTIMEB  := build-runtime
STAMPS    := .stamps
JOBS      ?= 2
CMAKE_GEN := $(shell command -v ninja >/dev/null 2>&1 && echo "-G Ninja")

APT_PACKAGES := build-essential cmake ninja-build pkg-config libsuitesparse-dev libnlopt-dev \
                libopenblas-dev clang libomp-14-dev libclang-rt-14-dev \
                libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri chromium \
                libmetis-dev curl xz-utils
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)
# Every file the Python package is built from: a change makes `make setup` reinstall it.
PKG_SOURCES := $(shell find libcgp bindings python cmake -type f -not -path 'python/cgp/studio/static/*' 2>/dev/null) \
               CMakeLists.txt pyproject.toml
# The studio page: web/ bundled into python/cgp/studio/static/ (git-ignored), rebuilt when a source changed.
WEB_SOURCES := $(shell find web/src -type f 2>/dev/null) web/package.json web/package-lock.json web/build.mjs \
               bindings/wasm/cgp.mjs
WEB_OUT     := python/cgp/studio/static/app.js

.PHONY: blender-extension test-blender bench-blender
.PHONY: help setup demo studio wheel test test-c test-runtime test-asan test-fuzz test-fuzz-py fuzz test-embed test-python bench quality clean
.PHONY: bindings-native test-csharp test-wasm
.PHONY: quality-weights

help:
	@echo "make demo   set up everything missing, then run the main job on the built-in sample"
	@echo "make test   set up everything missing, then run every C test (also under ASan+UBSan) and Python test"
	@echo "make setup  the set-up step both run first (Debian packages, .venv/, build)"
	@echo "make test-runtime  the dependency-free engine runtime (libcgp_runtime): build, symbols, size, tests"
	@echo "make bench  run the benchmarks under bench/"
	@echo "make blender-extension  the Blender add-on zip (dist/cgp_blender-*.zip, bundles the cgp wheel)"
	@echo "make test-blender  the add-on's headless tests in .venv-blender (PyPI bpy 5.0.1, numpy<2)"
	@echo "make bench-blender  learn, apply and the live follow timed in Blender and in plain Python"
	@echo "make fuzz   a longer run of the C fuzzers and the Python file-corpus fuzzer (FUZZ_SECONDS, PY_FUZZ_SECONDS)"
	@echo "make quality  the evaluation against the paper's comparisons (bench/results/quality.md)"
	@echo "make quality-weights  only its weight-space part (issue 15), into the last run's quality.md"
	@echo "make studio   the browser editor on the built-in sample (SEQ=file for another sequence)"
	@echo "make studio the interactive editor in the browser (cgp studio; SEQ=file to open a sequence)"
	@echo "make wheel  the manylinux wheel into dist/ (bundles an LGPL-only CHOLMOD; see README, THIRD-PARTY.md)"

setup: $(STAMPS)/apt $(STAMPS)/apt-bindings $(STAMPS)/venv $(STAMPS)/install $(STAMPS)/web

# npm ci && npm run build in web/, when a source changed or the bundle is missing.
$(STAMPS)/web: $(WEB_SOURCES) $(if $(wildcard $(WEB_OUT)),,FORCE) | $(STAMPS)/apt
	@command -v npm >/dev/null 2>&1 || { $(SUDO) apt-get update -qq && \
	  DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq nodejs npm; }
	cd web && npm ci --no-audit --no-fund --loglevel=error && npm run build --silent
	@mkdir -p $(STAMPS) && touch $@

FORCE:

$(STAMPS)/apt: Makefile
	@missing=$$(for p in $(APT_PACKAGES); do dpkg -s $$p >/dev/null 2>&1 || echo $$p; done); \
	if [ -n "$$missing" ]; then \
	  echo "installing Debian packages:" $$missing; \
	  $(SUDO) apt-get update -qq && DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq $$missing; \
	fi
	@python3 -c "import venv, ensurepip" 2>/dev/null || { $(SUDO) apt-get update -qq && \
	  DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq python3-venv python3-dev; }
	@mkdir -p $(STAMPS) && touch $@

$(STAMPS)/venv: requirements-dev.txt $(STAMPS)/apt
	@[ -x $(PY) ] || python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -r requirements-dev.txt
	@touch $@

# Editable install that rebuilds the C extension on import when a source changed.
$(STAMPS)/install: $(STAMPS)/venv $(PKG_SOURCES)
	$(PY) -m pip install -q --no-build-isolation -e . -Ceditable.rebuild=true
	@touch $@

# The main job on the built-in sample: edit, learn, propagate, transfer; writes into demo-out/.
demo: setup
	$(VENV)/bin/cgp demo --out demo-out

studio: setup
	$(VENV)/bin/cgp studio $(SEQ)

# The manylinux wheel into dist/ (packaging/build_wheel.sh): CHOLMOD rebuilt without its GPL modules, scikit-build's
# build-dir and the downloaded source in CGP_WHEEL_CACHE (default ~/.cache/cgp-wheel), auditwheel repair.
wheel: setup
	JOBS=$(JOBS) packaging/build_wheel.sh $(CURDIR)/$(PY)

test-c: setup
	cmake -S . -B $(BUILD) $(CMAKE_GEN) -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCGP_BUILD_TESTS=ON -DCGP_WERROR=ON
	cmake --build $(BUILD) -j $(JOBS)
	ctest --test-dir $(BUILD) --output-on-failure -j $(JOBS)

# The engine runtime (libcgp_runtime) configured where no dependency can be found (CGP_RUNTIME_ONLY, every
# find_package disabled), built in its own directory; its tests: undefined symbols beyond libc/libm, the
# stripped size (<= 200 KB), exports against cgp_runtime.h, and a style and faces written by the full
# library (make_runtime_fixture, from test-c's build) applied bit for bit; then Python against the runtime
# loaded with ctypes, bit for bit.
test-runtime: test-c
	@mkdir -p $(RUNTIMEB)/fixture && $(BUILD)/tests/make_runtime_fixture $(CURDIR)/$(RUNTIMEB)/fixture
	cmake -S . -B $(RUNTIMEB) $(CMAKE_GEN) -DCMAKE_BUILD_TYPE=Release -DCGP_RUNTIME_ONLY=ON -DCGP_BUILD_TESTS=ON \
	  -DCGP_WERROR=ON -DCGP_RUNTIME_FIXTURE=$(CURDIR)/$(RUNTIMEB)/fixture --no-warn-unused-cli \
	  -DCMAKE_DISABLE_FIND_PACKAGE_LAPACK=ON -DCMAKE_DISABLE_FIND_PACKAGE_BLAS=ON \
	  -DCMAKE_DISABLE_FIND_PACKAGE_NLopt=ON -DCMAKE_DISABLE_FIND_PACKAGE_CHOLMOD=ON \
	  -DCMAKE_DISABLE_FIND_PACKAGE_OpenMP=ON
	cmake --build $(RUNTIMEB) -j $(JOBS)
	ctest --test-dir $(RUNTIMEB) --output-on-failure -V | grep -E '^[0-9]+: [^ET]|tests passed|FAIL'; \
	  test $${PIPESTATUS[0]} -eq 0
	CGP_RUNTIME_LIB=$(CURDIR)/$(RUNTIMEB)/libcgp/libcgp_runtime.so $(PY) -m pytest tests/python/test_runtime_ctypes.py -q

test-asan: setup
	cmake -S . -B $(ASAN) $(CMAKE_GEN) -DCMAKE_BUILD_TYPE=Debug -DCGP_BUILD_TESTS=ON -DCGP_SANITIZE=ON
	cmake --build $(ASAN) -j $(JOBS)
	ASAN_OPTIONS=detect_leaks=1:abort_on_error=0 UBSAN_OPTIONS=print_stacktrace=1 \
	  ctest --test-dir $(ASAN) --output-on-failure -j $(JOBS)

# The C example of examples/embed, built by CMake against the installed library through find_package(cgp).
test-embed: test-c
	cmake --install $(BUILD) --prefix $(BUILD)/install >/dev/null
	cmake -S examples/embed -B $(BUILD)/embed $(CMAKE_GEN) -DCMAKE_BUILD_TYPE=Release -DCMAKE_PREFIX_PATH=$(CURDIR)/$(BUILD)/install
	cmake --build $(BUILD)/embed
	$(BUILD)/embed/embed_example
	CGP_EMBED_EXAMPLE=$(CURDIR)/$(BUILD)/embed/embed_example $(PY) -m pytest tests/python/test_embed.py -q

# Every libFuzzer target for a fixed time from a seed corpus made by the library's own writers.
test-fuzz: setup
	CC=clang cmake -S . -B $(FUZZB) $(CMAKE_GEN) -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCGP_BUILD_TESTS=OFF -DCGP_BUILD_FUZZ=ON
	cmake --build $(FUZZB) -j $(JOBS)
	@set -e; rm -rf $(FUZZB)/corpus && mkdir -p $(FUZZB)/corpus && $(FUZZB)/tests/fuzz/fuzz_seeds $(FUZZB)/corpus; \
	for f in $(FUZZB)/tests/fuzz/fuzz_*; do \
	  case "$$f" in *fuzz_seeds|*.corpus) continue;; esac; [ -f "$$f" ] && [ -x "$$f" ] || continue; \
	  mkdir -p "$$f.corpus" && cp $(FUZZB)/corpus/* "$$f.corpus/"; \
	  echo "== $$f for $(FUZZ_SECONDS) s"; \
	  ASAN_OPTIONS=detect_leaks=1 "$$f" -max_total_time=$(FUZZ_SECONDS) -seed=1 -print_final_stats=1 \
	    -artifact_prefix=$(FUZZB)/ "$$f.corpus" 2>&1 | grep -E "^(stat::number_of_executed_runs|Done|==[0-9]+==ERROR|SUMMARY)" ; \
	  test $${PIPESTATUS[0]} -eq 0; \
	done

test-python: setup
	$(PY) -m pytest tests/python -q

# Mutations of valid files of every format through every cgp.load_* and the CLI, in a child process with a
# memory and time limit (tests/fuzz/py_corpus.py); fails on a crash, a hang or a non-cgp traceback.
test-fuzz-py: setup
	$(PY) tests/fuzz/py_corpus.py --seconds $(PY_FUZZ_SECONDS) --seed $(PY_FUZZ_SEED) --out $(FUZZB)/py-corpus

# The deeper run: each libFuzzer target for 5 minutes, the Python corpus for 10 (PY_FUZZ_SEED=N for another
# sequence of mutations).
fuzz: setup
	$(MAKE) test-fuzz FUZZ_SECONDS=$(if $(filter command line,$(origin FUZZ_SECONDS)),$(FUZZ_SECONDS),300)
	$(MAKE) test-fuzz-py PY_FUZZ_SECONDS=$(if $(filter command line,$(origin PY_FUZZ_SECONDS)),$(PY_FUZZ_SECONDS),600)

# ---- C# (Mono) and WebAssembly wrappers of the engine runtime (bindings/csharp, bindings/wasm; issue 17) ----
# Their toolchains, without recommends: Mono's compiler and runtime; clang 14's wasm32-wasi target (wasi-libc,
# lld, compiler-rt builtins) instead of emscripten (~805 MB with its own LLVM).
BINDINGS_APT := mono-mcs mono-runtime wasi-libc lld-14 libclang-rt-14-dev-wasm32
CSB  := build-csharp
WASMB := build-wasm

$(STAMPS)/apt-bindings: Makefile | $(STAMPS)/apt
	@missing=$$(for p in $(BINDINGS_APT); do dpkg -s $$p >/dev/null 2>&1 || echo $$p; done); \
	if [ -n "$$missing" ]; then \
	  echo "installing Debian packages:" $$missing; \
	  $(SUDO) apt-get update -qq && DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq --no-install-recommends $$missing; \
	fi
	@mkdir -p $(STAMPS) && touch $@

# bindings-native: the engine runtime alone (CGP_RUNTIME_ONLY) as a shared object (libcgp_runtime.so: what
# Unity's Assets/Plugins/ holds). test-csharp: Cgp.dll, the test driver and the struct-layout probe;
# tests/python/test_csharp.py runs the driver against Python's results (styles and faces saved from Python).
bindings-native: setup
	cmake -S . -B $(CSB) $(CMAKE_GEN) -DCMAKE_BUILD_TYPE=Release -DCGP_RUNTIME_ONLY=ON -DCGP_BUILD_TESTS=OFF -DCGP_INSTALL=OFF
	cmake --build $(CSB) -j $(JOBS) --target cgp_runtime_shared
	cp -P $(CSB)/libcgp/libcgp_runtime.so* $(CSB)/

test-csharp: bindings-native
	mcs -nologo -warnaserror -optimize+ -target:library -out:$(CSB)/Cgp.dll bindings/csharp/*.cs
	mcs -nologo -warnaserror -r:$(CSB)/Cgp.dll -out:$(CSB)/CgpTest.exe tests/csharp/CgpTest.cs
	cc -std=c11 -Wall -Werror -Ilibcgp/include -I$(CSB)/include \
	  tests/csharp/abi_probe.c -o $(CSB)/abi_probe && $(CSB)/abi_probe > $(CSB)/abi.txt
	CGP_CSHARP_DIR=$(CURDIR)/$(CSB) $(PY) -m pytest tests/python/test_csharp.py -q

# The runtime for wasm32-wasi (cmake/wasm32-wasi.cmake): build-wasm/cgp_runtime.wasm, its size, and
# tests/python/test_wasm.py running bindings/wasm/cgp.mjs under node against Python's results.
test-wasm: setup
	cmake -S . -B $(WASMB) $(CMAKE_GEN) -DCMAKE_BUILD_TYPE=Release -DCMAKE_TOOLCHAIN_FILE=cmake/wasm32-wasi.cmake \
	  -DCGP_RUNTIME_ONLY=ON -DCGP_BUILD_WASM=ON -DCGP_BUILD_TESTS=OFF -DCGP_INSTALL=OFF
	cmake --build $(WASMB) -j $(JOBS) --target cgp_runtime_wasm
	@echo "$(WASMB)/cgp_runtime.wasm: $$(stat -c %s $(WASMB)/cgp_runtime.wasm) bytes (at most 300 KB = 307200)"
	mkdir -p python/cgp/studio/static && cp $(WASMB)/cgp_runtime.wasm python/cgp/studio/static/  # the studio's "Preview here"
	CGP_WASM_MODULE=$(CURDIR)/$(WASMB)/cgp_runtime.wasm $(PY) -m pytest tests/python/test_wasm.py -q

# test-wasm before test-python: it puts the module into the studio's static files (the page's preview, the wheel)
test: test-c test-runtime test-asan test-fuzz test-fuzz-py test-embed test-csharp test-wasm test-python test-blender

bench: setup
	cmake -S . -B $(BENCHB) $(CMAKE_GEN) -DCMAKE_BUILD_TYPE=Release -DCGP_BUILD_TESTS=OFF -DCGP_BUILD_BENCH=ON
	cmake --build $(BENCHB) -j $(JOBS)
	@set -e; for b in $(BENCHB)/bench/bench_*; do [ -x "$$b" ] && { echo "== $$b"; "$$b"; }; done; \
	for s in bench/bench_*.py; do [ -f "$$s" ] && { echo "== $$s"; $(PY) "$$s"; }; done; true

# Quality against the paper's comparisons on the real faces of ../shared/data (issue 8): bench/results/quality.md
quality: setup
	$(PY) -m bench.quality

# Only the weight-space experiment of `make quality` (issue 15), into the last run's quality.json / quality.md
quality-weights: setup
	$(PY) -m bench.quality --weight-space

# ---- Blender extension (issue 20): the add-on in blender/cgp_blender/, tested headless with PyPI's bpy ----
# .venv-blender holds bpy 5.0.1 (CPython 3.11, pins numpy<2) and the cgp wheel the extension bundles.
BLENDER_VENV := .venv-blender
BLENDER_PY   := $(BLENDER_VENV)/bin/python
BLENDER_BPY  ?= bpy==5.0.1
CGP_VERSION  := $(shell grep -o 'project.cgp VERSION [0-9.]*' CMakeLists.txt | awk '{print $$3}')
BLENDER_ZIP  := dist/cgp_blender-$(CGP_VERSION).zip

# bpy is 374 MB: pip's cache keeps it. A machine where it cannot be installed gets a stamp saying why, and
# test-blender skips with that message.
$(STAMPS)/blender-venv: | $(STAMPS)/apt
	@[ -x $(BLENDER_PY) ] || python3 -m venv $(BLENDER_VENV)
	$(BLENDER_PY) -m pip install -q --upgrade pip
	@rm -f $(STAMPS)/blender-no-bpy; mkdir -p $(STAMPS)
	@$(BLENDER_PY) -m pip install -q "$(BLENDER_BPY)" "numpy<2" "pytest>=7" 2>$(STAMPS)/blender-pip.log || \
	  { echo "bpy could not be installed ($(BLENDER_BPY), see $(STAMPS)/blender-pip.log)" > $(STAMPS)/blender-no-bpy; \
	    $(BLENDER_PY) -m pip install -q "numpy<2" "pytest>=7"; }
	@touch $@

# The manylinux wheel of `make wheel` (dist/), installed into .venv-blender: the cgp the tests import is the one
# the zip bundles. The zip also bundles ezc3d's wheel (MIT; cgp reads C3D takes with it), from PyPI.
BLENDER_EXTRA_WHEELS := ezc3d==1.7.2
$(STAMPS)/blender-extra-wheels: Makefile $(STAMPS)/blender-venv
	@rm -rf dist/blender-extra
	$(BLENDER_PY) -m pip download -q --no-deps --only-binary=:all: -d dist/blender-extra $(BLENDER_EXTRA_WHEELS)
	$(BLENDER_PY) -m pip install -q --no-deps dist/blender-extra/*.whl
	@touch $@

$(STAMPS)/blender-wheel: $(PKG_SOURCES) $(STAMPS)/blender-venv
	$(MAKE) wheel
	$(BLENDER_PY) -m pip install -q --no-deps --force-reinstall "$$(ls -t dist/cgp-$(CGP_VERSION)-*manylinux*.whl | head -1)"
	@touch $@

blender-extension: $(BLENDER_ZIP)

$(BLENDER_ZIP): $(STAMPS)/blender-wheel $(STAMPS)/blender-extra-wheels $(shell find blender -type f -not -name '*.pyc' 2>/dev/null)
	$(BLENDER_PY) blender/build_extension.py $@ "$$(ls -t dist/cgp-$(CGP_VERSION)-*manylinux*.whl | head -1)" \
	  dist/blender-extra/*.whl

test-blender: $(BLENDER_ZIP)
	@if [ -f $(STAMPS)/blender-no-bpy ]; then echo "SKIPPED test-blender: $$(cat $(STAMPS)/blender-no-bpy)"; \
	else CGP_BLENDER_ZIP=$(CURDIR)/$(BLENDER_ZIP) $(BLENDER_PY) -m pytest tests/blender -q; fi

# Learn, apply on 500 frames and the live follow, timed in Blender and in plain Python in the same run.
bench-blender: $(BLENDER_ZIP)
	CGP_BLENDER_ZIP=$(CURDIR)/$(BLENDER_ZIP) $(BLENDER_PY) bench/blender/bench_blender.py

clean:
	rm -rf $(BUILD) $(ASAN) $(FUZZB) $(BENCHB) $(RUNTIMEB) build-py $(STAMPS) dist
