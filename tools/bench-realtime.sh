#!/usr/bin/env bash
# Real-time benchmarks of the paper cell, each compared with a baseline measured in the same
# session (README, "Benchmarks"). Installs what it needs (rt-tests for cyclictest, strace).
#
#   tools/bench-realtime.sh [OUT_DIR]      (default runs/bench-<time>)
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-runs/bench-$(date -u +%Y%m%d-%H%M%S)}
mkdir -p "$out"

need() { command -v "$1" >/dev/null || { echo "bench: installing $2"; apt-get update -qq && apt-get install -y -qq "$2" >/dev/null; }; }
need cyclictest rt-tests
need strace strace

cargo build --release -p nerve
nerve=target/release/nerve
cell=configs/paper-two-link.toml

# Percentiles of a cyclictest histogram (lines "<us> <count>"), in microseconds.
percentiles() {
    awk '/^[0-9]/ { n += $2; c[NR] = $2; v[NR] = $1 + 0 } END {
        split("0.5 0.9 0.99 0.999", q, " "); acc = 0; j = 1
        for (i = 1; i <= NR; i++) if (i in c) { acc += c[i]; while (j <= 4 && acc >= q[j] * n) { p[j] = v[i]; j++ } }
        printf "p50 %d us  p90 %d us  p99 %d us  p99.9 %d us", p[1], p[2], p[3], p[4] }' "$1"
}

echo "== 1. cyclictest -m -p 80 -i 1000, 10 s (baseline for wake_latency)"
cyclictest -m -p 80 -i 1000 -l 10000 -q -h 5000 > "$out/cyclictest.txt"
echo "cyclictest: $(percentiles "$out/cyclictest.txt"), max $(grep -m1 'Max Latencies' "$out/cyclictest.txt" | awk '{print $NF}') us" | tee "$out/cyclictest-summary.txt"

echo "== 2. nerve run, realtime 10 s, default waits (controller blocks on an event)"
$nerve run $cell --duration 10 --namespace bench-event --out "$out/event" | tee "$out/event.txt" || true

echo "== 3. nerve run, realtime 10 s, spin waits (configs/bench-spin.toml)"
$nerve run configs/bench-spin.toml --duration 10 --namespace bench-spin --out "$out/spin" | tee "$out/spin.txt" || true

echo "== 4. lockstep, the 10 s cell"
start=$(date +%s.%N)
$nerve run $cell --mode lockstep --namespace bench-lockstep --out "$out/lockstep" > "$out/lockstep.txt" || true
end=$(date +%s.%N)
awk -v s="$start" -v e="$end" 'BEGIN { printf "lockstep: 10000 cycles in %.3f s wall (%.0f cycles/s, processes started and ended included)\n", e - s, 10000 / (e - s) }' | tee "$out/lockstep-summary.txt"

echo "== 5. syscalls per cycle (strace -c -f on each process, 5 s realtime)"
ns=bench-strace
strace -c -f -o "$out/strace-supervisor.txt" $nerve supervisor $cell --namespace $ns --duration 5 --out "$out/strace" 2>/dev/null &
strace -c -f -o "$out/strace-controller.txt" $nerve controller $cell --namespace $ns --duration 5 2>/dev/null &
sleep 0.5
strace -c -f -o "$out/strace-plant.txt" $nerve plant $cell --namespace $ns --duration 5 --out "$out/strace" 2>/dev/null || true
wait
for p in plant controller supervisor; do
    echo "-- $p (5000 cycles; start-up and shut-down included)"
    awk 'NR > 2 && $NF != "total" && $1 !~ /^-/ { calls = ($4 ~ /^[0-9]+$/) ? $4 : $3; name = $NF; if (calls + 0 >= 1000) printf "  %-18s %8d calls  %.2f per cycle\n", name, calls, calls / 5000 }' "$out/strace-$p.txt"
done | tee "$out/strace-summary.txt"
echo "results in $out"
