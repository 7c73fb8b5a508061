#!/bin/bash
# `make test-slurm`: the array jobs of examples/slurm/ under a real Slurm, on a one-node
# cluster on this machine, each output checked against a single-process run.
#
#   examples/slurm/test-slurm.sh /var/tmp/p3d-target/release/p3d-tools [testweights.safetensors]
#
# Installs slurm-wlm and munge from Debian (apt-get) when missing, starts munged,
# slurmctld and slurmd in a scratch folder (their own key, socket, state and logs,
# listening on 127.0.0.1; nothing outside the machine and nothing under /etc), submits
# nyu_sync.sbatch, kitti_completed.sbatch (inpaint over a list), eval_shards.sbatch and,
# given weights, infer_shards.sbatch followed by eval_shards.sbatch (afterok) on the
# fixtures, waits for them, compares every output with one process's, merges the
# eval shards with `eval --from-scores` (against one run's JSON, bootstrap included; a
# lost shard and a shard given twice must be errors naming them) and stops the daemons
# it started, also when a step fails. Needs root (apt-get, the daemons' users).
set -euo pipefail
BIN=$(realpath "${1:?usage: test-slurm.sh path/to/p3d-tools [weights.safetensors]}")
WEIGHTS=${2:+$(realpath "$2")}
HERE=$(cd "$(dirname "$0")" && pwd)
REPO=$(cd "$HERE/../.." && pwd)
[ "$(id -u)" = 0 ] || { echo "test-slurm: run as root (apt-get, munged, slurmd)" >&2; exit 2; }
if ! command -v slurmctld > /dev/null || ! command -v munged > /dev/null; then
  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq slurm-wlm munge
fi

W=$(mktemp -d /tmp/p3d-slurm.XXXXXX)
D=$W/cluster
mkdir -p "$D/munge" "$D/state" "$D/spool"
chmod 700 "$D/munge"
stop() {
  # Only the daemons this script started, by the pids they wrote; then up to 10 s for
  # each to exit (a zombie, which the container's init may never reap, has exited).
  local f pid
  for f in "$D/slurmd.pid" "$D/slurmctld.pid" "$D/munge/munged.pid"; do
    [ -s "$f" ] || continue
    pid=$(cat "$f")
    kill "$pid" 2> /dev/null || continue
    for _ in $(seq 50); do
      grep -qs '^State:[[:space:]]*[^Z]' "/proc/$pid/status" || break
      sleep 0.2
    done
  done
}
fail() {
  echo "test-slurm: FAILED: $* (the files are left in $W)" >&2
  for log in "$D"/*.log "$W"/jobs/*.log; do
    [ -f "$log" ] && { echo "--- $log" >&2; tail -n 20 "$log" >&2; }
  done
  exit 1
}
trap stop EXIT

# munge: a fresh key, its own socket.
dd if=/dev/urandom of="$D/munge/munge.key" bs=1024 count=1 status=none
chmod 400 "$D/munge/munge.key"
munged --force --socket="$D/munge/munge.socket" --key-file="$D/munge/munge.key" \
  --pid-file="$D/munge/munged.pid" --log-file="$D/munge/munged.log" --seed-file="$D/munge/munged.seed"

HOST=$(hostname -s)
CPUS=$(nproc)
MEM=$(( $(awk '/MemTotal/ {print $2}' /proc/meminfo) / 1024 / 2 ))
# Two free ports (not Slurm's defaults), so that neither a real installation on the
# machine nor a second run of this test beside it is disturbed.
read -r CTLD_PORT D_PORT < <(python3 -c '
import socket
s = [socket.socket() for _ in range(2)]
for x in s: x.bind(("127.0.0.1", 0))
print(*[x.getsockname()[1] for x in s])')
sed -e "s|@HOST@|$HOST|g" -e "s|@DIR@|$D|g" -e "s|@CPUS@|$CPUS|g" -e "s|@MEM@|$MEM|g" \
    -e "s|@CTLD_PORT@|$CTLD_PORT|g" -e "s|@D_PORT@|$D_PORT|g" "$HERE/slurm.conf.in" > "$D/slurm.conf"
export SLURM_CONF=$D/slurm.conf
slurmctld -c -f "$SLURM_CONF"
slurmd -c -f "$SLURM_CONF" -N "$HOST"
for _ in $(seq 60); do
  sinfo -h -N -o '%T' 2> /dev/null | grep -qE '^(idle|mixed|allocated)' && break
  sleep 1
done
sinfo -h -N -o '%T' | grep -qE '^(idle|mixed|allocated)' || fail "the node did not come up"
echo "test-slurm: cluster up ($HOST, $CPUS CPUs)"

mkdir -p "$W/jobs"
cd "$W/jobs"
export P3D=$BIN
# Submits an array and waits for it; the directives' sizes are a real cluster's, so the
# command line fits them to this node (it overrides #SBATCH; kitti_completed.sbatch asks
# --mem-per-cpu=1G, which fits, and may not be given --mem besides).
submit() {
  sbatch --wait --quiet --chdir="$W/jobs" --cpus-per-task=1 "$@" \
    || fail "sbatch $* (exit $?)"
}

# 1. nyu sync (task I owns every N-th scene), then the final pass the script's comment asks for.
SINGLE=$W/single
"$BIN" nyu sync --raw "$REPO/fixtures/nyu_raw/raw" --out "$SINGLE/nyu/sync" \
  --completed "$SINGLE/nyu/completed" --quiet 2> /dev/null
RAW=$REPO/fixtures/nyu_raw/raw OUT=$W/slurm/nyu/sync COMPLETED=$W/slurm/nyu/completed \
  submit --array=0-1 --mem=1G "$HERE/nyu_sync.sbatch"
"$BIN" nyu sync --raw "$REPO/fixtures/nyu_raw/raw" --out "$W/slurm/nyu/sync" \
  --completed "$W/slurm/nyu/completed" --quiet 2> /dev/null
diff -r "$SINGLE/nyu" "$W/slurm/nyu" > /dev/null || fail "nyu_sync.sbatch differs from one process"
echo "test-slurm: nyu_sync.sbatch (2 tasks) = one process"

# 2. inpaint over a list (kitti_completed.sbatch): three frames of BTS's layout, 3 tasks.
KF=$REPO/fixtures/kitti_completion
mk_kitti() {
  local root=$1
  : > "$root.txt"
  for f in 5 6 7; do
    local name rgb depth
    name=$(printf '%010d.png' "$f")
    rgb=2011_09_26/2011_09_26_drive_0001_sync/image_02/data/$name
    depth=2011_09_26_drive_0001_sync/proj_depth/groundtruth/image_02/$name
    mkdir -p "$(dirname "$root/raw/$rgb")" "$(dirname "$root/annotated/$depth")"
    cp "$KF/rgb_0000000005.png" "$root/raw/$rgb"
    cp "$KF/depth_0000000005.png" "$root/annotated/$depth"
    echo "$rgb $depth 721.5377" >> "$root.txt"
  done
}
mk_kitti "$SINGLE/kitti"
mk_kitti "$W/slurm/kitti"
"$BIN" inpaint --list "$SINGLE/kitti.txt" --root "$SINGLE/kitti/raw" --depth-root "$SINGLE/kitti/annotated" \
  --out-dir "$SINGLE/kitti/annotated" --out-layout completed --depth-scale 256 --quiet 2> /dev/null
LIST=$W/slurm/kitti.txt RAW=$W/slurm/kitti/raw ANNOTATED=$W/slurm/kitti/annotated \
  submit --array=0-2 "$HERE/kitti_completed.sbatch"
diff -r "$SINGLE/kitti" "$W/slurm/kitti" > /dev/null || fail "kitti_completed.sbatch differs from one process"
echo "test-slurm: kitti_completed.sbatch (3 tasks) = one process"

# 3. eval per shard, merged: the sparse KITTI maps against their fills (a pairs CSV, 3
#    tasks) and the NYU sync maps against theirs (two folders, 2 tasks).
PAIRS=$W/pairs.csv
{
  echo "id,gt,pred"
  for f in 5 6 7; do
    name=$(printf '%010d.png' "$f")
    echo "kitti/$f,slurm/kitti/annotated/2011_09_26_drive_0001_sync/proj_depth/groundtruth/image_02/$name,slurm/kitti/annotated/2011_09_26_drive_0001_sync/proj_depth/completed/image_02/$name"
  done
} > "$PAIRS"
# eval_check NAME TASKS INPUT_FLAGS... : one run, the array, the merge, compared.
eval_check() {
  local name=$1 tasks=$2
  shift 2
  local settings=(--dataset "$DATASET" --protocol "$PROTOCOL" "$@")
  "$BIN" eval "${settings[@]}" --bootstrap 200 --quiet --json "$W/$name-single.json" > /dev/null 2>&1 \
    || fail "eval over all of $name"
  OUT=$W/scores-$name submit --array=0-$((tasks - 1)) --mem=1G "$HERE/eval_shards.sbatch"
  "$BIN" eval "${settings[@]}" --from-scores "$W/scores-$name"/shard_*.csv --bootstrap 200 --quiet \
    --json "$W/$name-merged.json" > /dev/null 2>&1 || fail "eval --from-scores ($name)"
  cmp -s "$W/$name-single.json" "$W/$name-merged.json" || fail "$name: the merged shards' JSON differs from one run's"
  echo "test-slurm: eval_shards.sbatch ($name, $tasks tasks) merged by eval --from-scores = one run (bootstrap included)"
}
export DATASET=kitti PROTOCOL=bts PAIRS GT= PRED=
eval_check kitti 3 --pairs "$PAIRS"
export DATASET=nyu PROTOCOL=bts PAIRS= GT=$W/slurm/nyu/sync PRED=$W/slurm/nyu/completed
eval_check nyu 2 --gt "$GT" --pred "$PRED"
# 4. infer per shard, then eval per shard once the infer array has ended (afterok), merged:
#    P3Depth (the test weights p3d-testweights-v1, a full ResNet-101) on the NYU sync frames
#    of every 4th raw frame, 2 tasks of 1 CPU each, against one process on all the CPUs.
if [ -n "$WEIGHTS" ]; then
  "$BIN" nyu sync --raw "$REPO/fixtures/nyu_raw/raw" --out "$W/infer-set" --step 4 --quiet 2> /dev/null
  LIST=$W/infer-set/nyudepthv2_train_files_with_gt.txt
  frames=$(wc -l < "$LIST")
  "$BIN" infer --checkpoint "$WEIGHTS" --input "$LIST" --root "$W/infer-set" --out "$SINGLE/pred" \
    --dataset nyu --prepared-cache off --quiet 2> /dev/null || fail "infer over all frames"
  job=$(CHECKPOINT=$WEIGHTS INPUT=$LIST ROOT=$W/infer-set OUT=$W/slurm/pred PREPARED=off \
    sbatch --parsable --chdir="$W/jobs" --cpus-per-task=1 --mem=2G --array=0-1 "$HERE/infer_shards.sbatch") \
    || fail "sbatch infer_shards.sbatch"
  export DATASET=nyu PROTOCOL=p3depth PAIRS=$LIST GT=$W/infer-set PRED=$W/slurm/pred
  "$BIN" eval --dataset nyu --protocol p3depth --pairs "$LIST" --gt "$GT" --pred "$SINGLE/pred" \
    --bootstrap 200 --quiet --json "$W/infer-single.json" > /dev/null 2>&1 || fail "eval of one process's predictions"
  OUT=$W/scores-infer submit --dependency="afterok:${job%%;*}" --kill-on-invalid-dep=yes --array=0-1 --mem=1G "$HERE/eval_shards.sbatch"
  diff -r "$SINGLE/pred" "$W/slurm/pred" > /dev/null || fail "infer_shards.sbatch's predictions differ from one process's"
  "$BIN" eval --dataset nyu --protocol p3depth --pairs "$LIST" --gt "$GT" --pred "$PRED" \
    --from-scores "$W/scores-infer"/shard_*.csv --bootstrap 200 --quiet --json "$W/infer-merged.json" \
    > /dev/null 2>&1 || fail "eval --from-scores (infer)"
  cmp -s "$W/infer-single.json" "$W/infer-merged.json" || fail "infer: the merged shards' JSON differs from one run's"
  echo "test-slurm: infer_shards.sbatch ($frames frames, 2 tasks) = one process; eval_shards.sbatch after it (afterok), merged = one run"
else
  echo "test-slurm: infer_shards.sbatch NOT run: no weights given (make test-slurm writes the test weights)" >&2
fi
# A lost task and a task's scores given twice.
KITTI=(--dataset kitti --protocol bts --pairs "$W/pairs.csv")
if err=$("$BIN" eval "${KITTI[@]}" --from-scores "$W/scores-kitti/shard_0.csv" \
    "$W/scores-kitti/shard_2.csv" --quiet 2>&1 > /dev/null); then
  fail "a lost shard was not noticed"
fi
grep -q "kitti/6" <<< "$err" || fail "the lost shard's error does not name its image: $err"
if err=$("$BIN" eval "${KITTI[@]}" --from-scores "$W/scores-kitti/shard_1.csv" "$W/scores-kitti/shard_1.csv" \
    --quiet 2>&1 > /dev/null); then
  fail "a shard given twice was not noticed"
fi
grep -q "is in both" <<< "$err" || fail "the duplicated shard's error: $err"
echo "test-slurm: a lost shard and a shard given twice are errors naming them"
stop
trap - EXIT
rm -rf "$W"
echo "test-slurm: all passed"
