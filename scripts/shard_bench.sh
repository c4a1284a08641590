#!/usr/bin/env bash
# What sharding costs: for each workload, the wall time of one render, then of N = 2, 4, 8
# shards run one after another on this machine (each a whole `rtxc` process: scene load,
# BVH build, JIT compile, its share of the launch, its part file), and of the merge; each
# merged image is checked against the single render byte for byte.
#
#   cargo build --release -p rtxc && bash scripts/shard_bench.sh
#
# Per shard overhead = (sum of the N shards' times - one render's time) / (N - 1): what
# each extra process adds. BENCHMARKS.md section 10 has the figures and the speed-up model.
set -euo pipefail
cd "$(dirname "$0")/.."
rtxc=${RTXC:-target/release/rtxc}
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT

now() { date +%s.%N; }
secs() { awk -v a="$1" -v b="$2" 'BEGIN { printf "%.3f", b - a }'; }

bench() {
    local name=$1 scene=$2 split=$3
    shift 3
    local t0 t1 whole
    t0=$(now)
    "$rtxc" render "$scene" -o "$out/$name.exr" "$@" 2>/dev/null
    t1=$(now)
    whole=$(secs "$t0" "$t1")
    echo "$name ($split): one render $whole s"
    for n in 2 4 8; do
        local sum=0 max=0 min=1e9 parts=()
        for ((k = 0; k < n; k++)); do
            t0=$(now)
            "$rtxc" render "$scene" --shard "$k/$n" --split "$split" -o "$out/part-$k.exr" "$@" 2>/dev/null
            t1=$(now)
            local t
            t=$(secs "$t0" "$t1")
            sum=$(awk -v a="$sum" -v b="$t" 'BEGIN { print a + b }')
            max=$(awk -v a="$max" -v b="$t" 'BEGIN { print (b > a) ? b : a }')
            min=$(awk -v a="$min" -v b="$t" 'BEGIN { print (b < a) ? b : a }')
            parts+=("$out/part-$k.exr")
        done
        t0=$(now)
        "$rtxc" merge "${parts[@]}" -o "$out/merged.exr" 2>/dev/null
        t1=$(now)
        cmp -s "$out/merged.exr" "$out/$name.exr" || { echo "$name: N=$n merged differs" >&2; exit 1; }
        awk -v n="$n" -v sum="$sum" -v max="$max" -v min="$min" -v whole="$whole" -v merge="$(secs "$t0" "$t1")" 'BEGIN {
            printf "  N=%d: shards %.3f s in all (slowest %.3f, fastest %.3f), merge %.3f s, overhead per shard %.3f s; merged = one render\n",
                n, sum, max, min, merge, (sum - whole) / (n - 1) }'
        rm -f "${parts[@]}"
    done
}

# What every process pays whatever its share: start, scene load, BVH build, JIT compile and
# writing an 8x8 image (the fastest of three).
fixed() {
    local best=1e9 t0 t1
    for _ in 1 2 3; do
        t0=$(now)
        "$rtxc" render "$1" --size 8x8 -o "$out/fixed.exr" 2>/dev/null
        t1=$(now)
        best=$(awk -v a="$best" -v b="$(secs "$t0" "$t1")" 'BEGIN { print (b < a) ? b : a }')
    done
    echo "$1: one process's fixed cost $best s"
}

fixed examples/ao.toml
fixed examples/sibenik_path.toml
bench sibenik-ao examples/ao.toml tiles --size 1024x768
bench sibenik-path examples/sibenik_path.toml tiles --spp 64
bench sibenik-path examples/sibenik_path.toml samples --spp 64
"$rtxc" render examples/ao.toml --size 1024x768 --stats -o "$out/stats.exr" 2>&1 | grep -E "^load|^acceleration|^JIT"
