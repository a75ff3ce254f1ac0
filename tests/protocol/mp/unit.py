# Protocol checks that run under the MicroPython unix port itself.
# usage: micropython unit.py PROTOCOL_DIR VECTORS_JSON ; prints "N passed, M failed"
import json
import sys

sys.path.insert(0, sys.argv[1])
import cmmwire  # noqa: E402
from cmmwire.stuffing import stuff, unstuff  # noqa: E402

passed = failed = 0


def check(ok, what):
    global passed, failed
    if ok:
        passed += 1
    else:
        failed += 1
        print("FAIL", what)


with open(sys.argv[2]) as f:
    doc = json.load(f)
check(doc["table_hash"] == cmmwire.TABLE_HASH, "table hash")
for v in doc["vectors"]:
    frame = cmmwire.encode(v["name"], v["seq"], v["fields"])
    check(frame.hex() == v["frame"], "encode " + v["name"])
    msgs = cmmwire.Decoder().feed(bytes.fromhex(v["frame"]))
    check(len(msgs) == 1 and msgs[0].name == v["name"] and msgs[0].seq == v["seq"]
          and msgs[0].fields == v["fields"], "decode " + v["name"])
    check(3 not in frame[1:-1] and 0 not in frame[1:-1], "no 0x00 or 0x03 in " + v["name"])

for r in doc["refused"]:
    dec = cmmwire.Decoder()
    check(dec.feed(bytes.fromhex(r["frame"])) == [] and dec.stats[r["reject"]] == 1, "refuse " + r["what"])

# stuffing round trips with the special bytes everywhere
seed = 12345
for n in range(0, 300, 7):
    data = bytearray(n)
    for i in range(n):
        seed = (seed * 1103515245 + 12345) & 0x7FFFFFFF
        data[i] = (0, 3, seed >> 16 & 0xFF)[seed % 3]
    enc = stuff(data)
    check(unstuff(enc) == bytes(data) and 0 not in enc and 3 not in enc, "stuffing %d" % n)

# garbage never raises and the decoder resynchronises
dec = cmmwire.Decoder()
junk = bytes([(i * 37 + 11) & 0xFF for i in range(2000)])
good = cmmwire.encode("heartbeat", 0, {"nonce": 9})
msgs = dec.feed(junk + good)
check(len(msgs) == 1 and msgs[0].nonce == 9, "resync after garbage")
check(dec.rejected() > 0, "garbage counted")
print("%d passed, %d failed" % (passed, failed))
