#!/usr/bin/env bash
# Simulate every shipped mission into OUT/<name>/ (trajectory.csv, summary.json), with the
# binary BIN. Used to check that a change leaves every trajectory byte-identical:
#   scripts/simulate-all.sh target/debug/quadform /tmp/before   (on the old commit)
#   scripts/simulate-all.sh target/debug/quadform /tmp/after    (on the new one)
#   scripts/simulate-all.sh --compare /tmp/before /tmp/after
set -euo pipefail
if [[ "${1:-}" == "--compare" ]]; then
  status=0
  for d in "$2"/*/; do
    name=$(basename "$d")
    if cmp -s "$d/trajectory.csv" "$3/$name/trajectory.csv"; then
      echo "identical  $name"
    else
      echo "DIFFERENT  $name"; status=1
    fi
  done
  exit $status
fi
bin=$1 out=$2
cd "$(dirname "$0")/.."
for m in mission/*.toml; do
  name=$(basename "$m" .toml)
  "$bin" simulate "$m" --out "$out/$name" --quiet || echo "FAILED $name"
done
