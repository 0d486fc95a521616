#!/usr/bin/env bash
# Everything nerve needs beyond the Rust toolchain, installed by the project itself.
# Called by the README's quick start and by .ci/run; safe to run again.
#
# Plots use plotters with a bundled font (crates/report/assets), so no fontconfig/freetype.
# This script checks the toolchain pieces CI uses and says what is missing, and installs the
# Python reference peers the CAN interop tests run (python-can's udp_multicast bus, the
# canopen stack) and the MCAP readers the recording test reads every recording with (PyPI's
# mcap, npm's @mcap/core in tools/mcap-readers); it is quiet when they are already there.
set -euo pipefail

missing=0
for tool in cargo rustc; do
    command -v "$tool" >/dev/null || { echo "setup: $tool not found: install Rust (rustup)" >&2; missing=1; }
done
cargo fmt --version >/dev/null 2>&1 || { echo "setup: rustfmt missing: rustup component add rustfmt" >&2; missing=1; }
cargo clippy --version >/dev/null 2>&1 || { echo "setup: clippy missing: rustup component add clippy" >&2; missing=1; }
command -v python3 >/dev/null || { echo "setup: python3 not found: the CAN interop tests need it" >&2; missing=1; }
for tool in node npm; do
    command -v "$tool" >/dev/null || { echo "setup: $tool not found: the recording test's MCAP reader needs it" >&2; missing=1; }
done
[ "$missing" = 0 ] || exit 1

# The pinned ones at their versions (zstandard and lz4: what mcap 1.2.2 decompresses with;
# ruckig: the official generator the motion tests check nerve's against; iceoryx2: the
# bindings nerve's Python client, python/nerve_client, runs on; pin, Pinocchio, and
# example-robot-data's URDFs: the reference nerve-model's spatial arms are checked against),
# msgpack at any.
python_peers=(python-can==4.6.1 msgpack canopen==2.4.1 mcap==1.2.2 zstandard==0.25.0 lz4==4.4.5
    ruckig==0.19.4 iceoryx2==0.9.3 pin==4.1.0 example-robot-data==6.0.0)
if ! python3 - "${python_peers[@]}" 2>/dev/null <<'PY'
import sys
from importlib.metadata import version
for peer in sys.argv[1:]:
    name, _, pinned = peer.partition("==")
    if version(name) != (pinned or version(name)):
        sys.exit(1)
PY
then
    echo "setup: installing ${python_peers[*]} (CAN interop, MCAP reader, generator and dynamics test peers)"
    python3 -m pip install --quiet --disable-pip-version-check --root-user-action=ignore \
        "${python_peers[@]}"
fi

# nerve's own Python client (python/nerve_client), editable: the tests use this checkout's.
repo="$(cd "$(dirname "$0")/.." && pwd)"
if ! python3 -c 'import nerve_client, sys; sys.exit(not nerve_client.__file__.startswith(sys.argv[1]))' \
        "$repo/python/" 2>/dev/null; then
    echo "setup: installing python/nerve_client (editable)"
    python3 -m pip install --quiet --disable-pip-version-check --root-user-action=ignore \
        --no-deps -e "$repo/python"
fi

# @mcap/core and @foxglove/wasm-zstd, as tools/mcap-readers/package-lock.json pins them.
readers="$(cd "$(dirname "$0")" && pwd)/mcap-readers"
if ! (cd "$readers" && npm ls --all >/dev/null 2>&1); then
    echo "setup: installing tools/mcap-readers' npm packages (MCAP reader test peers)"
    (cd "$readers" && npm ci --no-audit --no-fund --loglevel=error >/dev/null)
fi
echo "setup: $(rustc --version), rustfmt, clippy, node $(node --version), ${python_peers[*]}, python/nerve_client and tools/mcap-readers' npm packages present"
