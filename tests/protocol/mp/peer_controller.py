# A controller end of the link under the MicroPython unix port, for the conformance tests.
# usage: micropython peer_controller.py PORT PROTOCOL_DIR N_STATES
# Connects to 127.0.0.1:PORT, delivers host commands through ControllerLink, streams
# N_STATES state messages, and when the host closes prints what it delivered as JSON.
import json
import socket
import sys
import time

sys.path.insert(0, sys.argv[2])
from cmmwire import ControllerLink  # noqa: E402

IDENTITY = {"tick_hz": 1000000, "loop_hz": 1000, "step_fm": [99218750] * 3, "window": 8,
            "max_payload": 240, "config_crc": 0, "board": "peer", "build": "conformance",
            "boot": 7, "reset": ""}
link = ControllerLink(IDENTITY)
delivered = []
urgent = []


def handler(msg):
    if msg.name == "segment":
        delivered.append(msg.segment_id)
    elif msg.name in ("stop", "estop"):
        urgent.append(msg.seq)
    elif msg.name == "heartbeat":
        link.reply_heartbeat(msg, time.ticks_us())
    elif msg.name == "clock_query":
        link.send("clock", {"token": msg.token, "tick": time.ticks_us() & 0xFFFFFFFF})
    return 0


sock = socket.socket()
sock.connect(socket.getaddrinfo("127.0.0.1", int(sys.argv[1]))[0][-1])
sock.setblocking(False)
n_states = int(sys.argv[3])
states = 0
pending = b""
last = time.ticks_ms()
while True:
    try:
        data = sock.recv(512)
        if not data:
            break
        link.receive_data(data, handler)
    except OSError:
        pass
    now = time.ticks_ms()
    if states < n_states and time.ticks_diff(now, last) >= 2 and link.session is not None:
        last = now
        link.send("state", {"tick": states * 1000, "steps": [states, -states, 2 * states], "flags": 0,
                            "queue": 0, "segment_id": 0, "event_seq": 0})
        states += 1
    pending += link.data_to_send()
    if pending:
        try:
            sent = sock.send(pending)
            pending = pending[sent:]
        except OSError:
            pass
    else:
        time.sleep_ms(1)
stats = link.all_stats()
stats["tx_frames_total"] = link.tx_seq
print(json.dumps({"delivered": delivered, "urgent": urgent, "states": states, "stats": stats}))
