#!/usr/bin/env bash
# Keep a campaign's runs as data (docs/validation.md): per run its summary.json, config.toml,
# timeseries.csv (gzipped) and, where its last snapshot is damaged, damage_site.json (the most
# damaged element, which report.py prints; examples/validation/report.py --site; a run without
# snapshots keeps the damage_site.json it has, as those seed.py gives back), never snapshots
# or checkpoints.
#
#   bash examples/validation/results/keep.sh CAMPAIGN_NAME FOLDER...
#
# FOLDER is what the campaign wrote (examples/validation/run.sh, OUT/<name>):
#   a sweep folder (FOLDER/cases/<case>/)      -> CAMPAIGN_NAME/<case>/
#   a critical search (FOLDER/critical.json and FOLDER/runs/<run>/, or the runs alone)
#                                              -> CAMPAIGN_NAME/critical.json, CAMPAIGN_NAME/runs/<run>/
#   a run folder                               -> CAMPAIGN_NAME/<basename of FOLDER>/
# A run kept before is replaced. Environment: RESULTS (where to keep, default this folder),
# EVERY (keep every EVERY-th row of a time series and its last, to thin a long run; default 1),
# PYTHON (default python, with capswim).
set -euo pipefail
usage() { echo "usage: bash $0 CAMPAIGN_NAME FOLDER... (see the head of $0)" >&2; exit 2; }
[ $# -ge 2 ] || usage
name=$1; shift
case $name in ""|*/*|.*) echo "keep.sh: bad campaign name '$name'" >&2; exit 2 ;; esac
here=$(cd "$(dirname "$0")" && pwd)
root=${RESULTS:-$here}
every=${EVERY:-1}
python=${PYTHON:-python}
if ! [[ $every =~ ^[1-9][0-9]*$ ]]; then
    echo "keep.sh: EVERY must be a positive integer, not '$every'" >&2; exit 2
fi

keep_run() {          # keep_run RUN_DIR DEST: the run's files into DEST (written beside, then moved)
    local run=$1 dest=$2 tmp
    if [ ! -f "$run/summary.json" ] || [ ! -f "$run/config.toml" ]; then
        echo "keep.sh: $run has no summary.json or config.toml (never started?): not kept" >&2
        return 0
    fi
    tmp="$(dirname "$dest")/.$(basename "$dest").keep-$$"
    rm -rf "$tmp"; mkdir -p "$tmp"
    cp "$run/summary.json" "$run/config.toml" "$tmp/"
    if [ -f "$run/timeseries.csv" ]; then
        awk -v k="$every" 'NR == 1 || (NR - 2) % k == 0 { print; last = NR; next }
                           { held = $0 } END { if (NR > 1 && last != NR) print held }' \
            "$run/timeseries.csv" | gzip -9 -n > "$tmp/timeseries.csv.gz"
    fi
    if ! "$python" "$here/../report.py" --site "$run" > "$tmp/damage_site.json"; then
        echo "keep.sh: $run: its damage site is not kept (see above)" >&2
    fi
    if [ ! -s "$tmp/damage_site.json" ] && [ -f "$run/damage_site.json" ]; then
        # a run seed.py gave back: no snapshot, but its record (kept if it is one)
        if "$python" -c 'import json, sys; d = json.load(open(sys.argv[1]))
sys.exit(not (isinstance(d, dict) and "angle_deg" in d))' "$run/damage_site.json" 2>/dev/null
        then cp "$run/damage_site.json" "$tmp/"
        else echo "keep.sh: $run/damage_site.json is not a damage site record: not kept" >&2
        fi
    fi
    [ -s "$tmp/damage_site.json" ] || rm "$tmp/damage_site.json"
    rm -rf "$dest"; mv "$tmp" "$dest"
}

for src in "$@"; do
    src=${src%/}
    [ -d "$src" ] || { echo "keep.sh: '$src' is not a folder" >&2; exit 2; }
    if [ -d "$src/cases" ]; then                                 # a sweep
        mkdir -p "$root/$name"
        for run in "$src"/cases/*/; do
            if [ -d "$run" ]; then keep_run "${run%/}" "$root/$name/$(basename "$run")"; fi
        done
    elif [ -f "$src/critical.json" ] || [ -d "$src/runs" ]; then  # a critical search
        mkdir -p "$root/$name/runs"
        if [ -f "$src/critical.json" ]; then
            cp "$src/critical.json" "$root/$name/.critical.json.keep-$$"
            mv "$root/$name/.critical.json.keep-$$" "$root/$name/critical.json"
        fi
        for run in "$src"/runs/*/; do
            if [ -d "$run" ]; then keep_run "${run%/}" "$root/$name/runs/$(basename "$run")"; fi
        done
    else                                                          # a run
        mkdir -p "$root/$name"
        keep_run "$src" "$root/$name/$(basename "$src")"
    fi
done
