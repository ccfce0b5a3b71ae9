"""The Python package against `pedcast eval` on the same source, model and R level, and
its shapes, errors and threads. Run from the repository root (the data folder is
`data/`), with PEDCAST_BIN naming the pedcast binary (scripts/test.sh sets it)."""

import json
import math
import os
import subprocess
import threading
import time

import numpy as np
import pytest

import pedcast

BIN = os.environ.get("PEDCAST_BIN", "pedcast")
KEYS = ["ade", "fde", "nll", "picp_pred", "picp_total", "mace", "nll_mixture"]
# The best-of-N keys: drawn per window from seeds of its identity, so equal to eval's
# where the forecasts were given the windows' ids.
SAMPLED = ["min_ade", "min_fde", "min_ade_modes", "min_fde_modes", "miss_rate", "miss_rate_modes", "brier_min_fde",
           "nll_kde"]


def eval_rows(*args):
    out = subprocess.run([BIN, "eval", *args, "--format", "json"], check=True, capture_output=True, text=True)
    return json.loads(out.stdout)


def assert_same(ours, theirs, tol=1e-9, keys=KEYS):
    for k in keys:
        a, b = ours[k], theirs[k]
        if b is None:
            assert a is None, k
        else:
            assert a is not None and abs(a - b) <= tol * max(1.0, abs(b)), f"{k}: {a} vs {b}"


@pytest.fixture(scope="module")
def hotel():
    return pedcast.read_scene("hotel")


def test_windows_have_the_shapes_and_keys_eval_uses(hotel):
    n = len(hotel)
    assert n > 100
    assert hotel.observed.shape == (n, 8, 2) and hotel.observed.dtype == np.float64
    assert hotel.future.shape == (n, 12, 2)
    assert len(hotel.keys) == n and hotel.keys[0][0] == "hotel"
    z = hotel.measured(5.0)
    assert z.shape == (n, 8, 2)
    # The simulated draw is seeded: the same seed, the same draw; noise is added.
    assert np.array_equal(z, hotel.measured(5.0, seed=42))
    assert not np.array_equal(z, hotel.measured(5.0, seed=7))
    assert np.all(np.abs(z - hotel.observed) < 1.0) and not np.array_equal(z, hotel.observed)
    assert np.array_equal(hotel.measured(0.0), hotel.observed)


@pytest.mark.parametrize("model,r", [("ensemble", 5.0), ("kf", 5.0), ("ensemble", 10.0)])
def test_metrics_equal_eval_on_a_scene(hotel, model, r):
    theirs = eval_rows("--model", model, "--scene", "hotel", "--r-level", str(r))[0]
    m = pedcast.load("loo-hotel-ensemble" if model == "ensemble" else model)
    # kf has no training q: eval's q for the windows is theirs.
    q = None if model == "ensemble" else hotel.q
    ours = pedcast.metrics(m.forecast(hotel.measured(r), r_level=r, q=q, ids=hotel.ids), hotel.future)
    assert ours["windows"] == theirs["windows"]
    assert_same(ours, theirs, keys=KEYS + SAMPLED)


def test_dropout_with_the_windows_ids_equals_eval():
    w = pedcast.read_scene("zara1")
    theirs = eval_rows("--model", "dropout", "--scene", "zara1")[0]
    fc = pedcast.load("loo-zara1-dropout").forecast(w.measured(5.0), r_level=5.0, ids=w.ids)
    assert_same(pedcast.metrics(fc, w.future), theirs, keys=KEYS + SAMPLED)


def test_modes_and_samples_have_their_shapes_and_seeds(hotel):
    n = 50
    fc = pedcast.load("loo-hotel-ensemble").forecast(hotel.measured(5.0)[:n], r_level=5.0, ids=hotel.ids[:n])
    weights, means, covs = fc.modes
    # The shipped loo ensembles have M = 3 members of K = 20 modes: each member's weights
    # sum to 1/3, and the weighted means are the forecast's mean.
    assert weights.shape == (n, 60) and means.shape == (n, 60, 12, 2) and covs.shape == (n, 60, 12, 2, 2)
    assert np.allclose(weights.reshape(n, 3, 20).sum(axis=-1), 1.0 / 3.0)
    assert np.allclose((weights[..., None, None] * means).sum(axis=1), fc.mean)
    assert np.allclose(covs[..., 0, 1], covs[..., 1, 0])
    paths = fc.samples(20)
    assert paths.shape == (n, 20, 12, 2)
    assert np.array_equal(paths, fc.samples(20)) and not np.array_equal(paths, fc.samples(20, seed=3))
    # minADE over the paths, recomputed here, is the metrics' min_ade.
    d = np.linalg.norm(paths - hotel.future[:n, None], axis=-1)
    m = pedcast.metrics(fc, hotel.future[:n])
    assert abs(d.mean(axis=-1).min(axis=-1).mean() - m["min_ade"]) < 1e-9
    assert abs(d[..., -1].min(axis=-1).mean() - m["min_fde"]) < 1e-9
    kf = pedcast.load("kf").forecast(hotel.measured(5.0)[:n], r_level=5.0)
    assert kf.modes[0].shape == (n, 1)
    with pytest.raises(ValueError, match="no uncertainty"):
        pedcast.load("cv").forecast(hotel.measured(5.0)[:n]).samples(5)
    with pytest.raises(ValueError, match="0 to 10000 paths per window"):
        fc.samples(20_000)


def test_auto_equals_eval_auto(hotel):
    theirs = eval_rows("--model", "ensemble", "--scene", "hotel", "--r-level", "auto")[0]
    # The windows' ids seed the mixture's draws (its HDR levels) as eval's do.
    fc = pedcast.load("loo-hotel-ensemble").forecast(hotel.measured(5.0), r_level="auto", ids=hotel.ids)
    assert_same(pedcast.metrics(fc, hotel.future), theirs)


def test_a_users_csv_equals_eval_csv(tmp_path):
    csv = tmp_path / "walk.csv"
    lines = ["id,t,x,y"]
    for k in range(60):
        t = 0.2 * k
        lines.append(f"a,{t},{t},{0.1 + 0.02 * math.sin(t)}")
        lines.append(f"b,{t},{0.3 * math.sin(0.5 * t)},{0.8 * t}")
    csv.write_text("\n".join(lines) + "\n")
    w = pedcast.read_csv(str(csv))
    assert len(w) == 22
    theirs = eval_rows("--model", "ensemble", "--csv", str(csv))[0]
    fc = pedcast.load("all-ensemble").forecast(w.measured(5.0), r_level=5.0, q=w.q, ids=w.ids)
    assert_same(pedcast.metrics(fc, w.future), theirs)
    # Given the windows themselves, eval's answer by default: the windows' own q.
    assert_same(pedcast.metrics(pedcast.load("all-ensemble").forecast(w), w.future), theirs)


@pytest.mark.parametrize("model,r", [("dropout", "5"), ("ensemble", "auto"), ("kf", "10")])
def test_forecasting_windows_gives_eval_s_answer_by_default(model, r):
    w = pedcast.read_scene("zara1")
    theirs = eval_rows("--model", model, "--scene", "zara1", "--r-level", r)[0]
    m = pedcast.load(f"loo-zara1-{model}" if model != "kf" else "kf")
    fc = m.forecast(w, r_level=r if r == "auto" else float(r))
    assert_same(pedcast.metrics(fc, w.future), theirs, keys=KEYS + SAMPLED)


def test_forecast_arrays(hotel):
    z = hotel.measured(5.0)[:10]
    fc = pedcast.load("loo-hotel-ensemble").forecast(z, r_level=5.0)
    assert len(fc) == 10 and fc.mean.shape == (10, 12, 2)
    for cov in [fc.aleatoric, fc.epistemic, fc.predictive, fc.sensing, fc.total_outer]:
        assert cov.shape == (10, 12, 2, 2)
        assert np.allclose(cov[..., 0, 1], cov[..., 1, 0])
        assert np.all(np.linalg.eigvalsh(cov) >= -1e-12)
    assert np.allclose(fc.predictive, fc.aleatoric + fc.epistemic)
    # The outer ellipse holds the whole exact boundary of the total region.
    b = fc.total_boundary(points=48)
    assert b.shape == (10, 12, 48, 2)
    d = b - fc.mean[:, :, None, :]
    inv = np.linalg.inv(fc.total_outer)
    r2 = np.einsum("nkpi,nkij,nkpj->nkp", d, inv, d)
    assert np.all(r2 <= 1.0 + 1e-6)
    # float32 input gives the same forecast up to float32 rounding of the positions.
    f32 = pedcast.load("loo-hotel-ensemble").forecast(z.astype(np.float32), r_level=5.0)
    assert np.allclose(f32.mean, fc.mean, atol=1e-4)


def test_bad_input_raises_value_error_with_the_cli_s_message(hotel):
    m = pedcast.load("kf")
    with pytest.raises(ValueError, match=r"\[N, 8, 2\]"):
        m.forecast(np.zeros((3, 7, 2)))
    bad = hotel.measured(5.0)[:2].copy()
    bad[1, 3, 0] = np.nan
    with pytest.raises(ValueError, match=r"measured\[1\].*NaN"):
        m.forecast(bad)
    with pytest.raises(ValueError, match="R level"):
        m.forecast(hotel.measured(5.0)[:2], r_level=25.0)
    with pytest.raises(ValueError, match="no model 'nope'.*loo-hotel-ensemble"):
        pedcast.load("nope")
    # The command line's refusals, in its words.
    cli = subprocess.run([BIN, "eval", "--model", "kf", "--scene", "atlantis"], capture_output=True, text=True)
    with pytest.raises(ValueError, match="unknown scene 'atlantis'") as e:
        pedcast.read_scene("atlantis")
    assert str(e.value) in cli.stderr
    with pytest.raises(ValueError, match="q.*no effect with.*r_level.*auto"):
        m.forecast(hotel, r_level="auto", q=0.04)
    with pytest.raises(ValueError, match="r_level 'loud'"):
        m.forecast(hotel, r_level="loud")
    with pytest.raises(ValueError, match=r"shape"):
        pedcast.metrics(m.forecast(hotel.measured(5.0)[:2]), hotel.future[:3])


def test_a_forecast_releases_the_gil():
    # Shown by behaviour, not by a timed speed-up: a Python thread keeps counting while a long
    # forecast runs on the main thread. With the GIL held it could not run at all during the
    # call, and its ticks would leave one gap as long as the forecast.
    w = pedcast.read_scene("zara1")
    z = np.ascontiguousarray(np.concatenate([w.measured(5.0)] * 8)[:16000])
    m = pedcast.load("loo-zara1-ensemble")
    ticks = []
    done = threading.Event()

    def count():
        n = 0
        while not done.is_set():
            n += 1
            if n % 200 == 0:
                ticks.append(time.perf_counter())

    t = threading.Thread(target=count)
    t.start()
    time.sleep(0.05)
    start = time.perf_counter()
    m.forecast(z, r_level=5.0)
    end = time.perf_counter()
    done.set()
    t.join()
    inside = [start] + [x for x in ticks if start < x < end] + [end]
    gap = max(b - a for a, b in zip(inside, inside[1:]))
    assert end - start > 0.05, f"the forecast took {end - start:.3f} s: too short to tell"
    assert gap < 0.5 * (end - start), f"the counting thread stopped for {gap:.3f} of {end - start:.3f} s"


def test_the_docs_example_runs_as_written(capsys):
    here = os.path.dirname(os.path.abspath(__file__))
    text = open(os.path.join(here, "..", "..", "docs", "python.md")).read()
    block = text.split("```python\n", 1)[1].split("```", 1)[0]
    exec(compile(block, "docs/python.md", "exec"), {})
    out = capsys.readouterr().out
    assert "'ade'" in out and "'picp_total'" in out


def test_the_predictor_serves_what_pedcast_stream_writes(tmp_path):
    frames = []
    for k in range(40):
        t = round(0.2 * k, 3)
        agents = {"a": (t, 0.1 + 0.02 * math.sin(t)), "b": (0.3 * math.sin(0.5 * t), 0.8 * t)}
        if k >= 10:
            agents["c"] = (5.0 - 0.9 * t, 2.0)
        frames.append((t, agents))
    lines = tmp_path / "frames.jsonl"
    lines.write_text(
        "".join(
            json.dumps({"t": t, "agents": [{"id": i, "x": x, "y": y} for i, (x, y) in a.items()]}) + "\n"
            for t, a in frames
        )
    )
    out = subprocess.run([BIN, "stream", "--model", "ensemble", "--in", str(lines)], check=True, capture_output=True, text=True)
    theirs = [json.loads(x) for x in out.stdout.splitlines()]
    p = pedcast.Predictor("all-ensemble", r_level=5.0)
    ours = [f for t, a in frames for f in p.update(t, a)]
    assert len(ours) == len(theirs) > 10
    for a, b in zip(ours, theirs):
        assert (a["pedestrian"], a["t"]) == (b["pedestrian"], b["t"])
        assert np.allclose(a["mean"], b["mean"], atol=1e-9) and np.allclose(a["total_outer"], b["total_outer"], atol=1e-9)
        assert "truth" not in a
        # The stream's fields, but its two about serving (latency, the told level).
        assert set(a) == set(b) - {"latency_ms", "r_level"}, set(a) ^ set(b)
        assert a["modes"][0].keys() == b["modes"][0].keys() and a["modes_per_member"] == b["modes_per_member"]
    # A sample back in time is refused with a warning, and the stream goes on.
    with pytest.warns(UserWarning, match="does not come after"):
        p.update(1.0, {"a": (0.0, 0.0)})
