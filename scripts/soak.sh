#!/usr/bin/env bash
# soak.sh: the recorded soak of the reliability work (docs/reliability.md): gvf-safetyd
# (release build) at 20 Hz against `gvf-tools sim --closed-loop` for SECONDS (default 3600),
# scenario SCENARIO (default random), inside a private network namespace (scripts/netns-run,
# udpm ttl=0). Runs the ignored integration test `reliability::soak_recorded_run`
# (tests/it/reliability.rs): prints RSS over time, schedule drift against the wall clock,
# tick gaps, deadline misses and the daemon's percentile table, writes the .hgrm files to
# $SOAK_OUT/hgrm, and fails on a leak (> 5 MB after the first minute), drift or lost ticks.
# GVF_SOAK_FEED=python replaces the simulator by the open-loop Python feed of
# tests/peer/adversary.py. A benchmark, not CI. Output in $SOAK_OUT/soak.txt (default target-rel/soak-UTCSTAMP/).
#
#   scripts/soak.sh [SECONDS] [SCENARIO]
set -euo pipefail
cd "$(dirname "$0")/.."
secs=${1:-3600}
scenario=${2:-random}
export CARGO_TARGET_DIR=${CARGO_TARGET_DIR:-$PWD/target-rel}
export ORT_DYLIB_PATH=${ORT_DYLIB_PATH:-$(ls "$PWD"/.venv/lib/python3*/site-packages/onnxruntime/capi/libonnxruntime.so.* | head -n 1)}
cargo build --release --bins -p gvf_safetyd -p gvf-tools
export GVF_SAFETYD_BIN=$CARGO_TARGET_DIR/release/gvf-safetyd GVF_TOOLS_BIN=$CARGO_TARGET_DIR/release/gvf-tools
# The test binary in the CI profile drives the release daemon and simulator.
exe=$(cargo test -p gvf-tests --test it --no-run --message-format=json 2>/dev/null |
  python3 -c 'import json, sys
for line in sys.stdin:
    m = json.loads(line)
    if m.get("reason") == "compiler-artifact" and m.get("executable") and m["target"]["name"] == "it":
        print(m["executable"])' | tail -n 1)
[[ -x $exe ]] || { echo "soak.sh: no test binary" >&2; exit 1; }
out=${SOAK_OUT:-$CARGO_TARGET_DIR/soak-$(date -u +%Y%m%dT%H%M%SZ)}
mkdir -p "$out"
echo "soak.sh: ${secs} s of $scenario, output in $out" >&2
GVF_SOAK_SECONDS=$secs GVF_SOAK_SCENARIO=$scenario GVF_SOAK_OUT=$out \
  scripts/netns-run "$exe" --ignored --exact reliability::soak_recorded_run --nocapture --test-threads=1 2>&1 |
  tee "$out/soak.txt"
exit "${PIPESTATUS[0]}"
