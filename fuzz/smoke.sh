#!/usr/bin/env bash
# CI smoke run of the fuzz targets (docs/fuzzing.md): builds them, then fuzzes each
# for SECONDS (default 3) starting from its committed corpus, with the memory and
# time limits of fuzz.sh. New inputs go to a temporary directory (the committed
# corpus is only read). Exits non-zero on the first crash, hang or OOM; the
# reproducer is left in fuzz/artifacts/TARGET/.
#
#   fuzz/smoke.sh [SECONDS]
#
# Needs only the Rust toolchain and a C++ compiler (libFuzzer is built from the
# libfuzzer-sys crate), plus what the workspace itself needs (OpenCV etc.).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
secs="${1:-3}"
triple="$(rustc -vV | sed -n 's/^host: //p')"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$here/target}"
bin="$CARGO_TARGET_DIR/$triple/release"

"$here/fuzz.sh" build
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
fail=0
for t in $("$here/fuzz.sh" list); do
    mkdir -p "$tmp/$t" "$here/artifacts/$t"
    dict=()
    if [ -f "$here/dict/$t.dict" ]; then dict=("-dict=$here/dict/$t.dict"); fi
    log="$tmp/$t.log"
    if "$bin/$t" -rss_limit_mb=2048 -malloc_limit_mb=2048 -timeout=10 "${dict[@]}" \
        -max_total_time="$secs" -print_final_stats=1 \
        -artifact_prefix="$here/artifacts/$t/" "$tmp/$t" "$here/corpus/$t" >"$log" 2>&1; then
        runs="$(sed -n 's/^stat::number_of_executed_units: *//p' "$log")"
        cov="$(grep -o 'cov: [0-9]*' "$log" | tail -1)"
        echo "fuzz smoke: $t ok ($runs executions, $cov)"
    else
        echo "fuzz smoke: $t FAILED; last lines of its log:"
        tail -40 "$log"
        fail=1
    fi
done
exit "$fail"
