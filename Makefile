# make demo  -- install missing packages, configure, build, then run `m3vs demo`
# make test  -- install missing packages, configure, build, then run every test (ctest)
# make demo-real -- the same set-up, then `m3vs demo --real` (a real scan, the real model)
BUILD ?= build
JOBS ?= $(shell nproc)
CMAKE_ARGS ?=

.PHONY: all deps deps-test configure build test demo demo-real bench format clean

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

clean:
	rm -rf $(BUILD)
