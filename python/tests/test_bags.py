"""ROS 2 bags written by `rosbags` (not by pedcast) read by `pedcast forecast --mcap`, which
must give the forecasts `pedcast forecast --csv` gives on the same tracks; the MCAP output
read back with the `mcap` package; bad bags refused in one line naming file and topic."""

import json
import math
import os
import subprocess
import sys

import pytest

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import bags  # noqa: E402

from mcap.reader import make_reader  # noqa: E402

BIN = os.environ.get("PEDCAST_BIN", "pedcast")
FIELDS = ["mean", "aleatoric", "epistemic", "predictive", "sensing", "total_outer"]


def run(*args, ok=True):
    out = subprocess.run([BIN, *args], capture_output=True, text=True)
    if ok:
        assert out.returncode == 0, out.stderr
    return out


def records(*args):
    return [json.loads(line) for line in run("forecast", *args).stdout.splitlines()]


def worst_difference(ours, theirs):
    worst = 0.0
    for a, b in zip(ours, theirs):
        assert (a["pedestrian"], a["start_frame"], a["t"]) == (b["pedestrian"], b["start_frame"], b["t"])
        assert a["truth_steps"] == b["truth_steps"]
        for k in FIELDS:
            for u, v in zip(a[k], b[k]):
                worst = max(worst, max(abs(p - q) for p, q in zip(u, v)))
    return worst


@pytest.mark.parametrize("kind", ["spencer", "people", "poses", "markers"])
@pytest.mark.parametrize("model", ["ensemble", "kf"])
def test_a_bag_gives_the_forecasts_of_the_same_tracks_as_csv(tmp_path, kind, model):
    messages = bags.walkers()
    if kind == "poses":
        # PoseArray's ids are places: everyone in every message, named by place.
        messages = bags.everyone(messages)
        places = {pid: str(i) for i, (pid, _, _) in enumerate(messages[0][2])}
        csv_messages = [(s, n, [(places[p], x, y) for p, x, y in people]) for s, n, people in messages]
    else:
        csv_messages = messages
    bag = bags.write_bag(tmp_path / "walk", kind, messages)
    bags.write_csv(tmp_path / "walk.csv", csv_messages)
    ours = records("--model", model, "--mcap", str(bag))
    theirs = records("--model", model, "--csv", str(tmp_path / "walk.csv"))
    assert len(ours) == len(theirs) > 10
    assert worst_difference(ours, theirs) <= 1e-9
    # The bag's one .mcap file, given alone, is the same bag.
    assert worst_difference(records("--model", model, "--mcap", str(bag / "walk.mcap")), theirs) <= 1e-9


def test_the_forecasts_read_back_from_mcap_with_the_input_copied(tmp_path):
    messages = bags.walkers()
    bag = bags.write_bag(tmp_path / "walk", "spencer", messages)
    out = tmp_path / "forecasts.mcap"
    run("forecast", "--model", "ensemble", "--mcap", str(bag), "--out", str(out), "--copy-input")
    lines = records("--model", "ensemble", "--mcap", str(bag))
    with open(out, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        by_topic = {c.topic: c for c in summary.channels.values()}
        assert set(by_topic) == {"/people", "/pedcast/forecasts"}
        channel = by_topic["/pedcast/forecasts"]
        schema = summary.schemas[channel.schema_id]
        assert (channel.message_encoding, schema.encoding) == ("json", "jsonschema")
        assert set(json.loads(schema.data)["required"]) <= set(lines[0])
        got, people, times = [], 0, []
        for _, ch, msg in reader.iter_messages(log_time_order=False):
            times.append(msg.log_time)
            if ch.topic == "/people":
                people += 1
                continue
            rec = json.loads(msg.data)
            # Log time: the last observed sample's time in ns.
            assert msg.log_time == round(rec["t"] * 1e9)
            got.append(rec)
    assert people == len(messages)
    assert times == sorted(times), "messages in log-time order"
    key = lambda r: (r["pedestrian"], r["start_frame"])  # noqa: E731
    assert sorted(map(key, got)) == sorted(map(key, lines))
    assert worst_difference(sorted(got, key=key), sorted(lines, key=key)) == 0.0
    # The Rerun CLI of the crate's version checks the file: both channels whole.
    rerun = os.path.join(os.path.dirname(sys.executable), "rerun")
    if os.path.exists(rerun):
        check = subprocess.run([rerun, "mcap", "check", str(out)], capture_output=True, text=True)
        assert check.returncode == 0, check.stdout + check.stderr
        rows = [line.split() for line in check.stdout.splitlines() if "/pedcast/forecasts" in line or "/people" in line]
        assert sorted(r[0] for r in rows) == ["ok", "ok"], check.stdout
    # The output is a bag pedcast reads again: its one topic of people is the input's.
    assert worst_difference(records("--model", "kf", "--mcap", str(out)), records("--model", "kf", "--mcap", str(bag))) == 0.0


def test_a_stream_of_a_bag_writes_its_forecasts_to_mcap(tmp_path):
    bag = bags.write_bag(tmp_path / "walk", "people", bags.walkers())
    out = tmp_path / "live.mcap"
    lines = run("stream", "--model", "kf", "--mcap", str(bag), "--out-mcap", str(out)).stdout.splitlines()
    with open(out, "rb") as f:
        got = [json.loads(m.data) for _, _, m in make_reader(f).iter_messages()]
    assert len(got) == len(lines) > 10
    assert [(g["pedestrian"], g["t"]) for g in got] == [(json.loads(x)["pedestrian"], json.loads(x)["t"]) for x in lines]


def one_error(*args):
    out = run("forecast", "--model", "kf", *args, ok=False)
    assert out.returncode != 0 and out.stdout == ""
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1, out.stderr
    return lines[0]


def test_bad_bags_get_one_line_naming_the_file_and_the_topic(tmp_path):
    messages = bags.walkers()
    good = bags.write_bag(tmp_path / "good", "spencer", messages)
    mcap = good / "good.mcap"

    # Truncated: the recording stopped before it closed.
    cut = tmp_path / "cut.mcap"
    data = mcap.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    e = one_error("--mcap", str(cut))
    assert "cut.mcap" in e and "truncated" in e, e

    # A message that does not match its schema: PoseArray bytes on a TrackedPersons topic.
    ts = bags.typestore()
    from rosbags.rosbag2 import StoragePlugin, Writer

    wrong = tmp_path / "wrong"
    with Writer(wrong, version=8, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection("/people", bags.TYPES["spencer"], typestore=ts)
        for sec, nanosec, people in messages[:5]:
            pose_array = bags.message(ts, "poses", sec, nanosec, people)
            w.write(conn, sec * 10**9 + nanosec, ts.serialize_cdr(pose_array, bags.TYPES["poses"]))
    e = one_error("--mcap", str(wrong))
    assert "wrong.mcap" in e and "topic /people" in e and "does not match its schema" in e, e

    # A topic of another type.
    other = tmp_path / "other"
    with Writer(other, version=8, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection("/chatter", "std_msgs/msg/String", typestore=ts)
        w.write(conn, 1, ts.serialize_cdr(ts.types["std_msgs/msg/String"](data="hi"), "std_msgs/msg/String"))
    e = one_error("--mcap", str(other), "--topic", "/chatter")
    assert "other.mcap" in e and "/chatter" in e and "std_msgs/msg/String" in e, e
    e = one_error("--mcap", str(other))
    assert "no topic of tracked people" in e and "/chatter (std_msgs/msg/String)" in e, e

    # A time going back.
    back = list(messages)
    back[30], back[31] = back[31], back[30]
    e = one_error("--mcap", str(bags.write_bag(tmp_path / "back", "spencer", back)))
    assert "back.mcap" in e and "topic /people" in e and "does not come after" in e, e

    # A NaN position.
    nan = [(s, n, [(p, math.nan if k == 40 else x, y) for p, x, y in people]) for k, (s, n, people) in enumerate(messages)]
    e = one_error("--mcap", str(bags.write_bag(tmp_path / "nan", "spencer", nan)))
    assert "nan.mcap" in e and "topic /people" in e and "not finite" in e, e

    # Messages that change frame.
    frames = ["map"] * 50 + ["odom"] * (len(messages) - 50)
    e = one_error("--mcap", str(bags.write_bag(tmp_path / "frames", "spencer", messages, frames=frames)))
    assert "frames.mcap" in e and "'odom'" in e and "'map'" in e, e

    # Two topics of people: the error lists them; --topic picks one.
    two = bags.write_bag(tmp_path / "two", "spencer", messages, extra_topics=[("/people2", "people")])
    e = one_error("--mcap", str(two))
    assert "/people, /people2" in e and "--topic" in e, e
    assert len(records("--model", "kf", "--mcap", str(two), "--topic", "/people2")) > 10

    # A bag in SQLite storage.
    db3 = tmp_path / "old"
    db3.mkdir()
    (db3 / "metadata.yaml").write_text("rosbag2_bagfile_information:\n  storage_identifier: sqlite3\n")
    (db3 / "old_0.db3").write_bytes(b"SQLite format 3\0" + bytes(100))
    e = one_error("--mcap", str(db3))
    assert "SQLite" in e and "MCAP" in e, e


def test_the_docs_worked_example_runs_as_written(tmp_path, capsys, monkeypatch):
    here = os.path.dirname(os.path.abspath(__file__))
    text = open(os.path.join(here, "..", "..", "docs", "cli.md")).read()
    section = text.split("## Robot logs", 1)[1].split("## Training across machines", 1)[0]
    shell = section.split("```sh\n", 1)[1].split("```", 1)[0]
    python = section.split("```python\n", 1)[1].split("```", 1)[0]
    bags.write_bag(tmp_path / "my_bag", "spencer", bags.walkers())
    env = dict(os.environ, PATH=os.path.dirname(os.path.abspath(BIN)) + os.pathsep + os.environ["PATH"],
               PEDCAST_DATA_DIR=os.path.abspath("data"))
    subprocess.run(["bash", "-euo", "pipefail", "-c", shell], cwd=tmp_path, env=env, check=True)
    assert json.loads((tmp_path / "metrics.json").read_text())[0]["scene"] == "my_bag"
    monkeypatch.chdir(tmp_path)
    exec(compile(python, "docs/cli.md", "exec"), {})
    out = capsys.readouterr().out
    assert "['/pedcast/forecasts', '/people']" in out and "forecasts; the first of pedestrian 10" in out, out


def test_flags_that_do_nothing_with_mcap_output_are_refused(tmp_path):
    bag = bags.write_bag(tmp_path / "walk", "people", bags.walkers())
    out = run("forecast", "--model", "kf", "--mcap", str(bag), "--out", str(tmp_path / "f.mcap"), "--format", "csv", ok=False)
    assert out.returncode == 2 and "--format csv has no effect" in out.stderr, out.stderr
    out = run("forecast", "--model", "kf", "--csv", "x.csv", "--copy-input", ok=False)
    assert out.returncode == 2 and "--copy-input" in out.stderr, out.stderr
    out = run("forecast", "--model", "kf", "--mcap", str(bag), "--out", str(bag / "walk.mcap"), ok=False)
    assert out.returncode != 0 and "is the input bag" in out.stderr, out.stderr
    assert not (tmp_path / "f.mcap").exists()
    # --out with another name: the lines, written whole.
    run("forecast", "--model", "kf", "--mcap", str(bag), "--out", str(tmp_path / "f.jsonl"))
    assert len((tmp_path / "f.jsonl").read_text().splitlines()) > 10
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.jsonl", "walk"]
    out = subprocess.run([BIN, "stream", "--model", "kf", "--mcap", str(bag), "--out-mcap", str(bag / "walk.mcap")],
                         capture_output=True, text=True)
    assert out.returncode != 0 and "is the input bag" in out.stderr, out.stderr
