# p3d-tools: build, test, demo, bench, lint. The README and .ci/run use these targets.
# One release profile serves tests, benchmarks and the binary, and one target
# directory outside the clone lets repeated CI runs on a machine reuse the
# compiled dependencies.
export CARGO_TARGET_DIR ?= /var/tmp/p3d-target
BIN := $(CARGO_TARGET_DIR)/release/p3d-tools
CARGO := cargo

PREFIX ?= /usr/local

.PHONY: deps build test demo bench bench-infer lint fmt clean install fuzz

# System packages the build needs (Debian). Safe to rerun. libhdf5-dev (serial
# HDF5, for `nyu extract`) is found by hdf5-metno-sys through pkg-config `hdf5`
# (hdf5-serial.pc) or its built-in /usr/include/hdf5/serial path: no HDF5_DIR needed.
# libturbojpeg0-dev (libjpeg-turbo's TurboJPEG, for `nyu extract`'s JPEGs as OpenCV
# writes them) is found by turbojpeg-sys through pkg-config `libturbojpeg`.
deps:
	@if ! command -v cc > /dev/null || ! command -v pkg-config > /dev/null \
	    || ! { pkg-config --exists hdf5 || test -e /usr/include/hdf5/serial/hdf5.h; } \
	    || ! pkg-config --exists libturbojpeg; then \
	  apt-get update -qq && apt-get install -y -qq build-essential pkg-config libhdf5-dev libturbojpeg0-dev; \
	fi
	@# Headless Chromium renders `eval --report` pages in the report test.
	@command -v chromium > /dev/null || { apt-get update -qq && apt-get install -y -qq chromium; }
	@command -v cargo > /dev/null || { echo "cargo not found: install Rust (rustup) first" >&2; exit 1; }

build: deps
	$(CARGO) build --release

test: deps
	$(CARGO) test --release --workspace

# A real job on data the repo ships: the golden NYU and KITTI frames under
# every protocol, with JSON, per-image CSV and a per-scene Parquet summary;
# then the dense fill of a real NYU frame and its Eigen crop.
demo: build
	@mkdir -p demo-out
	$(BIN) eval --dataset nyu --protocol all \
	  --gt fixtures/eval/nyu/gt --pred fixtures/eval/nyu/pred \
	  --json demo-out/nyu.json --per-image demo-out/nyu.csv --summary demo-out/nyu.parquet
	$(BIN) eval --dataset kitti --split garg --protocol all \
	  --gt fixtures/eval/kitti/gt --pred fixtures/eval/kitti/pred_kb --json demo-out/kitti-garg.json
	$(BIN) eval --dataset kitti --split eigen --protocol bts \
	  --gt fixtures/eval/kitti/gt --pred fixtures/eval/kitti/pred_kb
	$(BIN) inpaint --rgb fixtures/inpaint/nyu/rgb_00000.png \
	  --depth fixtures/inpaint/nyu/raw_depth_00000.png --out demo-out/filled_00000.png
	$(BIN) crop --quiet --overwrite --crop eigen-nyu demo-out/filled_00000.png demo-out/filled_00000_eigen.png
	@echo "demo outputs in demo-out/"

bench: build
	bench/bench_eval.sh

# The binary, one man page per subcommand and the bash completion, under
# $(DESTDIR)$(PREFIX) (e.g. make install PREFIX=$$HOME/.local).
install: build
	install -d $(DESTDIR)$(PREFIX)/bin $(DESTDIR)$(PREFIX)/share/man/man1 \
	  $(DESTDIR)$(PREFIX)/share/bash-completion/completions
	install -m 755 $(BIN) $(DESTDIR)$(PREFIX)/bin/p3d-tools
	$(BIN) man $(DESTDIR)$(PREFIX)/share/man/man1
	$(BIN) completions bash > $(DESTDIR)$(PREFIX)/share/bash-completion/completions/p3d-tools

# Every fuzz target, FUZZ_ITERS executions each (RELIABILITY.md): long. Chunks:
# make fuzz FUZZ_TARGETS=npy,pfm FUZZ_FROM=1000000 FUZZ_ITERS=500000
FUZZ_ITERS ?= 1000000
FUZZ_FROM ?= 0
FUZZ_TARGETS ?= all
fuzz: deps
	$(CARGO) build --release --example fuzz
	nice -n 19 $(CARGO_TARGET_DIR)/release/examples/fuzz --from $(FUZZ_FROM) --iters $(FUZZ_ITERS) \
	  $(if $(filter-out all,$(FUZZ_TARGETS)),--target $(FUZZ_TARGETS))

# The P3Depth forward and cold start against PyTorch CPU (installs torch into
# bench/.venv on first use); BENCHMARKS.md, section "P3Depth forward".
bench-infer: deps
	bench/bench_infer.sh

lint:
	$(CARGO) fmt --all -- --check
	$(CARGO) clippy --release --workspace --all-targets -- -D warnings

fmt:
	$(CARGO) fmt --all

clean:
	rm -rf demo-out bench/out
