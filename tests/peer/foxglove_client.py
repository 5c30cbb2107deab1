#!/usr/bin/env python3
"""foxglove_client.py: an independent Foxglove WebSocket client for gvf-safetyd's live view.

Uses only the PyPI `websockets` package (the protocol) and `protobuf` (the well-known schemas,
decoded from the FileDescriptorSet each channel advertises). Used by tests/it/foxglove.rs.

Usage: foxglove_client.py URL SECONDS TOPIC [TOPIC ...]
  Connects with the subprotocol foxglove.sdk.v1, checks serverInfo, subscribes to every
  channel as it is advertised, and decodes every message it receives (JSON channels as JSON
  with the advertised schema name, protobuf channels with the advertised descriptors). Stops
  when every TOPIC has had 3 messages, or after SECONDS. Prints one JSON summary line: per
  topic the schema, encoding, message count and facts of the last message (points of a
  foxglove.PointCloud, cube sizes of a foxglove.SceneUpdate, the JSON fields of ours), and
  the safety boxes' lengths compared with the safety states' of the same log time.
  Exit status 0 if every advertised channel that sent a message decoded and every TOPIC was
  received, 1 if a check failed, 3 if a TOPIC never arrived.
"""

import asyncio
import base64
import json
import struct
import sys
import time

import websockets
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory


def proto_class(schema_name, schema_b64):
    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(schema_b64))
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))


def facts(channel, payload):
    """Decodes one message; returns a dict of facts about it (raises if it does not decode)."""
    if channel["encoding"] == "json":
        m = json.loads(payload)
        if not isinstance(m, dict):
            raise ValueError("JSON message is not an object")
        return {"fields": sorted(m.keys()), "json": m}
    if channel["encoding"] == "protobuf":
        cls = channel["cls"]
        m = cls.FromString(payload)
        name = channel["schemaName"]
        if name == "foxglove.PointCloud":
            stride = m.point_stride
            if stride <= 0 or len(m.data) % stride:
                raise ValueError(f"point data {len(m.data)} not a multiple of stride {stride}")
            return {"points": len(m.data) // stride, "frame_id": m.frame_id}
        if name == "foxglove.SceneUpdate":
            cubes = []
            for e in m.entities:
                for c in e.cubes:
                    cubes.append([e.id, round(c.size.x, 4), round(c.size.y, 4), round(c.size.z, 4)])
            return {"cubes": cubes}
        if name == "foxglove.FrameTransforms":
            return {"frames": sorted(t.child_frame_id for t in m.transforms)}
        return {}
    raise ValueError(f"unknown encoding {channel['encoding']}")


async def main():
    url, seconds, wanted = sys.argv[1], float(sys.argv[2]), sys.argv[3:]
    channels, subs, summary, errors = {}, {}, {}, []
    deadline = time.monotonic() + seconds
    server_info = None
    state_boxes, scene_boxes = {}, {}
    async with websockets.connect(url, subprotocols=["foxglove.sdk.v1"], max_size=None) as ws:
        if ws.subprotocol != "foxglove.sdk.v1":
            errors.append(f"subprotocol {ws.subprotocol}")
        next_sub = 1
        while time.monotonic() < deadline:
            if all(summary.get(t, {}).get("count", 0) >= 3 for t in wanted):
                break
            try:
                msg = await asyncio.wait_for(ws.recv(), timeout=max(0.01, deadline - time.monotonic()))
            except asyncio.TimeoutError:
                break
            if isinstance(msg, str):
                m = json.loads(msg)
                op = m.get("op")
                if op == "serverInfo":
                    server_info = m
                elif op == "advertise":
                    new = []
                    for c in m["channels"]:
                        if c["encoding"] == "protobuf":
                            if c.get("schemaEncoding") != "protobuf":
                                errors.append(f"{c['topic']}: schemaEncoding {c.get('schemaEncoding')}")
                            c["cls"] = proto_class(c["schemaName"], c["schema"])
                        elif c["encoding"] == "json":
                            if c.get("schemaEncoding") != "jsonschema":
                                errors.append(f"{c['topic']}: schemaEncoding {c.get('schemaEncoding')}")
                            json.loads(c["schema"])
                        channels[c["id"]] = c
                        subs[next_sub] = c["id"]
                        new.append({"id": next_sub, "channelId": c["id"]})
                        next_sub += 1
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
                elif op == "status":
                    errors.append(f"status from the server: {m.get('message')}")
                continue
            if len(msg) < 13 or msg[0] != 1:
                errors.append(f"binary message of {len(msg)} bytes, opcode {msg[0] if msg else None}")
                continue
            sub, log_time = struct.unpack_from("<IQ", msg, 1)
            if sub not in subs:
                errors.append(f"message for unknown subscription {sub}")
                continue
            c = channels[subs[sub]]
            s = summary.setdefault(c["topic"], {"schema": c["schemaName"], "encoding": c["encoding"], "count": 0})
            try:
                f = facts(c, msg[13:])
            except Exception as e:  # a message that does not decode
                errors.append(f"{c['topic']}: {e}")
                continue
            s["count"] += 1
            s["log_time_ns"] = log_time
            s["last"] = f
            if c["schemaName"] == "gvfsafety.safety_state_t":
                m = f["json"]
                state_boxes[log_time] = (m["front_box_length_m"], m["rear_box_length_m"])
            elif c["schemaName"] == "foxglove.SceneUpdate" and f["cubes"]:
                sizes = {cube[0]: cube[1] for cube in f["cubes"]}
                if "front_box" in sizes:
                    scene_boxes[log_time] = (sizes.get("front_box"), sizes.get("rear_box"))
    if server_info is None:
        errors.append("no serverInfo")
    missing = [t for t in wanted if summary.get(t, {}).get("count", 0) == 0]
    compared = 0
    for t, (front, rear) in scene_boxes.items():
        if t not in state_boxes:
            continue
        compared += 1
        want = state_boxes[t]
        if abs(front - want[0]) > 1e-3 or abs(rear - want[1]) > 1e-3:
            errors.append(f"boxes at {t}: scene {front}, {rear}; safety state {want}")
    print(json.dumps({
        "server": (server_info or {}).get("name"),
        "advertised": sorted(c["topic"] for c in channels.values()),
        "topics": summary,
        "missing": missing,
        "boxes_compared": compared,
        "errors": errors[:20],
    }), flush=True)
    if errors:
        return 1
    return 3 if missing else 0


if __name__ == "__main__":
    sys.exit(asyncio.run(main()))
