# stopgo: build, test, lint, demo and benchmarks.
# `make demo` and `make test` work from a fresh clone; setup is pulled in by both.

SHELL := /bin/bash
CARGO ?= cargo
BIN := target/release/stopgo
DEBS := libproj-dev libgdal-dev pkg-config clang gdal-bin proj-bin python3-venv
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)

.PHONY: setup setup-deps build test lint demo bench man clean sample-data arm-study

## Install the Debian packages stopgo links against (when missing), then build.
setup: setup-deps build

setup-deps:
	@missing=$$(for p in $(DEBS); do dpkg-query -W -f='$${Status}\n' $$p 2>/dev/null | grep -q 'install ok installed' || echo $$p; done); \
	if [ -n "$$missing" ]; then \
	  echo "installing: $$missing"; \
	  $(SUDO) apt-get update -qq && $(SUDO) DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing; \
	fi

SOURCES := $(shell find src schemas -type f) Cargo.toml Cargo.lock

# The binary is a real file target, so the demo's stage rules rerun only when it changed.
$(BIN): $(SOURCES) | setup-deps
	$(CARGO) build --release
	@touch $@

build: $(BIN)

# ezdxf (PyPI) audits the DXF exports in the tests.
target/venv/bin/ezdxf: | setup-deps
	python3 -m venv target/venv && target/venv/bin/pip install -q ezdxf

test: setup-deps target/venv/bin/ezdxf
	$(CARGO) test --all-targets
	$(CARGO) test --doc

lint: setup-deps
	$(CARGO) fmt --check
	$(CARGO) clippy --all-targets -- -D warnings

bench: setup-deps
	$(CARGO) bench --bench bench

## Seed 000's Fig. 17 redone: the yard for arms of 3 … 0.5 m, ARM_STUDY_SEEDS seeds each.
arm-study: setup-deps
	$(CARGO) test --test tests georef::arm_study -- --ignored --nocapture --test-threads 1

man: build
	$(BIN) man target/man
	@echo "man pages in target/man"

clean:
	rm -rf out

# ---- sample surveys: regenerated from their scene files (a test checks they match) ----

SAMPLES := yard interior

sample-data: build
	@for s in $(SAMPLES); do \
	  echo "simulate $$s"; \
	  $(BIN) simulate $$(cat sample-data/$$s/simulate.args) -o sample-data/$$s/raw || exit 1; \
	done

# ---- demo: one pattern rule per stage, so `make -j2 demo` redoes only what changed ----

INGEST_yard := sample-data/yard/raw/laser.scip sample-data/yard/raw/gnss-scanner.nmea sample-data/yard/raw/gnss-target.nmea
INGEST_interior := sample-data/interior/raw/laser.clf.gz sample-data/interior/raw/control.gsi
INGEST_intel := sample-data/real/carmen/intel-corrected.log.gz
INGEST_FLAGS_intel := --stations per-scan
REGISTER_intel := --range-sigma 0.02
DEMO := yard interior intel

DEMO_FILES := info.txt features.mcap constraints.mcap adjusted.mcap adjust-report.json \
  walls.geojson walls.dxf stations.shp poses.csv

demo: $(foreach s,$(DEMO),$(foreach f,$(DEMO_FILES),out/$(s)/$(f)))
	@for s in $(DEMO); do echo "== out/$$s: $$(ls out/$$s | tr '\n' ' ')"; cat out/$$s/info.txt; echo; done

# Exit code 3 means "finished, some records or pairs dropped" (reported on stderr): the
# output is complete, so the demo goes on; any other failure stops it.
OK3 = || [ $$? -eq 3 ]

# Every stage's output is a result a user looks at: keep them all.
.SECONDARY:
.SECONDEXPANSION:
out/%/survey.mcap: $$(INGEST_$$*) $(BIN)
	@mkdir -p $(@D)
	$(BIN) ingest $(INGEST_FLAGS_$*) $(INGEST_$*) -o $@

out/%/features.mcap: out/%/survey.mcap
	$(BIN) features $< -o $@

out/%/constraints.mcap: out/%/features.mcap
	$(BIN) register $(REGISTER_$*) $< -o $@ $(OK3)

out/%/adjusted.mcap out/%/adjust-report.json: out/%/constraints.mcap
	$(BIN) adjust $< -o out/$*/adjusted.mcap --report out/$*/adjust-report.json $(OK3)

out/%/info.txt: out/%/adjusted.mcap
	$(BIN) info $< > $@

# ---- grid: the occupancy grid of an adjusted (or georeferenced) survey, one rule per output ----

out/%/grid.tif: out/%/adjusted.mcap $(BIN)
	$(BIN) grid $< -o $@

out/%/map.yaml: out/%/adjusted.mcap $(BIN)
	$(BIN) grid $< -o $@

out/%/grid.png: out/%/adjusted.mcap $(BIN)
	$(BIN) grid $< -o $@

# ---- export: vector layers of an adjusted (or georeferenced) survey, one rule per output ----

out/%/walls.geojson: out/%/adjusted.mcap $(BIN)
	$(BIN) export $< --layer walls -o $@ $(OK3)

out/%/walls.dxf: out/%/adjusted.mcap $(BIN)
	$(BIN) export $< --layer walls -o $@ $(OK3)

out/%/stations.shp: out/%/adjusted.mcap $(BIN)
	$(BIN) export $< --layer stations -o $@ $(OK3)

out/%/poses.csv: out/%/adjusted.mcap $(BIN)
	$(BIN) export $< --layer poses -o $@ $(OK3)
