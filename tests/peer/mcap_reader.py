"""Reads an MCAP file with the PyPI `mcap` package (an independent reader of what
`gvf-tools export-mcap` writes) and prints one JSON summary: each channel's schema, encodings,
metadata and message count; the point clouds (decoded from their protobuf schema with
google.protobuf) with their point counts and first points; the safety boxes' sizes; and how
many JSON messages did not parse. Usage: mcap_reader.py FILE.mcap"""

import json
import struct
import sys

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader


def message_class(schema):
    """The protobuf class of a `protobuf` schema (a FileDescriptorSet)."""
    fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
    pool = descriptor_pool.DescriptorPool()
    for fd in fds.file:
        pool.Add(fd)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))


def main(path):
    channels, classes, clouds, boxes = {}, {}, [], []
    json_errors = 0
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        for ch in summary.channels.values():
            schema = summary.schemas.get(ch.schema_id)
            channels[ch.topic] = {
                "schema": schema.name if schema else None,
                "schema_encoding": schema.encoding if schema else None,
                "message_encoding": ch.message_encoding,
                "metadata": dict(ch.metadata),
                "count": 0,
            }
        for schema, ch, msg in reader.iter_messages(log_time_order=True):
            info = channels[ch.topic]
            info["count"] += 1
            if ch.message_encoding == "json":
                try:
                    json.loads(msg.data)
                except ValueError:
                    json_errors += 1
                continue
            if schema.id not in classes:
                classes[schema.id] = message_class(schema)
            m = classes[schema.id].FromString(msg.data)
            if schema.name == "foxglove.PointCloud":
                n = len(m.data) // m.point_stride if m.point_stride else 0
                xyz = [list(struct.unpack_from("<3f", m.data, i * m.point_stride)) for i in range(min(n, 5))]
                clouds.append({"topic": ch.topic, "log_time": msg.log_time, "frame_id": m.frame_id,
                               "points": n, "fields": [fl.name for fl in m.fields], "xyz": xyz})
            elif schema.name == "foxglove.SceneUpdate" and ch.topic == "/safety_boxes":
                sizes = {e.id: [e.cubes[0].size.x, e.cubes[0].size.y, e.cubes[0].size.z] for e in m.entities}
                boxes.append({"log_time": msg.log_time, "sizes": sizes,
                              "frames": [e.frame_id for e in m.entities]})
    print(json.dumps({"channels": channels, "clouds": clouds, "boxes": boxes, "json_errors": json_errors}))


if __name__ == "__main__":
    main(sys.argv[1])
