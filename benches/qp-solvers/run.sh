#!/bin/sh
# Builds and runs the Clarabel / OSQP benchmark (README.md). Arguments go to the binary:
# none for the JSON report, --table for Markdown, --sweep for the OSQP eps sweep, --reps N.
set -eu
cd "$(dirname "$0")"

# osqp-sys builds OSQP's C sources with cmake.
if ! command -v cmake >/dev/null 2>&1; then
    if [ "$(id -u)" -ne 0 ]; then
        echo "run.sh: cmake is missing; install it (apt-get install -y cmake) as root" >&2
        exit 1
    fi
    apt-get install -y cmake || { apt-get update && apt-get install -y cmake; }
fi

# The Clarabel measured must be the one the stack builds with.
clarabel_version() {
    sed -n '/^name = "clarabel"$/{n;s/^version = "\(.*\)"$/\1/p;}' "$1"
}
want=$(clarabel_version ../../Cargo.lock)
have=$(clarabel_version Cargo.lock)
if [ "$want" != "$have" ]; then
    echo "run.sh: clarabel $have here but $want in the workspace; align Cargo.lock" >&2
    exit 1
fi

# osqp-sys 1.0 has CMake clone QDLDL from GitHub during the build. Without GitHub access, point
# QDLDL_GIT at a local clone of https://github.com/osqp/qdldl (with tag v0.1.8): git is told to
# use it instead, for this build only.
if [ -n "${QDLDL_GIT:-}" ]; then
    export GIT_CONFIG_COUNT=1
    export GIT_CONFIG_KEY_0="url.$QDLDL_GIT.insteadOf"
    export GIT_CONFIG_VALUE_0="https://github.com/osqp/qdldl.git"
fi

nice -n 10 cargo build --release
exec ./target/release/qp-solvers "$@"
