#!/usr/bin/env bash
# Everything nerve needs beyond the Rust toolchain, installed by the project itself.
# Called by the README's quick start and by .ci/run; safe to run again.
#
# Today the offline simulator needs nothing else: plots use plotters with a bundled font
# (crates/report/assets), so no fontconfig/freetype. This script checks the toolchain pieces
# CI uses and says what is missing.
set -euo pipefail

missing=0
for tool in cargo rustc; do
    command -v "$tool" >/dev/null || { echo "setup: $tool not found: install Rust (rustup)" >&2; missing=1; }
done
cargo fmt --version >/dev/null 2>&1 || { echo "setup: rustfmt missing: rustup component add rustfmt" >&2; missing=1; }
cargo clippy --version >/dev/null 2>&1 || { echo "setup: clippy missing: rustup component add clippy" >&2; missing=1; }
[ "$missing" = 0 ] || exit 1
echo "setup: $(rustc --version), rustfmt and clippy present; nothing else to install"
