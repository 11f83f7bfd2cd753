#!/usr/bin/env bash
# Fuzzes the log reading code (recorder/fuzz): each target for FUZZ_SECONDS (default 60) from
# the committed seed corpus, with a memory limit. New inputs go to a scratch corpus (the
# committed one stays as it is); a crash, a timeout or an input over the RSS limit fails and
# leaves the input in recorder/fuzz/artifacts/<target>/: turn it into a regression test
# (tests/crafted_logs.rs or recorder/tests/). `.ci/run` runs it with FUZZ_SECONDS=60.
#
# Built like the release binaries (`-O`: no overflow checks, as `cargo build --release`) and
# without a sanitizer (`-s none`): the fuzzed code is safe Rust, so AddressSanitizer finds
# nothing the Rust checks do not, and it made the build of the iceoryx2 tree take over 50 min on
# a 2-core host. Coverage guidance, the RSS limit and the timeout work as with ASan. (With
# overflow checks, mcap 0.26's linear reader panics at sans_io/linear_reader.rs:745 on a chunk
# record longer than its chunk; the release build wraps there and reports the chunk damaged.) Uses the
# nightly toolchain when there is one, else the stable one with RUSTC_BOOTSTRAP (cargo-fuzz
# passes nightly-only flags); installs cargo-fuzz if missing.
set -euo pipefail
cd "$(dirname "$0")/.."
seconds=${FUZZ_SECONDS:-60}
if cargo +nightly --version >/dev/null 2>&1; then
    fuzz=(cargo +nightly fuzz)
else
    export RUSTC_BOOTSTRAP=1
    fuzz=(cargo fuzz)
fi
if ! cargo fuzz --version >/dev/null 2>&1; then
    cargo install cargo-fuzz --locked
fi
fuzz_scratch=$(mktemp -d)
trap 'rm -rf "$fuzz_scratch"' EXIT
cd recorder/fuzz
"${fuzz[@]}" build -O -s none
for target in cdr read_log recover; do
    mkdir -p "$fuzz_scratch/$target"
    "${fuzz[@]}" run -O -s none "$target" "$fuzz_scratch/$target" "corpus/$target" -- \
        -max_total_time="$seconds" -rss_limit_mb=512 -timeout=10
done
