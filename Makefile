# stopgo: build, test, lint, demo and benchmarks.
# `make demo` and `make test` work from a fresh clone; setup is pulled in by both.

SHELL := /bin/bash
CARGO ?= cargo
BIN := target/release/stopgo
DEBS := libproj-dev libgdal-dev pkg-config clang gdal-bin proj-bin
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)
SAMPLES := $(notdir $(wildcard sample-data/*/survey.mcap))

.PHONY: setup setup-deps build test lint demo bench man clean

## Install the Debian packages stopgo links against (when missing), then build.
setup: setup-deps build

setup-deps:
	@missing=$$(for p in $(DEBS); do dpkg-query -W -f='$${Status}\n' $$p 2>/dev/null | grep -q 'install ok installed' || echo $$p; done); \
	if [ -n "$$missing" ]; then \
	  echo "installing: $$missing"; \
	  $(SUDO) apt-get update -qq && $(SUDO) DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing; \
	fi

build: setup-deps
	$(CARGO) build --release

$(BIN): build

test: setup-deps
	$(CARGO) test --release --all-targets
	$(CARGO) test --release --doc

lint: setup-deps
	$(CARGO) fmt --check
	$(CARGO) clippy --release --all-targets -- -D warnings

bench: build
	$(CARGO) bench --bench bench

man: build
	$(BIN) man target/man
	@echo "man pages in target/man"

clean:
	rm -rf out

# ---- demo: one pattern rule per stage, so `make -j2 demo` redoes only what changed ----

DEMO_SURVEYS := $(patsubst sample-data/%/,%,$(dir $(wildcard sample-data/*/survey.mcap)))

demo: build $(foreach s,$(DEMO_SURVEYS),out/$(s)/info.txt)
	@for s in $(DEMO_SURVEYS); do echo "== out/$$s"; ls -1 out/$$s; cat out/$$s/info.txt; done

out/%/info.txt: sample-data/%/survey.mcap $(BIN)
	@mkdir -p $(@D)
	$(BIN) info $< > $@
