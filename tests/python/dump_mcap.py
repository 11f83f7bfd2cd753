"""Decodes an MCAP log with the official `mcap` and `mcap-ros2-support` readers (independent of
the asv code) and prints every message as one JSON object per line:
{"topic", "schema", "log_time", "publish_time", "sequence", "msg": {field: value}}, with every
float as its IEEE-754 bit pattern (an integer), so comparisons are exact.
Fails (non-zero exit) if any channel's schema or payload does not decode."""

import json
import struct
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory


def plain(value):
    """A decoded ROS 2 message as JSON-ready data."""
    if hasattr(value, "__slots__"):
        return {name: plain(getattr(value, name)) for name in value.__slots__}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, (bytes, bytearray)):
        return list(value)
    if isinstance(value, float):
        return struct.unpack("<Q", struct.pack("<d", value))[0]
    return value


def main(path):
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        if summary is None:
            sys.exit(f"{path}: no summary section")
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            print(
                json.dumps(
                    {
                        "topic": channel.topic,
                        "schema": schema.name,
                        "encoding": channel.message_encoding,
                        "log_time": message.log_time,
                        "publish_time": message.publish_time,
                        "sequence": message.sequence,
                        "msg": plain(decoded),
                    }
                )
            )


if __name__ == "__main__":
    main(sys.argv[1])
