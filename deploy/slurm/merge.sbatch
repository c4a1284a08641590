#!/usr/bin/env bash
#SBATCH --job-name=rtx-merge
#SBATCH --output=rtx-merge-%j.out
# Merges the parts of render.sbatch's array into $OUTPUT (submit it with
# --dependency=afterok:ARRAY_JOB, as submit.sh does). rtxc merge checks that shards 0 to
# SHARDS-1 are all there, once each, and rendered from the same scene and programs; a
# missing part is named, and rerunning its array task repairs the job.
set -euo pipefail
: "${PARTS:?set PARTS to the folder of the part files}" "${OUTPUT:?set OUTPUT to the image to write}"
: "${SHARDS:?set SHARDS to the number of shards}"
parts=()
for ((k = 0; k < SHARDS; k++)); do
    parts+=("$PARTS/part-$k.exr")
done
exec "${RTXC:-rtxc}" merge "${parts[@]}" -o "$OUTPUT"
