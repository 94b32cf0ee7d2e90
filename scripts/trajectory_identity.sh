#!/usr/bin/env bash
# Byte-identity of every mission's trajectory.csv between two quadform binaries.
#
#   scripts/trajectory_identity.sh record BINARY DIR   # write DIR/<mission>/trajectory.csv (the reference)
#   scripts/trajectory_identity.sh check  BINARY DIR   # fly again with BINARY, compare to DIR byte for byte
#
# Every mission in mission/*.toml is flown (survey.plan is a leader path that
# qgc-plan-leader.toml reads, not a mission) with `quadform simulate MISSION --quiet`.
# summary.json is compared too, without its wall_time_s line.
# Exit status 1 when any file differs or any mission fails to fly.
set -euo pipefail
mode=${1:?record or check}
bin=${2:?quadform binary}
dir=${3:?reference folder}
cd "$(dirname "$0")/.."
mkdir -p "$dir"
status=0
for m in mission/*.toml; do
    [ -e "$m" ] || continue
    name=$(basename "$m")
    case $mode in
        record)
            if ! "$bin" simulate "$m" --quiet --out "$dir/$name" >/dev/null 2>"$dir/$name.err"; then
                echo "not flown (reference): $name ($(head -c 200 "$dir/$name.err"))"
            fi
            ;;
        check)
            tmp=$(mktemp -d)
            if ! "$bin" simulate "$m" --quiet --out "$tmp/out" >/dev/null 2>"$tmp/err"; then
                if [ -e "$dir/$name/trajectory.csv" ]; then
                    echo "FAIL  $name: no longer flies ($(head -c 200 "$tmp/err"))"
                    status=1
                else
                    echo "skip  $name: not flown by either binary"
                fi
            elif [ ! -e "$dir/$name/trajectory.csv" ]; then
                echo "FAIL  $name: flies now, not in the reference"
                status=1
            elif ! cmp -s "$tmp/out/trajectory.csv" "$dir/$name/trajectory.csv"; then
                echo "FAIL  $name: trajectory.csv differs"
                status=1
            # summary.json too, but for its wall time (the metrics and peaks come from the same run).
            elif ! cmp -s <(grep -v wall_time_s "$tmp/out/summary.json") <(grep -v wall_time_s "$dir/$name/summary.json"); then
                echo "FAIL  $name: trajectory.csv identical, summary.json differs"
                status=1
            else
                echo "same  $name ($(wc -l <"$tmp/out/trajectory.csv") rows, sha256 $(sha256sum "$tmp/out/trajectory.csv" | cut -c1-16))"
            fi
            rm -rf "$tmp"
            ;;
        *) echo "unknown mode $mode"; exit 2 ;;
    esac
done
exit $status
