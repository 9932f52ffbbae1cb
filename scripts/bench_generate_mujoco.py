"""A plain Python + MuJoCo dataset generator: the peer that `scripts/bench-generate` measures
`facetwin generate` against, written as a researcher would write their own script.

Each of W processes loads the same MJCF, then loops: draw a random command for the 23 facial
actuators (uniform over their control ranges, eyes and neck neutral), step until no DOF moves more
than --disp-tol metres in a step (facetwin's convergence criterion, max --max-steps steps), render
the robot camera at --size px, encode a PNG with Pillow and write it to --out. Each sample settles
from the pose before (the plain loop a user writes). Prints samples/s for the whole run.
"""

import argparse
import multiprocessing as mp
import os
import time


def worker(args, k, n, q):
    os.environ.setdefault("MUJOCO_GL", "egl")
    import mujoco
    import numpy as np
    from PIL import Image

    m = mujoco.MjModel.from_xml_path(args.model)
    if args.offsamples is not None:
        m.vis.quality.offsamples = args.offsamples
    d = mujoco.MjData(m)
    r = mujoco.Renderer(m, args.size, args.size)
    lo, hi = m.actuator_ctrlrange[:23, 0], m.actuator_ctrlrange[:23, 1]
    rng = np.random.default_rng(args.seed + k)
    prev = d.qpos.copy()
    steps = 0
    t0 = time.perf_counter()
    for i in range(n):
        d.ctrl[:23] = lo + rng.random(23) * (hi - lo)
        for _ in range(args.max_steps):
            mujoco.mj_step(m, d)
            steps += 1
            moved = np.abs(d.qpos - prev).max()
            prev[:] = d.qpos
            if moved < args.disp_tol:
                break
        r.update_scene(d, camera="face_cam")
        img = r.render()
        Image.fromarray(img).save(os.path.join(args.out, f"w{k}_{i:06d}.png"), compress_level=1)
    q.put((n, steps, time.perf_counter() - t0))


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--model", default="mjcf/generated/pengrui.xml")
    p.add_argument("--samples", type=int, default=400)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--size", type=int, default=224)
    p.add_argument("--disp-tol", type=float, default=1e-5)
    p.add_argument("--max-steps", type=int, default=400)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--offsamples", type=int, default=None,
                   help="multisamples of the offscreen render (default: the model's, 4)")
    p.add_argument("--out", default="/tmp/facetwin-peer")
    args = p.parse_args()
    os.makedirs(args.out, exist_ok=True)
    q = mp.Queue()
    per = [args.samples // args.workers + (1 if k < args.samples % args.workers else 0) for k in range(args.workers)]
    t0 = time.perf_counter()
    procs = [mp.Process(target=worker, args=(args, k, per[k], q)) for k in range(args.workers)]
    for pr in procs:
        pr.start()
    results = [q.get() for _ in procs]
    for pr in procs:
        pr.join()
    wall = time.perf_counter() - t0
    n = sum(r[0] for r in results)
    steps = sum(r[1] for r in results)
    print(f"python+mujoco peer: {n} samples, {args.workers} processes, {args.size} px: "
          f"{n / wall:.1f} samples/s ({wall:.1f} s wall incl. start-up, {steps / n:.1f} steps/sample)")


if __name__ == "__main__":
    main()
