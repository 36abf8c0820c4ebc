"""The host's own wake-up lateness, measured in a process of its own beside a timed run.

``WakeupProbe`` starts this file as a process that waits for deadlines ``PERIOD_S`` apart the
way a real-time node does (``wait_until``, with ``SPIN_S`` of watching the clock before each,
under ``SCHED_FIFO`` at ``PRIORITY`` when it is above 0, as ``clock.priority``) until its
standard input closes, and appends each deadline and the wall time it woke at to
``OUT`` (two little-endian int64 [ns], written out at least every 50 ms). A process of its own,
so that what it measures is the host's (the scheduler, the hypervisor), not the GIL of the test
that reads it. Usage: python wakeup_probe.py PERIOD_S SPIN_S OUT [PRIORITY]
"""

from __future__ import annotations

import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

FLUSH_NS = 50_000_000
"""How often the probe's samples are written out at least [ns]."""


class WakeupProbe:
    """The host's own wake-up lateness beside a timed run: a process that sleeps to deadlines
    ``period_s`` apart as a node's loop does and notes when it woke (``main`` below).

    A wall-clock bound through the host's processes (a node, a device emulator, Zenoh) holds on
    a host that runs them when they wake; on one that does not, the bound may grow by what the
    host took from this process in the same moments (``stolen``), never by more."""

    def __init__(self, period_s: float = 0.002, spin_s: float = 0.0, priority: int = 0) -> None:
        self.period_s = period_s
        self.spin_s = spin_s
        self.priority = priority
        self._samples: list[tuple[int, int]] | None = None
        """All of the samples, once the block has ended."""

    def __enter__(self) -> WakeupProbe:
        self._out = tempfile.NamedTemporaryFile(prefix="wakeup-", suffix=".bin")
        argv = [sys.executable, __file__, str(self.period_s), str(self.spin_s), self._out.name,
                str(self.priority)]  # fmt: skip
        self._popen = subprocess.Popen(
            argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
        )
        assert self._popen.stdout.readline() == "ready\n", "the wake-up probe did not start"
        self.pid = self._popen.pid
        return self

    def __exit__(self, *exc: object) -> None:
        self._popen.communicate(timeout=30)
        self._samples = self._read()
        self._out.close()

    def _read(self) -> list[tuple[int, int]]:
        data = Path(self._out.name).read_bytes()
        return list(struct.iter_unpack("<qq", data[: len(data) - len(data) % 16]))

    def samples(self, until_ns: int = 0) -> list[tuple[int, int]]:
        """Each deadline [ns] and when the probe woke for it [ns]: all of them once the block
        has ended; inside it, waiting (up to 5 s) until the probe has passed ``until_ns``."""
        if self._samples is not None:
            return self._samples
        deadline = time.monotonic() + 5.0
        while True:
            samples = self._read()
            if (samples and samples[-1][0] >= until_ns) or time.monotonic() > deadline:
                return samples
            time.sleep(0.01)

    def late_s(self) -> list[float]:
        """How late [s] the probe woke for each deadline, in order."""
        return [(woken - deadline) / 1e9 for deadline, woken in self.samples()]

    def p99_per_second(self, start_ns: int | None = None) -> dict[int, float]:
        """The p99 lateness [s] of each whole second from ``start_ns`` (the probe's start
        without it) in which the probe was due to wake at least 90 % of its deadlines, by the
        second's index: the figure a node's ``stats`` give per second, for the host."""
        from runtime.binding import percentiles

        samples = self.samples()
        if start_ns is None and samples:
            start_ns = samples[0][0] - round(self.period_s * 1e9)
        seconds: dict[int, list[float]] = {}
        for deadline, woken in samples:
            seconds.setdefault((deadline - start_ns) // 1_000_000_000, []).append(
                (woken - deadline) / 1e9
            )
        whole = 0.9 / self.period_s
        return {
            second: percentiles(late, (99,))[0]
            for second, late in sorted(seconds.items())
            if second >= 0 and len(late) >= whole
        }

    def stolen(self, start_ns: int, end_ns: int) -> float:
        """The longest time [s] within ``start_ns``..``end_ns`` that the probe was due to run and
        did not: the part of its latest wake-up inside the interval."""
        return max(
            (
                (min(woken, end_ns) - max(deadline, start_ns)) / 1e9
                for deadline, woken in self.samples(until_ns=end_ns)
                if woken > start_ns and deadline < end_ns
            ),
            default=0.0,
        )


def main() -> None:
    # the probe process's imports, not the class's: conftest (every worker) imports the class
    from runtime.executors.realtime import raise_priority, wait_until
    from runtime.node import NS

    period_s, spin_s, out = float(sys.argv[1]), float(sys.argv[2]), sys.argv[3]
    raise_priority("wakeup probe", int(sys.argv[4]) if len(sys.argv) > 4 else 0)
    stop = threading.Event()
    threading.Thread(target=lambda: (sys.stdin.read(), stop.set()), daemon=True).start()
    with open(out, "ab") as samples:
        first = flushed = time.time_ns()  # before it says so: from then on a stall shows
        print("ready", flush=True)
        k = 0
        while True:
            k += 1
            deadline = first + round(k * period_s * NS)
            if wait_until(deadline, stop, round(spin_s * NS)):
                return
            woken = time.time_ns()
            samples.write(struct.pack("<qq", deadline, woken))
            if woken - flushed > FLUSH_NS:
                samples.flush()
                flushed = woken


if __name__ == "__main__":
    main()
