#!/usr/bin/env bash
# Benchmark: `p3d-tools nyu sync`, the whole pipeline (list, match, read and decode
# the dumps, project, encode JPEG and PNG, write atomically) on a synthetic raw set
# made of SCENES copies of the golden scene (fixtures/nyu_raw, 14 frames each at
# --step 1), read from the page cache: scene folders, and the same scenes as one
# stored zip and as deflated zips. With GNU Octave installed (apt-get install octave)
# and NYU_TOOLBOX naming a folder with the NYU toolbox's .m files
# (get_synched_frames.m, project_depth_map.m, camera_params.m, undistort.m,
# undistort_depth.m, apply_distortion.m, depth_rel2depth_abs.m,
# depth_plane2depth_world.m, depth_world2rgb_world.m, rgb_world2rgb_plane.m), the
# same work through the toolbox in Octave on OCTAVE_SCENES of the scenes, in the
# same run. Prints seconds, frames/s and peak RSS; copy them into BENCHMARKS.md.
set -euo pipefail
cd "$(dirname "$0")/.."
TARGET="${CARGO_TARGET_DIR:-/var/tmp/p3d-target}"
BIN="$TARGET/release/p3d-tools"
SCENES="${SCENES:-20}"
OCTAVE_SCENES="${OCTAVE_SCENES:-1}"
RUNS="${RUNS:-3}"
OUT=bench/out/nyu_sync
[ -x "$BIN" ] || cargo build --release
rm -rf "$OUT"
mkdir -p "$OUT/raw" "$OUT/zips-stored" "$OUT/zips-deflated"
python3 - "$OUT/raw" "$SCENES" <<'EOF'
import sys, zipfile, os
out, n = sys.argv[1], int(sys.argv[2])
with zipfile.ZipFile("fixtures/nyu_raw/raw/bedroom_0901.zip") as z:
    files = {os.path.basename(m): z.read(m) for m in z.namelist() if not m.endswith("/")}
for k in range(n):
    d = os.path.join(out, f"scene_{k:04d}")
    os.makedirs(d)
    for name, data in files.items():
        with open(os.path.join(d, name), "wb") as f:
            f.write(data)
EOF
(cd "$OUT/raw" && zip -q -0 -r ../zips-stored/all.zip . && zip -q -6 -r ../zips-deflated/all.zip .)
FRAMES=$((SCENES * 14))

timed() { # name frames command...
  local name=$1 frames=$2; shift 2
  local best=""
  for _ in $(seq "$RUNS"); do
    /usr/bin/time -v "$@" > /dev/null 2> "$OUT/time_$name.txt"
    local wall
    wall=$(grep 'Elapsed (wall clock)' "$OUT/time_$name.txt" | awk '{print $NF}' | awk -F: '{ if (NF == 3) print $1*3600 + $2*60 + $3; else print $1*60 + $2 }')
    best=$(awk -v a="$best" -v b="$wall" 'BEGIN { print (a == "" || b < a) ? b : a }')
  done
  local rss cpu
  rss=$(grep 'Maximum resident set size' "$OUT/time_$name.txt" | awk '{print $NF}')
  cpu=$(awk -F': ' '/User time|System time/ { s += $2 } END { print s }' "$OUT/time_$name.txt")
  awk -v n="$name" -v f="$frames" -v w="$best" -v r="$rss" -v c="$cpu" \
    'BEGIN { printf "%-20s %4d frames  wall %7.2f s (best)  %6.1f frames/s  %7.4f s/frame  CPU %7.4f s/frame (last run)  peak RSS %6.1f MiB\n", n, f, w, f / w, w / f, c / f, r / 1024 }'
}

SYNC=("$BIN" nyu sync --quiet --overwrite --step 1)
timed folders-jpg "$FRAMES" "${SYNC[@]}" --raw "$OUT/raw" --out "$OUT/sync"
timed folders-png "$FRAMES" "${SYNC[@]}" --raw "$OUT/raw" --out "$OUT/sync-png" --rgb-format png
timed zip-stored-jpg "$FRAMES" "${SYNC[@]}" --raw "$OUT/zips-stored" --out "$OUT/sync-zs"
timed zip-deflated-jpg "$FRAMES" "${SYNC[@]}" --raw "$OUT/zips-deflated" --out "$OUT/sync-zd"
timed folders-jpg-j1 "$FRAMES" "${SYNC[@]}" --raw "$OUT/raw" --out "$OUT/sync-j1" -j 1

if command -v octave > /dev/null && [ -n "${NYU_TOOLBOX:-}" ]; then
  ls "$OUT/raw" | head -n "$OCTAVE_SCENES" > "$OUT/octave_scenes.txt"
  cat > "$OUT/sync_octave.m" <<'EOF'
% The BTS loop over the toolbox, sequential (BTS ran 6 such loops in parallel).
addpath(getenv('NYU_TOOLBOX'));
raw = getenv('RAW'); dst = getenv('DST');
names = strsplit(strtrim(fileread(getenv('SCENE_LIST'))), "\n");
for s = 1:numel(names)
  name = strtrim(names{s});
  frames = get_synched_frames([raw '/' name]);
  mkdir([dst '/' name]);
  ind = 0;
  for ii = 1:1:numel(frames)
    rgb = imread([raw '/' name '/' frames(ii).rawRgbFilename]);
    if strcmp(frames(ii).rawDepthFilename, 'd-1315166703.129542-2466101449.pgm')
      continue;
    end
    d = swapbytes(imread([raw '/' name '/' frames(ii).rawDepthFilename]));
    [dp, rgbUd] = project_depth_map(d, rgb);
    imwrite(rgbUd, sprintf('%s/%s/rgb_%05d.jpg', dst, name, ind));
    imwrite(uint16(dp * 1000), sprintf('%s/%s/sync_depth_%05d.png', dst, name, ind));
    ind = ind + 1;
  end
end
EOF
  mkdir -p "$OUT/octave"
  RUNS=1 RAW="$OUT/raw" DST="$OUT/octave" SCENE_LIST="$OUT/octave_scenes.txt" \
    timed octave-toolbox "$((OCTAVE_SCENES * 14))" octave --no-gui --quiet "$OUT/sync_octave.m"
  # The same frames through p3d-tools, one worker, for the like-for-like ratio.
  timed p3d-same-frames-j1 "$((OCTAVE_SCENES * 14))" "${SYNC[@]}" --raw "$OUT/raw" --out "$OUT/sync-oct" \
    --scenes "$OUT/octave_scenes.txt" -j 1
  for f in "$OUT"/octave/*/sync_depth_*.png; do
    rel=${f#"$OUT/octave/"}
    cmp -s "$f" "$OUT/sync-oct/$rel" || python3 - "$f" "$OUT/sync-oct/$rel" <<'EOF' || echo "differs: $rel"
import sys, zlib, struct
def pixels(path):
    data = open(path, "rb").read()
    pos, idat = 8, b""
    while pos < len(data):
        n, kind = struct.unpack(">I4s", data[pos:pos + 8])
        if kind == b"IHDR":
            w, h = struct.unpack(">II", data[pos + 8:pos + 16])
        if kind == b"IDAT":
            idat += data[pos + 8:pos + 8 + n]
        pos += 12 + n
    raw, bpp, stride = zlib.decompress(idat), 2, w * 2
    rows, prev = [], bytearray(stride)
    for r in range(h):
        f, line = raw[r * (stride + 1)], bytearray(raw[r * (stride + 1) + 1:(r + 1) * (stride + 1)])
        for i in range(stride):
            a = line[i - bpp] if i >= bpp else 0
            b, c = prev[i], prev[i - bpp] if i >= bpp else 0
            if f == 1: line[i] = (line[i] + a) & 255
            elif f == 2: line[i] = (line[i] + b) & 255
            elif f == 3: line[i] = (line[i] + (a + b) // 2) & 255
            elif f == 4:
                p = a + b - c; pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                line[i] = (line[i] + (a if pa <= pb and pa <= pc else b if pb <= pc else c)) & 255
        rows.append(bytes(line)); prev = line
    return b"".join(rows)
sys.exit(0 if pixels(sys.argv[1]) == pixels(sys.argv[2]) else 1)
EOF
  done
  echo "octave vs p3d-tools sync_depth PNGs compared pixel by pixel (a 'differs' line above for each mismatch)"
else
  echo "octave-toolbox: skipped (install octave and set NYU_TOOLBOX to the toolbox's folder)"
fi
