#!/usr/bin/env python3
"""The PyTorch version of pedcast's reference network, for the speed comparison of
issue 3 (run by scripts/bench-vs-torch.sh in its own venv; CPU, one thread).

Same architecture and sizes as src/model/network.rs: input embedding 7 -> 32 (ReLU),
LSTM encoder (hidden 64) over 8 observed steps, LSTM decoder over 12 future steps fed
the encoder's last hidden state, a linear head 64 -> 8 per step; beta-NLL (beta 0.5,
weight detached) plus the sensing MSE; Adam at 1e-3, batch 64. The M = 3 ensemble is
three such networks trained on the same batches (looped, as a plain PyTorch ensemble
is written). Inputs are random tensors of the right shapes: the cost does not depend
on the values. Prints JSON."""
import json
import math
import sys
import time

import torch
from torch import nn

torch.set_num_threads(int(sys.argv[1]) if len(sys.argv) > 1 else 1)
OBS, PRED, B = 8, 12, 64


class Net(nn.Module):
    def __init__(self, embed=32, hidden=64):
        super().__init__()
        self.embed = nn.Linear(7, embed)
        self.enc = nn.LSTM(embed, hidden)
        self.dec = nn.LSTM(hidden, hidden)
        self.head = nn.Linear(hidden, 8)

    def forward(self, obs):  # obs [T, B, 7]
        _, (h, c) = self.enc(torch.relu(self.embed(obs)))
        ctx = h.expand(PRED, -1, -1)
        out, _ = self.dec(ctx, (h, c))
        return self.head(out)  # [P, B, 8]


def loss_fn(raw, target, sens_target, beta=0.5):
    mu = raw[..., :2]
    lsx, lsy, rho = raw[..., 2], raw[..., 3], torch.tanh(raw[..., 4])
    l11, l21, l22 = torch.exp(raw[..., 5]), raw[..., 6], torch.exp(raw[..., 7])
    sens = torch.stack([l11 * l11, l11 * l21, l21 * l21 + l22 * l22], -1)
    d = target - mu
    z1, z2 = d[..., 0] / torch.exp(lsx), d[..., 1] / torch.exp(lsy)
    omr = (1 - rho * rho).clamp(1e-6, 1)
    quad = (z1 * z1 + z2 * z2 - 2 * rho * z1 * z2) / omr
    half_logdet = lsx + lsy + 0.5 * torch.log(omr)
    nll = half_logdet + 0.5 * quad + math.log(2 * math.pi)
    w = torch.exp(beta * half_logdet).detach()
    return (nll * w).mean() + ((sens - sens_target) ** 2).mean()


def train_rate(members, batches=60):
    torch.manual_seed(0)
    nets = [Net() for _ in range(members)]
    opts = [torch.optim.Adam(n.parameters(), lr=1e-3) for n in nets]
    data = [(torch.randn(OBS, B, 7), torch.randn(PRED, B, 2), torch.rand(PRED, B, 3)) for _ in range(10)]
    def step(i):
        x, y, s = data[i % len(data)]
        for n, o in zip(nets, opts):
            o.zero_grad()
            loss_fn(n(x), y, s).backward()
            o.step()
    for i in range(10):
        step(i)
    t0 = time.perf_counter()
    for i in range(batches):
        step(i)
    return batches * B / (time.perf_counter() - t0)


def infer_ms_per_window(batch, members=3, reps=200):
    nets = [Net().eval() for _ in range(members)]
    x = torch.randn(OBS, batch, 7)
    with torch.no_grad():
        for _ in range(10):
            [n(x) for n in nets]
        reps = max(5, reps // max(1, batch // 16))
        t0 = time.perf_counter()
        for _ in range(reps):
            outs = torch.stack([n(x) for n in nets])  # [M, P, B, 8]
            mu = outs[..., :2]
            mu.mean(0)  # the mixture mean; the covariances are a few more elementwise ops
        return 1000 * (time.perf_counter() - t0) / reps / batch


print(json.dumps({
    "torch": torch.__version__,
    "threads": torch.get_num_threads(),
    "train_windows_per_s_m1": train_rate(1),
    "train_windows_per_s_m3": train_rate(3),
    "infer_ms_per_window_m3_b1": infer_ms_per_window(1),
    "infer_ms_per_window_m3_b256": infer_ms_per_window(256),
}))
