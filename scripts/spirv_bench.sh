#!/usr/bin/env bash
# The SPIR-V backend on this machine's Vulkan device against the JIT, in one run: for each
# scene, the launch time and Mrays/s of a warm render (shader in Mesa's cache) on both, and
# the shader's compile time (a render with the cache off, less the warm launch).
#
#   bash scripts/spirv_bench.sh [SIZE]        (default 256x192; lavapipe: apt, see .ci/run)
set -euo pipefail
cd "$(dirname "$0")/.."
size=${1:-256x192}
cargo build -q --release -p rtxc
rtxc=target/release/rtxc
export VK_ICD_FILENAMES=${VK_ICD_FILENAMES:-/usr/share/vulkan/icd.d/lvp_icd.json}
cache=$(mktemp -d)
trap 'rm -rf "$cache" /tmp/rtx-spirv-bench.png' EXIT
# "wrote ... N rays in T s (M Mrays/s, EXECUTOR)": the seconds and the Mrays/s.
field() { sed -n 's/.* rays in \([0-9.]*\) s (\([0-9.]*\) Mrays\/s.*/\1 \2/p'; }
run() { "$rtxc" render "$1" --size "$size" --backend "$2" -o /tmp/rtx-spirv-bench.png 2>&1 | field; }
echo "Vulkan driver: $VK_ICD_FILENAMES"
printf '%-22s %12s %12s %12s %12s %14s\n' scene "JIT s" "JIT Mrays/s" "SPIR-V s" "Mrays/s" "compile s"
for scene in examples/sibenik.toml examples/ao.toml examples/figure4.toml examples/whitted.toml; do
    read -r jt jm < <(run "$scene" jit)
    read -r cold _ < <(MESA_SHADER_CACHE_DISABLE=true run "$scene" spirv)
    MESA_SHADER_CACHE_DIR=$cache run "$scene" spirv >/dev/null
    read -r st sm < <(MESA_SHADER_CACHE_DIR=$cache run "$scene" spirv)
    printf '%-22s %12s %12s %12s %12s %14.2f\n' "$(basename "$scene")" "$jt" "$jm" "$st" "$sm" \
        "$(echo "$cold - $st" | bc -l)"
done
