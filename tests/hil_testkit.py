"""Helpers of the runtime tests: free ports, ``hil`` runs, raw Zenoh clients, MCAP reading.

Everything here drives the real thing: ``hil`` as a subprocess, Zenoh sessions on loopback and
MCAP files read back with the ``mcap`` library. Each whole-stack run gets its own TCP port.
"""

from __future__ import annotations

import collections
import contextlib
import hashlib
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from mcap.reader import make_reader

REPO = Path(__file__).resolve().parents[1]
DEMO = REPO / "configs" / "demo.yaml"
EPOCH_NS = 1000
"""A fixed ``--epoch-ns`` so that stamps (and so payload bytes) are comparable between runs."""


def hil_argv() -> list[str]:
    """The ``hil`` console script of this interpreter, or ``python -m runtime.cli``."""
    script = Path(sys.executable).with_name("hil")
    if script.exists():
        return [str(script)]
    return [sys.executable, "-m", "runtime.cli"]


def pick_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def listen(port: int) -> list[str]:
    return ["--listen", f"tcp/127.0.0.1:{port}"]


def run_hil(*args: str, cwd: Path, timeout: float = 120.0) -> subprocess.CompletedProcess:
    """Run ``hil ARGS`` to completion and return its output (text)."""
    return subprocess.run(
        [*hil_argv(), *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,
        stdin=subprocess.DEVNULL,
    )


class LiveHil:
    """A ``hil`` process whose stdout and stderr lines are timestamped as they arrive."""

    def __init__(self, *args: str, cwd: Path) -> None:
        self.popen = subprocess.Popen(
            [*hil_argv(), *args],
            cwd=cwd,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            stdin=subprocess.DEVNULL,
            text=True,
        )
        self.lines: list[tuple[float, str, str]] = []
        self._lock = threading.Lock()
        self._readers = [
            threading.Thread(target=self._read, args=(stream, name), daemon=True)
            for stream, name in ((self.popen.stdout, "out"), (self.popen.stderr, "err"))
        ]
        for reader in self._readers:
            reader.start()

    def _read(self, stream, name: str) -> None:
        for line in stream:
            with self._lock:
                self.lines.append((time.monotonic(), name, line.rstrip("\n")))

    def wait(self, timeout: float) -> int:
        code = self.popen.wait(timeout)
        for reader in self._readers:
            reader.join(timeout=5)
        return code

    def text(self) -> str:
        with self._lock:
            return "\n".join(f"[{name}] {line}" for _, name, line in self.lines)

    def first_line(self, needle: str) -> tuple[float, str] | None:
        with self._lock:
            for when, _, line in self.lines:
                if needle in line:
                    return when, line
        return None

    def kill(self) -> None:
        if self.popen.poll() is None:
            self.popen.kill()
            self.popen.wait(10)


def _direct_children(pid: int) -> dict[int, list[str]]:
    """Direct children of ``pid`` and their argv (a title's words), read from /proc."""
    out = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
            ppid = int(stat.rsplit(")", 1)[1].split()[1])
            if ppid == pid:
                argv = Path(f"/proc/{entry}/cmdline").read_bytes().split(b"\0")
                words = [a.decode() for a in argv if a]
                out[int(entry)] = words[0].split() if len(words) == 1 else words
        except (OSError, ValueError, IndexError):
            continue
    return out


def fork_servers_of(pid: int) -> list[int]:
    """The fork servers ``pid`` started (runtime/forkserver.py: ``hil up`` starts one)."""
    return [c for c, argv in _direct_children(pid).items() if "runtime.forkserver" in argv]


def children_of(pid: int) -> dict[int, list[str]]:
    """The processes ``pid`` started and their argv: its children, and for a fork server among
    them, the processes the server forked for it (``hil node NAME ...``, their titles)."""
    out = {}
    for child, argv in _direct_children(pid).items():
        if "runtime.forkserver" in argv:
            out.update(_direct_children(child))
        else:
            out[child] = argv
    return out


def node_pid(up_pid: int, name: str) -> int | None:
    """PID of the ``hil node NAME`` child of the orchestrator ``up_pid``."""
    for pid, argv in children_of(up_pid).items():
        if "node" in argv and argv[argv.index("node") + 1 : argv.index("node") + 2] == [name]:
            return pid
    return None


def group_pid(up_pid: int, process: str) -> int | None:
    """PID of the ``hil node --process NAME`` child of the orchestrator ``up_pid``."""
    for pid, argv in children_of(up_pid).items():
        if "--process" in argv and argv[argv.index("--process") + 1] == process:
            return pid
    return None


def wait_until_flowing(port: int, key: str = "hil/demo/signal/filtered", timeout: float = 30):
    """Block until ``key`` carries a message on the router at ``port``: the stack is running."""
    with raw_client(port) as session:
        assert wait_for_sample(session, key, timeout=timeout) is not None, f"nothing on {key}"


@dataclass
class LiveDemo:
    """A running ``hil up demo`` (``live_demo``); its output once it has stopped."""

    up: subprocess.Popen
    port: int
    stdout: str = ""
    stderr: str = ""


@contextlib.contextmanager
def live_demo(folder: Path) -> Iterator[LiveDemo]:
    """``hil up demo`` in real time (60 s at most, not recorded) on a free port, flowing; Ctrl-C'd
    on leaving, its output and exit code kept. The sink's ``stop_after`` (10 s in the demo) is
    raised past the duration, so that a slow start on a loaded host does not end the run first."""
    port = pick_port()
    up = run_hil_async(
        "up", str(DEMO), "--clock", "realtime", "--duration", "60", "--no-record", *listen(port),
        "--set", "nodes.sink.stop_after=1000", cwd=folder,
    )  # fmt: skip
    run = LiveDemo(up, port)
    try:
        wait_until_flowing(port)
        yield run
    finally:
        up.send_signal(signal.SIGINT)
        run.stdout, run.stderr = up.communicate(timeout=60)


def raw_client(port: int, timeout: float = 20.0):
    """A bare zenoh-python client session on the router at ``port`` (not the runtime's helper),
    retried until the router listens."""
    import zenoh

    deadline = time.monotonic() + timeout
    while True:
        conf = zenoh.Config()
        conf.insert_json5("mode", json.dumps("client"))
        conf.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
        conf.insert_json5("scouting/multicast/enabled", "false")
        try:
            return zenoh.open(conf)
        except zenoh.ZError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)


def gone(pid: int) -> bool:
    """True when process ``pid`` has exited (absent, or a zombie awaiting its parent)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z"
    except OSError:
        return True


def wait_for_sample(session, key: str, timeout: float) -> bytes | None:
    """Subscribe to ``key`` and return the first payload seen within ``timeout`` s."""
    got: list[bytes] = []
    event = threading.Event()

    def on_sample(sample) -> None:
        got.append(sample.payload.to_bytes())
        event.set()

    deadline = time.monotonic() + timeout
    sub = session.declare_subscriber(key, on_sample)
    try:
        while not event.wait(0.05):
            if time.monotonic() > deadline:
                return None
        return got[0]
    finally:
        sub.undeclare()


@dataclass
class Recording:
    """An MCAP file read back: messages per topic in file order, schemas, metadata, chunks."""

    path: Path
    messages: dict[str, list] = field(default_factory=lambda: collections.defaultdict(list))
    channels: dict[str, object] = field(default_factory=dict)
    schemas: dict[str, object] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    chunk_compressions: set[str] = field(default_factory=set)

    def payloads(self, topic: str) -> list[bytes]:
        return [m.data for m in self.messages[topic]]

    def decoded(self, topic: str) -> list[dict]:
        return [json.loads(m.data) for m in self.messages[topic]]

    def digest(self, topic: str) -> str:
        """A hash of the topic's payload bytes, in order, each length-prefixed."""
        h = hashlib.sha256()
        for data in self.payloads(topic):
            h.update(len(data).to_bytes(8, "little"))
            h.update(data)
        return h.hexdigest()

    def data_topics(self) -> list[str]:
        return sorted(t for t in self.messages if not t.startswith("stats/"))


def assert_same_stream(a: Recording, b: Recording) -> None:
    """Same data topics; per topic the same count, order, payload bytes, seqs, and publish
    times relative to each run's ``run.epoch_ns`` (log time is the recorder's receive time)."""
    assert a.data_topics() == b.data_topics()
    epochs = [int(r.metadata["run"]["epoch_ns"]) for r in (a, b)]
    for topic in a.data_topics():
        x, y = a.payloads(topic), b.payloads(topic)
        assert len(x) == len(y), f"{topic}: {len(x)} != {len(y)} messages"
        first = next((i for i, (p, q) in enumerate(zip(x, y, strict=True)) if p != q), None)
        assert first is None, f"{topic}: message {first} differs: {x[first]!r} != {y[first]!r}"
        times = [
            [(m.sequence, m.publish_time - e) for m in r.messages[topic]]
            for r, e in zip((a, b), epochs, strict=True)
        ]
        assert times[0] == times[1], f"{topic}: seqs or times differ"


def assert_topics_hold_their_types(rec: Recording) -> None:
    """Every message on every channel that names a type passes that type's schema: no payload
    was recorded under another topic's key (a run with no foreign messages)."""
    from runtime.codec import Registry, Reject

    registry = Registry()
    for topic, channel in rec.channels.items():
        type_name = channel.metadata.get("type", "")
        if type_name not in registry.types:
            continue
        bad = [
            m for m in rec.messages[topic] if isinstance(registry.decode(type_name, m.data), Reject)
        ]
        assert not bad, (
            f"{topic} ({type_name}): {len(bad)} messages fail it, e.g. {bad[0].data[:80]!r}"
        )


def read_mcap(path: Path) -> Recording:
    """Read every message, channel, schema, metadata record and chunk index of ``path``."""
    rec = Recording(Path(path))
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary is not None, f"{path}: no summary section (file not finished?)"
        rec.chunk_compressions = {c.compression for c in summary.chunk_indexes}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            rec.messages[channel.topic].append(message)
            rec.channels[channel.topic] = channel
            if schema is not None:
                rec.schemas[channel.topic] = schema
        for record in reader.iter_metadata():
            rec.metadata[record.name] = dict(record.metadata)
    return rec


def stack_runs(
    tmp: Path, port: int
) -> tuple[Path, Path, subprocess.CompletedProcess, subprocess.CompletedProcess]:
    """Record the demo with ``hil sim`` and with ``hil up --clock lockstep`` (same seed, epoch)."""
    sim = tmp / "sim.mcap"
    up = tmp / "lockstep.mcap"
    common = ["--epoch-ns", str(EPOCH_NS)]
    sim_run = run_hil("sim", str(DEMO), "--record", str(sim), "--quiet", *common, cwd=tmp)
    up_run = run_hil(
        "up", str(DEMO), "--clock", "lockstep", "--record", str(up), *common, *listen(port), cwd=tmp
    )
    return sim, up, sim_run, up_run


_HEAD = b'{"stamp":{"sec":1,"nsec":0},"seq":0,'
MALFORMED_SIGNALS: list[tuple[str, bytes, str]] = [
    ("not-json", b"this is not json", "malformed"),
    ("wrong-type", _HEAD + b'"value":"1.5"}', "schema"),
    ("missing-key", _HEAD[:-1] + b"}", "schema"),
    ("nan-literal", _HEAD + b'"value":NaN}', "nonfinite"),
    ("huge-number", _HEAD + b'"value":1e999}', "nonfinite"),
    ("oversize", _HEAD + b'"value":0,"pad":"' + b"x" * (300 * 1024) + b'"}', "oversize"),
    ("truncated", (_HEAD + b'"value":0.25}')[:-7], "malformed"),
]
"""One bad ``demo.Signal`` payload of each kind, with the Reject reason the codec must give."""


def run_hil_async(*args: str, cwd: Path) -> subprocess.Popen:
    """Start ``hil ARGS`` with stdout and stderr piped (text); the caller communicates."""
    return subprocess.Popen(
        [*hil_argv(), *args],
        cwd=cwd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        stdin=subprocess.DEVNULL,
        text=True,
    )
