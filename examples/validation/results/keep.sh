#!/usr/bin/env bash
# Keep a finished campaign's runs as data (docs/validation.md): per case its summary.json,
# config.toml and timeseries.csv (gzipped), never snapshots or checkpoints.
#   bash examples/validation/results/keep.sh CAMPAIGN_NAME RUN_OR_SWEEP_DIR...
# A sweep directory contributes each of its cases/<case>; a run directory itself.
set -euo pipefail
name=$1; shift
here=$(cd "$(dirname "$0")" && pwd)
for src in "$@"; do
    if [ -d "$src/cases" ]; then runs=("$src"/cases/*/); else runs=("$src"); fi
    for run in "${runs[@]}"; do
        run=${run%/}
        dest="$here/$name/$(basename "$run")"
        mkdir -p "$dest"
        cp "$run/summary.json" "$run/config.toml" "$dest/"
        gzip -9 -n -c "$run/timeseries.csv" > "$dest/timeseries.csv.gz"
    done
done
