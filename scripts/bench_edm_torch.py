"""EDM inference speed in PyTorch: the same networks as
`cargo run --release -p facetwin-models --example bench_edm` (run both with `scripts/bench-torch`).

models/src/edm.rs in PyTorch: ResNet-18/50 of a given base width (stem 7x7/2 conv without bias,
batch norm, ReLU, 3x3/2 max pool; basic or bottleneck blocks; global average pool; one linear
head of 20 + 4 + 20 + 3 outputs), in eval mode without gradients, on images filled with 0.5 as
the Rust bench. Batch 1 (mean of 20 runs, 5 for ResNet-50, after one warm-up) and one batch of 32.
"""
import os
import time

import torch
from torch import nn


def conv(cin, cout, k, stride):
    return nn.Conv2d(cin, cout, k, stride=stride, padding=k // 2, bias=False)


class Basic(nn.Module):
    def __init__(self, cin, cout, stride):
        super().__init__()
        self.c1, self.b1 = conv(cin, cout, 3, stride), nn.BatchNorm2d(cout)
        self.c2, self.b2 = conv(cout, cout, 3, 1), nn.BatchNorm2d(cout)
        self.down = nn.Sequential(conv(cin, cout, 1, stride), nn.BatchNorm2d(cout)) if stride != 1 or cin != cout else None

    def forward(self, x):
        y = self.b2(self.c2(torch.relu(self.b1(self.c1(x)))))
        return torch.relu(y + (self.down(x) if self.down is not None else x))


class Bottleneck(nn.Module):
    def __init__(self, cin, mid, stride):
        super().__init__()
        cout = mid * 4
        self.c1, self.b1 = conv(cin, mid, 1, 1), nn.BatchNorm2d(mid)
        self.c2, self.b2 = conv(mid, mid, 3, stride), nn.BatchNorm2d(mid)
        self.c3, self.b3 = conv(mid, cout, 1, 1), nn.BatchNorm2d(cout)
        self.down = nn.Sequential(conv(cin, cout, 1, stride), nn.BatchNorm2d(cout)) if stride != 1 or cin != cout else None

    def forward(self, x):
        y = torch.relu(self.b1(self.c1(x)))
        y = torch.relu(self.b2(self.c2(y)))
        y = self.b3(self.c3(y))
        return torch.relu(y + (self.down(x) if self.down is not None else x))


def edm(depth, width):
    bottleneck = depth == 50
    blocks = [3, 4, 6, 3] if depth in (34, 50) else [2, 2, 2, 2]
    layers = [conv(3, width, 7, 2), nn.BatchNorm2d(width), nn.ReLU(), nn.MaxPool2d(3, 2, 1)]
    cin = width
    for stage, n in enumerate(blocks):
        ch = width << stage
        for b in range(n):
            stride = 2 if b == 0 and stage > 0 else 1
            if bottleneck:
                layers.append(Bottleneck(cin, ch, stride))
                cin = ch * 4
            else:
                layers.append(Basic(cin, ch, stride))
                cin = ch
    layers += [nn.AdaptiveAvgPool2d(1), nn.Flatten(), nn.Linear(cin, 20 + 4 + 20 + 3)]
    return nn.Sequential(*layers).eval()


def main():
    if "FACETWIN_TORCH_THREADS" in os.environ:
        torch.set_num_threads(int(os.environ["FACETWIN_TORCH_THREADS"]))
    print(f"PyTorch {torch.__version__}, {torch.get_num_threads()} thread(s), CPU")
    with torch.no_grad():
        for depth, width, size in [(18, 16, 64), (18, 64, 128), (50, 64, 224)]:
            model = edm(depth, width)
            one = torch.full((1, 3, size, size), 0.5)
            model(one)
            runs = 5 if depth == 50 else 20
            t = time.perf_counter()
            for _ in range(runs):
                model(one)
            per = (time.perf_counter() - t) * 1e3 / runs
            batch = torch.full((32, 3, size, size), 0.5)
            t = time.perf_counter()
            model(batch)
            ips = 32 / (time.perf_counter() - t)
            print(f"PyTorch ResNet-{depth} width {width} at {size}x{size}: inference {per:.1f} ms/image (batch 1, {1e3 / per:.1f} images/s), {ips:.1f} images/s (batch 32)")


if __name__ == "__main__":
    main()
