#!/usr/bin/env bash
# Renders SCENE on a Slurm cluster in N shards and merges them into OUTPUT:
#
#   deploy/slurm/submit.sh SCENE OUTPUT N [rtxc render flags...]
#   deploy/slurm/submit.sh examples/sibenik_path.toml sibenik.exr 16 --spp 256 --split samples
#
# Submits render.sbatch as a job array of N tasks and merge.sbatch after it
# (--dependency=afterok), and prints both job ids. Parts go to OUTPUT.parts/ (or $PARTS),
# which every node must be able to write; RTXC names the rtxc binary (default: on PATH).
# SBATCH_ARGS adds sbatch flags to both jobs (e.g. --partition=render --cpus-per-task=8;
# each render task then runs 8 threads).
set -euo pipefail
[ $# -ge 3 ] || { echo "usage: submit.sh SCENE OUTPUT N [rtxc render flags...]" >&2; exit 2; }
scene=$1 output=$2 n=$3
shift 3
here=$(cd "$(dirname "$0")" && pwd)
parts=${PARTS:-$output.parts}
mkdir -p "$parts"
export SCENE=$scene SHARDS=$n PARTS=$parts OUTPUT=$output RTX_ARGS="$*"
# shellcheck disable=SC2086 # SBATCH_ARGS is a list of flags
array=$(sbatch --parsable ${SBATCH_ARGS:-} --array="0-$((n - 1))" \
    --output="$parts/render-%A_%a.out" --export=ALL "$here/render.sbatch")
array=${array%%;*}
# shellcheck disable=SC2086
merge=$(sbatch --parsable ${SBATCH_ARGS:-} --dependency="afterok:$array" \
    --output="$parts/merge-%j.out" --export=ALL "$here/merge.sbatch")
echo "render array $array, merge $merge"
