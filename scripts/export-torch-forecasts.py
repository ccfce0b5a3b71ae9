#!/usr/bin/env python3
"""A worked example of forecasts from outside pedcast: a small PyTorch model trained on a
loo split, its test forecasts written as a forecasts file that `pedcast eval
--forecasts`, `pedcast log --forecasts` and `pedcast tui --forecasts` read.

    scripts/export-torch-forecasts.py SCENE OUT.jsonl [--epochs N] [--data-dir data]

The model is the reference network of the speed comparison (scripts/torch-reference.py):
an input embedding 7 -> 32 (ReLU), an LSTM encoder (hidden 64) over the 8 observed
steps, an LSTM decoder over the 12 future steps fed the encoder's last state, a linear
head per step. Here the head's first five outputs are read as a Gaussian per step: the
offset from constant velocity (x, y), two log sigmas and a correlation; the loss is its
negative log-likelihood; Adam at 1e-3, batch 64, a few epochs. The inputs per observed
step are the position relative to the last observed one, the velocity, the speed and
the acceleration (7 numbers), from the positions pedcast's own models are fed at R = 5 %
(the clean track plus the seeded noise of `pedcast eval`, by the `pedcast` Python
package). It is a small reference, not a strong model: no rotation normalisation, no
ensemble, no sensing head.

Each line holds the window's key (scene, pedestrian, start_frame), the model's name, its
12 means, its predictive covariance per step and 20 sampled paths (one standard normal
per path shared by the 12 steps, as pedcast draws them). One line per test window; the
training runs on one thread, seeded, so the file is the same on every run."""
import argparse
import json
import math

import numpy as np
import pedcast
import torch
from torch import nn

OBS, PRED, DT = 8, 12, 0.4
SAMPLES = 20


class Net(nn.Module):
    """The reference network (scripts/torch-reference.py)."""

    def __init__(self, embed=32, hidden=64):
        super().__init__()
        self.embed = nn.Linear(7, embed)
        self.enc = nn.LSTM(embed, hidden)
        self.dec = nn.LSTM(hidden, hidden)
        self.head = nn.Linear(hidden, 8)

    def forward(self, obs):  # obs [T, B, 7]
        _, (h, c) = self.enc(torch.relu(self.embed(obs)))
        out, _ = self.dec(h.expand(PRED, -1, -1), (h, c))
        return self.head(out)  # [P, B, 8]


def features(z):
    """[N, 8, 2] measured positions -> [8, N, 7] inputs, and the constant-velocity
    path [N, 12, 2] that the means are offsets from."""
    last = z[:, -1:, :]
    v = np.diff(z, axis=1, prepend=z[:, :1, :]) / DT
    a = np.diff(v, axis=1, prepend=v[:, :1, :]) / DT
    speed = np.linalg.norm(v, axis=2, keepdims=True)
    x = np.concatenate([z - last, v, speed, a / 10.0], axis=2)
    cv = last + v[:, -1:, :] * DT * np.arange(1, PRED + 1)[None, :, None]
    return torch.tensor(x.transpose(1, 0, 2), dtype=torch.float32), cv


def gaussian(raw, cv):
    """The head's outputs as means [P, B, 2] and covariance entries [P, B, 3]."""
    mu = torch.as_tensor(cv, dtype=torch.float32).permute(1, 0, 2) + raw[..., :2]
    sx, sy = torch.exp(raw[..., 2]).clamp(1e-3, 50), torch.exp(raw[..., 3]).clamp(1e-3, 50)
    rho = 0.95 * torch.tanh(raw[..., 4])
    return mu, sx, sy, rho


def nll(raw, cv, y):
    mu, sx, sy, rho = gaussian(raw, cv)
    d = y - mu
    z1, z2 = d[..., 0] / sx, d[..., 1] / sy
    omr = 1 - rho * rho
    quad = (z1 * z1 + z2 * z2 - 2 * rho * z1 * z2) / omr
    return (torch.log(sx) + torch.log(sy) + 0.5 * torch.log(omr) + 0.5 * quad + math.log(2 * math.pi)).mean()


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene")
    ap.add_argument("out")
    ap.add_argument("--epochs", type=int, default=5)
    ap.add_argument("--data-dir", default="data")
    args = ap.parse_args()
    torch.manual_seed(0)
    torch.set_num_threads(1)
    rng = np.random.default_rng(0)

    train = pedcast.read_scene(args.scene, split="train", data_dir=args.data_dir, protocol="loo")
    x, cv = features(train.measured(r_level=5.0, seed=42))
    y = torch.tensor(train.future.transpose(1, 0, 2), dtype=torch.float32)
    net = Net()
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    n = len(train)
    for epoch in range(args.epochs):
        order = rng.permutation(n)
        total = 0.0
        for b in range(0, n, 64):
            idx = order[b : b + 64]
            loss = nll(net(x[:, idx]), cv[idx], y[:, idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += loss.item() * len(idx)
        print(f"epoch {epoch + 1}: training NLL {total / n:.3f} ({n} windows)", flush=True)

    test = pedcast.read_scene(args.scene, split="test", data_dir=args.data_dir, protocol="loo")
    xt, cvt = features(test.measured(r_level=5.0, seed=42))
    with torch.no_grad():
        mu, sx, sy, rho = gaussian(net(xt), cvt)
    mu = mu.permute(1, 0, 2).double().numpy()
    cov = torch.stack([sx * sx, rho * sx * sy, sy * sy], -1).permute(1, 0, 2).double().numpy()
    name = f"torch-reference ({args.epochs} epochs, loo-{args.scene})"
    with open(args.out, "w") as f:
        for i, (scene, ped, start) in enumerate(test.keys):
            # Paths that move as a whole: one standard normal per path, L z at each step.
            z = rng.standard_normal((SAMPLES, 2))
            l11 = np.sqrt(cov[i, :, 0])
            l21 = cov[i, :, 1] / l11
            l22 = np.sqrt(np.maximum(cov[i, :, 2] - l21 * l21, 1e-12))
            paths = mu[i][None] + np.stack(
                [l11[None] * z[:, :1], l21[None] * z[:, :1] + l22[None] * z[:, 1:]], axis=2
            )
            line = {
                "scene": scene,
                "pedestrian": ped,
                "start_frame": int(start),
                "model": name,
                "mean": mu[i].tolist(),
                "predictive": cov[i].tolist(),
                "samples": paths.tolist(),
            }
            f.write(json.dumps(line) + "\n")
    print(f"wrote {args.out}: {len(test)} forecasts of {args.scene}'s test windows")


if __name__ == "__main__":
    main()
