#!/usr/bin/env bash
# Any hit programs in lockstep with and without a Transform above the mesh:
# examples/sibenik.toml with one triangle in eight cut out by an any hit program
# (`cutout.rtx`, BENCHMARKS.md section 7), its GeometryGroup as the root and under a
# Transform (translate 0) under a Group, rendered alternately twice each at 1024x768 with
# `--stats` and 4 samples a pixel. RTXC_BEFORE (a second rtxc build) is rendered beside RTXC when set;
# SCHEDULE (recursive, groups or regroup; default recursive) picks the JIT's schedule. Needs
# ../shared/scenes.
set -euo pipefail
cd "$(dirname "$0")/.."
RTXC=${RTXC:-target/release/rtxc}
SCHEDULE=${SCHEDULE:-recursive}
[ -x "$RTXC" ] || cargo build --release -q -p rtxc
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT
cat examples/eyelight.rtx - > "$dir/cutout.rtx" <<'RTX'

any_hit @cutout payload Radiance {
    reg %p: u32
    reg %h: u32
    reg %cut: pred
entry:
    %p = sreg.u32 primitive_index
    %h = mul.u32 %p, 2654435761
    %h = shr.u32 %h, 29
    %cut = eq.u32 %h, 0
    cbr %cut, cut, keep
cut:
    ignore_intersection
keep:
    ret
}
RTX
sed "s#\.\./\.\./shared#$(cd .. && pwd)/shared#; s#programs = \"eyelight.rtx\"#programs = \"cutout.rtx\"#; s#closest_hit = { radiance = \"eyelight\" }#closest_hit = { radiance = \"eyelight\" }\nany_hit = { radiance = \"cutout\" }#" \
    examples/sibenik.toml > "$dir/plain.toml"
python3 scripts/transform_scene.py "$dir/plain.toml" "$dir/transform.toml"
builds=("$RTXC")
[ -n "${RTXC_BEFORE:-}" ] && builds=("$RTXC_BEFORE" "$RTXC")
for run in 1 2; do
    for scene in plain transform; do
        for b in "${builds[@]}"; do
            printf '%-9s %-28s ' "$scene" "$b"
            "$b" render "$dir/$scene.toml" -o "$dir/$scene-$(basename "$(dirname "$(dirname "$b")")").png" \
                --size 1024x768 --spp 4 --stats --schedule "$SCHEDULE" 2>&1 \
                | grep -oE "[0-9.]+ Mrays/s|[0-9]+ any hit and intersection calls" | tr '\n' ' '
            echo
        done
    done
done
# The images of every build agree byte for byte.
for scene in plain transform; do
    set -- "$dir/$scene"-*.png
    for f in "$@"; do cmp "$1" "$f"; done
done
echo "images identical across builds and scenes' own runs"
