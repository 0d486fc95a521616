#!/usr/bin/env bash
# The real-time benchmarks (README, "The real-time loop"): `nerve bench` from a release build,
# with the arguments given (e.g. --quick, --out DIR, a cell). cyclictest (Debian: rt-tests) is
# one of its baselines; it is installed here when missing and apt-get is there to run as root.
# Without it the bench says so in its table and measures the rest.
set -euo pipefail
cd "$(dirname "$0")/.."
if ! command -v cyclictest >/dev/null && [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "bench: installing rt-tests (cyclictest)"
    apt-get update -qq && apt-get install -y -qq rt-tests >/dev/null
fi
cargo build --release -p nerve
exec target/release/nerve bench "$@"
