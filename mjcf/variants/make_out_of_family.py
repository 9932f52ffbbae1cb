#!/usr/bin/env python3
"""Writes the out-of-family variant of the Pengrui twin: a robot that `identify` cannot fit exactly.

Usage: make_out_of_family.py [SEED] < pengrui_real.toml > pengrui_out_of_family.toml

It starts from the in-family variant (pengrui_real.toml: pad offsets, pull tilts, a stiffer and thicker
silicone, a softer jaw, a moved camera, all of which `identify` fits) and changes what `identify` does
not fit, each factor drawn once from its range with the seed (default 31):
- the soft tissue under the skin (the elastic foundation): 1.6-2.0x stiffer and 0.75-0.85x as thick;
- the skin's thickness 1.25-1.35x at the same E*t (young_pa divided by the same factor): the in-plane
  stiffness `identify` fits stays, the bending stiffness (E*t^3) grows by the factor squared;
- the linkages' compliant couplers 0.4-0.6x as stiff and their lateral stiffness 1.5-2.5x;
- pads of 7-9 mm radius instead of 10 mm;
- a few mm of face shape: cheeks +1.5-2.5 mm, lips +1-2 mm, brow ridge +1-2 mm, nose +1.5-2.5 mm.
No randomness beyond the seed: the same input and seed give the same bytes. Not modelled, so not in
the variant: backlash in the linkages, a thickness profile that varies over the face, skin texture
and lighting (the renderer's look is drawn per sample by `generate --randomise`, not described here).
"""
import re
import sys

import numpy as np


def scale(text, section, key, factor):
    """Multiplies `key = value` inside `[section]` by factor; the line's comment is replaced."""
    head = text.index(f"[{section}]\n")
    end = text.find("\n[", head + 1)
    end = len(text) if end < 0 else end
    body = text[head:end]
    m = re.search(rf"^{key} = ([0-9.eE+-]+).*$", body, re.M)
    if m is None:
        raise SystemExit(f"no {key} in [{section}]")
    old = float(m.group(1))
    new = old * factor
    line = f"{key} = {new:.6g}  # in-family {old:g}: x{factor:.3f}"
    return text[:head] + body[: m.start()] + line + body[m.end():] + text[end:]


def add(text, section, key, delta_m):
    head = text.index(f"[{section}]\n")
    end = text.find("\n[", head + 1)
    body = text[head:end]
    m = re.search(rf"^{key} = ([0-9.eE+-]+).*$", body, re.M)
    if m is None:
        raise SystemExit(f"no {key} in [{section}]")
    old = float(m.group(1))
    line = f"{key} = {old + delta_m:.6g}  # in-family {old:g}: {delta_m * 1e3:+.2f} mm"
    return text[:head] + body[: m.start()] + line + body[m.end():] + text[end:]


def main():
    seed = int(sys.argv[1]) if len(sys.argv) > 1 else 31
    rng = np.random.default_rng(seed)
    u = lambda lo, hi: float(rng.uniform(lo, hi))
    text = sys.stdin.read()
    body = text[text.index("robot_id"):]
    body = body.replace('robot_id = "pengrui-variant-real"', 'robot_id = "pengrui-variant-out-of-family"')
    body = scale(body, "tissue", "young_pa", u(1.6, 2.0))
    body = scale(body, "tissue", "thickness_m", u(0.75, 0.85))
    t = u(1.25, 1.35)
    body = scale(body, "silicone", "thickness_m", t)
    body = scale(body, "silicone", "young_pa", 1.0 / t)
    body = scale(body, "sim", "coupler_n_per_m", u(0.4, 0.6))
    body = scale(body, "sim", "linkage_lateral_n_per_m", u(1.5, 2.5))
    body = scale(body, "mechanics", "pad_radius_m", u(0.7, 0.9))
    body = add(body, "face", "cheek_m", u(0.0015, 0.0025))
    body = add(body, "face", "lip_m", u(0.001, 0.002))
    body = add(body, "face", "brow_ridge_m", u(0.001, 0.002))
    body = add(body, "face", "nose_height_m", u(0.0015, 0.0025))
    header = (
        "# The out-of-family variant of the Pengrui twin (`mjcf/variants/make_out_of_family.py "
        f"{seed} < pengrui_real.toml`).\n"
        "# pengrui_real.toml's differences from the nominal (which `identify` fits), and on top what it\n"
        "# does not fit: soft tissue, skin thickness at the same E*t (bending), coupler and lateral\n"
        "# linkage stiffness, pad size and a few mm of face shape. Each changed line names its in-family\n"
        "# value. See the script for the ranges and for what is not modelled.\n"
    )
    sys.stdout.write(header + body)


main()
