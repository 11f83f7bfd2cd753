"""The super-twisting disturbance estimate of a paper-scenario log, computed from the log alone
with the official readers: d = -M R(psi)^T z of each command against the state's
tau_disturbance, over t >= 20 s (SPEC section 5's steady window). M is the paper's printed
inertia matrix (SPEC section 1). Prints one JSON object."""

import json
import math
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

M = [[25.8, 0.0, 0.0], [0.0, 33.8, 1.0115], [0.0, 1.0115, 2.76]]
INTEGRATING = {2, 3, 6}  # CONTROLLER_STSMC, CONTROLLER_MP_STSMC, CONTROLLER_MP_STSMC_QP

states, commands = {}, {}
with open(sys.argv[1], "rb") as f:
    reader = make_reader(f, decoder_factories=[DecoderFactory()])
    for _, channel, _, msg in reader.iter_decoded_messages(topics=["/asv/state", "/asv/command"]):
        if channel.topic == "/asv/state":
            states[msg.seq] = msg
        else:
            commands.setdefault(msg.state_seq, msg)

err, truth, n = [0.0] * 3, [0.0] * 3, 0
for seq, s in states.items():
    c = commands.get(seq)
    if s.t < 20.0 or c is None or c.controller_id not in INTEGRATING:
        continue
    cos, sin = math.cos(s.eta[2]), math.sin(s.eta[2])
    body = [cos * c.z[0] + sin * c.z[1], -sin * c.z[0] + cos * c.z[1], c.z[2]]
    estimate = [-sum(M[i][j] * body[j] for j in range(3)) for i in range(3)]
    for i in range(3):
        err[i] += (estimate[i] - s.tau_disturbance[i]) ** 2
        truth[i] += s.tau_disturbance[i] ** 2
    n += 1
print(json.dumps({
    "samples": n,
    "rms_error": [math.sqrt(x / n) for x in err],
    "rms_truth": [math.sqrt(x / n) for x in truth],
}))
