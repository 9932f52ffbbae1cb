"""Markdown table of the FER judge on two arms of the same prototype faces (plain skin, detail)."""
import json
import math
import os
import sys

FER = {"anger": "angry"}
ORDER = ["neutral", "happy", "sad", "surprise", "fear", "anger", "disgust"]


def read(path):
    classes = json.load(open(os.path.join(os.path.dirname(path), "classes.json")))
    top = {}
    for e in json.load(open(path)):
        name = os.path.basename(e["image"])
        top.setdefault(name, e.get("top"))  # the largest face: the first listed
    out = []
    for i, c in enumerate(classes):
        t = top.get(f"f{i:03d}.png")
        out.append((c, t, t == FER.get(c, c)))
    return out


def wilson(k, n, z=1.96):
    if n == 0:
        return (0.0, 0.0)
    p = k / n
    c = (p + z * z / (2 * n)) / (1 + z * z / n)
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return (100 * (c - h), 100 * (c + h))


plain, detail, what = read(sys.argv[1]), read(sys.argv[2]), sys.argv[3]
print(f"FER-2013 judge on the prototype faces ({what}); 95 % Wilson intervals; chance 14.3 %\n")
print("| class | plain skin | with expression detail |\n|---|---|---|")
for c in ORDER:
    a = [r for r in plain if r[0] == c]
    b = [r for r in detail if r[0] == c]
    print(f"| {c} | {sum(r[2] for r in a)}/{len(a)} | {sum(r[2] for r in b)}/{len(b)} |")
for name, arm in (("plain skin", plain), ("with expression detail", detail)):
    k, n = sum(r[2] for r in arm), len(arm)
    lo, hi = wilson(k, n)
    print(f"| **all: {name}** | {100 * k / n:.1f} % [{lo:.1f}, {hi:.1f}] | |")
gain = sum(1 for a, b in zip(plain, detail) if b[2] and not a[2])
loss = sum(1 for a, b in zip(plain, detail) if a[2] and not b[2])
print(f"\nSame faces, paired: {gain} right only with the detail, {loss} only without it.")
