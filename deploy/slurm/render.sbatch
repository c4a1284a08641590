#!/usr/bin/env bash
#SBATCH --job-name=rtx-render
#SBATCH --output=rtx-render-%A_%a.out
# One shard of a render: array task K renders shard K/SHARDS to $PARTS/part-K.exr.
# Submit with submit.sh, or by hand:
#
#   sbatch --array=0-7 --export=ALL,SCENE=scene.toml,SHARDS=8,PARTS=parts deploy/slurm/render.sbatch
#
# Environment: SCENE (the scene file), SHARDS (N: the array's size; given, not taken from
# Slurm, so that a rerun of one failed task, `--array=K`, renders the same shard), PARTS (a
# folder every node can write), RTX_ARGS (more `rtxc render` flags, e.g. `--spp 64 --split
# samples --size 1920x1080`; the same for every task), RTXC (rtxc, default: on PATH).
# A task killed part way leaves no part file: rtxc writes a temporary name and renames it.
set -euo pipefail
k=${SLURM_ARRAY_TASK_ID:?run as a job array (sbatch --array=0-N-1)}
: "${SCENE:?set SCENE to the scene file}" "${SHARDS:?set SHARDS to the number of shards}"
: "${PARTS:?set PARTS to the folder for the part files}"
mkdir -p "$PARTS"
# As many worker threads as the task was given CPUs (--cpus-per-task), not one per core of
# the node: tasks that share a node would fight over its cores. The shard's bytes do not
# depend on it. A --threads in RTX_ARGS wins.
threads=${SLURM_CPUS_PER_TASK:+--threads $SLURM_CPUS_PER_TASK}
case " ${RTX_ARGS:-} " in *" --threads "* | *" --threads="*) threads= ;; esac
# shellcheck disable=SC2086 # RTX_ARGS and threads are lists of flags
exec "${RTXC:-rtxc}" render "$SCENE" --shard "$k/$SHARDS" -o "$PARTS/part-$k.exr" $threads ${RTX_ARGS:-}
