"""A recording you can trust: the disk fills or turns read-only mid-run, on real file systems.

A small tmpfs (``mount -t tmpfs -o size=2m``) filled to a few hundred kilobytes of room, and an
ext4 image on a loop device turned read-only by the kernel's own ``errors=remount-ro`` path
(``/sys/fs/ext4/<dev>/trigger_fs_error``: a plain ``mount -o remount,ro`` is refused with EBUSY
while the recorder holds its file open for writing). In each: the run goes on to its end, the
failure is said on stderr and ``health/nodes`` as it happens, the end says what was kept,
``hil up`` exits 5, the file reads back (indexed, or a clean cut that ``hil recover`` reads to
the end) and ``hil check`` says where it stopped. In lockstep, the stream every node publishes
is the same as on a good disk.
"""

from __future__ import annotations

import collections
import fcntl
import hashlib
import json
import os
import re
import shutil
import subprocess
import threading
import time
from pathlib import Path
from typing import Any

import pytest
from hil_testkit import listen, raw_client, run_hil, run_hil_async
from mcap.exceptions import McapError
from process_kit import stop_up

from runtime.check import read_run
from runtime.codec import Registry
from runtime.executors import EXIT_OK, EXIT_RECORDING
from runtime.mcap_log import McapLog, read_messages
from runtime.recover import recover

pytestmark = pytest.mark.slow

EPOCH_NS = 1_700_000_000_000_000_000
REGISTRY = Registry()


def _mount(*argv: str) -> None:
    result = subprocess.run(["mount", *argv], capture_output=True, text=True)
    if result.returncode != 0:
        pytest.skip(f"mount {' '.join(argv)} is not permitted here: {result.stderr.strip()}")


@pytest.fixture
def small_disk(tmp_path):
    """A 2 MB tmpfs, unmounted after the test."""
    where = tmp_path / "disk"
    where.mkdir()
    _mount("-t", "tmpfs", "-o", "size=2m", "tmpfs", str(where))
    yield where
    subprocess.run(["umount", "-l", str(where)], check=False)


def fill(disk: Path, leave: int) -> None:
    """Fill ``disk`` with a file until ``leave`` bytes are free."""
    free = os.statvfs(disk).f_bavail * os.statvfs(disk).f_frsize
    with open(disk / "filler", "wb") as out:
        out.write(b"\0" * max(0, free - leave))


@pytest.fixture
def ext4_disk(tmp_path):
    """An 8 MB ext4 image on a loop device mounted ``errors=remount-ro``, and the function that
    makes the kernel turn it read-only (the error path of a failing disk)."""
    image, where = tmp_path / "disk.img", tmp_path / "ext4"
    where.mkdir()
    with open(image, "wb") as out:
        out.truncate(8 << 20)
    made = subprocess.run(["mkfs.ext4", "-q", "-F", str(image)], capture_output=True, text=True)
    if made.returncode != 0:
        pytest.skip(f"mkfs.ext4 is not available: {made.stderr.strip()}")
    _mount("-o", "loop,errors=remount-ro", str(image), str(where))
    source = subprocess.run(
        ["findmnt", "-no", "SOURCE", str(where)], capture_output=True, text=True
    ).stdout.strip()
    trigger = Path(f"/sys/fs/ext4/{Path(source).name}/trigger_fs_error")
    if not trigger.exists():
        subprocess.run(["umount", str(where)], check=False)
        pytest.skip(f"{trigger}: this kernel cannot be told to fail the file system")

    def turn_read_only() -> None:
        trigger.write_text("test: the disk fails\n")

    yield where, turn_read_only
    subprocess.run(["umount", "-l", str(where)], check=False)


def write_until_full(path: Path) -> tuple[McapLog, int]:
    """Messages into ``path`` until the disk says no; the log and the messages handed over."""
    log = McapLog(path, REGISTRY, "sirene", chunk_size=8192, flush_period=1e9)
    k = 0
    with pytest.raises(OSError):
        while k < 10**7:
            t = 1_000_000_000 + k * 20_000_000
            data = REGISTRY.encode("demo.Signal", {"value": (k % 977) / 7}, t, k)
            log.write("nav/state", "demo.Signal", data, t, t, k)
            k += 1
    return log, k + 1


def test_a_full_disk_leaves_a_closed_indexed_file_of_what_was_written(small_disk):
    fill(small_disk, 600_000)
    log, handed = write_until_full(small_disk / "run.mcap")
    for j in range(50):  # after the failure: dropped and counted, never raised again
        log.write("nav/state", "demo.Signal", b"{}", 0, 0, handed + j)
    log.finish()
    failure = log.failure
    assert failure is not None and failure.reason == "no space left on device"
    assert failure.kept + failure.lost == handed + 50
    assert failure.closed, "the reserve gives the summary room"
    run = read_run(small_disk / "run.mcap")
    assert run.truncated is None
    assert run.hygiene["summary"] and run.hygiene["statistics"] and run.hygiene["message_indexes"]
    seqs = [m.sequence for m in read_messages(small_disk / "run.mcap")]
    assert seqs == list(range(failure.kept)), "a gap-free prefix of what was handed over"
    said = json.loads(run.metadata["recording"]["failure"])
    assert said["reason"] == failure.reason and said["closed"] and said["kept"] == failure.kept
    assert not (small_disk / ".run.mcap.reserve").exists()


def test_a_file_system_turned_read_only_leaves_a_clean_cut(ext4_disk, tmp_path):
    where, turn_read_only = ext4_disk
    log = McapLog(where / "run.mcap", REGISTRY, "sirene", chunk_size=8192, flush_period=1e9)
    k = 0
    with pytest.raises(OSError) as raised:
        while k < 10**6:
            t = 1_000_000_000 + k * 20_000_000
            data = REGISTRY.encode("demo.Signal", {"value": (k % 977) / 7}, t, k)
            log.write("nav/state", "demo.Signal", data, t, t, k)
            k += 1
            if k == 3000:
                turn_read_only()
    log.finish()
    assert raised.value.errno == 30
    assert log.failure is not None and log.failure.reason == "read-only file system"
    assert not log.failure.closed
    kept = [m.sequence for m in read_messages_until_cut(where / "run.mcap")]
    assert kept == list(range(log.failure.kept))
    assert 0 < log.failure.kept < 3000
    rescued = recover(where / "run.mcap", tmp_path / "rescued.mcap")
    assert rescued.messages == log.failure.kept, "hil recover reads the cut file to its end"
    check = run_hil("check", str(where / "run.mcap"), cwd=tmp_path)
    assert re.search(r"TRUNCATED at t = \d+\.\d s: ", check.stdout), check.stdout


def read_messages_until_cut(path: Path) -> list:
    out = []
    try:
        for message in read_messages(path):
            out.append(message)
    except (ValueError, McapError):  # the cut
        pass
    return out


class Witness:
    """Every message the stack publishes, as a bare client on its router sees it."""

    def __init__(self, session, key: str) -> None:
        self.seen: dict[str, list[tuple[int, str]]] = collections.defaultdict(list)
        self.lock = threading.Lock()
        self.sub = session.declare_subscriber(key, self._on)

    def _on(self, sample) -> None:
        topic = str(sample.key_expr).split("/", 2)[2]
        data = sample.payload.to_bytes()
        with self.lock:
            self.seen[topic].append(hashlib.sha256(data).hexdigest()[:16])


def witnessed_up(tmp_path: Path, port: int, record: Path, *extra: str) -> tuple:
    """``hil up positioning`` recorded to ``record`` and witnessed; (exit, stdout, stderr, seen)."""
    up = run_hil_async(
        "up", "positioning", "--record", str(record), "--epoch-ns", str(EPOCH_NS),
        *listen(port), *extra, cwd=tmp_path,
    )  # fmt: skip
    try:
        with raw_client(port) as session:
            witness = Witness(session, "hil/sirene/**")
            stdout, stderr = up.communicate(timeout=240)
            time.sleep(0.2)
            del witness.sub
    finally:
        stop_up(up)
    return up.returncode, stdout, stderr, dict(witness.seen)


def test_lockstep_on_a_full_disk_runs_the_same_stream_and_exits_5(small_disk, tmp_path, port):
    good = tmp_path / "good.mcap"
    code, out, err, seen = witnessed_up(tmp_path, port, good, "--clock", "lockstep",
                                        "--duration", "60")  # fmt: skip
    assert code == EXIT_OK, err[-2000:]
    fill(small_disk, 700_000)
    code, out, err, seen_full = witnessed_up(tmp_path, port, small_disk / "run.mcap",
                                             "--clock", "lockstep", "--duration", "60")  # fmt: skip
    assert code == EXIT_RECORDING, out + err[-2000:]
    topics = [t for t in seen if not t.startswith("stats/")]
    assert "truth/state" in topics and "thrusters/cmd" in topics
    for topic in topics:  # every node stepped as on the good disk: same messages, same bytes
        assert seen_full[topic] == seen[topic], topic
    line = next(x for x in out.splitlines() if x.startswith("recording stopped at t = "))
    assert re.fullmatch(
        r"recording stopped at t = \d+\.\d s: no space left on device "
        r"\([\d,]+ messages kept in run\.mcap, up to t = \d+\.\d s, closed and indexed\)",
        line,
    ), line
    assert "recording stopped at t = " in err, "said on stderr, not only on the full disk"
    kept = int(re.search(r"\(([\d,]+) messages", line).group(1).replace(",", ""))
    run = read_run(small_disk / "run.mcap")
    assert run.truncated is None and run.hygiene["summary"]
    assert sum(len(t.log_time) for t in run.topics.values()) == kept
    until = float(re.search(r"up to t = (\d+\.\d) s", line).group(1))
    check = run_hil("check", str(small_disk / "run.mcap"), cwd=tmp_path)
    assert f"TRUNCATED at t = {until:.1f} s: no space left on device" in check.stdout
    prefix = collections.defaultdict(list)
    for m in read_messages(good):
        prefix[m.topic].append(m)
    for m_topic, log in run.topics.items():  # what was kept is the good run's beginning
        assert log.sequence == [m.sequence for m in prefix[m_topic][: len(log.sequence)]]


@pytest.mark.cores(0.5)
def test_realtime_on_a_full_disk_says_so_on_health_and_exits_5(small_disk, tmp_path, port):
    fill(small_disk, 500_000)
    record = small_disk / "run.mcap"
    up = run_hil_async(
        "up", "positioning", "--clock", "realtime", "--duration", "20", "--record", str(record),
        "--set", "nodes.supervisor.report_recording=true", *listen(port), cwd=tmp_path,
    )  # fmt: skip
    health: list[dict] = []
    status: list[dict] = []
    try:
        with raw_client(port) as session:

            def keep(into: list) -> Any:
                return lambda sample: into.append(json.loads(sample.payload.to_bytes()))

            subs = [
                session.declare_subscriber("hil/sirene/health/nodes", keep(health)),
                session.declare_subscriber("hil/sirene/mission/status", keep(status)),
            ]
            stdout, stderr = up.communicate(timeout=120)
            del subs
    finally:
        stop_up(up)
    assert up.returncode == EXIT_RECORDING, stdout + stderr[-2000:]
    first = next(line for line in stdout.splitlines() if line.startswith("positioning: "))
    assert "t = 20." in first or "t = 19." in first, "the mission ran to its end"
    assert re.search(r"recording stopped at t = \d+\.\d s: no space left on device", stderr)
    recorder = [entry for h in health for entry in h["nodes"] if entry["name"] == "recorder"]
    assert recorder and recorder[-1]["state"] == "failed", "health/nodes names the recorder"
    assert any(h["event"] == "failed" and h["node"] == "recorder" for h in health)
    noted = [m["reason"] for m in status if "; recording stopped at t = " in m["reason"]]
    assert noted and "no space left on device" in noted[-1], "mission/status, as asked"
    assert status[-1]["state"] != "failsafe", "the mission goes on"
    line = next(x for x in stdout.splitlines() if x.startswith("recording stopped"))
    kept = int(re.search(r"\(([\d,]+) messages", line).group(1).replace(",", ""))
    assert kept > 1000
    run = read_run(record)
    assert sum(len(t.log_time) for t in run.topics.values()) == kept
    check = run_hil("check", str(record), cwd=tmp_path)
    assert re.search(
        r"TRUNCATED at t = \d+\.\d s: no space left on device \(the recording stopped; the file "
        r"is closed and indexed\)",
        check.stdout,
    ), check.stdout


def test_a_run_larger_than_the_free_space_is_warned_of_at_start(small_disk, tmp_path, port):
    result = run_hil(
        "up", "positioning", "--clock", "lockstep", "--duration", "2", "--record",
        str(small_disk / "run.mcap"), *listen(port), cwd=tmp_path,
    )  # fmt: skip
    assert result.returncode == EXIT_OK, result.stderr[-2000:]
    assert "needs about" not in result.stderr, "2 s fit"
    fill(small_disk, 500_000)
    result = run_hil(
        "up", "positioning", "--clock", "lockstep", "--duration", "30", "--record",
        str(small_disk / "run.mcap"), *listen(port), cwd=tmp_path,
    )  # fmt: skip
    warnings = [x for x in result.stderr.splitlines() if "needs about" in x]
    assert len(warnings) == 1, result.stderr[-2000:]
    assert re.search(r"needs about \d+\.\d MB for 30 s .* has 0\.\d MB free", warnings[0])


@pytest.mark.parametrize("what", ["the file", "its folder"])
def test_a_deleted_file_or_folder_is_a_failure_named_as_such(tmp_path, what):
    folder = tmp_path / "runs"
    log = McapLog(folder / "run.mcap", REGISTRY, "sirene", chunk_size=4096, flush_period=0.01)
    data = REGISTRY.encode("demo.Signal", {"value": 0.5}, 1, 0)
    log.write("nav/state", "demo.Signal", data, 1, 1, 0)
    if what == "the file":
        (folder / "run.mcap").unlink()
    else:
        shutil.rmtree(folder)
    time.sleep(0.02)
    with pytest.raises(FileNotFoundError):
        log.write("nav/state", "demo.Signal", data, 2, 2, 1)
    log.finish()
    expected = "the file was deleted" if what == "the file" else "its folder was removed"
    assert log.failure is not None and log.failure.reason == expected
    assert not log.failure.closed


def test_a_stalled_write_is_reported_as_degraded_while_it_lasts(tmp_path):
    """The run file is a named pipe whose reader stops reading: a write that really blocks."""
    from runtime import keys, transport
    from runtime import recorder as recorder_mod
    from runtime.config import find_stack, load

    stack = load(find_stack("demo"), {"record.stall_s": 0.5, "record.flush_period": 0.05})
    fifo = tmp_path / "run.mcap"
    os.mkfifo(fifo)
    held: list[int] = []

    def open_and_shrink() -> None:  # a pipe of one page: full after the first few writes
        fd = os.open(fifo, os.O_RDONLY)
        fcntl.fcntl(fd, getattr(fcntl, "F_SETPIPE_SZ", 1031), 4096)
        held.append(fd)

    def drain() -> None:
        while os.read(held[0], 1 << 16):
            pass

    threading.Thread(target=open_and_shrink, daemon=True).start()
    news: list[dict] = []
    endpoint = transport.free_local_endpoint()
    info = {"mode": "realtime", "warp": 1.0, "epoch_ns": time.time_ns()}
    with transport.router({"listen": [endpoint]}) as session:
        sub = session.declare_subscriber(
            keys.ack("demo", "recorder"), lambda s: news.append(json.loads(s.payload.to_bytes()))
        )
        rec = recorder_mod.Recorder(stack, fifo, session, info)
        rec.start(info)
        pub = transport.reliable_publisher(session, "hil/demo/signal/raw")
        deadline = time.monotonic() + 20
        seq = 0
        while not any(n.get("recording", {}).get("state") == "degraded" for n in news):
            assert time.monotonic() < deadline, f"no stall reported: {news}"
            t_ns = info["epoch_ns"] + seq * 20_000_000
            pub.put(REGISTRY.encode("demo.Signal", {"value": seq / 7}, t_ns, seq))
            seq += 1
            time.sleep(0.002)
        threading.Thread(target=drain, daemon=True).start()  # the write goes through
        deadline = time.monotonic() + 20
        while not any(n.get("recording", {}).get("state") == "alive" for n in news):
            assert time.monotonic() < deadline, f"the end of the stall not reported: {news}"
            time.sleep(0.05)
        rec.close({}, timeout=2.0)
        del sub
    stalled = next(n["recording"] for n in news if n.get("recording", {}).get("state"))
    assert stalled["reason"] == "a write has stalled for more than 0.5 s"
