#!/usr/bin/env bash
# Embree 4 (../shared/peers/embree_bench.py) and `rtxc bench`, interleaved twice per scene on
# the same rays (1024x768 primary, 4 AO per hit), for BENCHMARKS.md section 2. Needs
# `bash ../shared/peers/setup.sh` once and a release build of rtxc.
cd "$(dirname "$0")/.."
PY=~/.cache/peers-venv/bin/python
for s in bunny dragon sponza sibenik conference cornell_box; do
  d=../shared/scenes/$s
  obj=$(ls $d/*.obj | head -1)
  for round in 1 2; do
    $PY ../shared/peers/embree_bench.py $obj --camera $d/camera.json --width 1024 --height 768 --ao 4 --repeats 3 2>/dev/null \
      | grep -E '"(primary_mrays_s|ao_mrays_s)"' | tr -d ' \n' | sed "s/^/EMBREE $s $round /"; echo
    ./target/release/rtxc bench $d --no-programs --repeats 3 2>&1 | grep -E "^\| $s" | sed "s/^/OURS $s $round /"
  done
done
