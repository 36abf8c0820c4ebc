"""Long runs split: ``record.split`` closes one MCAP file and opens the next between two
messages. Over the set no message is lost or doubled (seq continuous per topic), each file is a
complete MCAP file alone (its own summary, schemas, channels and run metadata, as Foxglove
opens it), and ``hil check``, ``hil replay`` and ``hil recover`` take the set as one run: its
check equals the check of an unsplit run of the same seed.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from hil_testkit import listen, run_hil
from mcap.reader import make_reader

from runtime.codec import Registry
from runtime.config import ConfigError, find_stack, load
from runtime.mcap_log import SplitLog, part_path, read_messages, run_files
from runtime.replay import load as replay_load

REGISTRY = Registry()
EPOCH_NS = 1_700_000_000_000_000_000


def write_split(path: Path, n: int, **split) -> SplitLog:
    log = SplitLog(path, REGISTRY, "sirene", chunk_size=4096, flush_period=1e9, **split)
    log.metadata("run", {"name": "split-test", "epoch_ns": "0"})
    for k in range(n):
        topic = ("nav/state", "sensors/gyro")[k % 2]
        t = 1_000_000_000 + k * 10_000_000
        data = REGISTRY.encode("demo.Signal", {"value": k / 7}, t, k // 2)
        log.write(topic, "demo.Signal", data, t, t, k // 2)
    log.finish()
    return log


def test_a_split_by_duration_loses_and_doubles_nothing_and_each_file_stands_alone(tmp_path):
    log = write_split(tmp_path / "run.mcap", 3000, duration=8.0)  # 30 s of log time
    assert log.paths == [part_path(tmp_path / "run.mcap", i) for i in range(4)]
    assert [p.name for p in run_files(tmp_path)] == [f"run-00{i}.mcap" for i in range(4)]
    seqs: dict[str, list[int]] = {}
    for message in read_messages(tmp_path):
        seqs.setdefault(message.topic, []).append(message.sequence)
    assert seqs == {"nav/state": list(range(1500)), "sensors/gyro": list(range(1500))}
    assert log.count == 3000 and log.seq_gaps == {}
    for path in log.paths:
        with open(path, "rb") as stream:
            reader = make_reader(stream)
            summary = reader.get_summary()
            assert summary is not None and summary.statistics.message_count > 0
            assert {s.name for s in summary.schemas.values()} == {"demo.Signal"}
            assert {c.topic for c in summary.channels.values()} == {"nav/state", "sensors/gyro"}
            meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
            spans = [(c.message_start_time, c.message_end_time) for c in summary.chunk_indexes]
        assert meta["run"]["name"] == "split-test", "every file carries the run's metadata"
        assert max(e for _, e in spans) - min(s for s, _ in spans) < 8.0e9
    with open(log.paths[-1], "rb") as stream:
        last = {m.name: dict(m.metadata) for m in make_reader(stream).iter_metadata()}
    assert json.loads(last["recording"]["set"])["messages"] == 3000


def test_a_split_by_size_keeps_each_file_near_its_size(tmp_path):
    log = write_split(tmp_path / "run.mcap", 20000, size=65536)
    sizes = [p.stat().st_size for p in log.paths]
    assert len(sizes) >= 3
    assert all(size < 65536 + 3 * 4096 + 16384 for size in sizes), sizes
    assert sum(1 for _ in read_messages(tmp_path / "run-*.mcap")) == 20000


def test_a_bad_split_size_is_refused_at_load_with_its_path():
    with pytest.raises(ConfigError, match=r"record\.split\.size: expected a size such as 512MB"):
        load(find_stack("demo"), {"record.split.size": "lots"})
    with pytest.raises(ConfigError, match=r"record\.split\.size: expected at least 64KiB"):
        load(find_stack("demo"), {"record.split.size": "1KB"})


@pytest.mark.slow
def test_hil_check_of_a_split_lockstep_run_equals_the_unsplit_run(tmp_path, port):
    common = ["--clock", "lockstep", "--duration", "60", "--epoch-ns", str(EPOCH_NS), *listen(port)]
    whole = run_hil("up", "positioning", "--record", str(tmp_path / "whole.mcap"), *common,
                    cwd=tmp_path, timeout=300)  # fmt: skip
    assert whole.returncode == 0, whole.stderr[-2000:]
    (tmp_path / "set").mkdir()
    split = run_hil("up", "positioning", "--record", str(tmp_path / "set" / "run.mcap"),
                    "--split-duration", "20", *common, cwd=tmp_path, timeout=300)  # fmt: skip
    assert split.returncode == 0, split.stderr[-2000:]
    files = run_files(tmp_path / "set")
    assert len(files) >= 3, files
    assert "recorded" in split.stdout and f"to {len(files)} files" in split.stdout

    def stream(path) -> dict[str, list[tuple]]:
        """Per topic (seq, stamp, payload); stats payloads hold wall-clock figures: no payload."""
        out: dict[str, list] = {}
        for m in read_messages(path):
            data = b"" if m.topic.startswith("stats/") else m.data
            out.setdefault(m.topic, []).append((m.sequence, m.publish_time, data))
        return out

    assert stream(tmp_path / "set") == stream(tmp_path / "whole.mcap"), "nothing lost, doubled"

    def figures(target: str) -> dict:
        checked = run_hil("check", target, "--json", cwd=tmp_path)
        out = json.loads(checked.stdout)
        out["code"] = checked.returncode
        for key in ("chunk_indexes", "files"):  # how the bytes are laid out, not the run
            out["figures"]["run"].pop(key, None)
        for topic in out["figures"]["topics"].values():  # when the recorder's thread ran:
            topic.pop("recorder_lag_p99_s", None)  # two unsplit runs differ there too
        return {k: out[k] for k in ("code", "ok", "figures", "failures")}

    whole_check = figures(str(tmp_path / "whole.mcap"))
    assert whole_check["figures"]["run"]["messages"] > 20000
    assert figures(str(tmp_path / "set")) == whole_check
    assert figures(str(tmp_path / "set" / "run-*.mcap")) == whole_check

    def replayed(path) -> list[tuple]:
        """What a replay sends (ties in stamp come in arrival order, which runs may differ in)."""
        return sorted(
            (m.stamp_ns, m.topic, m.seq) for m in replay_load(path, None, None, None).messages
        )

    assert replayed(tmp_path / "set") == replayed(tmp_path / "whole.mcap")

    recovered = run_hil("recover", str(tmp_path / "set"), "-o", str(tmp_path / "rec"),
                        cwd=tmp_path)  # fmt: skip
    assert recovered.returncode == 0, recovered.stdout
    assert recovered.stdout.count(": complete; kept") == len(files)
    assert stream(tmp_path / "rec") == stream(tmp_path / "whole.mcap")


def test_hil_sim_split_by_size_checks_as_the_unsplit_run(tmp_path):
    common = ["--epoch-ns", str(EPOCH_NS), "--duration", "120", "--quiet"]
    whole = run_hil("sim", "positioning", "--record", str(tmp_path / "whole.mcap"), *common,
                    cwd=tmp_path)  # fmt: skip
    assert whole.returncode == 0, whole.stderr[-2000:]
    (tmp_path / "set").mkdir()
    split = run_hil("sim", "positioning", "--record", str(tmp_path / "set" / "run.mcap"),
                    "--split-size", "256KiB", *common, cwd=tmp_path)  # fmt: skip
    assert split.returncode == 0, split.stderr[-2000:]
    files = run_files(tmp_path / "set")
    assert len(files) >= 4, [p.stat().st_size for p in files]
    assert all(p.stat().st_size < 256 * 1024 + 300 * 1024 for p in files)

    def figures(target: Path) -> dict:
        out = json.loads(run_hil("check", str(target), "--json", cwd=tmp_path).stdout)
        for key in ("chunk_indexes", "files"):
            out["figures"]["run"].pop(key, None)
        return out["figures"]

    assert figures(tmp_path / "set") == figures(tmp_path / "whole.mcap")
