#!/usr/bin/env bash
# Build and run the fuzz targets of fuzz/ with libFuzzer on the stable toolchain
# (docs/fuzzing.md). No cargo-fuzz needed: the flags below are the ones `cargo fuzz
# build -s none` passes, all of them stable rustc options.
#
#   fuzz/fuzz.sh build                 build every target (release, debug assertions,
#                                      overflow checks)
#   fuzz/fuzz.sh run TARGET [ARGS...]  fuzz TARGET on fuzz/corpus/TARGET (libFuzzer
#                                      ARGS, e.g. -runs=10000000 or -max_total_time=60)
#   fuzz/fuzz.sh cmin TARGET           minimise fuzz/corpus/TARGET in place (-merge=1,
#                                      keeping every covered edge)
#   fuzz/fuzz.sh repro TARGET FILE...  run TARGET once on each FILE (a crash reproducer)
#   fuzz/fuzz.sh seeds                 write the seed inputs (fuzz/corpus/*/seed-*) and
#                                      the dictionaries (fuzz/dict/) with the project's
#                                      own encoders
#   fuzz/fuzz.sh list                  the targets
#
# Every run bounds memory (-rss_limit_mb, -malloc_limit_mb: 2048) and time per input
# (-timeout: 10 s, the hang limit), so that unbounded allocation and hangs are
# findings like panics. Crashes go to fuzz/artifacts/TARGET/.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
triple="$(rustc -vV | sed -n 's/^host: //p')"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$here/target}"
bin="$CARGO_TARGET_DIR/$triple/release"
limits=(-rss_limit_mb=2048 -malloc_limit_mb=2048 -timeout=10)

targets() { sed -n 's/^name = "\(.*\)"$/\1/p' "$here/Cargo.toml" | grep -v -e '^dart-fuzz$' -e '^write_seeds$'; }

build() {
    local flags=(
        -Cpasses=sancov-module
        -Cllvm-args=-sanitizer-coverage-level=4
        -Cllvm-args=-sanitizer-coverage-inline-8bit-counters
        -Cllvm-args=-sanitizer-coverage-pc-table
        -Cllvm-args=-sanitizer-coverage-trace-compares
        -Cllvm-args=-sanitizer-coverage-stack-depth
        -Cllvm-args=-simplifycfg-branch-fold-threshold=0
        --cfg fuzzing
    )
    RUSTFLAGS="${flags[*]} ${RUSTFLAGS:-}" cargo build --manifest-path "$here/Cargo.toml" \
        --release --target "$triple" --bins "$@"
}

# Longest input per target: frames are at most 64 (mixer link, SBUS: 25) or 280
# (MAVLink) bytes, so a few kB of stream say all there is to say, faster.
len_args() {
    case "$1" in
        sbus | ppm | mixer_link) echo "-max_len=1024" ;;
        mavlink) echo "-max_len=2048" ;;
    esac
}

dict_args() {
    local d="$here/dict/$1.dict"
    if [ -f "$d" ]; then echo "-dict=$d"; fi
}

cmd="${1:-}"
shift || true
case "$cmd" in
    build) build "$@" ;;
    list) targets ;;
    seeds) "$bin/write_seeds" -runs=0 ;;
    run)
        t="$1"; shift
        mkdir -p "$here/corpus/$t" "$here/artifacts/$t"
        # shellcheck disable=SC2046
        exec "$bin/$t" "${limits[@]}" $(dict_args "$t") $(len_args "$t") \
            -artifact_prefix="$here/artifacts/$t/" "$@" "$here/corpus/$t"
        ;;
    cmin)
        t="$1"; shift
        tmp="$(mktemp -d)"
        # edges only (-use_counters=0): a much smaller corpus with the same coverage
        "$bin/$t" "${limits[@]}" -merge=1 -use_counters=0 "$@" "$tmp" "$here/corpus/$t"
        rm -rf "$here/corpus/$t"
        mv "$tmp" "$here/corpus/$t"
        ;;
    repro)
        t="$1"; shift
        exec "$bin/$t" "${limits[@]}" -runs=1 "$@"
        ;;
    *)
        sed -n '2,21p' "$0" | sed 's/^# \{0,1\}//'
        exit 2
        ;;
esac
