"""Speed of simulation: the way-point mission with current (configs/waypoints_current.yaml)
under ``hil sim`` (recording to MCAP, and ``--no-record``), under ``hil up --clock lockstep``
with the stack's process groups and recording, under ``hil up --clock lockstep --processes
per-node --no-record``, and in bench/plain_loop.py ``run()`` (same model and laws, no runtime:
the floor).

    python bench/sim_speed.py [--duration 200] [--repeat 3] [--no-lockstep] [--json]

Each round runs them side by side; figures are medians over rounds. ``loop`` times only the
stepping (``inprocess.run`` / the orchestrator's ``_lockstep``, from the start of the run until
every process is done); ``cmd`` is the wall time of the whole command (interpreter start,
imports, spawning the processes, the recorder's flush, shutdown).
"""

from __future__ import annotations

import cProfile
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from _common import (
    ROOT,
    ProcSampler,
    emit,
    free_port,
    load_text,
    median,
    parser,
    say,
    table,
    timed_orchestrator,
)

CONFIG = "waypoints_current"
PER_NODE_BEFORE_RTF = 7.1
"""Real-time factor of per-node lockstep before the data-driven lockstep (BENCHMARKS.md)."""
PLAIN_SCENARIO = "waypoints Ud=0.5 Vc=0.2"


def plain(duration: float) -> float:
    """Wall time [s] of bench/plain_loop.py ``run()`` on the same scenario for ``duration``."""
    import plain_loop

    scenario = next(s for s in plain_loop.SCENARIOS if s["name"] == PLAIN_SCENARIO)
    started = time.perf_counter()
    plain_loop.run({**scenario, "duration": duration}, seed=1, noise=True)
    return time.perf_counter() - started


def sim_loop(duration: float, profile: Path | None = None, record: bool = False) -> float:
    """Wall time [s] of ``inprocess.run`` (what ``hil sim`` steps) in this process; with
    ``record``, recording to an MCAP file as ``hil sim`` does (the file's close included)."""
    from runtime import cli
    from runtime import config as config_mod
    from runtime.executors import inprocess
    from runtime.mcap_log import WriterProcess

    stack = config_mod.load(cli.find_config(CONFIG))
    with tempfile.TemporaryDirectory() as folder:
        recorder = None
        if record:
            recorder = WriterProcess(
                Path(folder) / "run.mcap",
                stack.schema_dirs(),
                stack.vehicle,
                stack.config["record"]["chunk_size"],
                stack.config["record"]["flush_period"],
            )
        profiler = cProfile.Profile() if profile is not None else None
        started = time.perf_counter()
        if profiler is not None:
            profiler.enable()
        result = inprocess.run(stack, duration, recorder)
        if recorder is not None:
            recorder.finish()
        wall = time.perf_counter() - started
        if profiler is not None:
            profiler.disable()
            name = "hil_sim_record.prof" if record else "hil_sim.prof"
            profiler.dump_stats(str(profile / name))
    if abs(result.t_end - duration) > 1e-6:
        raise RuntimeError(f"hil sim stopped early: {result.reason}")
    return wall


def sim_cmd(duration: float) -> float:
    """Wall time [s] of the ``hil sim`` command, start to exit."""
    argv = [sys.executable, "-m", "runtime.cli", "--log-level", "WARNING", "sim", CONFIG]
    argv += ["--no-record", "--duration", f"{duration:g}", "--quiet"]
    started = time.perf_counter()
    subprocess.run(argv, check=True, cwd=ROOT, stdout=subprocess.DEVNULL)
    return time.perf_counter() - started


def up(
    duration: float, profile: Path | None = None, per_node: bool = False, record: bool = False
) -> dict[str, Any]:
    """``hil up --clock lockstep`` as the CLI runs it (the stack's groups, or ``per_node``;
    recording to a temporary MCAP with ``record``), clock loop timed apart; CPU seconds per
    process (this process is the orchestrator) over the loop."""
    port = free_port()
    sampler = ProcSampler(os.getpid()).start()
    cpu: dict[str, Any] = {}
    overrides: dict[str, Any] = {"zenoh.listen": [f"tcp/127.0.0.1:{port}"]}
    if per_node:
        overrides["processes"] = {}
    out = Path(tempfile.mkdtemp(prefix="sim-speed-")) / "up.mcap" if record else None
    run = timed_orchestrator(
        CONFIG,
        overrides,
        "lockstep",
        duration,
        record=out,
        before_loop=lambda _: sampler.mark(),
        after_loop=lambda _: cpu.update(sampler.stop()),
        profile_dir=profile,
    )
    if run["code"] != 0:
        raise RuntimeError(f"hil up failed: {run['reason']}")
    run["cpu"] = cpu
    return run


def measure(
    duration: float, repeat: int, profile: Path | None = None, lockstep: bool = True
) -> dict[str, Any]:
    """``repeat`` rounds of the executors; medians and ratios. With ``profile``, one more round
    under cProfile (not timed) writes hil_sim.prof, hil_sim_record.prof, <node>.prof,
    orchestrator.prof."""
    if profile is not None:
        profile.mkdir(parents=True, exist_ok=True)
        say(f"profiling into {profile}")
        sim_loop(duration, profile)
        sim_loop(duration, profile, record=True)
        if lockstep:
            up(duration, profile, record=True)
    rounds = []
    cpu_rounds = []
    for i in range(repeat):
        load = load_text()
        say(f"round {i + 1}/{repeat} (load {load})")
        row: dict[str, Any] = {"load": load}
        row["plain_s"] = plain(duration)
        row["sim_record_s"] = sim_loop(duration, record=True)
        row["sim_loop_s"] = sim_loop(duration)
        row["sim_cmd_s"] = sim_cmd(duration)
        if lockstep:
            run = up(duration, record=True)
            row["up_loop_s"] = run["loop_wall_s"]
            row["up_total_s"] = run["total_wall_s"]
            row["processes"] = run["processes"]
            cpu_rounds.append(run["cpu"])
            per_node = up(duration, per_node=True)
            row["per_node_loop_s"] = per_node["loop_wall_s"]
            row["processes_per_node"] = per_node["processes"]
        say("  " + ", ".join(f"{k} {v:.2f}" for k, v in row.items() if isinstance(v, float)))
        rounds.append(row)
    med = {k: median(r[k] for r in rounds) for k in rounds[0] if isinstance(rounds[0][k], float)}
    rows = []
    for name, key, what in (
        ("plain loop (floor)", "plain_s", "bench/plain_loop.py run()"),
        ("hil sim recording, loop", "sim_record_s", "inprocess.run + McapLog"),
        ("hil sim, loop", "sim_loop_s", "inprocess.run"),
        ("hil sim, command", "sim_cmd_s", "hil sim --no-record"),
        ("hil up lockstep, groups, loop", "up_loop_s", "recording; orchestrator _lockstep"),
        ("hil up lockstep, groups, command", "up_total_s", "spawn + ready + loop + shutdown"),
        ("hil up lockstep, per node, loop", "per_node_loop_s", "--processes per-node --no-record"),
    ):
        if key not in med:
            continue
        wall = med[key]
        rows.append(
            {
                "executor": name,
                "what": what,
                "wall_s": wall,
                "rtf": duration / wall,
                "x_plain": wall / med["plain_s"],
                "speed_vs_plain": med["plain_s"] / wall,
                "x_sim": wall / med["sim_loop_s"],
            }
        )
    names = list(cpu_rounds[0]) if cpu_rounds else []
    cpu = [
        {
            "process": name,
            "cpu_share": median(c.get(name, {}).get("cpu_share", 0.0) for c in cpu_rounds),
            "cpu_ms_per_tick": median(
                1e3 * c.get(name, {}).get("cpu_s", 0.0) / (duration / 0.02) for c in cpu_rounds
            ),
            "switches_per_tick": median(
                c.get(name, {}).get("switches", 0) / (duration / 0.02) for c in cpu_rounds
            ),
        }
        for name in names
    ]
    cpu.append(
        {
            "process": "total",
            "cpu_share": sum(c["cpu_share"] for c in cpu),
            "cpu_ms_per_tick": sum(c["cpu_ms_per_tick"] for c in cpu),
            "switches_per_tick": sum(c["switches_per_tick"] for c in cpu),
        }
    )
    return {
        "config": CONFIG,
        "lockstep_cpu": cpu,
        "duration_s": duration,
        "repeat": repeat,
        "processes_up": rounds[0].get("processes", 0),
        "processes_per_node": rounds[0].get("processes_per_node", 0),
        "rounds": rounds,
        "rows": rows,
        "targets": {
            "hil_sim_rtf>=500": duration / med["sim_loop_s"] >= 500,
            "hil_sim_recording>=0.5x_plain": med["plain_s"] / med["sim_record_s"] >= 0.5,
            **(
                {
                    "lockstep_groups_rtf>=50": duration / med["up_loop_s"] >= 50,
                    "lockstep_groups>=0.15x_plain": med["plain_s"] / med["up_loop_s"] >= 0.15,
                    f"lockstep_per_node_rtf>=2x{PER_NODE_BEFORE_RTF:g}": duration
                    / med["per_node_loop_s"]
                    >= 2 * PER_NODE_BEFORE_RTF,
                }
                if lockstep
                else {}
            ),
        },
    }


def render(result: dict[str, Any]) -> str:
    head = (
        f"{result['config']}: {result['duration_s']:g} s of sim time, median of "
        f"{result['repeat']} round(s); hil up = {result['processes_up']} processes with the "
        f"groups (recorder included), {result['processes_per_node']} per node; "
        f"loads per round: {', '.join(r['load'] for r in result['rounds'])}"
    )
    cols = [
        ("executor", "executor"),
        ("wall_s", "wall [s]"),
        ("rtf", "real-time factor"),
        ("x_plain", "x plain loop"),
        ("speed_vs_plain", "speed / plain loop's"),
        ("x_sim", "x hil sim loop"),
    ]
    targets = ", ".join(f"{k}: {'met' if v else 'NOT met'}" for k, v in result["targets"].items())
    cpu_cols = [
        ("process", "lockstep process (groups, recording)"),
        ("cpu_share", "CPU (cores) during the loop"),
        ("cpu_ms_per_tick", "CPU ms per 20 ms tick"),
        ("switches_per_tick", "context switches per tick"),
    ]
    cpu = table(result["lockstep_cpu"], cpu_cols, 3) if len(result["lockstep_cpu"]) > 1 else ""
    return f"{head}\n{table(result['rows'], cols)}\ntargets: {targets}\n\n{cpu}"


def main() -> int:
    p = parser(__doc__)
    p.add_argument("--duration", type=float, default=200.0, help="sim time per run [s]")
    p.add_argument("--repeat", type=int, default=3, help="rounds (default 3)")
    p.add_argument("--profile", type=Path, help="also write cProfile files into this folder")
    p.add_argument("--no-lockstep", action="store_true", help="only the plain loop and hil sim")
    args = p.parse_args()
    result = measure(args.duration, args.repeat, args.profile, not args.no_lockstep)
    emit(args, result, render)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
