#!/usr/bin/env bash
# The tests, from a fresh clone, with nothing installed but a Rust toolchain and Python 3:
#
#   scripts/test.sh [cargo test arguments...]
#
# 1. The independent judges the tests read our logs and servers with (the official Python
#    `mcap` readers, a Foxglove-protocol client, the Prometheus parser, Zenoh's Python client),
#    pinned in tests/python/requirements.txt, go into a virtual environment under target/ that
#    the tests find first on PATH (nothing is installed into the system's Python).
# 2. Every binary the tests start (asv, asv-gateway, asv-bridge, asv-shore, the daemons) is built:
#    `cargo test` alone builds only the binaries of the package whose tests run. All targets, so
#    that the dependencies' features are the ones `cargo test` builds with (no second build).
# 3. `cargo test --release --workspace`. Tests that need root are `#[ignore = "needs root: ..."]`
#    in a module `needs_root`, so they are listed as ignored; run as root, this script runs them
#    too (a second pass: `-- --ignored needs_root::`), and one that cannot do its job there
#    fails: none of them skips.
#
# Arguments are cargo's (e.g. `--test gateway`), given to both passes.
set -euo pipefail
cd "$(dirname "$0")/.."
target=${CARGO_TARGET_DIR:-target}
venv=$target/python
if [ ! -x "$venv/bin/python3" ]; then
    python3 -m venv "$venv"
fi
"$venv/bin/python3" -m pip install --quiet --disable-pip-version-check \
    -r tests/python/requirements.txt
PATH=$(cd "$venv/bin" && pwd):$PATH
export PATH

cargo build --release --workspace --all-targets
cargo test --release --workspace "$@"
if [ "$(id -u)" = 0 ]; then
    # What they use beyond the toolchain: network namespaces (iproute2), another user
    # (setpriv, util-linux) and cyclictest (rt-tests), the OS floor `asv bench loop` compares with.
    missing=()
    command -v ip >/dev/null || missing+=(iproute2)
    command -v setpriv >/dev/null || missing+=(util-linux)
    command -v cyclictest >/dev/null || missing+=(rt-tests)
    if [ ${#missing[@]} -gt 0 ]; then
        DEBIAN_FRONTEND=noninteractive apt-get install -y -q "${missing[@]}"
    fi
    cargo test --release --workspace "$@" -- --ignored needs_root::
else
    echo "scripts/test.sh: not root: the tests that need root were listed as ignored above" >&2
fi
