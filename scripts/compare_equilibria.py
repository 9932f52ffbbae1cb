#!/usr/bin/env python3
"""Where two MJCF models of the same skin settle, vertex by vertex.

Used to check that a numerical change to the twin keeps its physics: both models get the same
commands (each facial actuator alone at full command, then random facial commands with the jaw
closed and open), each is stepped from rest until no skin vertex moves more than 1 um a step,
and the script prints the largest distance between the two skins' physics vertices
(`flexvert_xpos`, same vertex order in both) next to how far the skin moved.

    python3 scripts/compare_equilibria.py OLD.xml NEW.xml [--random 20] [--seed 0]

Needs the `mujoco` Python package (3.17). Prints a Markdown table; exits 0.
"""
import argparse

import mujoco
import numpy as np


def settle(m, d, tol_m=1e-6, max_steps=2000):
    for n in range(max_steps):
        before = d.flexvert_xpos.copy()
        mujoco.mj_step(m, d)
        if n > 2 and np.abs(d.flexvert_xpos - before).max() < tol_m:
            return n + 1
    raise RuntimeError("did not settle")


def equilibrium(m, ctrl):
    d = mujoco.MjData(m)
    d.ctrl[:] = ctrl
    settle(m, d)
    mujoco.mj_forward(m, d)
    return d.flexvert_xpos.copy()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("old")
    ap.add_argument("new")
    ap.add_argument("--random", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    a = mujoco.MjModel.from_xml_path(args.old)
    b = mujoco.MjModel.from_xml_path(args.new)
    assert a.nu == b.nu and a.nflexvert == b.nflexvert, "not the same face"
    names = [mujoco.mj_id2name(a, mujoco.mjtObj.mjOBJ_ACTUATOR, i) for i in range(a.nu)]
    lo, hi = a.actuator_ctrlrange[:, 0].copy(), a.actuator_ctrlrange[:, 1].copy()
    facial = list(range(23))
    jaw = names.index("jaw_open")
    rest = equilibrium(a, lo)
    rows = []

    def row(label, ctrl):
        x, y = equilibrium(a, ctrl), equilibrium(b, ctrl)
        diff = np.linalg.norm(x - y, axis=1)
        moved = np.linalg.norm(x - rest, axis=1).max()
        rows.append((label, moved * 1e3, diff.max() * 1e3, np.percentile(diff, 90) * 1e3))

    row("neutral", lo)
    for i in facial:
        c = lo.copy()
        c[i] = hi[i]
        row(f"{names[i]} = 1", c)
    rng = np.random.default_rng(args.seed)
    for k in range(args.random):
        c = lo.copy()
        c[facial] = lo[facial] + rng.random(len(facial)) * (hi[facial] - lo[facial])
        if k % 2 == 0:
            c[jaw] = lo[jaw]
        row(f"random {k} (jaw {'closed' if k % 2 == 0 else 'open'})", c)
    print(f"{args.old} against {args.new}: {a.nv} -> {b.nv} DOFs, {a.neq} -> {b.neq} equalities")
    print()
    print("| command | skin moved from neutral (mm, worst vertex) | max difference (mm) | p90 (mm) |")
    print("|---|---|---|---|")
    for label, moved, mx, p90 in rows:
        print(f"| {label} | {moved:.2f} | {mx:.3f} | {p90:.3f} |")


if __name__ == "__main__":
    main()
