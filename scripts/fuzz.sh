#!/usr/bin/env bash
# Fuzzes the log reading code (recorder/fuzz): each target for 60 s from the committed seed
# corpus, with a memory limit. New inputs go to a scratch corpus (the committed one stays as it
# is); a crash or an input over the RSS limit fails and leaves the input in
# recorder/fuzz/artifacts/<target>/: turn it into a regression test (tests/crafted_logs.rs or
# recorder/tests/). Needs the nightly toolchain and cargo-fuzz (installed if missing).
set -euo pipefail
cd "$(dirname "$0")/.."
if ! cargo fuzz --version >/dev/null 2>&1; then
    cargo install cargo-fuzz --locked
fi
fuzz_scratch=$(mktemp -d)
trap 'rm -rf "$fuzz_scratch"' EXIT
cd recorder/fuzz
cargo +nightly fuzz build
for target in cdr read_log recover; do
    mkdir -p "$fuzz_scratch/$target"
    cargo +nightly fuzz run "$target" "$fuzz_scratch/$target" "corpus/$target" -- \
        -max_total_time=60 -rss_limit_mb=512 -timeout=10
done
