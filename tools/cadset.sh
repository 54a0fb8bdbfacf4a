#!/usr/bin/env bash
# The shared CAD set as judge scenes: each of the 21 meshes in
# ../shared/data/real/cad made into a scene by tools/genmesh.py (200 k
# points, 0.2 % noise, seed 1; generated once, kept), reconstructed, and
# scored by the judge's score.py. Writes OUT_DIR/results.md: per model the
# README's CAD-table columns (Chamfer, normal consistency, crease recall
# and precision at 0.5 %, border lines, boundary loops) and the share of
# the mesh's area whose normal points against the true surface's
# (tools/flipped_area.py; a sheet meshed inside out cannot be zipped to
# its neighbours and keeps its loops). Needs the judge's Python
# requirements. Not part of the test suite.
#
#   tools/cadset.sh [OUT_DIR] [MODEL...]
#   tools/cadset.sh out/cad
#   BIN=/tmp/patchgraph-old tools/cadset.sh out/cad-old sharp_sphere twirl
set -euo pipefail
[ -z "${BIN:-}" ] || BIN=$(realpath "$BIN")
cd "$(dirname "$0")/.."
out=${1:-out/cad}
shift || true
judge=${JUDGE:-../shared/eval}
cad=${CAD:-../shared/data/real/cad}
if [ -n "${BIN:-}" ]; then
  bin=$BIN
else
  bin=target/release/patchgraph
  cargo build --release --quiet
fi
models="trimesh/1002_tray_bottom.STL trimesh/20mm-xyz-cube.stl
trimesh/ADIS16480.STL trimesh/angle_block.STL easy3d/building.off
trimesh/busted.STL meshlab/conrod.stl trimesh/cycloidal.ply
easy3d/domik.obj libigl/fandisk.off trimesh/featuretype.ply
easy3d/house.obj trimesh/idler_riser.STL trimesh/octagonal_pocket.ply
trimesh/plate_holes.STL easy3d/room.obj trimesh/round.stl
libigl/screwdriver.off meshlab/sharp_sphere.off meshlab/trim-star.off
meshlab/twirl.off"
mkdir -p "$out"
rm -f "$out/results.md"
echo "| model | Chamfer | NC | crease R | crease P | border lines | loops | flipped area |" >"$out/results.md"
echo "|---|---|---|---|---|---|---|---|" >>"$out/results.md"
for path in $models; do
  name=$(basename "${path%.*}")
  if [ $# -gt 0 ] && [[ " $* " != *" $name "* ]]; then
    continue
  fi
  scene="$out/scenes/$name"
  if [ ! -f "$scene/scene.json" ]; then
    python3 tools/genmesh.py "$cad/$path" "$scene" --noise 0.2 --n 200000 --seed 1 --formats laz >/dev/null
  fi
  r="$out/$name"
  mkdir -p "$r"
  "$bin" -q reconstruct "$scene/points.laz" -o "$r/mesh.ply" --features "$r/lines.ply" --report "$r/report.json"
  # The judge's featfile metric counts every polyline as a crease.
  "$bin" -q features "$scene/points.laz" -o "$r/creases.ply" --creases-only
  python3 "$judge/score.py" "$r/mesh.ply" --scene "$scene" --features "$r/creases.ply" --json-out "$r/score.json" >/dev/null
  flipped=$(python3 tools/flipped_area.py "$r/mesh.ply" "$scene/gt_mesh.ply")
  python3 - "$name" "$r" "$flipped" >>"$out/results.md" <<'PY'
import json, sys
name, r, flipped = sys.argv[1:4]
s = json.load(open(f"{r}/score.json"))
rep = json.load(open(f"{r}/report.json"))
print(f"| {name} | {s['chamfer']:.2e} | {s['normal_consistency']:.3f} | "
      f"{s['feat_recall_t05'] or 0:.3f} | {s['feat_precision_t05'] or 0:.3f} | "
      f"{rep['border_lines']} | {rep['boundary_loops']} | {flipped} |")
PY
  tail -1 "$out/results.md"
done
