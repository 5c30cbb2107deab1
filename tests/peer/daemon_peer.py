#!/usr/bin/env python3
"""daemon_peer.py: an independent Python LCM peer that checks gvf-safetyd's outputs.

Uses only the pip `lcm` package and the classes stock lcm-gen (`lcm-gen -p`) generated from
msg_types/lcm/*.lcm (their directory on PYTHONPATH). Used by tests/it/daemon.rs.

Usage: daemon_peer.py SECONDS MIN_TICKS
  Subscribes to ACC_COMMAND, SAFETY_STATE, REAR_ALERT and GVF_QUALITY, prints READY, and
  receives for up to SECONDS (or until each per-tick channel has MIN_TICKS messages and the
  daemon has stopped the ego). Checks every message (valid enums, finite values in range, known
  status bits, three horizons with the model gammas; gvf_quality_t rows consistent, on ticks a
  second apart, its flag agreeing with SAFETY_STATE's bit) and that the three per-tick channels
  carry the same tick numbers with tick times one period apart. Prints one JSON summary line;
  exit status 0 if every check passed, 1 if not, 3 if too few messages arrived.
"""

import json
import math
import select
import sys
import time

import lcm
from gvfsafety import acc_command_t, gvf_quality_t, rear_alert_t, safety_state_t

GAMMAS = (0.95, 0.975, 0.983)
KNOWN_STATUS_BITS = 1 | 2 | 4 | 8 | 16 | 32 | 64 | 128
PREDICTIONS_UNRELIABLE = 128
KNOWN_MODES = (0, 1, 2, 3, 4, 5)
TICKS_PER_SECOND = 20
PERIOD_US = 50_000


def main():
    seconds = float(sys.argv[1])
    min_ticks = int(sys.argv[2])
    got = {"ACC_COMMAND": {}, "SAFETY_STATE": {}, "REAR_ALERT": {}}
    quality = {}
    errors = []

    def err(msg):
        if len(errors) < 20:
            errors.append(msg)

    def in_unit(x):
        return math.isfinite(x) and 0.0 <= x <= 1.0

    def on_acc(channel, data):
        m = acc_command_t.decode(data)
        got[channel][m.tick] = m
        if m.mode not in KNOWN_MODES:
            err(f"ACC_COMMAND tick {m.tick}: mode {m.mode}")
        if not (math.isfinite(m.target_speed_mps) and m.target_speed_mps >= 0.0):
            err(f"ACC_COMMAND tick {m.tick}: target {m.target_speed_mps}")
        if not in_unit(m.front_prediction):
            err(f"ACC_COMMAND tick {m.tick}: front_prediction {m.front_prediction}")

    def on_state(channel, data):
        m = safety_state_t.decode(data)
        got[channel][m.tick] = m
        if m.num_horizons != 3 or any(abs(a - b) > 1e-6 for a, b in zip(m.gammas, GAMMAS)):
            err(f"SAFETY_STATE tick {m.tick}: horizons {m.num_horizons} {list(m.gammas)}")
        for p in list(m.front_predictions) + list(m.rear_predictions):
            if not in_unit(p):
                err(f"SAFETY_STATE tick {m.tick}: prediction {p}")
        if m.status_flags & ~KNOWN_STATUS_BITS:
            err(f"SAFETY_STATE tick {m.tick}: unknown status bits {m.status_flags:#x}")
        if m.front_safe not in (0, 1) or m.rear_safe not in (0, 1):
            err(f"SAFETY_STATE tick {m.tick}: cumulants {m.front_safe} {m.rear_safe}")
        if not (m.front_box_length_m >= 4.0 - 1e-4 and math.isfinite(m.front_box_length_m)):
            err(f"SAFETY_STATE tick {m.tick}: front box {m.front_box_length_m}")

    def on_alert(channel, data):
        m = rear_alert_t.decode(data)
        got[channel][m.tick] = m
        if m.level not in (0, 1, 2):
            err(f"REAR_ALERT tick {m.tick}: level {m.level}")
        if not in_unit(m.rear_prediction):
            err(f"REAR_ALERT tick {m.tick}: rear_prediction {m.rear_prediction}")
        if not (math.isfinite(m.rear_range_m) and math.isfinite(m.closing_speed_mps)):
            err(f"REAR_ALERT tick {m.tick}: range {m.rear_range_m} closing {m.closing_speed_mps}")

    def on_quality(channel, data):
        m = gvf_quality_t.decode(data)
        quality[m.tick] = m
        n = m.num_rows
        if n not in (12, 18):
            err(f"GVF_QUALITY tick {m.tick}: {n} rows")
        for name in ("cumulant", "gamma", "return_ticks", "window_s", "matured_ticks",
                     "counted_ticks", "counted_fraction", "rmse", "bias", "mean_abs_td_error",
                     "card_rmse", "threshold_rmse", "threshold_abs_bias",
                     "threshold_mean_abs_td_error", "over_threshold"):
            if len(getattr(m, name)) != n:
                err(f"GVF_QUALITY tick {m.tick}: {name} has {len(getattr(m, name))} != {n}")
        for r in range(min(n, len(m.counted_ticks), len(m.rmse))):
            if m.cumulant[r] not in (0, 1, 2) or not any(abs(m.gamma[r] - g) < 1e-6 for g in GAMMAS):
                err(f"GVF_QUALITY tick {m.tick} row {r}: cumulant {m.cumulant[r]} gamma {m.gamma[r]}")
            if not 0 <= m.counted_ticks[r] <= m.matured_ticks[r]:
                err(f"GVF_QUALITY tick {m.tick} row {r}: counted {m.counted_ticks[r]} of {m.matured_ticks[r]}")
            if m.counted_ticks[r] > 0 and not (math.isfinite(m.rmse[r]) and m.rmse[r] >= 0.0):
                err(f"GVF_QUALITY tick {m.tick} row {r}: rmse {m.rmse[r]}")
            if m.over_threshold[r] not in (0, 1):
                err(f"GVF_QUALITY tick {m.tick} row {r}: over_threshold {m.over_threshold[r]}")
        if m.unreliable not in (0, 1) or m.fallback_enabled not in (0, 1):
            err(f"GVF_QUALITY tick {m.tick}: flags {m.unreliable} {m.fallback_enabled}")

    lc = lcm.LCM()
    lc.subscribe("ACC_COMMAND", on_acc)
    lc.subscribe("SAFETY_STATE", on_state)
    lc.subscribe("REAR_ALERT", on_alert)
    lc.subscribe("GVF_QUALITY", on_quality)
    print("READY", flush=True)
    deadline = time.monotonic() + seconds
    fd = lc.fileno()
    while time.monotonic() < deadline:
        r, _, _ = select.select([fd], [], [], 0.1)
        if r:
            lc.handle()
        accs = got["ACC_COMMAND"]
        if min(len(v) for v in got.values()) >= min_ticks and accs:
            last = accs[max(accs)]
            if last.target_speed_mps == 0.0 and len(accs) >= min_ticks + 40:
                break

    common = sorted(set(got["ACC_COMMAND"]) & set(got["SAFETY_STATE"]) & set(got["REAR_ALERT"]))
    for t in common:
        times = {got[c][t].utime for c in got}
        if len(times) != 1:
            err(f"tick {t}: channels disagree on the tick time {times}")
    for a, b in zip(common, common[1:]):
        ua, ub = got["ACC_COMMAND"][a].utime, got["ACC_COMMAND"][b].utime
        if ub - ua != (b - a) * PERIOD_US:
            err(f"ticks {a}->{b}: tick times {ua}->{ub} are not on the {PERIOD_US} us grid")
    qticks = sorted(quality)
    for a, b in zip(qticks, qticks[1:]):
        if b - a != TICKS_PER_SECOND:
            err(f"GVF_QUALITY ticks {a}->{b}: not one second apart")
    for t in qticks:
        s = got["SAFETY_STATE"].get(t)
        if s is not None and bool(s.status_flags & PREDICTIONS_UNRELIABLE) != bool(quality[t].unreliable):
            err(f"tick {t}: GVF_QUALITY unreliable {quality[t].unreliable} vs SAFETY_STATE {s.status_flags:#x}")
    accs = got["ACC_COMMAND"]
    modes = {}
    for m in accs.values():
        modes[str(m.mode)] = modes.get(str(m.mode), 0) + 1
    levels = {}
    for m in got["REAR_ALERT"].values():
        levels[str(m.level)] = levels.get(str(m.level), 0) + 1
    summary = {
        "acc": len(accs),
        "safety": len(got["SAFETY_STATE"]),
        "alert": len(got["REAR_ALERT"]),
        "common_ticks": len(common),
        "quality": len(quality),
        "modes": modes,
        "alert_levels": levels,
        "min_target_mps": min((m.target_speed_mps for m in accs.values()), default=None),
        "min_front_prediction": min((m.front_prediction for m in accs.values()), default=None),
        "errors": errors,
    }
    print(json.dumps(summary), flush=True)
    if errors:
        sys.exit(1)
    if min(len(v) for v in got.values()) < min_ticks:
        sys.exit(3)


if __name__ == "__main__":
    main()
