#!/usr/bin/env bash
#! The README's main job: installs what is missing (scripts/setup.sh, idempotent), builds
#! gvf-tools in release mode and runs its closed-loop demo (the daemon's pipeline against the
#! in-process simulator on the shipped models: emergency-stop and follow-and-stop). No network
#! set-up is needed.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
cargo run --release -q -p gvf-tools --bin gvf-tools -- demo "$@"
