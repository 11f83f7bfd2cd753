#!/usr/bin/env bash
# The main job, from a fresh clone: builds every binary of a default run (asv, the daemons and
# the network gateway; `cargo run` alone would build only `asv`) and runs
#
#   asv run [arguments...]
#
# the paper scenario embedded in the binary (configs/paper.toml), 40 s in real time, with the
# recorder, controller, plant and gateway as supervised child processes, and its summary.
# Arguments are asv run's (`scripts/run.sh --help`; e.g. `--lockstep`, `--config FILE`).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --workspace --bins
exec "${CARGO_TARGET_DIR:-target}/release/asv" run "$@"
