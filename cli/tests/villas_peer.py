#!/usr/bin/env python3
"""A plant speaking villas-binary as VILLASnode's RT-LAB asynchronous process does.

usage: villas_peer.py BIND_PORT CONTROLLER_PORT FRAMES

Each datagram is one VILLASnode message, version 2, big-endian: the header `sequence` is the
node's own send counter (starting at 1000, +1 per message, no gaps), `source_index` is the
send ID 3, `ts_sec`/`ts_nsec` its CLOCK_REALTIME at sending. Values in the default
plant->controller order; `seq` and `echo_seq` are integer signals (i32), the rest float (f32).
The model's `seq` starts 200 below 2**24 (an f32 would lose it there), `t_sim` = k * 1 ms.

Along the way: model steps 100..104 and 250 are computed but never sent (resync must see the
loss in the seq slot and t_sim, not in the header); one message with source index 9 (another
RecvID); one datagram of two messages, of which VILLASnode (and resync) reads the first.
Waits for the controller's first frame (sent while it has no plant frame) before starting.
Prints a JSON report of the controller's frames on stdout.
"""
import json, math, socket, struct, sys, time

from toy_plant import h, integrate, measurements

bind_port, ctrl_port, frames = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
ctrl = ("127.0.0.1", ctrl_port)
sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
sock.bind(("127.0.0.1", bind_port))

SEQ0, SOURCE, SKIP = (1 << 24) - 200, 3, set(range(100, 105)) | {250}
INT_SLOTS_P2C, INT_SLOTS_C2P = {0, 2}, {0, 1, 10}
header_seq = 1000


def message(seq, t_sim, echo, source=SOURCE):
    global header_seq
    vals = [seq, t_sim, echo] + measurements()
    now = time.time_ns()
    out = struct.pack(">BBHIII", 2 << 4, source, len(vals), header_seq & 0xFFFFFFFF,
                      now // 10**9, now % 10**9)
    header_seq += 1
    for i, v in enumerate(vals):
        out += struct.pack(">i", int(v) - (1 << 32) if int(v) >= 1 << 31 else int(v)) \
            if i in INT_SLOTS_P2C else struct.pack(">f", v)
    return out


def decode(data):
    b0, source, n, hseq, ts_sec, ts_nsec = struct.unpack_from(">BBHIII", data)
    if b0 >> 4 != 2 or len(data) != 16 + 4 * n:
        return None
    vals = [struct.unpack_from(">i" if i in INT_SLOTS_C2P else ">f", data, 16 + 4 * i)[0]
            for i in range(n)]
    return source, n, hseq, ts_sec + ts_nsec * 1e-9, vals


report = {"replies": 0, "other": 0, "malformed": 0, "finite": True, "echo_ok": 0,
          "modes": {}, "sources": [], "header_is_slot_seq": True, "stamp_off_s": 0.0,
          "sent": 0}


def take(data):
    """Check one controller frame; returns its echo_seq (None if malformed)."""
    got = decode(data)
    if got is None or got[1] != 11:
        report["malformed"] += 1
        return None
    source, _, hseq, ts, vals = got
    if source not in report["sources"]:
        report["sources"].append(source)
    if not all(math.isfinite(v) for v in vals):
        report["finite"] = False
    if hseq != (vals[0] & 0xFFFFFFFF):
        report["header_is_slot_seq"] = False
    report["stamp_off_s"] = max(report["stamp_off_s"], abs(time.time() - ts))
    mode = str(int(vals[10]))
    report["modes"][mode] = report["modes"].get(mode, 0) + 1
    return vals


sock.settimeout(10.0)
first = take(sock.recvfrom(2048)[0])
report["first"] = {"echo_seq": first[1], "mode": first[10],
                   "rates_zero": all(v == 0.0 for v in first[2:10])}
# Frames the controller sent while it waited for us: not answers.
sock.setblocking(False)
try:
    while True:
        take(sock.recvfrom(2048)[0])
except BlockingIOError:
    pass
sock.settimeout(1.0)  # generous on a loaded machine: the first timeout ends the run
echo, done = -1, False
for k in range(frames):
    seq = SEQ0 + k
    if k in SKIP:
        continue
    if k == 200:
        sock.sendto(message(seq, k * h, echo, source=9), ctrl)
    if k == 300:
        # Two messages in one datagram: the first is the frame; the second, a model step
        # far ahead, must not be taken.
        sock.sendto(message(seq, k * h, echo) + message(seq + 1000, (k + 1000) * h, echo), ctrl)
    else:
        sock.sendto(message(seq, k * h, echo), ctrl)
    report["sent"] += 1
    # The answer to this frame: the one whose echo_seq names it (anything else is counted).
    while True:
        try:
            data, _ = sock.recvfrom(2048)
        except socket.timeout:
            done = True
            break
        vals = take(data)
        if vals is None:
            continue
        report["replies"] += 1
        echo = vals[0]
        if (vals[1] & 0xFFFFFFFF) == seq:
            report["echo_ok"] += 1
            integrate(vals[2:10])  # a toy plant: the setpoints integrate the rates
            break
        report["other"] += 1
    if done:
        break
print(json.dumps(report))
