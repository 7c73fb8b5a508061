# p3d-tools: build, test, demo, bench, lint. The README and .ci/run use these targets.
# One release profile serves tests, benchmarks and the binary, and one target
# directory outside the clone lets repeated CI runs on a machine reuse the
# compiled dependencies.
export CARGO_TARGET_DIR ?= /var/tmp/p3d-target
BIN := $(CARGO_TARGET_DIR)/release/p3d-tools
CARGO := cargo

PREFIX ?= /usr/local

.PHONY: deps test-deps build test test-slurm demo nyu-train bench bench-infer bench-python lint fmt clean install fuzz

# System packages the build needs (Debian). Safe to rerun.
# HDF5 (for `nyu extract`) is no system package: hdf5-metno's `static` feature
# builds the HDF5 C library that the hdf5-metno-src crate ships (2.x) with cmake,
# which must be 3.26 or newer (bookworm's is 3.25, so there it comes from
# bookworm-backports, on the mirror the machine's own Debian sources name). Its
# deflate filter links the system zlib (zlib1g-dev), found by libz-sys through
# pkg-config `zlib` (.cargo/config.toml sets LIBZ_SYS_STATIC=0, so libz-sys does
# not compile a copy of its own). libturbojpeg0-dev (libjpeg-turbo's TurboJPEG, for
# `nyu extract`'s JPEGs as OpenCV writes them) is found by turbojpeg-sys through
# pkg-config `libturbojpeg`.
deps:
	@if ! command -v cc > /dev/null || ! command -v pkg-config > /dev/null \
	    || ! pkg-config --exists zlib || ! pkg-config --exists libturbojpeg; then \
	  apt-get update -qq && apt-get install -y -qq build-essential pkg-config zlib1g-dev libturbojpeg0-dev; \
	fi
	@v=$$(cmake --version 2> /dev/null | sed -n '1s/^cmake version //p'); \
	if [ -z "$$v" ] || ! dpkg --compare-versions "$$v" ge 3.26; then \
	  . /etc/os-release; \
	  if [ "$$VERSION_CODENAME" = bookworm ]; then \
	    d=/etc/apt/sources.list.d; \
	    if [ -e $$d/debian.sources ]; then \
	      test -e $$d/bookworm-backports.sources || awk -v RS= 'NR == 1 { print; exit }' $$d/debian.sources \
	        | sed 's/^Suites:.*/Suites: bookworm-backports/' > $$d/bookworm-backports.sources; \
	    else \
	      test -e $$d/bookworm-backports.list || sed -n 's/^\(deb .* \)bookworm main.*/\1bookworm-backports main/p' \
	        /etc/apt/sources.list | head -n 1 > $$d/bookworm-backports.list; \
	    fi; \
	    apt-get update -qq && apt-get install -y -qq -t bookworm-backports cmake; \
	  else \
	    apt-get update -qq && apt-get install -y -qq cmake; \
	  fi; \
	fi
	@command -v cargo > /dev/null || { echo "cargo not found: install Rust (rustup) first" >&2; exit 1; }

# What the tests need beyond the build, kept out of `deps` so that `make demo` on a fresh
# machine does not wait for Chromium: the Python package's tests build it in a virtual
# environment (python3-venv); headless Chromium renders `eval --report` pages in the report test.
test-deps: deps
	@python3 -c "import ensurepip, venv" 2> /dev/null || { apt-get update -qq && apt-get install -y -qq python3 python3-venv; }
	@command -v chromium > /dev/null || { apt-get update -qq && apt-get install -y -qq chromium; }

build: deps
	$(CARGO) build --release

# The Rust tests, then the Python package's (built into $(PY_VENV)).
test: test-deps
	$(CARGO) test --release --workspace
	$(MAKE) python-test

# Slurm for real: a one-node cluster on this machine (examples/slurm/slurm.conf.in; the
# script installs slurm-wlm and munge with apt-get when missing, needs root, and stops the
# daemons it started), the array jobs of examples/slurm/ on the fixtures, each output
# compared with one process's, the eval shards merged with `eval --from-scores`.
# Inference runs on the test weights p3d-testweights-v1 (a full ResNet-101, 338 MB, written
# from the golden fixture by p3d-core's bench_infer example, which `make test` has built).
# About 70 s once Slurm is installed.
TESTWEIGHTS := $(CARGO_TARGET_DIR)/p3d-testweights-v1.safetensors
test-slurm: build
	$(CARGO) build --release --workspace --example bench_infer
	test -s $(TESTWEIGHTS) || { $(CARGO_TARGET_DIR)/release/examples/bench_infer --write-weights $(TESTWEIGHTS).tmp \
	  && mv $(TESTWEIGHTS).tmp $(TESTWEIGHTS); }
	examples/slurm/test-slurm.sh $(BIN) $(TESTWEIGHTS)

# A real job on data the repo ships: the golden NYU and KITTI frames under
# every protocol, with JSON, per-image CSV and a per-scene Parquet summary; the
# iBims-1 golden scenes under the official script's protocol, with one image's
# boundaries and planes drawn; then the dense fill of a real NYU frame and its
# Eigen crop; BTS's sync frames of the golden raw scene (read from its zip)
# with P3Depth's dense maps (nyu-train); the Eigen ground truth of the mini KITTI
# raw tree as monodepth2 exports it, and a prediction scored on it as
# evaluate_depth.py scores it (kitti-eigen-gt, kitti-eval-md2).
demo: build
	@mkdir -p demo-out
	$(BIN) eval --dataset nyu --protocol all \
	  --gt fixtures/eval/nyu/gt --pred fixtures/eval/nyu/pred \
	  --json demo-out/nyu.json --per-image demo-out/nyu.csv --summary demo-out/nyu.parquet
	@# The full-size prediction: pred_kb's holes, resized as OpenCV (IPP) resizes them, are
	@# NaN under the monodepth2 presets, as in evaluate_depth.py (README, Protocols).
	$(BIN) eval --dataset kitti --split garg --protocol all \
	  --gt fixtures/eval/kitti/gt --pred fixtures/eval/kitti/pred_full --json demo-out/kitti-garg.json
	$(BIN) eval --dataset kitti --split eigen --protocol bts \
	  --gt fixtures/eval/kitti/gt --pred fixtures/eval/kitti/pred_kb
	$(BIN) eval --dataset ibims --gt fixtures/ibims/gt --pred fixtures/ibims/pred_noisy \
	  --json demo-out/ibims.json --per-plane demo-out/ibims-planes.csv
	$(BIN) viz edges --gt fixtures/ibims/gt/synth_office_01.mat \
	  --pred fixtures/ibims/pred_noisy/synth_office_01_results.mat -o demo-out/ibims-edges.png --planes
	$(BIN) inpaint --rgb fixtures/inpaint/nyu/rgb_00000.png \
	  --depth fixtures/inpaint/nyu/raw_depth_00000.png --out demo-out/filled_00000.png
	$(BIN) crop --quiet --overwrite --crop eigen-nyu demo-out/filled_00000.png demo-out/filled_00000_eigen.png
	$(MAKE) --no-print-directory nyu-train
	$(MAKE) --no-print-directory kitti-eigen-gt kitti-eval-md2
	@echo "demo outputs in demo-out/"

# P3Depth's NYU training input from the raw set, as one target to copy: the raw
# archives (a folder of .zip files or of scene folders) -> BTS's sync tree and
# train list -> the toolbox fill of every frame (train_completed) with its list.
# The defaults run it on the golden raw scene the repository ships.
NYU_RAW ?= fixtures/nyu_raw/raw
NYU_SCENES ?=
NYU_OUT ?= demo-out/nyu-train
nyu-train: build
	$(BIN) nyu sync --raw $(NYU_RAW) --out $(NYU_OUT)/sync \
	  --completed $(NYU_OUT)/train_completed $(if $(NYU_SCENES),--scenes $(NYU_SCENES))

bench: build
	bench/bench_eval.sh

# The Python package's in-memory evaluation against numpy (BENCHMARKS.md,
# section "Python package").
bench-python: python
	$(PY_VENV)/bin/python bench/bench_python.py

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

# The Python package (python/: PyO3 + maturin, `import p3d_tools`), built into
# a virtual environment of its own from the same target directory as the CLI
# (python/ is a workspace member: the extension reuses every compiled
# dependency), then its pytest suite, which compares it with the CLI built by
# `build`. pandas and polars are installed so that the DataFrame tests run, and
# torch so that the torch.distributed test runs a real 2-process gloo group (PyPI's
# wheel is the CUDA build, ~5 GB with its nvidia wheels, and runs on the CPU; it is
# installed once into $(PY_VENV) and reused), with torchmetrics for the Metric wrapper.
PY_VENV ?= /var/tmp/p3d-pyvenv
PY_PACKAGES := "maturin>=1.5,<2" numpy pytest pandas polars torch torchmetrics
.PHONY: python python-test
python: test-deps build
	test -x $(PY_VENV)/bin/python || python3 -m venv $(PY_VENV)
	$(PY_VENV)/bin/python -c "import maturin, numpy, pytest, pandas, polars, torch, torchmetrics" 2> /dev/null \
	  || $(PY_VENV)/bin/pip install -q $(PY_PACKAGES)
	cd python && VIRTUAL_ENV=$(PY_VENV) PATH=$(PY_VENV)/bin:$$PATH $(PY_VENV)/bin/maturin develop --release -q

python-test: python
	cd python && P3D_TOOLS_BIN=$(BIN) $(PY_VENV)/bin/python -m pytest -q tests

# KITTI recipes (README, "KITTI: raw Velodyne ground truth and P3Depth's completed maps").
# The defaults run on the shipped mini raw tree (make kitti-eigen-gt kitti-eval-md2);
# point them at your data: make kitti-eigen-gt KITTI_RAW=/data/kitti_raw
# KITTI_SPLIT=/data/monodepth2/splits/eigen/test_files.txt KITTI_OUT=/data/kitti_eigen.
KITTI_RAW ?= fixtures/kitti_velodyne/raw
KITTI_SPLIT ?= fixtures/kitti_velodyne/splits/eigen/test_files.txt
KITTI_OUT ?= demo-out/kitti_eigen
KITTI_PRED ?= fixtures/kitti_velodyne/pred/disp_good.npy
KITTI_TRAIN_LIST ?= eigen_train_files_with_gt.txt
KITTI_ANNOTATED ?= data_depth_annotated
.PHONY: kitti-eigen-gt kitti-eval-md2 kitti-completed
# raw Velodyne -> the eigen ground truth as export_gt_depth.py makes it (per-frame PNGs + gt_depths.npz)
kitti-eigen-gt: build
	$(BIN) kitti velodyne --raw $(KITTI_RAW) --split $(KITTI_SPLIT) --out $(KITTI_OUT)/gt \
	  --cam 2 --vel-depth --npz $(KITTI_OUT)/gt_depths.npz
# ...scored as evaluate_depth.py --eval_split eigen --ext_disp_to_eval $(KITTI_PRED) --eval_mono
kitti-eval-md2: build
	$(BIN) eval --dataset kitti --protocol monodepth2 --gt $(KITTI_OUT)/gt_depths.npz \
	  --pred $(KITTI_PRED) --pairs $(KITTI_SPLIT)
# annotated depth -> P3Depth's completed maps beside it (.../proj_depth/completed/...); on a
# cluster: examples/slurm/kitti_completed.sbatch
kitti-completed: build
	$(BIN) inpaint --list $(KITTI_TRAIN_LIST) --root $(KITTI_RAW) --depth-root $(KITTI_ANNOTATED) \
	  --out-dir $(KITTI_ANNOTATED) --out-layout completed --depth-scale 256
