#!/usr/bin/env bash
# Run the cargo-fuzz targets of fuzz/, one at a time, one fuzzing process each.
#
#   scripts/fuzz.sh [TARGET|all] [SECONDS]     e.g. scripts/fuzz.sh vehicle_datagram 600
#   scripts/fuzz.sh cmin [TARGET|all]           minimise the corpus in place
#
# Targets: vehicle_datagram, commander_telemetry, mission_parse (docs/fuzzing.md). Needs a
# nightly toolchain (`rustup toolchain install nightly`); installs cargo-fuzz if missing. The
# corpus grows in fuzz/corpus/TARGET (seeded, when empty, by `cargo run --example fuzz_seeds`;
# the mission parser also reads mission/ and tests/malformed/); crashes go to
# fuzz/artifacts/TARGET. Extra libFuzzer flags: FUZZ_FLAGS="-max_len=8192".
set -euo pipefail
cd "$(dirname "$0")/.."

targets=(vehicle_datagram commander_telemetry mission_parse)
export CARGO_BUILD_JOBS="${CARGO_BUILD_JOBS:-1}"

if ! cargo +nightly --version >/dev/null 2>&1; then
    echo "fuzz.sh: needs a nightly toolchain: rustup toolchain install nightly" >&2
    exit 2
fi
if ! cargo fuzz --version >/dev/null 2>&1; then
    echo "fuzz.sh: installing cargo-fuzz" >&2
    cargo install cargo-fuzz --locked
fi

pick() {
    case "$1" in
        all) echo "${targets[@]}" ;;
        vehicle_datagram | commander_telemetry | mission_parse) echo "$1" ;;
        *)
            echo "fuzz.sh: unknown target '$1' (one of: ${targets[*]}, all)" >&2
            exit 2
            ;;
    esac
}

seed() {
    local t=$1
    mkdir -p "fuzz/corpus/$t"
    if [ "$t" != mission_parse ] && [ -z "$(ls -A "fuzz/corpus/$t")" ]; then
        cargo run --quiet --example fuzz_seeds -- fuzz/corpus
    fi
}

if [ "${1:-}" = cmin ]; then
    for t in $(pick "${2:-all}"); do
        cargo +nightly fuzz cmin "$t" "fuzz/corpus/$t" -- -rss_limit_mb=4096
        echo "fuzz.sh: $t corpus: $(ls "fuzz/corpus/$t" | wc -l) files, $(du -sh "fuzz/corpus/$t" | cut -f1)"
    done
    exit 0
fi

seconds="${2:-600}"
for t in $(pick "${1:-all}"); do
    seed "$t"
    extra=()
    if [ "$t" = mission_parse ]; then
        extra=(mission tests/malformed)
    fi
    echo "fuzz.sh: $t for $seconds s"
    # One process (no -jobs/-fork): libFuzzer fuzzes in this process and prints here.
    # shellcheck disable=SC2086
    cargo +nightly fuzz run "$t" "fuzz/corpus/$t" "${extra[@]}" -- \
        -max_total_time="$seconds" -timeout=20 -rss_limit_mb=4096 -print_final_stats=1 ${FUZZ_FLAGS:-}
    echo "fuzz.sh: $t corpus: $(ls "fuzz/corpus/$t" | wc -l) files, $(du -sh "fuzz/corpus/$t" | cut -f1)"
done
