#!/usr/bin/env bash
# Builds every fuzz target and runs each for SECONDS (default 30), one after the other.
#
#   fuzz/run.sh [SECONDS] [TARGET ...]
#
# Each target starts from the committed seeds (fuzz/corpus/<target>/) plus what earlier runs on
# this machine found (fuzz/target/corpus/<target>/, not committed), and uses its dictionary
# (fuzz/dict/<target>.dict) if there is one. Prints one line per target; exits non-zero if any
# target crashed, timed out or ran out of memory. A failing input is written to
# fuzz/artifacts/<target>/ and the run's log is in fuzz/target/logs/<target>.log.
#
# Needs rustup's nightly toolchain and cargo-fuzz (`cargo install cargo-fuzz --locked`), and a
# C++ compiler for libFuzzer (g++ or clang++). Environment:
#   FUZZ_TOOLCHAIN   the rustup toolchain (default: nightly)
#   FUZZ_SANITIZER   none (default: the code under test is safe Rust), address, ...
#   FUZZ_ARGS        extra libFuzzer flags, e.g. "-max_len=256"
#   CARGO_BUILD_JOBS the build's parallelism (cargo's default: all cores)
set -euo pipefail
cd "$(dirname "$0")"

seconds=${1:-30}
if ! [[ "$seconds" =~ ^[0-9]+$ ]] || [ "$seconds" -lt 1 ]; then
    echo "usage: $0 [SECONDS] [TARGET ...]" >&2
    exit 2
fi
shift || true
toolchain=${FUZZ_TOOLCHAIN:-nightly}
sanitizer=${FUZZ_SANITIZER:-none}
fuzz=(cargo "+$toolchain" fuzz)

if ! "${fuzz[@]}" --version >/dev/null 2>&1; then
    echo "fuzz: needs cargo-fuzz on the $toolchain toolchain: cargo install cargo-fuzz --locked" >&2
    exit 2
fi

if [ "$#" -gt 0 ]; then
    targets=("$@")
else
    mapfile -t targets < <("${fuzz[@]}" list)
fi

echo "fuzz: building the targets (sanitizer: $sanitizer)"
mkdir -p target/logs
build_started=$SECONDS
if ! "${fuzz[@]}" build -s "$sanitizer" >target/logs/build.log 2>&1; then
    cat target/logs/build.log >&2
    echo "fuzz: build failed" >&2
    exit 1
fi
echo "fuzz: built in $((SECONDS - build_started)) s"

stat() { # stat NAME LOG: a value of libFuzzer's -print_final_stats block
    sed -n "s/^stat::$1: *//p" "$2" | tail -n 1
}

failed=0
for target in "${targets[@]}"; do
    work=target/corpus/$target
    mkdir -p "$work" "artifacts/$target" "corpus/$target"
    log=target/logs/$target.log
    args=(-max_total_time="$seconds" -print_final_stats=1 -timeout=10 -rss_limit_mb=2048
          -artifact_prefix="artifacts/$target/")
    [ -f "dict/$target.dict" ] && args+=(-dict="dict/$target.dict")
    # shellcheck disable=SC2206 # FUZZ_ARGS is a list of flags
    args+=(${FUZZ_ARGS:-})
    rc=0
    "${fuzz[@]}" run -s "$sanitizer" "$target" "$work" "corpus/$target" -- "${args[@]}" \
        >"$log" 2>&1 || rc=$?
    execs=$(stat number_of_executed_units "$log")
    speed=$(stat average_exec_per_sec "$log")
    added=$(stat new_units_added "$log")
    coverage=$(grep -o 'cov: [0-9]* ft: [0-9]*' "$log" | tail -n 1 || true)
    # libFuzzer's corpus (inputs that add coverage), not the files in the two directories.
    corpus=$(grep -o 'corp: [0-9]*/[0-9]*[A-Za-z]*' "$log" | tail -n 1 \
        | sed 's|corp: \([0-9]*\)/\(.*\)|\1 inputs / \2|' || true)
    if [ "$rc" -eq 0 ]; then
        echo "$target: ok, ${execs:-?} execs in $seconds s (${speed:-?}/s)," \
            "corpus ${corpus:-?} (+${added:-0} new), ${coverage:-no coverage line}"
    else
        failed=1
        artifact=$(sed -n 's/.*Test unit written to \(.*\)$/\1/p' "$log" | tail -n 1)
        input=${artifact:+fuzz/$artifact}
        echo "$target: FAILED (exit $rc) after ${execs:-?} execs;" \
            "input: ${input:-none}; log: fuzz/$log"
        # The panic and its message (the line after), or libFuzzer's report, for the CI log.
        awk '/panicked at/ { print; if (getline > 0) print; n += 2 }
             /^==[0-9]+== ?ERROR|^ERROR: libFuzzer|^SUMMARY: libFuzzer/ { print; n++ }
             n >= 6 { exit }' "$log" | cut -c 1-300 | sed 's/^/    /' || true
        if [ -n "$artifact" ]; then
            echo "    reproduce: cargo +$toolchain fuzz run -s $sanitizer $target fuzz/$artifact"
        fi
    fi
done
exit "$failed"
