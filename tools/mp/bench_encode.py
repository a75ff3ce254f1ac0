# Encode and decode time per frame under MicroPython (run by tools/bench_protocol.py).
# usage: micropython bench_encode.py PROTOCOL_DIR
import sys
import time

sys.path.insert(0, sys.argv[1])
import cmmwire  # noqa: E402

STATE = {"tick": 123456789, "steps": [1511811, 1511811, -3], "flags": 0x0203, "queue": 2, "segment_id": 7,
         "event_seq": 3}
LASER = {"batch": 42, "first_tick": 1000000, "first_frame": 1050, "period_us": 1333, "overflow": 0,
         "samples": [(i * 661) % 16384 for i in range(75)]}
for name, fields in (("state", STATE), ("laser_batch", LASER)):
    n = 2000
    t = time.ticks_us()
    for i in range(n):
        frame = cmmwire.encode(name, i, fields)
    enc = time.ticks_diff(time.ticks_us(), t) / n
    dec = cmmwire.Decoder()
    t = time.ticks_us()
    for _ in range(n):
        dec.feed(frame)
    print("%s %.2f %.2f" % (name, enc, time.ticks_diff(time.ticks_us(), t) / n))
