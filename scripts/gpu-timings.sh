#!/usr/bin/env bash
# GPU timings of the wgpu backend (issue 22): builds `bench` with the wgpu feature, then runs
# `bench perf` (CPU and wgpu) and the paper preset's full protocol on wgpu, writing everything
# under OUT (default gpu-timings/); compare OUT/paper with results/baselines/paper.json through
# `bench compare`:
#
#   OUT/adapters.txt          the adapters wgpu sees (vulkaninfo --summary when installed)
#   OUT/perf/perf.json, perf.md   bench perf --backend all (paper preset)
#   OUT/paper/                bench run --preset paper --backend wgpu (results, report)
#   OUT/paper.time            wall-clock seconds of that run
#
# Usage: scripts/gpu-timings.sh [OUT] [extra bench run flags...]
# On a machine without a hardware adapter the run refuses with the adapters it tried; set
# GGBENCH_WGPU_ADAPTER=<name> to take a named (e.g. software) adapter instead.
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-gpu-timings}"
shift || true
mkdir -p "$out"

cargo build --release -p harness --features wgpu
bench=target/release/bench

{ command -v vulkaninfo >/dev/null && vulkaninfo --summary 2>/dev/null || echo "vulkaninfo not installed"; } \
  > "$out/adapters.txt"
nvidia-smi >> "$out/adapters.txt" 2>/dev/null || true

"$bench" perf --backend all --out "$out/perf"

start=$(date +%s)
"$bench" run --preset paper --backend wgpu --out "$out/paper" "$@" | tee "$out/paper.stdout"
end=$(date +%s)
echo "$((end - start))" > "$out/paper.time"
echo "paper preset on wgpu: $((end - start)) s; results in $out/paper"
