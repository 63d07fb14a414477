# make demo  -- install missing packages, configure, build, then run `m3vs demo`
# make test  -- install missing packages, configure, build, then run every test (ctest)
# make demo-real -- the same set-up, then `m3vs demo --real` (a real scan, the real model)
BUILD ?= build
JOBS ?= $(shell nproc)
CMAKE_ARGS ?=

.PHONY: all deps deps-test configure build test test-asan test-asan-core demo demo-real bench format \
  clean fuzz fuzz-configure fuzz-ci

all: build

deps:
	bash scripts/install-deps.sh

# The packages only the tests need as well (headless Chromium for the report-page check).
deps-test:
	bash scripts/install-deps.sh --tests

$(BUILD)/build.ninja:
	cmake -S . -B $(BUILD) -G Ninja -DCMAKE_BUILD_TYPE=Release $(CMAKE_ARGS)

configure: deps $(BUILD)/build.ninja

build: configure
	cmake --build $(BUILD) -j $(JOBS)

# deps-test first, then the build (not side by side: two apt-get runs would collide under -j).
test: deps-test
	$(MAKE) build
	cd $(BUILD) && ctest --output-on-failure -j $(JOBS) --timeout 1200

# The library and the tests under ASan + UBSan in build-asan (scripts/test-asan.sh; leaks fail).
# ASAN_TESTS="io_test util_test" limits it to those test binaries.
ASAN_TESTS ?=
test-asan: deps-test
	$(MAKE) deps
	bash scripts/test-asan.sh $(ASAN_TESTS)

# The demos build only the CLI (not the tests).
demo: configure
	cmake --build $(BUILD) -j $(JOBS) --target m3vs_cli
	$(BUILD)/m3vs demo

demo-real: configure
	cmake --build $(BUILD) -j $(JOBS) --target m3vs_cli
	$(BUILD)/m3vs demo --real

bench: build
	@echo "benchmarks: see BENCHMARKS.md for the commands"

format:
	bash scripts/format.sh

# libFuzzer harnesses of the parsers (fuzz/, docs/reliability.md), built with clang + ASan/UBSan
# into $(FUZZ_BUILD); `scripts/fuzz.sh SECONDS [HARNESS...]` runs them. fuzz-ci: 20 s each.
# The fuzz build has the gtest binaries too (only test-asan-core builds them).
FUZZ_BUILD ?= build-fuzz
FUZZ_SECONDS ?= 20

fuzz-configure:
	bash scripts/install-deps.sh --fuzz
	grep -qs '^M3VS_BUILD_TESTS:BOOL=ON' $(FUZZ_BUILD)/CMakeCache.txt || cmake -S . -B $(FUZZ_BUILD) \
	  -G Ninja -DCMAKE_C_COMPILER=clang -DCMAKE_CXX_COMPILER=clang++ -DM3VS_FUZZ=ON \
	  -DCMAKE_BUILD_TYPE=RelWithDebInfo -DM3VS_BUILD_TESTS=ON -DM3VS_BUILD_BENCH=OFF

fuzz: fuzz-configure
	nice -n 10 cmake --build $(FUZZ_BUILD) -j $(JOBS) --target m3vs_fuzz

# CI's check is reproducible: one fixed seed and at most FUZZ_RUNS executions per harness (a
# slower machine stops at FUZZ_SECONDS, on a prefix of the same sequence).
FUZZ_SEED ?= 1
FUZZ_RUNS ?= 20000
fuzz-ci: fuzz
	FUZZ_BUILD=$(FUZZ_BUILD) FUZZ_SEED=$(FUZZ_SEED) FUZZ_RUNS=$(FUZZ_RUNS) \
	  bash scripts/fuzz.sh $(FUZZ_SECONDS)

# The gtest binaries of the modules without LibTorch code (io, synth, fusion, eval), of util
# under them and of the model's LibTorch-free SIMD convolution kernels (model_kernels_test), with
# ASan + UBSan + leak checks, in the fuzz build: clang, sharing m3vs_pch and the
# libraries with the harnesses (docs/reliability.md, "Sanitizers"). CI runs this, not test-asan.
ASAN_CORE_TESTS ?= util_test io_test synth_test fusion_test eval_test model_kernels_test
test-asan-core: fuzz-configure
	ASAN_BUILD=$(FUZZ_BUILD) bash scripts/test-asan.sh $(ASAN_CORE_TESTS)

clean:
	rm -rf $(BUILD)
