#!/usr/bin/env bash
# Table III of the wgpu backend against the CPU backend over several seeds (issue 22). Table
# III's rows are one trial per scene, so one run cannot tell a backend difference from float
# rounding amplified by training and grasping; over seeds (each a different scene) the paired
# differences can. For each seed, runs `bench run --preset smoke --tables 3` on both backends
# (flags after the seed count go to both runs; default `--resolution 160x120`, so that a
# software adapter takes minutes), then prints per metric and method the per-seed values, the
# mean paired difference (wgpu - cpu) with a 95 % t interval, and the CPU runs' spread over
# seeds.
#
# Usage: scripts/backend-agreement.sh OUT SEEDS [bench run flags...]
# Needs python3 (standard library only) and a wgpu adapter (GGBENCH_WGPU_ADAPTER=llvmpipe
# without a GPU).
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:?usage: scripts/backend-agreement.sh OUT SEEDS [bench run flags...]}"
seeds="${2:?usage: scripts/backend-agreement.sh OUT SEEDS [bench run flags...]}"
shift 2
flags=("$@")
if [ ${#flags[@]} -eq 0 ]; then flags=(--resolution 160x120); fi
mkdir -p "$out"

cargo build --release -p harness --features wgpu --bin bench
bench="$out/bench"
cp target/release/bench "$bench"

for ((seed = 0; seed < seeds; seed++)); do
  for backend in cpu wgpu; do
    dir="$out/$backend-$seed"
    if [ -f "$dir/results.json" ]; then continue; fi
    start=$(date +%s)
    "$bench" run --preset smoke --tables 3 --seed "$seed" --backend "$backend" "${flags[@]}" \
      --out "$dir" > "$out/$backend-$seed.log" 2>&1
    echo "seed $seed $backend: $(( $(date +%s) - start )) s"
  done
done

python3 - "$out" "$seeds" <<'PY'
import json, math, statistics, sys
out, seeds = sys.argv[1], int(sys.argv[2])
# Two-sided 95 % Student t quantiles by degrees of freedom.
T95 = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365, 8: 2.306,
       9: 2.262, 10: 2.228, 15: 2.131, 20: 2.086, 30: 2.042}
def t95(df):
    return T95.get(df) or T95[max(k for k in T95 if k <= df)]
rows = {}
for seed in range(seeds):
    for backend in ("cpu", "wgpu"):
        r = json.load(open(f"{out}/{backend}-{seed}/results.json"))
        for row in r["table3"]:
            for metric in ("moved_object_iou", "second_grasp_success", "psnr_db", "depth_error_m"):
                v = row.get(metric)
                if v is not None:
                    rows.setdefault((metric, row["method"]), {}).setdefault(backend, {})[seed] = v
print(f"| metric | method | seeds | cpu per seed | wgpu per seed | mean wgpu - cpu | 95 % CI | cpu sd over seeds |")
print("|---|---|---:|---|---|---:|---|---:|")
for (metric, method), by in sorted(rows.items()):
    paired = sorted(set(by.get("cpu", {})) & set(by.get("wgpu", {})))
    if not paired:
        continue
    c = [by["cpu"][s] for s in paired]
    g = [by["wgpu"][s] for s in paired]
    d = [b - a for a, b in zip(c, g)]
    mean = statistics.fmean(d)
    if len(d) > 1:
        half = t95(len(d) - 1) * statistics.stdev(d) / math.sqrt(len(d))
        ci = f"[{mean - half:+.4f}, {mean + half:+.4f}]"
        sd = f"{statistics.stdev(c):.4f}"
    else:
        ci, sd = "-", "-"
    fmt = lambda xs: " ".join(f"{x:.3f}" for x in xs)
    print(f"| {metric} | {method} | {len(d)} | {fmt(c)} | {fmt(g)} | {mean:+.4f} | {ci} | {sd} |")
PY
