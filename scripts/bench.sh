#!/usr/bin/env bash
#! bench.sh [--quick] [gvf-tools bench options]: the whole benchmark suite with one
#! command. Builds release, installs cyclictest (Debian rt-tests) if missing, records the
#! radar-only and LIDAR logs with `gvf-tools sim` (once; kept in $CARGO_TARGET_DIR/bench-logs),
#! runs `gvf-tools bench all` (stages, replay, allocations, bus, tick loop beside cyclictest;
#! every udpm:// part runs inside scripts/netns-run, a private namespace with ttl=0), then
#! gvf_core's own divan bench (box pass vs memcpy) as a cross-check. Results: docs/bench/
#! (RESULTS.md, results/*.json, *.hgrm, cyclictest output). --quick: a few seconds per run.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR=${CARGO_TARGET_DIR:-$PWD/target-bench}
BIN=$CARGO_TARGET_DIR/release
LOGS=$CARGO_TARGET_DIR/bench-logs
OUT=${BENCH_OUT:-docs/bench}
# Radar-only and LIDAR recordings (65 s of stop-and-go traffic). LIDAR 128 beams x 2404 columns:
# about 43 % of the rays return (the upper beams see sky), i.e. ~131,100 points per scan.
SCENARIO=${BENCH_SCENARIO:-stop-and-go}
SEED=${BENCH_SEED:-1}
DURATION_S=${BENCH_LOG_S:-65}
LIDAR=${BENCH_LIDAR:-128x2404}

if ! command -v cyclictest >/dev/null 2>&1; then
  echo "bench: installing rt-tests (cyclictest)" >&2
  export DEBIAN_FRONTEND=noninteractive
  apt-get install -y -qq rt-tests >/dev/null 2>&1 || { apt-get update -qq && apt-get install -y -qq rt-tests >/dev/null; }
fi

echo "bench: cargo build --release (target $CARGO_TARGET_DIR)" >&2
cargo build --release -p gvf-tools -p gvf_safetyd --bins

mkdir -p "$LOGS" "$OUT"
record() { # NAME EXTRA_ARGS...
  local name=$1; shift
  local log=$LOGS/$name.lcmlog
  local stamp="$SCENARIO $SEED $DURATION_S $*"
  if [[ -f $log && $(cat "$log.cmd" 2>/dev/null) == "$stamp" ]]; then
    return
  fi
  echo "bench: recording $log" >&2
  "$BIN/gvf-tools" sim --scenario "$SCENARIO" --seed "$SEED" --duration "$DURATION_S" "$@" --out "$log.tmp"
  mv "$log.tmp" "$log"
  echo "$stamp" >"$log.cmd"
}
record radar
record lidar --lidar "$LIDAR"
{
  echo "gvf-tools sim --scenario $SCENARIO --seed $SEED --duration $DURATION_S --out radar.lcmlog"
  echo "gvf-tools sim --scenario $SCENARIO --seed $SEED --duration $DURATION_S --lidar $LIDAR --out lidar.lcmlog"
} >"$OUT/logs.txt"

echo "bench: uptime before: $(uptime)" >&2
"$BIN/gvf-tools" bench all --radar-log "$LOGS/radar.lcmlog" --lidar-log "$LOGS/lidar.lcmlog" \
  --out-dir "$OUT" --work-dir "$CARGO_TARGET_DIR/bench-work" "$@"
echo "bench: uptime after: $(uptime)" >&2

# gvf_core's own benchmark (box pass over 131,072 and 64 points vs memcpy), as a cross-check.
if [[ " $* " != *" --quick "* ]]; then
  cargo bench -p gvf_core --bench full_pass 2>&1 | tee "$OUT/gvf_core_full_pass.txt"
fi
