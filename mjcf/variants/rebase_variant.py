#!/usr/bin/env python3
"""Rebases a described variant onto a changed nominal description, keeping its drawn differences.

Usage: rebase_variant.py OLD_NOMINAL.toml NEW_NOMINAL.toml VARIANT.toml > NEW_VARIANT.toml

The variant's differences were drawn once against the old nominal (pengrui_real.toml: seed 13, see its
header). For every anchor, the variant's pad offset (variant uv - old nominal uv) is added to the new nominal
uv, and the rotation that took the old nominal pull to the variant's pull is applied to the new nominal pull.
The silicone thickness keeps its ratio to the nominal. Every other field the variant does not set
differently (the mechanism switches that are new in the nominal: bending, smooth_render, coupler_n_per_m,
pad_radius_m) is taken from the new nominal. No randomness: the same inputs give the same bytes.
"""
import re
import sys

import numpy as np


def anchors(text):
    """actuator -> (uv, pull) for every [[anchor]] block."""
    out = {}
    for block in text.split("[[anchor]]")[1:]:
        name = re.search(r'actuator = "([a-z_]+)"', block).group(1)
        uv = [float(x) for x in re.search(r"uv_m = \[([^\]]+)\]", block).group(1).split(",")]
        pull = [float(x) for x in re.search(r"pull = \[([^\]]+)\]", block).group(1).split(",")]
        out[name] = (np.array(uv), np.array(pull) / np.linalg.norm(pull))
    return out


def mirrored(table, name):
    if name in table or not name.endswith("_r"):
        return table.get(name)
    uv, pull = table[name[:-2] + "_l"]
    return np.array([-uv[0], uv[1]]), np.array([pull[0], -pull[1], pull[2]])


def rotation(a, b):
    """The smallest rotation taking unit vector a to unit vector b."""
    v = np.cross(a, b)
    c = float(a @ b)
    if np.linalg.norm(v) < 1e-12:
        return np.eye(3)
    k = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + k + k @ k / (1 + c)


def fmt(xs):
    return "[" + ", ".join(f"{x:.6g}" if abs(x) >= 1e-4 or x == 0 else f"{x:.5f}" for x in xs) + "]"


def main():
    old_nom, new_nom, var = (open(p).read() for p in sys.argv[1:4])
    a_old, a_new, a_var = anchors(old_nom), anchors(new_nom), anchors(var)
    out = var
    for name, (uv_v, pull_v) in a_var.items():
        uv_o, pull_o = mirrored(a_old, name)
        uv_n, pull_n = mirrored(a_new, name)
        if np.array_equal(uv_o, uv_n) and np.array_equal(pull_o, pull_n):
            continue
        uv = uv_n + (uv_v - uv_o)
        pull = rotation(pull_o, pull_v) @ pull_n
        block_re = re.compile(r'(actuator = "' + name + r'"\n(?:#[^\n]*\n)*uv_m = )\[[^\]]+\](\npull = )\[[^\]]+\]')
        out, n = block_re.subn(lambda m: m.group(1) + fmt(np.round(uv, 6)) + m.group(2) + fmt(np.round(pull, 5)), out)
        assert n == 1, name
    t_old = float(re.search(r"\[silicone\][^\[]*?thickness_m = ([0-9.e-]+)", old_nom, re.S).group(1))
    t_new = float(re.search(r"\[silicone\][^\[]*?thickness_m = ([0-9.e-]+)", new_nom, re.S).group(1))
    t_var = float(re.search(r"\[silicone\][^\[]*?thickness_m = ([0-9.e-]+)", var, re.S).group(1))
    t = round(t_new * t_var / t_old, 6)
    out = re.sub(r"(\[silicone\][^\[]*?thickness_m = )[0-9.e-]+[^\n]*", lambda m: m.group(1) + f"{t}  # nominal {t_new}: {t_var / t_old:.2f}x", out, count=1, flags=re.S)
    # Switches new in the nominal, inserted after the line they follow there.
    for section, key, after in [
        ("face", "smooth_render", "render_subdivision"),
        ("silicone", "bending", "damping"),
        ("sim", "coupler_n_per_m", "linkage_lateral_n_per_m"),
        ("mechanics", "pad_radius_m", "neck_base_m"),
    ]:
        m = re.search(r"\n" + key + r" = [^\n]+", new_nom)
        if m and not re.search(r"\n" + key + r" = ", out):
            out = re.sub(r"(\n" + after + r" = [^\n]+)", lambda mm: mm.group(1) + m.group(0), out, count=1)
    sys.stdout.write(out)


if __name__ == "__main__":
    main()
