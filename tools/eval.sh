#!/usr/bin/env bash
# Quality table: generate the independent judge's scenes, reconstruct them
# and score the results. Needs the judge (../shared/eval, Python with its
# requirements) and a release build. Not part of the test suite.
#
#   tools/eval.sh [OUT_DIR] [SCENES] [NOISES]
#   tools/eval.sh out/eval "cube block fandisk room" "0 0.2 0.4 0.8"
#
# Writes OUT_DIR/results.md (one markdown row per scene and noise level) and
# keeps every mesh, feature file and report next to it.
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-out/eval}
scenes=${2:-"cube block fandisk room"}
noises=${3:-"0 0.2 0.4 0.8"}
judge=${JUDGE:-../shared/eval}
n=${N:-200000}
bin=target/release/patchgraph
cargo build --release --quiet
mkdir -p "$out"
rm -f "$out/results.md"
for s in $scenes; do
  for z in $noises; do
    d="$out/${s}_n${z}"
    if [ ! -f "$d/scene.json" ]; then
      python3 "$judge/gen.py" "$s" --mode uniform --n "$n" --noise "$z" --seed 1 --formats laz --out "$d" >/dev/null
    fi
    "$bin" -q reconstruct "$d/points.laz" -o "$d/mesh.ply" --features "$d/lines.ply" --report "$d/report.json"
    # The judge's featfile metric counts every polyline as a crease, so it
    # gets the crease lines alone (lines.ply also holds the borders).
    "$bin" -q features "$d/points.laz" -o "$d/creases.ply" --creases-only
    python3 "$judge/score.py" "$d/mesh.ply" --scene "$d" --features "$d/creases.ply" \
      --label "${s} ${z}%" --md "$out/results.md" --json-out "$d/score.json" >/dev/null
  done
done
cat "$out/results.md"
