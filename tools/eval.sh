#!/usr/bin/env bash
# Quality table: generate the independent judge's scenes, reconstruct them
# and score the results. Needs the judge (../shared/eval, Python with its
# requirements) and a release build. Not part of the test suite.
#
#   tools/eval.sh [OUT_DIR] [SCENES] [NOISES]
#   tools/eval.sh out/eval "cube block fandisk room" "0 0.2 0.4 0.8"
#   SEEDS="1 2 3" tools/eval.sh out/eval3 "block room" 0.2
#   MODE=tls tools/eval.sh out/tls "room block" 0.2
#   RARGS="--tiles 4x4 --set tiling.mesh=tiles --set tiling.halo_factor=2" \
#     tools/eval.sh out/t4 "block room" 0.2
#   SEEDS="1 2 3" PSEEDS="0 11 12 13" tools/eval.sh out/p4 block 0.2
#   BIN=/tmp/patchgraph-old tools/eval.sh out/old block 0.2
#
# Writes OUT_DIR/results.md (one markdown row per scene, noise level and
# seed) and keeps every mesh, feature file and report next to it. With more
# than one seed it also writes OUT_DIR/means.md: per scene and noise level
# the mean and the range over the seeds of the columns that decide the
# targets. One seed's crease precision swings by ±0.05 on the same scene,
# so a change smaller than that needs the means. Boundary edges are there
# besides the loop count: a slit that reaches a true border joins its loop
# and adds edges, not loops (the room at 4×4, session 25: 180 edges more
# per run on the same two loops). The Hausdorff distance is there for
# flaps: a sheet grown a few ρ past the data moves no mean (the room at
# 4×4, session 26: a 20 cm flap above a wall's top doubled it, Chamfer
# within 1 %).
#
# PSEEDS reconstructs every scene once per patch seed (`patch.seed`, the
# random draw of the patch initialisation; default 0 only), patch seed P
# into the scene's subdirectory pP; the means are then over scenes and
# patch seeds. On the judge's block one input's false crease length ranges
# 0.3-2.5 m over four patch seeds, so comparing two pipelines (tiled
# against untiled) on one draw each compares lottery tickets.
set -euo pipefail
# A relative BIN is relative to the caller's directory.
[ -z "${BIN:-}" ] || BIN=$(realpath "$BIN")
cd "$(dirname "$0")/.."
out=${1:-out/eval}
scenes=${2:-"cube block fandisk room"}
noises=${3:-"0 0.2 0.4 0.8"}
seeds=${SEEDS:-1}
pseeds=${PSEEDS:-0}
judge=${JUDGE:-../shared/eval}
n=${N:-200000}
# The judge's sampling: uniform, tls (terrestrial scanners) or als (airborne).
mode=${MODE:-uniform}
# Extra arguments for `reconstruct` (a forced tiling, --set overrides).
read -r -a rargs <<<"${RARGS:-}"
# BIN: a patchgraph binary to judge instead of this checkout's release build
# (so a build in the checkout cannot change the binary mid-run).
if [ -n "${BIN:-}" ]; then
  bin=$BIN
else
  bin=target/release/patchgraph
  cargo build --release --quiet
fi
mkdir -p "$out"
rm -f "$out/results.md" "$out/means.md"
for s in $scenes; do
  for z in $noises; do
    for seed in $seeds; do
      # Seed 1 keeps the directory name of single-seed runs.
      d="$out/${s}_n${z}"
      [ "$seed" = 1 ] || d="${d}_s${seed}"
      if [ ! -f "$d/scene.json" ]; then
        python3 "$judge/gen.py" "$s" --mode "$mode" --n "$n" --noise "$z" --seed "$seed" --formats laz --out "$d" >/dev/null
      fi
      for p in $pseeds; do
        # Patch seed 0 writes into the scene's directory as before.
        r="$d"
        [ "$p" = 0 ] || r="$d/p$p"
        mkdir -p "$r"
        "$bin" -q reconstruct "$d/points.laz" -o "$r/mesh.ply" --features "$r/lines.ply" --report "$r/report.json" \
          --set "patch.seed=$p" ${rargs[@]+"${rargs[@]}"}
        # The judge's featfile metric counts every polyline as a crease, so it
        # gets the crease lines alone (lines.ply also holds the borders).
        "$bin" -q features "$d/points.laz" -o "$r/creases.ply" --creases-only --set "patch.seed=$p"
        python3 "$judge/score.py" "$r/mesh.ply" --scene "$d" --features "$r/creases.ply" \
          --label "${s} ${z}% seed ${seed} patch seed ${p}" --md "$out/results.md" --json-out "$r/score.json" >/dev/null
      done
    done
  done
done
cat "$out/results.md"
if [ "$(echo $seeds $pseeds | wc -w)" -gt 2 ]; then
  python3 - "$out" "$scenes" "$noises" "$seeds" "$pseeds" <<'PY'
import json, os, sys
out, scenes, noises, seeds, pseeds = sys.argv[1], *(a.split() for a in sys.argv[2:])
cols = [("chamfer", "CD", "{:.2e}"), ("hausdorff", "Hausdorff", "{:.4f}"),
        ("normal_consistency", "NC", "{:.4f}"),
        ("feat_recall_t05", "crease R", "{:.3f}"), ("feat_precision_t05", "crease P", "{:.3f}"),
        ("boundary_loops", "loops", "{:.1f}"), ("boundary_edges", "border edges", "{:.0f}"),
        ("nonmanifold_edges", "nm edges", "{:.0f}")]
def val(r, k):
    v = r.get(k)
    return None if v is None else float(v)
rows = ["| scene | noise | runs | " + " | ".join(c[1] for c in cols) + " |",
        "|---|---|---|" + "---|" * len(cols)]
for s in scenes:
    for z in noises:
        rs = []
        for seed in seeds:
            d = os.path.join(out, f"{s}_n{z}" + ("" if seed == "1" else f"_s{seed}"))
            for p in pseeds:
                r = d if p == "0" else os.path.join(d, f"p{p}")
                with open(os.path.join(r, "score.json")) as f:
                    rs.append(json.load(f))
        cells = []
        for k, _, fmt in cols:
            v = [x for x in (val(r, k) for r in rs) if x is not None]
            cells.append("–" if not v else
                         fmt.format(sum(v) / len(v)) + " (" + fmt.format(min(v)) + "–" + fmt.format(max(v)) + ")")
        rows.append(f"| {s} | {z}% | {len(rs)} | " + " | ".join(cells) + " |")
text = "\n".join(rows) + "\n"
open(os.path.join(out, "means.md"), "w").write(text)
print(text)
PY
fi
