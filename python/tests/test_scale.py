"""The package across processes: Model, Windows and MetricsAccumulator pickle; merged
accumulators of shards equal eval on the whole; and docs/scale.md's Ray jobs run as
written on a local cluster (ray.init(num_cpus=2))."""

import json
import math
import os
import pickle
import subprocess
import sys

import numpy as np
import pytest

import pedcast

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import bags  # noqa: E402

BIN = os.environ.get("PEDCAST_BIN", "pedcast")
HERE = os.path.dirname(os.path.abspath(__file__))
# Every key eval and an accumulator share whose value is a number.
KEYS = ["ade", "fde", "mse", "nll", "picp_pred", "picp_total", "mpiw", "mace", "nll_mixture",
        "min_ade", "min_fde", "miss_rate", "brier_min_fde", "nll_kde"]


def close(a, b, tol=1e-9):
    if b is None or (isinstance(b, float) and math.isnan(b)):
        return a is None or (isinstance(a, float) and math.isnan(a))
    if isinstance(b, list):
        return len(a) == len(b) and all(close(x, y, tol) for x, y in zip(a, b))
    return abs(a - b) <= tol * max(1.0, abs(b))


def test_models_windows_and_accumulators_pickle():
    w = pedcast.read_scene("hotel")
    back = pickle.loads(pickle.dumps(w))
    assert np.array_equal(back.observed, w.observed) and np.array_equal(back.future, w.future)
    assert back.keys == w.keys and back.ids == w.ids and back.q == w.q
    shard = w[100:300:2]
    assert len(shard) == 100 and shard.keys == w.keys[100:300:2]
    for name in ["loo-hotel-ensemble", "loo-hotel-dropout", "kf"]:
        m = pedcast.load(name)
        again = pickle.loads(pickle.dumps(m))
        assert again.label == m.label
        a, b = m.forecast(shard), again.forecast(shard)
        assert np.array_equal(a.mean, b.mean) and np.array_equal(a.total_outer, b.total_outer)
    # A model that another process would load as another one is refused, not swapped.
    name, data_dir, label = pedcast.load("all-ensemble").__reduce__()[1]
    with pytest.raises(ValueError, match="the pickled model was"):
        pedcast._pedcast._model_from_state(name, data_dir, label.replace("shipped", "trained"))
    # Forecasts pickle whole: every array and the draws seeded by the windows' ids.
    fc = pedcast.load("loo-hotel-ensemble").forecast(shard)
    again = pickle.loads(pickle.dumps(fc))
    for k in ["mean", "aleatoric", "epistemic", "sensing", "total_outer"]:
        assert np.array_equal(getattr(again, k), getattr(fc, k)), k
    assert all(np.array_equal(a, b) for a, b in zip(again.modes, fc.modes))
    assert np.array_equal(again.samples(20), fc.samples(20))
    assert np.array_equal(fc[10:20].mean, fc.mean[10:20])
    assert pedcast.metrics(again, shard.future) == pedcast.metrics(fc, shard.future)
    acc = pedcast.MetricsAccumulator()
    acc.add(pedcast.load("loo-hotel-ensemble").forecast(shard), shard.future)
    back = pickle.loads(pickle.dumps(acc))
    assert len(back) == len(acc) == 100 and back.result() == acc.result()
    with pytest.raises(ValueError, match="not a pickled MetricsAccumulator"):
        pedcast._pedcast._accumulator_from_state(b"\x00garbage")
    with pytest.raises(ValueError, match="same number of paths"):
        acc.merge(pedcast.MetricsAccumulator(samples=5))


@pytest.mark.parametrize("model", ["ensemble", "kf"])
def test_merged_shards_give_eval_s_metrics_of_the_whole(model):
    theirs = json.loads(subprocess.run([BIN, "eval", "--model", model, "--scene", "hotel", "--format", "json"],
                                       check=True, capture_output=True, text=True).stdout)[0]
    w = pedcast.read_scene("hotel")
    m = pedcast.load("loo-hotel-ensemble" if model == "ensemble" else "kf")
    shards = [w[0:400], w[400:800], w[800:]]
    accs = []
    for s in shards:
        acc = pedcast.MetricsAccumulator()
        acc.add(m.forecast(s), s.future)
        accs.append(pickle.loads(pickle.dumps(acc)))  # as a task returns it
    total = pedcast.MetricsAccumulator()
    for acc in reversed(accs):
        total.merge(acc)
    ours = total.result()
    assert ours["windows"] == theirs["windows"] == len(w)
    for k in KEYS:
        assert close(ours[k], theirs[k]), f"{k}: {ours[k]} vs {theirs[k]}"
    # The calibration curve, from counts: the one accumulator of every window's.
    whole = pedcast.MetricsAccumulator()
    whole.add(m.forecast(w), w.future)
    for k in ["calibration", "step_error", "step_sigma", "share_aleatoric"]:
        assert close(ours[k], whole.result()[k]), k
    assert ours["calibration"] is None if model == "cv" else len(ours["calibration"]) == 9


def docs_block(n):
    text = open(os.path.join(HERE, "..", "..", "docs", "scale.md")).read()
    return text.split("```python\n")[n + 1].split("```", 1)[0]


@pytest.fixture(scope="module")
def ray_env():
    pytest.importorskip("ray")
    old = dict(os.environ)
    # The docs call `pedcast` on PATH and read data/ from the repository root.
    os.environ["PATH"] = os.path.dirname(os.path.abspath(BIN)) + os.pathsep + os.environ["PATH"]
    os.environ["PEDCAST_DATA_DIR"] = os.path.abspath("data")
    yield
    import ray

    ray.shutdown()
    os.environ.clear()
    os.environ.update(old)


def test_the_docs_ray_job_over_a_folder_of_tracks_runs_as_written(tmp_path, ray_env, capsys):
    folder = tmp_path / "tracks"
    folder.mkdir()
    for i in range(4):
        bags.write_csv(folder / f"walk{i}.csv", bags.walkers(seconds=10.0 + 2 * i, people=2 + i % 2))
    bags.write_bag(folder / "bag", "spencer", bags.walkers(seconds=9.0))
    os.rename(folder / "bag" / "bag.mcap", folder / "robot.mcap")
    os.environ["PEDCAST_TRACKS"] = str(folder)
    scope = {}
    exec(compile(docs_block(0), "docs/scale.md", "exec"), scope)
    out = capsys.readouterr().out
    assert "5 files" in out and "MACE" in out, out
    # One process, every file into one accumulator: the same metrics.
    one = pedcast.MetricsAccumulator()
    model = pedcast.load("all-ensemble")
    for f in scope["files"]:
        w = (pedcast.read_mcap if f.endswith(".mcap") else pedcast.read_csv)(f)
        one.add(model.forecast(w), w.future)
    merged, alone = scope["total"].result(), one.result()
    assert merged["windows"] == alone["windows"] > 50
    for k in KEYS + ["calibration"]:
        assert close(merged[k], alone[k]), k


def test_the_docs_members_trained_as_ray_tasks_merge_to_one_run_s_ensemble(tmp_path, ray_env, capsys):
    os.environ["PEDCAST_EPOCHS"] = "2"
    os.environ["PEDCAST_OUT"] = str(tmp_path)
    exec(compile(docs_block(1), "docs/scale.md", "exec"), {})
    assert "byte for byte" in capsys.readouterr().out
    merged = json.loads((tmp_path / "paper-eth-ensemble.json").read_text())
    one = json.loads((tmp_path / "one-run.json").read_text())
    assert merged.pop("train_seconds") > 0 and one.pop("train_seconds") > 0
    assert merged == one and merged["train"]["net"]["members"] == 3
