#!/usr/bin/env bash
# Everything nerve needs beyond the Rust toolchain, installed by the project itself.
# Called by the README's quick start and by .ci/run; safe to run again.
#
# Plots use plotters with a bundled font (crates/report/assets), so no fontconfig/freetype.
# This script checks the toolchain pieces CI uses and says what is missing, and installs the
# Python reference peers the CAN interop tests run (python-can's udp_multicast bus, the
# canopen stack); it is quiet when they are already there.
set -euo pipefail

missing=0
for tool in cargo rustc; do
    command -v "$tool" >/dev/null || { echo "setup: $tool not found: install Rust (rustup)" >&2; missing=1; }
done
cargo fmt --version >/dev/null 2>&1 || { echo "setup: rustfmt missing: rustup component add rustfmt" >&2; missing=1; }
cargo clippy --version >/dev/null 2>&1 || { echo "setup: clippy missing: rustup component add clippy" >&2; missing=1; }
command -v python3 >/dev/null || { echo "setup: python3 not found: the CAN interop tests need it" >&2; missing=1; }
[ "$missing" = 0 ] || exit 1

python_peers=(python-can==4.6.1 msgpack canopen==2.4.1)
if ! python3 -c 'import can, canopen, msgpack, sys
sys.exit((can.__version__, canopen.__version__) != ("4.6.1", "2.4.1"))' 2>/dev/null; then
    echo "setup: installing ${python_peers[*]} (CAN interop test peers)"
    python3 -m pip install --quiet --disable-pip-version-check --root-user-action=ignore \
        "${python_peers[@]}"
fi
echo "setup: $(rustc --version), rustfmt, clippy, python-can 4.6.1 and canopen 2.4.1 present"
