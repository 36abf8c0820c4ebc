"""What a ``hil`` command costs in CPU before it does its work: the interpreter's start and the
imports, paid by every command and every node process (the test suite starts thousands).

    python bench/startup.py [--repeat 7] [--compare CHECKOUT] [--profile] [--json]

For each command, the CPU time (user + system) of the command and of every process it started
(a stack's nodes, its recorder), median of ``--repeat`` runs, and the wall time. ``--compare``
runs each command of another checkout of the project too (``git worktree add``), turn about
with this one, and gives the ratio. ``--profile`` prints, for one run of each command, its own
imports that took longest (``-X importtime``, cumulative).
"""

from __future__ import annotations

import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from _common import ROOT, emit, parser, say, table

HIL = [sys.executable, "-m", "runtime.cli"]
COMMANDS = {
    "python -c pass": [sys.executable, "-c", "pass"],
    "hil up --help": [*HIL, "up", "--help"],
    "hil arm --help": [*HIL, "arm", "--help"],
    "hil up demo, 1 s, lockstep, no record": [*HIL, "up", "demo", "--duration", "1", "--no-record"],
    "hil up demo, 1 s, lockstep, recorded": [*HIL, "up", "demo", "--duration", "1"],
    "hil up waypoints_current, 1 s, lockstep, no record": [
        *HIL,
        "up",
        "waypoints_current",
        "--duration",
        "1",
        "--no-record",
    ],
}
"""The commands measured (each from a fresh temporary folder)."""


def cpu_of(argv: list[str], env: dict[str, str] | None = None) -> tuple[float, float, str]:
    """(CPU [s] of ``argv`` and every process it reaped, wall [s], its stderr)."""
    with tempfile.TemporaryDirectory(prefix="bench-startup-") as folder:
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        done = subprocess.run(argv, cwd=folder, capture_output=True, text=True, env=env)
        wall = time.perf_counter() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(argv)} exited {done.returncode}: {done.stderr[-2000:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return cpu, wall, done.stderr


def imports(stderr: str, top: int = 8) -> list[tuple[float, str]]:
    """The ``top`` imports of a ``-X importtime`` report that took longest, cumulative [ms]."""
    rows = []
    for line in stderr.splitlines():
        match = re.match(r"import time:\s+\d+ \|\s+(\d+) \|(\s*)(\S+)", line)
        if match and len(match.group(2)) <= 3:
            rows.append((int(match.group(1)) / 1e3, match.group(3)))
    return sorted(rows, reverse=True)[:top]


def measure(argv: list[str], roots: dict[str, Path], repeat: int) -> dict[str, Any]:
    """Median CPU and wall [s] of ``argv`` from each checkout of ``roots``, run turn about."""
    cpus: dict[str, list[float]] = {label: [] for label in roots}
    walls: dict[str, list[float]] = {label: [] for label in roots}
    for _ in range(repeat):
        for label, root in roots.items():
            cpu, wall, _ = cpu_of(argv, {**os.environ, "PYTHONPATH": str(root)})
            cpus[label].append(cpu)
            walls[label].append(wall)
    row: dict[str, Any] = {"runs": repeat}
    for label in roots:
        row[f"cpu_{label}"] = statistics.median(cpus[label])
        row[f"wall_{label}"] = statistics.median(walls[label])
    if "other" in roots:
        row["ratio"] = row["cpu_this"] / row["cpu_other"]
    return row


def main() -> None:
    p = parser(__doc__)
    p.add_argument("--repeat", type=int, default=7, help="runs of each command (default 7)")
    p.add_argument("--compare", type=Path, metavar="CHECKOUT", help="another checkout to measure")
    p.add_argument("--profile", action="store_true", help="print each command's longest imports")
    args = p.parse_args()
    roots = {"this": ROOT}
    if args.compare is not None:
        roots["other"] = args.compare.resolve()
    rows: list[dict[str, Any]] = []
    for name, argv in COMMANDS.items():
        say(f"{name}: {args.repeat} runs" + (" each" if args.compare else ""))
        rows.append({"command": name, **measure(argv, roots, args.repeat)})
        if args.profile:
            _, _, stderr = cpu_of(
                argv, {**os.environ, "PYTHONPATH": str(ROOT), "PYTHONPROFILEIMPORTTIME": "1"}
            )
            print(f"\n{name}: its own longest imports (cumulative)")
            for ms, module in imports(stderr):
                print(f"  {ms:8.1f} ms  {module}")
    columns = [("command", "command"), ("cpu_this", "CPU, with children [s]"),
               ("wall_this", "wall [s]")]  # fmt: skip
    if args.compare is not None:
        columns += [
            ("cpu_other", f"CPU of {args.compare} [s]"),
            ("wall_other", f"wall of {args.compare} [s]"),
            ("ratio", "CPU ratio"),
        ]
    columns.append(("runs", "runs (medians)"))
    emit(args, {"rows": rows}, lambda result: table(result["rows"], columns, digits=3))


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    main()
