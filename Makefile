# stopgo: build, test, lint, demo and benchmarks.
# `make demo` and `make test` work from a fresh clone; setup is pulled in by both.

SHELL := /bin/bash
CARGO ?= cargo
BIN := target/release/stopgo
DEBS := libproj-dev libgdal-dev pkg-config clang gdal-bin proj-bin python3-venv chromium
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)

.PHONY: setup setup-deps build test lint demo bench man clean sample-data arm-study adjust-stats georef-stats fuzz fuzz-ci hostile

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

# ---- fuzzing: every reader under libFuzzer (nightly toolchain; cargo-fuzz built on first use) ----

FUZZ_TARGETS := logs mcap geojson tables g2o
FUZZ_SECONDS ?= 60
# How long each target runs: FUZZ_SECONDS of the clock, or (`fuzz-ci`) a fixed number of
# runs from a fixed seed, so that CI's verdict does not depend on the machine's speed.
FUZZ_LIMIT ?= -max_total_time=$(FUZZ_SECONDS)
FUZZ_CI_RUNS ?= 50000
# The seeds: the head of each sample file a target reads (libFuzzer works on small inputs).
FUZZ_SEEDS_logs := sample-data/yard/raw/laser.clf sample-data/yard/raw/laser.scip \
	sample-data/yard/raw/gnss-scanner.nmea sample-data/yard/raw/control.gsi \
	sample-data/yard/raw/control.csv sample-data/real/nmea/nmea-rtk.log \
	sample-data/real/rosbag/laser_scan_matcher_demo.bag sample-data/real/carmen/aces-corrected.log.gz \
	tests/fixtures/rosbags/scans-lz4.bag tests/fixtures/rosbags/scans-bz2.bag
FUZZ_SEEDS_mcap := tests/fixtures/tiny.mcap
FUZZ_SEEDS_geojson := sample-data/yard/world.geojson sample-data/yard/raw/perimeter.geojson
FUZZ_SEEDS_tables := sample-data/yard/stations.csv sample-data/real/relations/intel.relations
FUZZ_SEEDS_g2o := sample-data/real/g2o/input_INTEL.g2o

# Inputs of a few kB keep libFuzzer at hundreds of runs a second; a survey file needs more.
FUZZ_MAX_LEN_mcap := 65536
fuzz_max_len = $(or $(FUZZ_MAX_LEN_$(1)),4096)

# One target: its seeds refreshed, then FUZZ_SECONDS of libFuzzer on its corpus.
define fuzz_one
	@mkdir -p target/fuzz-seeds/$(1) target/fuzz-corpus/$(1)
	@for f in $(FUZZ_SEEDS_$(1)); do head -c $(call fuzz_max_len,$(1)) $$f > target/fuzz-seeds/$(1)/$$(basename $$f); done
	$(CARGO) +nightly fuzz run $(1) target/fuzz-corpus/$(1) target/fuzz-seeds/$(1) -- \
	  $(FUZZ_LIMIT) -timeout=20 -rss_limit_mb=4096 \
	  -max_len=$(call fuzz_max_len,$(1)) -print_final_stats=1

endef

## Fuzz each reader for FUZZ_SECONDS s; a crash stops with its input under fuzz/artifacts/.
fuzz: setup-deps
	@command -v cargo-fuzz >/dev/null || $(CARGO) install cargo-fuzz --locked
	$(foreach t,$(FUZZ_TARGETS),$(call fuzz_one,$(t)))

## CI's fuzzing: FUZZ_CI_RUNS inputs per reader from seed 1, on a fresh corpus.
fuzz-ci:
	rm -rf target/fuzz-corpus
	$(MAKE) fuzz FUZZ_LIMIT="-runs=$(FUZZ_CI_RUNS) -seed=1"

## Seed 000's Fig. 17 redone: the yard for arms of 3 … 0.5 m, ARM_STUDY_SEEDS seeds each.
arm-study: setup-deps
	$(CARGO) test --test tests georef::arm_study -- --ignored --nocapture --test-threads 1

## The real binary on HOSTILE_RUNS mutated files for each subcommand and input kind (make test runs 25).
HOSTILE_RUNS ?= 1000
hostile: setup-deps
	STOPGO_BINARY_MUTATIONS=$(HOSTILE_RUNS) $(CARGO) test --release --test tests \
	  hostile::subcommands_on_mutated_files_end_cleanly -- --nocapture

## The adjustment's statistics over 20 seeds of the sample interior and yard, without GNSS, with the constraints and with the walls as unknowns (STOPGO_SEEDS=N for more).
adjust-stats: setup-deps
	$(CARGO) test --release --test tests unseen::adjust_statistics_over_seeds -- --ignored --nocapture --test-threads 1

## The georeferencing adjustment's statistics over 20 seeds of the yard, with the constraints and with the walls as unknowns (STOPGO_SEEDS=N).
georef-stats: setup-deps
	$(CARGO) test --release --test tests georef::georef_statistics_over_seeds -- --ignored --nocapture --test-threads 1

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
# ACES (Austin), a real robot log not tuned on: processed as Intel is.
INGEST_aces := sample-data/real/carmen/aces-corrected.log.gz
INGEST_FLAGS_aces := --stations per-scan
REGISTER_aces := --range-sigma 0.02
GEOREF_yard := --antenna scanner=0,0,0.25 --antenna target=3,0,0.25
DEMO := yard interior intel aces
# The survey's final stage: georeferenced where it has GNSS, else adjusted (local frame).
final = $(if $(GEOREF_$(1)),georef.mcap,adjusted.mcap)

DEMO_FILES := info.txt features.mcap constraints.mcap adjusted.mcap adjust-report.json \
	grid.tif map.yaml grid.png walls.geojson openings.geojson rooms.geojson faces.csv walls.dxf plan.dxf plan.png stations.shp poses.csv

demo: $(foreach s,$(DEMO),$(foreach f,$(DEMO_FILES),out/$(s)/$(f))) out/yard/georef-report.json \
	out/interior/report.html out/yard/report.html out/interior/next.geojson out/intel/relations.md \
	out/intel/poses.md out/aces/poses.md
	@for s in $(DEMO); do echo "== out/$$s: $$(ls out/$$s | tr '\n' ' ')"; cat out/$$s/info.txt; echo; done
	@for s in interior yard; do echo "== out/$$s/report.md"; cat out/$$s/report.md; echo; done
	@echo "== out/intel/relations.md"; sed -n '/^## Ground-truth/,/^## Adjustment/p' out/intel/relations.md | sed '$$d'
	@for s in intel aces; do echo "== out/$$s/poses.md"; sed -n '/^## Truth poses/,/^## Adjustment/p' out/$$s/poses.md | sed '$$d'; done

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

# The walls as unknowns where every station sees walls in two directions (Intel's do not)
# and no georef follows (its joint adjustment takes the constraints again, as the yard's).
ADJUST_interior := --walls
out/%/adjusted.mcap out/%/adjust-report.json: out/%/constraints.mcap
	$(BIN) adjust $(ADJUST_$*) $< -o out/$*/adjusted.mcap --report out/$*/adjust-report.json $(OK3)

out/%/georef.mcap out/%/georef-report.json: out/%/adjusted.mcap
	$(BIN) georef $(GEOREF_$*) $< -o out/$*/georef.mcap --report out/$*/georef-report.json $(OK3)

out/%/info.txt: out/%/$$(call final,$$*)
	$(BIN) info $< > $@

# ---- grid: the occupancy grid of an adjusted (or georeferenced) survey, one rule per output ----

out/%/grid.tif: out/%/$$(call final,$$*) $(BIN)
	$(BIN) grid $< -o $@

out/%/map.yaml: out/%/$$(call final,$$*) $(BIN)
	$(BIN) grid $< -o $@

out/%/grid.png: out/%/$$(call final,$$*) $(BIN)
	$(BIN) grid $< -o $@

# ---- plan: where the next station would close the interior's remaining gaps ----

out/%/next.geojson out/%/score.png: out/%/adjusted.mcap $(BIN)
	$(BIN) plan $< -o out/$*/next.geojson --png out/$*/score.png

# ---- compare: the accuracy report; exit 3 (a tolerance exceeded, or too little of the
# control tested) is the report's verdict, which the demo shows rather than stops on ----

COMPARE_IN_interior := out/interior/adjusted.mcap
COMPARE_interior := --control sample-data/interior/raw/control.csv --max-error 0.006
COMPARE_IN_yard := out/yard/georef.mcap
COMPARE_yard := --perimeter sample-data/yard/raw/perimeter.geojson
# The statistics of the adjustment that placed the stations: the yard's are georef's.
ADJUST_REPORT_yard := out/yard/georef-report.json
adjust_report = $(or $(ADJUST_REPORT_$(1)),out/$(1)/adjust-report.json)

out/%/report.html out/%/report.json out/%/report.md: $$(COMPARE_IN_$$*) $$(call adjust_report,$$*)
	$(BIN) compare $< $(COMPARE_$*) --adjust-report $(call adjust_report,$*) \
	  --report out/$*/report.html --json out/$*/report.json --markdown out/$*/report.md $(OK3)

# Intel scored with Kümmerle et al.'s ground-truth relations; their clock is the corrected
# log's plus this offset (sample-data/README.md, `real/relations/intel.relations`).
INTEL_RELATIONS_OFFSET := 976052857.337

out/intel/relations.md out/intel/relations.json: out/intel/adjusted.mcap sample-data/real/relations/intel.relations
	$(BIN) compare $< --relations sample-data/real/relations/intel.relations \
	  --relations-offset $(INTEL_RELATIONS_OFFSET) --markdown out/intel/relations.md --json out/intel/relations.json

# The real logs against their own corrected poses (a SLAM solution good to a few
# centimetres, not survey truth): how far the plan is from the trajectory they give.
TRUTH_POSES_intel := sample-data/real/carmen/intel-corrected.log.gz
TRUTH_POSES_aces := sample-data/real/carmen/aces-corrected.log.gz

out/%/poses.md out/%/poses.json: out/%/adjusted.mcap out/%/adjust-report.json $$(TRUTH_POSES_$$*)
	$(BIN) compare $< --truth-poses $(TRUTH_POSES_$*) --adjust-report out/$*/adjust-report.json \
	  --markdown out/$*/poses.md --json out/$*/poses.json

# ---- export: vector layers of an adjusted (or georeferenced) survey, one rule per output;
# the interior, adjusted in its first station's frame, goes out in its control's frame ----

EXPORT_interior := --datum sample-data/interior/raw/control.csv
# A robot's map: its walls scatter by centimetres about their lines.
EXPORT_intel := --wall-band 0.06 --clutter-sigma 0.05
EXPORT_aces := $(EXPORT_intel)

out/%/walls.geojson: out/%/$$(call final,$$*) $(BIN)
	$(BIN) export $< --layer walls $(EXPORT_$*) -o $@ $(OK3)

out/%/walls.dxf: out/%/$$(call final,$$*) $(BIN)
	$(BIN) export $< --layer walls $(EXPORT_$*) -o $@ $(OK3)

out/%/openings.geojson: out/%/$$(call final,$$*) $(BIN)
	$(BIN) export $< --layer openings $(EXPORT_$*) -o $@ $(OK3)

# The plan over the simulator's world, to see one against the other.
PNG_TRUTH_interior := --truth sample-data/interior/world.geojson
PNG_TRUTH_yard := --truth sample-data/yard/raw/world.geojson

out/%/plan.png: out/%/$$(call final,$$*) $(BIN)
	$(BIN) export $< --layer rooms,clutter,walls,openings,unobserved,stations,poles $(EXPORT_$*) $(PNG_TRUTH_$*) -o $@ $(OK3)

# The table of the plan's wall faces.
out/%/faces.csv: out/%/$$(call final,$$*) $(BIN)
	$(BIN) export $< --layer faces $(EXPORT_$*) -o $@ $(OK3)

out/%/rooms.geojson: out/%/$$(call final,$$*) $(BIN)
	$(BIN) export $< --layer rooms $(EXPORT_$*) -o $@ $(OK3)

# The plan a draughtsman opens: walls, openings, unobserved stretches (dashed), clutter and
# rooms (closed, labelled with their area) each on a layer of its own, station marks and
# labels, poles as circles.
out/%/plan.dxf: out/%/$$(call final,$$*) $(BIN)
	$(BIN) export $< --layer walls,openings,unobserved,clutter,rooms,stations,poles $(EXPORT_$*) -o $@ $(OK3)

out/%/stations.shp: out/%/$$(call final,$$*) $(BIN)
	$(BIN) export $< --layer stations $(EXPORT_$*) -o $@ $(OK3)

out/%/poses.csv: out/%/$$(call final,$$*) $(BIN)
	$(BIN) export $< --layer poses $(EXPORT_$*) -o $@ $(OK3)
