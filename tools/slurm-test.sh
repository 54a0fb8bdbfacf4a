#!/usr/bin/env bash
# `patchgraph slurm` on a real single-node SLURM cluster (issue #7). Run by .ci/run, as root.
#
# 1. Install slurm-wlm + munge (Debian packages) and start munged, slurmctld, slurmd on localhost
#    (tools/slurm-local.sh). Only if the packages cannot be installed does this skip, loudly.
# 2. Chain mechanics (tests/slurm_cluster.rs with PATCHGRAPH_SLURM_TEST=1): the generated chain under sbatch
#    with a stand-in for the stage commands, a running tile task cancelled, --resubmit-failed, same bytes.
# 3. The real stages: gen block scene → plan --tiles 2x2 → patchgraph slurm --submit → poll squeue → cmp with
#    a local `patchgraph reconstruct --tiles 2x2`; then again with a tile task cancelled (scancel JOB_INDEX)
#    and `--resubmit-failed --submit`, which must give the same bytes and rerun only the cancelled tasks.
#    Needs the tile/stitch/merge stage commands in this build; without them this part is skipped, loudly.
#
# Prints the time of each part. Stops the daemons it started on exit (KEEP_SLURM=1 keeps them).
# PARTS="mechanics real" (default) selects the parts; CARGO_TARGET_DIR is honoured.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT="$PWD"
t_start=$SECONDS

loud() { printf '\n%s\n!!! %s\n%s\n\n' "!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!" "$*" \
  "!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!!"; }

echo "== slurm: install and start a single-node cluster"
if ! bash tools/slurm-local.sh install; then
  loud "SKIPPED the SLURM tests: slurm-wlm/munge could not be installed with apt-get on this machine"
  exit 0
fi
started=0
cleanup() { [ "$started" = 1 ] && [ "${KEEP_SLURM:-0}" != 1 ] && bash "$ROOT/tools/slurm-local.sh" stop || true; }
trap cleanup EXIT
already_up=0
sinfo -h -o %T 2>/dev/null | grep -qE 'idle|mix|alloc' && already_up=1
bash tools/slurm-local.sh start
[ "$already_up" = 1 ] || started=1
echo "slurm ready after $((SECONDS - t_start)) s"

PARTS="${PARTS:-mechanics real}"
if [[ " $PARTS " == *" mechanics "* ]]; then
  echo "== slurm: chain mechanics with a stand-in stage"
  t1=$SECONDS
  PATCHGRAPH_SLURM_TEST=1 cargo test --test slurm_cluster -- --nocapture
  echo "chain mechanics: $((SECONDS - t1)) s"
fi
[[ " $PARTS " == *" real "* ]] || exit 0

echo "== slurm: the real stages"
cargo build --release --bin patchgraph
PG="${CARGO_TARGET_DIR:-$ROOT/target}/release/patchgraph"
missing=()
for s in plan bucket tile stitch merge; do
  "$PG" "$s" --help >/dev/null 2>&1 || missing+=("$s")
done
"$PG" reconstruct --help 2>/dev/null | grep -q -- '--tiles' || missing+=("reconstruct --tiles")
if [ "${#missing[@]}" -gt 0 ]; then
  loud "SKIPPED the real-stage SLURM test: this build lacks: ${missing[*]} (issue #6 not merged yet)"
  echo "slurm test total: $((SECONDS - t_start)) s"
  exit 0
fi

T=$(mktemp -d /tmp/pg-slurm.XXXXXX)
chmod 755 "$T"
"$PG" -q gen block --n 60000 --noise 0.2 --out "$T/scene" --formats laz >/dev/null
IN="$T/scene/points.laz"
# sigma = "auto": `plan` measures sigma the way `reconstruct --tiles` does,
# so the SLURM chain and the local run must give the same bytes. Per-tile
# meshing (auto would mesh 60 k points in one process) puts the mesh job
# array into the chain.
SET=(--set tiling.mesh=tiles)

# wait_chain WORK: poll squeue until every job in WORK/slurm/jobs.json has left the queue (not sbatch --wait).
job_ids() { grep -o '"job_id": *"[0-9]*"' "$1/slurm/jobs.json" | grep -o '[0-9]*' | paste -sd, -; }
# gone IDS: true once squeue answers cleanly with nothing (or "Invalid job id": purged). A failing squeue
# (a busy slurmctld timing out) is not an empty queue.
gone() {
  local out err rc=0
  err=$(mktemp); out=$(squeue -h -j "$1" 2>"$err") || rc=$?
  if [ "$rc" = 0 ]; then [ -z "$out" ] && rm -f "$err" && return 0
  elif grep -q "Invalid job id" "$err"; then rm -f "$err"; return 0; fi
  rm -f "$err"; return 1
}
wait_chain() {
  local ids; ids=$(job_ids "$1")
  local t0=$SECONDS
  until gone "$ids"; do
    if [ $((SECONDS - t0)) -gt 900 ]; then echo "FAIL: chain still queued after 900 s" >&2; squeue >&2; return 1; fi
    sleep 0.5
  done
}
show_logs() { for f in "$1"/slurm/logs/*.log; do echo "--- $f"; tail -n 5 "$f"; done; }

echo "-- local reference: reconstruct --tiles 2x2"
t2=$SECONDS
"$PG" -q "${SET[@]}" reconstruct "$IN" --tiles 2x2 --work "$T/local.pgwork" -o "$T/local.ply"
echo "local reconstruct: $((SECONDS - t2)) s"

echo "-- clean chain under SLURM"
t3=$SECONDS
W1="$T/work one"
"$PG" -q "${SET[@]}" plan "$IN" --work "$W1" --tiles 2x2
"$PG" "${SET[@]}" slurm --work "$W1" --submit
wait_chain "$W1"
if ! cmp "$W1/mesh.ply" "$T/local.ply"; then show_logs "$W1"; echo "FAIL: SLURM mesh differs from local" >&2; exit 1; fi
echo "clean SLURM chain: $((SECONDS - t3)) s, mesh identical to local ($(stat -c %s "$T/local.ply") bytes)"
# The chain had a mesh job array, and it meshed every tile.
ls "$W1"/slurm/*-mesh.sbatch >/dev/null 2>&1 || { show_logs "$W1"; echo "FAIL: no mesh job array in the chain" >&2; exit 1; }
nmesh=$(find "$W1/mesh" -name 't*.pgmesh' | wc -l)
[ "$nmesh" = 4 ] || { echo "FAIL: $nmesh tile meshes from the mesh array, expected 4" >&2; exit 1; }
echo "mesh job array: 4 tile meshes"


echo "-- chain with a cancelled tile task, then --resubmit-failed"
t4=$SECONDS
W2="$T/work two"
"$PG" -q "${SET[@]}" plan "$IN" --work "$W2" --tiles 2x2
"$PG" "${SET[@]}" slurm --work "$W2" --submit
TILE=$(grep -B1 -A3 '"stage": *"tile"' "$W2/slurm/jobs.json" | grep -o '"job_id": *"[0-9]*"' | grep -o '[0-9]*' | head -1)
# Task 3 is cancelled as soon as it exists (pending or running: 2 CPUs, 4 tasks); task 1 once it runs.
scancel "${TILE}_3"
for _ in $(seq 1 100); do
  squeue -h -r -j "$TILE" -o '%i %T' | grep -q "^${TILE}_1 RUNNING" && break; sleep 0.1
done
sleep 0.3   # RUNNING shows before slurmd tracks the script; a kill in that window is lost (linuxproc)
scancel "${TILE}_1"
until gone "$TILE"; do sleep 0.3; done
out=$("$PG" "${SET[@]}" slurm --work "$W2" --resubmit-failed --submit)
echo "$out"
arr=$(echo "$out" | grep -o 'submitted tile job [0-9]* --array=[0-9,-]*' | sed 's/.*--array=//')
case "$arr" in
  3|1,3) ;;
  *) echo "FAIL: expected the cancelled tile tasks (3, or 1,3 if 1 was cancelled in time) resubmitted, got '$arr'" >&2; exit 1 ;;
esac
wait_chain "$W2"
if ! cmp "$W2/mesh.ply" "$T/local.ply"; then show_logs "$W2"; echo "FAIL: resumed SLURM mesh differs" >&2; exit 1; fi
echo "resubmitted tiles: $arr; resumed chain: $((SECONDS - t4)) s, mesh identical to local"
rm -rf "$T"
echo "slurm test total: $((SECONDS - t_start)) s"
