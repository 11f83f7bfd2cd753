#!/usr/bin/env bash
# The measurements behind docs/realtime.md: `asv bench loop` at 100 Hz and 1 kHz with the
# default settings and with each configs/realtime/*.toml (normal.toml: normal scheduling, the
# baseline). One JSON object per line on stdout.
# Usage: scripts/realtime-bench.sh [PHASE_S]   (default 10 s per phase; about 4 phases a run)
set -euo pipefail
cd "$(dirname "$0")/.."
phase=${1:-10}
cargo build --release --quiet --bin asv
asv=target/release/asv
command -v cyclictest >/dev/null || echo "note: cyclictest not installed (apt-get install rt-tests); the OS floor is skipped" >&2
for rate in 100 1000; do
  for cfg in "" configs/realtime/normal.toml configs/realtime/low-latency.toml configs/realtime/fifo.toml configs/realtime/fifo-spin.toml configs/realtime/fifo-pinned.toml; do
    args=(bench loop --rate "$rate" --phase "$phase" --json)
    [ -n "$cfg" ] && args+=(--config "$cfg")
    "$asv" "${args[@]}" 2>/dev/null | python3 -c "import json,sys; d=json.load(sys.stdin); d['config']='${cfg:-default}'; print(json.dumps(d))"
  done
done
