#!/usr/bin/env python3
"""What an expression gain does to the face, from `eval imitation`'s imitation_faces.json files.

Usage: scripts/gain_effect.py DIR [DIR ...]   (each an `eval imitation --out` folder)

Per folder: how strongly the twin's imitation reads against the human's reading (the ratio of the
norms of e_twin and e_human, and their cosine, over the non-neutral faces), and how many command
components sit on the box's faces: 0 (for most facial actuators their neutral, home position) and 1
(the actuator at the far end of its travel). Plain Python.
"""
import json
import math
import sys


def norm(v):
    return math.sqrt(sum(x * x for x in v))


for d in sys.argv[1:]:
    faces = json.load(open(f"{d}/imitation_faces.json"))
    faces = faces if isinstance(faces, list) else faces["faces"]
    ratios, cosines, lows, highs, comps = [], [], 0, 0, 0
    for f in faces:
        lows += sum(1 for a in f["command"] if a <= 0.0)
        highs += sum(1 for a in f["command"] if a >= 1.0)
        comps += len(f["command"])
        if f["expression"] == "neutral":
            continue
        h, t = f["e_human"], f["e_twin"]
        nh, nt = norm(h), norm(t)
        if nh > 0 and nt > 0:
            ratios.append(nt / nh)
            cosines.append(sum(a * b for a, b in zip(h, t)) / (nh * nt))
    ratios.sort()
    mean = lambda v: sum(v) / len(v)
    print(
        f"{d}: |e_twin|/|e_human| mean {mean(ratios):.2f} (median {ratios[len(ratios) // 2]:.2f}), "
        f"cosine mean {mean(cosines):.2f}; command components at 0: {100 * lows / comps:.1f} %, "
        f"at 1 (full travel): {100 * highs / comps:.1f} %"
    )
