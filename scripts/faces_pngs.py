"""Writes each picture of a faces folder (faces.safetensors) as DIR/fNNN.png and DIR/classes.json."""
import json
import struct
import sys

d = sys.argv[1]
b = open(f"{d}/faces.safetensors", "rb").read()
n = struct.unpack("<Q", b[:8])[0]
h = json.loads(b[8 : 8 + n])
base = 8 + n


def tensor(name):
    s, e = h[name]["data_offsets"]
    return b[base + s : base + e]


blob, offs = tensor("image_bytes"), tensor("image_offsets")
off = struct.unpack(f"<{len(offs) // 8}Q", offs)
for i in range(len(off) - 1):
    open(f"{d}/f{i:03d}.png", "wb").write(blob[off[i] : off[i + 1]])
classes = h["__metadata__"]["classes"].split(",")
json.dump([classes[c] if c < len(classes) else None for c in tensor("class")], open(f"{d}/classes.json", "w"))
