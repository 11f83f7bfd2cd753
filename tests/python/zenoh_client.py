"""An independent shore: Zenoh's own Python client (`eclipse-zenoh`) and the official
`mcap-ros2-support` CDR decoder, no project code.

Usage:
  zenoh_client.py watch ENDPOINT VESSEL SECONDS
      Fetches the ros2msg schema text from asv/VESSEL/schema/VesselState, subscribes to asv/**
      for SECONDS and prints {"schema_name", "encodings": {key: encoding}, "counts": {key: n},
      "states": [{"seq", "t", "mode", "eta", "tau_applied"}], "event_numbers": [n...]}.
  zenoh_client.py request ENDPOINT VESSEL BODY [TOKEN]
      Queries asv/VESSEL/operator with BODY (JSON) and, if given, TOKEN as the attachment;
      prints {"replies": [ack...]}.
Exits non-zero when it cannot connect or a state does not decode."""

import json
import sys
import time

import zenoh
from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory


def session(endpoint):
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    return zenoh.open(conf)


def get_until(s, selector, deadline, **kw):
    """The replies of the first query that has any, asking again until the deadline."""
    while time.monotonic() < deadline:
        replies = [r.ok for r in s.get(selector, timeout=2.0, **kw) if r.ok is not None]
        if replies:
            return replies
    raise RuntimeError(f"no reply to {selector}")


def watch(endpoint, vessel, seconds):
    s = session(endpoint)
    deadline = time.monotonic() + 20
    [schema_sample] = get_until(s, f"asv/{vessel}/schema/VesselState", deadline)
    schema = Schema(id=1, name="asv_msgs/msg/VesselState", encoding="ros2msg",
                    data=schema_sample.payload.to_bytes())
    decode = DecoderFactory().decoder_for("cdr", schema)
    samples = []
    sub = s.declare_subscriber("asv/**", lambda sample: samples.append(sample))
    # Wait for the first state (the link may take a moment), then watch for SECONDS.
    while time.monotonic() < deadline and not any(str(x.key_expr).endswith("/state") for x in samples):
        time.sleep(0.02)
    start_n = len(samples)
    time.sleep(seconds)
    got = samples[start_n:]
    sub.undeclare()
    out = {"schema_name": schema.name, "encodings": {}, "counts": {}, "states": [], "event_numbers": []}
    for x in got:
        key = str(x.key_expr)
        out["encodings"][key] = str(x.encoding)
        out["counts"][key] = out["counts"].get(key, 0) + 1
        if key == f"asv/{vessel}/state":
            m = decode(x.payload.to_bytes())
            out["states"].append({"seq": m.seq, "t": m.t, "mode": m.mode, "eta": list(m.eta),
                                  "tau_applied": list(m.tau_applied)})
        elif key == f"asv/{vessel}/events":
            out["event_numbers"].append(int(x.attachment.to_string()))
    s.close()
    print(json.dumps(out))


def request(endpoint, vessel, body, token=None):
    s = session(endpoint)
    kw = {"payload": body}
    if token is not None:
        kw["attachment"] = token
    replies = get_until(s, f"asv/{vessel}/operator", time.monotonic() + 20, **kw)
    s.close()
    print(json.dumps({"replies": [json.loads(r.payload.to_string()) for r in replies]}))


if __name__ == "__main__":
    cmd = sys.argv[1]
    if cmd == "watch":
        watch(sys.argv[2], sys.argv[3], float(sys.argv[4]))
    elif cmd == "request":
        request(sys.argv[2], sys.argv[3], sys.argv[4], *(sys.argv[5:6]))
    else:
        sys.exit(f"unknown command {cmd!r}")
