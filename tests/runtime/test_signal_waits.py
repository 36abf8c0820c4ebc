"""Waits that Ctrl-C lands in: a queue ``hil up``'s main thread reads with a timeout returns by
that timeout however many signals arrive meanwhile.

``queue.SimpleQueue.get(timeout)`` interrupted by a signal once its deadline has passed waits
on until the next put (CPython 3.11): in CI a Ctrl-C that came at that moment of the main
loop's 50 ms wait left ``hil up`` waiting forever, its interrupt set and never looked at.
Here a child sends the waiting process a signal every millisecond or so (SIGUSR1, with a
handler that does nothing, as SIGINT's only sets an event) while it waits 100 times for 10 ms
on each of the orchestrator's queues; a put every 2 s frees a wait that hangs, so that it
shows as a wait of up to 2 s instead of the test's timeout (the old queue hung in dozens).
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from hil_testkit import DEMO

PROBE = """
import json, os, queue, signal, subprocess, sys, threading, time
from runtime.config import load
from runtime.orchestrator import Orchestrator, UpOptions

orchestrator = Orchestrator(load(sys.argv[1]), UpOptions(clock="realtime"))
waits = {"requests": orchestrator.requests, "acks": orchestrator.acks}
signal.signal(signal.SIGUSR1, lambda *_: None)
storm = subprocess.Popen([sys.executable, "-c", (
    "import os, random, signal, sys, time\\n"
    "while True:\\n"
    "    os.kill(int(sys.argv[1]), signal.SIGUSR1)\\n"
    "    time.sleep(random.uniform(0, 0.002))\\n"
), str(os.getpid())])


def free(q):  # a wait that hangs ends at the next put
    while True:
        time.sleep(2.0)
        q.put(("", {}))


longest = {}
try:
    for name, q in waits.items():
        threading.Thread(target=free, args=(q,), daemon=True).start()
        worst = 0.0
        for _ in range(100):
            t0 = time.monotonic()
            try:
                q.get(timeout=0.01)
            except queue.Empty:
                pass
            worst = max(worst, time.monotonic() - t0)
        longest[name] = worst
finally:
    storm.kill()
print(json.dumps(longest))
"""


@pytest.mark.cores(0.5)  # two processes: one waits, one sleeps between signals
def test_the_orchestrators_waits_end_by_their_timeout_under_a_storm_of_signals() -> None:
    done = subprocess.run([sys.executable, "-c", PROBE, str(DEMO)], capture_output=True,
                          text=True, timeout=120)  # fmt: skip
    assert done.returncode == 0, done.stderr
    longest = json.loads(done.stdout)
    assert set(longest) == {"requests", "acks"}
    for name, seconds in longest.items():
        assert seconds < 0.75, f"{name}: a 10 ms wait took {seconds:.3f} s under signals"
