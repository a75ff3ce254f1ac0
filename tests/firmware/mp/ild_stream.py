# The ILD digital-output decoder under the unix port: reads JSON {"chunks": [hex, ...]} on stdin,
# feeds each chunk to one Stream, prints JSON {"codes": [...], "stats": {...}}. Usage:
# micropython ild_stream.py FIRMWARE < input.json
import json
import sys

sys.path.insert(0, sys.argv[1])
from cmmfw.devices.ild import Stream, encode  # noqa: E402

job = json.loads(sys.stdin.read())
s = Stream()
codes = []
for chunk in job["chunks"]:
    codes += s.feed(bytes.fromhex(chunk))
print(json.dumps({"codes": codes, "stats": s.stats, "encoded": [encode(c).hex() for c in job.get("encode", [])]}))
