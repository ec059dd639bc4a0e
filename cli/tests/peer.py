#!/usr/bin/env python3
"""A plant that is not op5650-emu: speaks opal-asyncip like an OP5650's AsyncIP block.

usage: peer.py BIND_PORT CONTROLLER_PORT FRAMES

It starts once the controller has gone to FailSafe for want of a plant (its first mode-2
frame, waited for up to 60 s), so the test sees that transition without guessing how long
start-up takes. Each period it sends a frame, waits for a reply and then takes the newest of
the replies queued (as an OP5650 applies the newest frame it holds): a reply the controller
sent on its own (a cycle that timed out on a busy machine) does not shift the rest.

Each frame: i16 dev_id, i32 msg_id (= seq), i16 msg_len, then 27 little-endian f64 in the
default plant→controller order (seq, t_sim, echo_seq, then per DG omega, v_od, p, q, omega_n,
v_n). A toy plant integrates the rates it receives into the setpoints. Along the way it sends
one malformed datagram, one frame with a NaN, and one frame from a foreign port. Prints a JSON
report of the replies on stdout.
"""
import json, math, socket, struct, sys

from toy_plant import h, integrate, measurements

bind_port, ctrl_port, frames = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
ctrl = ("127.0.0.1", ctrl_port)
sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
sock.bind(("127.0.0.1", bind_port))
sock.settimeout(0.2)
foreign = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
foreign.bind(("127.0.0.1", 0))

def frame(seq, echo, poison=False):
    vals = [float(seq), seq * h, float(echo)] + measurements(nan_v_od_of=1 if poison else None)
    return struct.pack("<hih", 1, seq, 8 * len(vals)) + struct.pack("<%dd" % len(vals), *vals)

def drain():
    """The replies waiting in the socket, oldest first (non-blocking)."""
    out = []
    sock.setblocking(False)
    try:
        while True:
            out.append(sock.recvfrom(2048)[0])
    except BlockingIOError:
        pass
    sock.settimeout(0.2)
    return out

sock.settimeout(60.0)
while True:
    first, _ = sock.recvfrom(2048)
    if len(first) == 8 + 8 * 11 and struct.unpack_from("<11d", first, 8)[10] == 2.0:
        break
drain()
sock.settimeout(0.2)

report = {"replies": 0, "finite": True, "bad_length": 0, "modes": {}, "echo_ok": 0, "max_abs_rate": 0.0,
          "mode_runs": []}
echo = -1
seq = 0
for k in range(frames):
    if k == 100:
        sock.sendto(struct.pack("<hih", 1, 99999, 64) + b"\0" * 8, ctrl)  # msg_len says 64, carries 8
    if k == 300:
        foreign.sendto(frame(seq, echo), ctrl)
    sock.sendto(frame(seq, echo, poison=(k == 200)), ctrl)
    seq += 1
    try:
        data = ([sock.recvfrom(2048)[0]] + drain())[-1]
    except socket.timeout:
        if report["replies"] > 0:
            break
        continue
    dev, msg_id, msg_len = struct.unpack_from("<hih", data)
    if msg_len != len(data) - 8 or msg_len != 8 * 11:
        report["bad_length"] += 1
        continue
    vals = struct.unpack_from("<11d", data, 8)
    report["replies"] += 1
    if not all(math.isfinite(v) for v in vals):
        report["finite"] = False
    if int(vals[1]) == seq - 1:
        report["echo_ok"] += 1
    mode = str(int(vals[10]))
    report["modes"][mode] = report["modes"].get(mode, 0) + 1
    runs = report["mode_runs"]
    if runs and runs[-1][0] == mode:
        runs[-1][1] += 1
    else:
        runs.append([mode, 1])
    echo = int(vals[0])
    rates = vals[2:10]
    report["max_abs_rate"] = max([report["max_abs_rate"]] + [abs(u) for u in rates])
    integrate(rates)
print(json.dumps(report))
