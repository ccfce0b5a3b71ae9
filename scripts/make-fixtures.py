#!/usr/bin/env python3
"""Makes the reference fixtures in tests/fixtures/ from independent implementations:
filterpy's KalmanFilter and rts_smoother for the sensing filter, numpy for the
uncertainty geometry, the metrics and the ensemble moments (SPEC 2, 4, 5).

    scripts/make-fixtures.py            # sets up .venv-fixtures (numpy, filterpy) itself

The output is committed, so that the tests need nothing outside the repository.
"""
import json
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
VENV = os.path.join(ROOT, ".venv-fixtures")

if os.environ.get("PEDCAST_FIXTURES_VENV") != "1":
    py = os.path.join(VENV, "bin", "python")
    if not os.path.exists(py):
        subprocess.check_call([sys.executable, "-m", "venv", VENV])
        subprocess.check_call([py, "-m", "pip", "install", "-q", "numpy", "filterpy"])
    os.environ["PEDCAST_FIXTURES_VENV"] = "1"
    os.execv(py, [py, __file__] + sys.argv[1:])

import numpy as np  # noqa: E402
from filterpy.kalman import KalmanFilter  # noqa: E402

OUT = os.path.join(ROOT, "tests", "fixtures")
DT = 0.4


def kalman_case(name, desc, clean, r_level, q, rng):
    sigma = 0.001 if r_level == 0 else r_level * 3.0
    z = clean + (0 if r_level == 0 else rng.normal(0, r_level * 3.0, clean.shape))
    kf = KalmanFilter(dim_x=4, dim_z=2)
    kf.F = np.array([[1, 0, DT, 0], [0, 1, 0, DT], [0, 0, 1, 0], [0, 0, 0, 1]], float)
    kf.H = np.array([[1, 0, 0, 0], [0, 1, 0, 0]], float)
    qa = np.array([[DT**3 / 3, DT**2 / 2], [DT**2 / 2, DT]]) * q
    kf.Q = np.zeros((4, 4))
    for a in range(2):
        kf.Q[np.ix_([a, a + 2], [a, a + 2])] = qa
    kf.R = np.eye(2) * sigma**2
    kf.x = np.array([z[0, 0], z[0, 1], 0.0, 0.0])
    kf.P = np.diag([sigma**2, sigma**2, 1.5**2, 1.5**2])
    means, covs = [kf.x.copy()], [kf.P.copy()]
    ll = 0.0
    for k in range(1, len(z)):
        kf.predict()
        kf.update(z[k])
        ll += kf.log_likelihood
        means.append(kf.x.copy())
        covs.append(kf.P.copy())
    ms, ps, _, _ = kf.rts_smoother(np.array(means), np.array(covs))
    # The filter's own 12-step prediction from the 8th sample.
    x, p = means[7].copy(), covs[7].copy()
    pred_m, pred_c = [], []
    for _ in range(12):
        x = kf.F @ x
        p = kf.F @ p @ kf.F.T + kf.Q
        pred_m.append(x[:2].tolist())
        pred_c.append(p[:2, :2].tolist())
    return {
        "name": name,
        "source": desc,
        "r_level": r_level,
        "sigma_r_m": sigma,
        "q": q,
        "dt_s": DT,
        "measurements": z.tolist(),
        "posterior_mean": [m.tolist() for m in means],
        "posterior_cov": [c.tolist() for c in covs],
        "log_likelihood_steps_1_to_19": ll,
        "smoothed_mean": ms.tolist(),
        "smoothed_cov": ps.tolist(),
        "predict12_from_step8_mean": pred_m,
        "predict12_from_step8_pos_cov": pred_c,
    }


def kalman(rng):
    t = np.arange(20) * DT
    straight = np.stack([0.5 + 1.3 * t, -2.0 + 0.4 * t], 1)
    s_curve = np.stack([1.1 * t, 1.5 * np.sin(0.6 * t)], 1)
    still = np.tile([[4.2, -1.3]], (20, 1)) + rng.normal(0, 0.01, (20, 2))
    ang = np.minimum(t, 4.0) * (np.pi / 8)
    turn = np.stack([3 * np.sin(ang) + np.where(t > 4, 0, 0), 3 - 3 * np.cos(ang)], 1)
    return {
        "description": "CV Kalman filter per SPEC 2 from filterpy KalmanFilter.predict/update and rts_smoother: "
        "state [x,y,u,v]; posterior at sample 0 = [z0,0,0], P0 = diag(R, 1.5^2 I2); log_likelihood is the sum of "
        "filterpy's innovation log-likelihoods of samples 1..19; prediction: 12 steps of F, Q from the 8th sample.",
        "cases": [
            kalman_case("straight_p2", "synthetic straight line 1.36 m/s", straight, 0.02, 0.2, rng),
            kalman_case("s_curve_p15", "synthetic sine path", s_curve, 0.15, 0.8, rng),
            kalman_case("standing_p0", "standing pedestrian with 1 cm jitter", still, 0.0, 0.05, rng),
            kalman_case("turn_p10_q2", "quarter turn, radius 3 m", turn, 0.10, 2.0, rng),
        ],
    }


def spd(rng, scale):
    a = rng.normal(0, scale, (2, 2))
    return a @ a.T + np.eye(2) * scale * scale * 0.05


def boundary(s, p, u):
    return s @ u / np.sqrt(u @ s @ u) + p @ u / np.sqrt(u @ p @ u)


def minkowski(rng):
    cases = []
    for i in range(4):
        s, p = spd(rng, 0.2 + 0.1 * i), spd(rng, 0.5)
        dirs = np.linspace(0, 2 * np.pi, 24, endpoint=False)
        us = np.stack([np.cos(dirs), np.sin(dirs)], 1)
        support = [float(np.sqrt(u @ s @ u) + np.sqrt(u @ p @ u)) for u in us]
        pts = [boundary(s, p, u).tolist() for u in us]
        c = np.sqrt(np.trace(s) / np.trace(p))
        outer = (1 + 1 / c) * s + (1 + c) * p
        probes = []
        for t in rng.uniform(0, 2 * np.pi, 12):
            b = boundary(s, p, np.array([np.cos(t), np.sin(t)]))
            probes.append({"point": (0.98 * b).tolist(), "inside": True})
            probes.append({"point": (1.02 * b).tolist(), "inside": False})
        cases.append({
            "sensing": s.tolist(), "predictive": p.tolist(), "directions_rad": dirs.tolist(),
            "support": support, "boundary_points": pts, "outer_ellipse_cov": outer.tolist(),
            "membership_probes": probes,
        })
    return {
        "description": "Minkowski sums of 1-sigma ellipses (numpy): support h(u) = sqrt(u'Su) + sqrt(u'Pu), boundary "
        "point Su/sqrt(u'Su) + Pu/sqrt(u'Pu), outer ellipse (1+1/c)S + (1+c)P with c = sqrt(trS/trP); probes are "
        "boundary points scaled by 0.98 (inside) and 1.02 (outside).",
        "cases": cases,
    }


def inside_polygon(poly, pt):
    # Convex polygon, counter-clockwise: inside when every edge has pt on its left.
    a, b = poly, np.roll(poly, -1, axis=0)
    cross = (b[:, 0] - a[:, 0]) * (pt[1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (pt[0] - a[:, 0])
    return bool(np.all(cross >= 0))


def metrics(rng):
    n, steps = 30, 12
    gt, means, pcov, scov = [], [], [], []
    for _ in range(n):
        v = rng.normal([1.2, 0.1], 0.3)
        truth = np.cumsum(np.tile(v * DT, (steps, 1)) + rng.normal(0, 0.08, (steps, 2)), 0)
        mean = truth + rng.normal(0, 0.25, (steps, 2)) * np.linspace(0.3, 1.5, steps)[:, None]
        gt.append(truth)
        means.append(mean)
        pcov.append([spd(rng, 0.1 + 0.04 * k) for k in range(steps)])
        scov.append([spd(rng, 0.08) for _ in range(steps)])
    dirs = np.linspace(0, 2 * np.pi, 7200, endpoint=False)
    us = np.stack([np.cos(dirs), np.sin(dirs)], 1)
    d_all, m2_all, inside_total, wmaj, wmin, nll = [], [], [], [], [], []
    fde = []
    for w in range(n):
        for k in range(steps):
            d = gt[w][k] - means[w][k]
            p, s = pcov[w][k], scov[w][k]
            d_all.append(np.linalg.norm(d))
            m2 = d @ np.linalg.solve(p, d)
            m2_all.append(m2)
            poly = np.array([boundary(s, p, u) for u in us])
            inside_total.append(inside_polygon(poly, d))
            lam = np.linalg.eigvalsh(p)
            wmaj.append(2 * np.sqrt(lam[1]))
            wmin.append(2 * np.sqrt(lam[0]))
            nll.append(np.log(2 * np.pi) + 0.5 * np.log(np.linalg.det(p)) + 0.5 * m2)
        fde.append(np.linalg.norm(gt[w][-1] - means[w][-1]))
    m2_all = np.array(m2_all)
    levels = [round(0.1 * i, 1) for i in range(1, 10)]
    cover = [float(np.mean(m2_all <= -2 * np.log(1 - a))) for a in levels]
    mx, my = float(np.mean(wmaj)), float(np.mean(wmin))
    return {
        "description": "Metrics per SPEC 5 (numpy) of 30 fixed forecasts of 12 steps; picp_total by a 7,200-vertex "
        "polygon of the exact Minkowski boundary.",
        "ground_truth": [g.tolist() for g in gt],
        "mean": [m.tolist() for m in means],
        "predictive_cov": [[c.tolist() for c in w] for w in pcov],
        "sensing_cov": [[c.tolist() for c in w] for w in scov],
        "ade": float(np.mean(d_all)), "fde": float(np.mean(fde)),
        "picp_pred": float(np.mean(m2_all <= 1.0)), "picp_total": float(np.mean(inside_total)),
        "mpiw_x": mx, "mpiw_y": my, "mpiw": float(np.sqrt(mx**2 / 2 + my**2 / 2)),
        "nll": float(np.mean(nll)), "calibration_levels": levels, "calibration_coverage": cover,
        "mace": float(np.mean(np.abs(np.array(cover) - np.array(levels)))),
    }


def ensemble(rng):
    m, steps = 5, 12
    mu = rng.normal(0, 1, (m, steps, 2))
    covs = np.array([[spd(rng, 0.4) for _ in range(steps)] for _ in range(m)])
    mean = mu.mean(0)
    alea = covs.mean(0)
    epi = np.einsum("isa,isb->sab", mu - mean, mu - mean) / m
    return {
        "description": "Mixture moments (numpy) of M = 5 members over 12 steps: mean, aleatoric = mean of covariances, "
        "epistemic = mean outer product of deviations (divided by M), predictive = aleatoric + epistemic.",
        "member_means": mu.tolist(), "member_covs": covs.tolist(), "mean": mean.tolist(),
        "aleatoric": alea.tolist(), "epistemic": epi.tolist(), "predictive": (alea + epi).tolist(),
    }


def main():
    rng = np.random.default_rng(20261212)
    os.makedirs(OUT, exist_ok=True)
    for name, make in [("kalman", kalman), ("minkowski", minkowski), ("metrics", metrics), ("ensemble", ensemble)]:
        path = os.path.join(OUT, name + ".json")
        tmp = path + ".tmp"
        with open(tmp, "w") as fh:
            json.dump(make(rng), fh, indent=1)
            fh.write("\n")
        os.replace(tmp, path)
        print("wrote", os.path.relpath(path, ROOT))


if __name__ == "__main__":
    main()
