# A dataset-preparation and evaluation pipeline on the frames this repository
# ships, written as a user would write one for a cluster: real file targets and
# pattern rules, so that `make -j2` builds everything, a second `make` does
# nothing, touching one input rebuilds only what depends on it, and a failing
# step leaves no target behind (p3d-tools writes atomically; .DELETE_ON_ERROR
# covers the rest), so the next `make` retries it.
#
#   make -C examples/pipeline -j2 P3D=/var/tmp/p3d-target/release/p3d-tools
#   make -C examples/pipeline -n        # the plain commands, to paste
#
# NYU: raw Kinect depth + RGB -> inpaint (dense ground truth) -> Eigen crop;
# every eval protocol of the shipped prediction on the filled ground truth (JSON,
# per-image CSV, per-scene Parquet); RGB | GT | prediction | error strips.
# KITTI: the annotated ground truth -> eval with the Garg crop.
P3D      ?= p3d-tools
FIXTURES ?= ../../fixtures
OUT      ?= out
NYU_IN   := $(FIXTURES)/inpaint/nyu
NYU_PRED := $(FIXTURES)/eval/nyu/pred
KITTI_IN := $(FIXTURES)/eval/kitti
NYU_IDS  := 00000
KITTI_IDS := 0000000005

FILLED     := $(NYU_IDS:%=$(OUT)/nyu/filled/%.png)
CROPPED    := $(NYU_IDS:%=$(OUT)/nyu/eigen/%.png)
STRIPS     := $(NYU_IDS:%=$(OUT)/nyu/strips/%.png)
NYU_EVAL   := $(OUT)/nyu/eval.json $(OUT)/nyu/per_image.csv $(OUT)/nyu/scenes.parquet
KITTI_EVAL := $(OUT)/kitti/eval.json

.PHONY: all clean
.DELETE_ON_ERROR:
# Keep every file, the staged RGB copies included: they are results too.
.SECONDARY:

all: $(CROPPED) $(NYU_EVAL) $(STRIPS) $(KITTI_EVAL)

# Dense ground truth: the NYU toolbox's colorization fill.
$(OUT)/nyu/filled/%.png: $(NYU_IN)/raw_depth_%.png $(NYU_IN)/rgb_%.png
	$(P3D) inpaint --depth $< --rgb $(word 2,$^) --out $@

# The Eigen crop (rows 45:471, cols 41:601) of the filled depth.
$(OUT)/nyu/eigen/%.png: $(OUT)/nyu/filled/%.png
	$(P3D) crop --quiet --overwrite --crop eigen-nyu $< $@

# Every protocol with a NYU configuration; one run writes the three files.
$(NYU_EVAL) &: $(FILLED) $(NYU_IDS:%=$(NYU_PRED)/rgb_%.png)
	$(P3D) eval --quiet --dataset nyu --protocol all --gt $(OUT)/nyu/filled --pred $(NYU_PRED) \
	  --json $(OUT)/nyu/eval.json --per-image $(OUT)/nyu/per_image.csv --summary $(OUT)/nyu/scenes.parquet

# The RGB under the ids the strips look up.
$(OUT)/nyu/rgb/%.png: $(NYU_IN)/rgb_%.png
	mkdir -p $(@D) && cp $< $@

$(OUT)/nyu/strips/%.png: $(OUT)/nyu/rgb/%.png $(OUT)/nyu/filled/%.png $(NYU_PRED)/rgb_%.png
	$(P3D) viz strip --quiet --overwrite --rgb-dir $(OUT)/nyu/rgb --gt-dir $(OUT)/nyu/filled \
	  --pred-dir $(NYU_PRED) --ids $* --out $(@D)

# KITTI Eigen test frames, Garg crop, as the P3Depth paper reports them (50 m).
$(KITTI_EVAL): $(KITTI_IDS:%=$(KITTI_IN)/gt/%.png) $(KITTI_IDS:%=$(KITTI_IN)/pred_kb/%.png)
	$(P3D) eval --quiet --dataset kitti --split garg --gt $(KITTI_IN)/gt --pred $(KITTI_IN)/pred_kb --json $@

clean:
	rm -rf $(OUT)
