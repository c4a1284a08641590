#!/usr/bin/env bash
# What a Transform above a mesh costs the JIT: examples/sibenik.toml as it is, and the same
# scene with its GeometryGroup under a Transform (translate 0) under a Group, rendered
# alternately twice each at 1024x768 (BENCHMARKS.md, section 11). Needs ../shared/scenes.
set -euo pipefail
cd "$(dirname "$0")/.."
RTXC=${RTXC:-target/release/rtxc}
[ -x "$RTXC" ] || cargo build --release -q -p rtxc
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT
ex=$(pwd)/examples
sed "s#\.\./\.\./shared#$(cd .. && pwd)/shared#; s#programs = \"eyelight.rtx\"#programs = \"$ex/eyelight.rtx\"#" \
    examples/sibenik.toml > "$dir/plain.toml"
python3 scripts/transform_scene.py "$dir/plain.toml" "$dir/transform.toml"
for run in 1 2; do
    for scene in plain transform; do
        printf '%-9s ' "$scene"
        "$RTXC" render "$dir/$scene.toml" -o "$dir/$scene.png" --size 1024x768 2>&1 | tail -1
    done
done
