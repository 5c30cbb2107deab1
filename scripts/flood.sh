#!/usr/bin/env bash
# flood.sh: the recorded flood run of the reliability work (docs/reliability.md):
# gvf-safetyd (release build, default config) under 10x the expected message rate with
# 131,072-point clouds from radar_front at 20 Hz, for SECONDS (default 60), inside a private
# network namespace (scripts/netns-run, udpm ttl=0). Runs the ignored integration test
# `reliability::flood_recorded_run` (tests/it/reliability.rs), which prints the figures (RSS
# over time, deadline misses, drops, newest-data ticks, SIGTERM stop time, the daemon's
# percentile table) and fails if a limit is exceeded. Output also goes to $FLOOD_OUT (default
# target-rel/flood-UTCSTAMP.txt). The short CI variant is `reliability::flood_drops_the_oldest_never_the_newest`.
#
#   scripts/flood.sh [SECONDS]
set -euo pipefail
cd "$(dirname "$0")/.."
secs=${1:-60}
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
[[ -x $exe ]] || { echo "flood.sh: no test binary" >&2; exit 1; }
out=${FLOOD_OUT:-$CARGO_TARGET_DIR/flood-$(date -u +%Y%m%dT%H%M%SZ).txt}
echo "flood.sh: ${secs} s, output in $out" >&2
# The URL's receive buffer takes the 2.6 MB clouds LCM fragments (granted up to rmem_max).
LCM_DEFAULT_URL='udpm://239.255.76.67:7667?ttl=0&recv_buf_size=4194304' GVF_FLOOD_SECONDS=$secs \
  scripts/netns-run "$exe" --ignored --exact reliability::flood_recorded_run --nocapture --test-threads=1 2>&1 |
  tee "$out"
exit "${PIPESTATUS[0]}"
