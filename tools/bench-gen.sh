#!/usr/bin/env bash
# Throughput and peak memory of `patchgraph gen` (release build): uniform
# sampling streamed to LAZ at two sizes. Peak RSS must not grow with N.
#
#   bash tools/bench-gen.sh [SCENE] [FORMATS] [N...]     defaults: block laz 1000000 10000000
#
# Prints one line per run: scene, formats, N, wall seconds of the point stage,
# points/s, CPU seconds of the whole process, points per CPU-second, peak RSS (MiB).
set -euo pipefail
cd "$(dirname "$0")/.."
scene=${1:-block}
formats=${2:-laz}
shift $(( $# > 2 ? 2 : $# )) || true
sizes=("$@")
[ ${#sizes[@]} -eq 0 ] && sizes=(1000000 10000000)
cargo build --release --quiet --bin patchgraph
bin=target/release/patchgraph
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
printf "%-8s %-8s %12s %8s %12s %8s %14s %10s\n" scene formats N seconds points/s cpu_s points/cpu_s peakMiB
for n in "${sizes[@]}"; do
  out="$work/$scene-$n"
  /usr/bin/time -v "$bin" gen "$scene" --mode uniform --n "$n" --noise 0.1 --formats "$formats" \
      --out "$out" --quiet > "$work/stdout" 2> "$work/time"
  secs=$(python3 -c "import json;print(json.load(open('$out/scene.json'))['timing_s']['points'])")
  rss=$(awk '/Maximum resident set size/ {printf "%.1f", $6/1024}' "$work/time")
  cpu=$(awk '/User time|System time/ {s += $NF} END {printf "%.2f", s}' "$work/time")
  pps=$(python3 -c "print(round($n/$secs))")
  ppc=$(python3 -c "print(round($n/$cpu))")
  printf "%-8s %-8s %12d %8.2f %12d %8.2f %14d %10s\n" "$scene" "$formats" "$n" "$secs" "$pps" "$cpu" "$ppc" "$rss"
  rm -rf "$out"
done
