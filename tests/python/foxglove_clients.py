"""Watches a Foxglove WebSocket server with N independent clients at once (the `websockets`
library, the Foxglove WebSocket protocol v1 as published, subprotocol `foxglove.sdk.v1`) and decodes one topic with the schema the server
advertises, through the official `mcap-ros2-support` CDR decoder.

Usage: foxglove_clients.py WS_URL TOPIC CLIENTS SECONDS
Prints one JSON object: {"clients": [{"schema": NAME, "messages": [{"seq", "eta"}]}]}, every
float as its IEEE-754 bit pattern. Exits non-zero if a client cannot connect, never sees the
topic advertised, or a message does not decode."""

import json
import struct
import sys
import threading
import time

from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory
from websockets.sync.client import connect

SUBPROTOCOL = "foxglove.sdk.v1"  # the Foxglove WebSocket protocol v1 (inline schemas)
MESSAGE_DATA = 0x01


def bits(x):
    return struct.unpack("<Q", struct.pack("<d", x))[0]


def watch(url, topic, seconds, out):
    with connect(url, subprotocols=[SUBPROTOCOL], open_timeout=10, max_size=16 << 20) as ws:
        if ws.subprotocol != SUBPROTOCOL:
            raise RuntimeError(f"server chose subprotocol {ws.subprotocol!r}")
        channel = None
        deadline = time.monotonic() + 10
        while channel is None:
            msg = ws.recv(timeout=max(0.1, deadline - time.monotonic()))
            if isinstance(msg, str):
                op = json.loads(msg)
                if op.get("op") == "advertise":
                    channel = next((c for c in op["channels"] if c["topic"] == topic), None)
        if channel["encoding"] != "cdr" or channel["schemaEncoding"] != "ros2msg":
            raise RuntimeError(f"unexpected encodings in {channel}")
        schema = Schema(
            id=1,
            name=channel["schemaName"],
            encoding="ros2msg",
            data=channel["schema"].encode(),
        )
        decode = DecoderFactory().decoder_for("cdr", schema)
        ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": channel["id"]}]}))
        messages = []
        end = None
        while end is None or time.monotonic() < end:
            left = 10 if end is None else max(0.01, end - time.monotonic())
            try:
                msg = ws.recv(timeout=left)
            except TimeoutError:
                break
            if isinstance(msg, str) or msg[0] != MESSAGE_DATA:
                continue
            sub_id = struct.unpack_from("<I", msg, 1)[0]
            if sub_id != 1:
                raise RuntimeError(f"message for subscription {sub_id}")
            m = decode(msg[13:])
            messages.append({"seq": m.seq, "eta": [bits(v) for v in m.eta]})
            if end is None:
                end = time.monotonic() + seconds
        out.append({"schema": channel["schemaName"], "messages": messages})


def main(url, topic, clients, seconds):
    results, errors = [], []

    def run():
        try:
            watch(url, topic, seconds, results)
        except Exception as e:  # reported below, as a failure of this client
            errors.append(repr(e))

    threads = [threading.Thread(target=run) for _ in range(clients)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    if errors:
        sys.exit(f"{len(errors)} of {clients} clients failed: {errors[0]}")
    print(json.dumps({"clients": results}))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4]))
