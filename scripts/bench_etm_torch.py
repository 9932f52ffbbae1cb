"""ETM-INV training speed in PyTorch, the same job as
`cargo run --release -p facetwin-models --example bench_etm` (run both with `scripts/bench-torch`).

Same synthetic pairs (the same LCG: 23 commands -> 21 expression values), same MLP
(23 -> 256 -> 256 -> 21, ReLU), Adam 1e-3, batch 32, 10 % validation, a fresh permutation each
epoch, the loss read back every step (`.item()`, as the Rust loop reads its scalar), validation
and a copy of the best weights after every epoch, 5 epochs. Threads: PyTorch's default
(one per core) unless FACETWIN_TORCH_THREADS is set. FACETWIN_TORCH_FLUSH_DENORMAL=1 sets
`torch.set_flush_denormal(True)` (flush-to-zero on the CPU), the counterpart of facetwin's
fused Adam flushing subnormal moments.
"""
import copy
import os
import time

import numpy as np
import torch

MASK = (1 << 64) - 1


def pairs(n):
    s = 7
    out = np.empty(n * 23, dtype=np.float32)
    for i in range(n * 23):
        s = (s * 6364136223846793005 + 1442695040888963407) & MASK
        out[i] = (s >> 40) / float(1 << 24)
    a = out.reshape(n, 23)
    k = np.arange(21)
    e = (a[:, k] - 0.5 * a[:, (k + 1) % 23]) * a[:, (k + 2) % 23]
    return torch.from_numpy(a), torch.from_numpy(e.astype(np.float32))


def main():
    if "FACETWIN_TORCH_THREADS" in os.environ:
        torch.set_num_threads(int(os.environ["FACETWIN_TORCH_THREADS"]))
    flush = os.environ.get("FACETWIN_TORCH_FLUSH_DENORMAL") == "1"
    if flush and not torch.set_flush_denormal(True):
        raise SystemExit("this CPU does not support flushing denormals")
    torch.manual_seed(1)
    print(f"PyTorch {torch.__version__}, {torch.get_num_threads()} thread(s), CPU, flush denormals: {flush}")
    for n in (10_000, 100_000):
        a, e = pairs(n)
        g = torch.Generator().manual_seed(1)
        idx = torch.randperm(n, generator=g)
        n_val = max(n // 10, 1)
        val, tr = idx[:n_val], idx[n_val:]
        model = torch.nn.Sequential(
            torch.nn.Linear(23, 256), torch.nn.ReLU(), torch.nn.Linear(256, 256), torch.nn.ReLU(), torch.nn.Linear(256, 21)
        )
        opt = torch.optim.Adam(model.parameters(), lr=1e-3)
        epochs, steps = 5, 0
        best = None
        t0 = time.perf_counter()
        for _ in range(epochs):
            perm = tr[torch.randperm(len(tr), generator=g)]
            for chunk in perm.split(32):
                loss = torch.mean((model(a[chunk]) - e[chunk]) ** 2)
                opt.zero_grad()
                loss.backward()
                opt.step()
                loss.item()
                steps += 1
            with torch.no_grad():
                v = torch.mean((model(a[val]) - e[val]) ** 2).item()
            if best is None or v < best[0]:
                best = (v, copy.deepcopy(model.state_dict()))
        secs = time.perf_counter() - t0
        print(f"PyTorch ETM-INV {n} pairs: {secs / epochs:.1f} s per epoch, {steps / secs:.0f} steps/s at batch 32 (final val MSE {v:.4f})")


if __name__ == "__main__":
    main()
