"""Campaign throughput: runs per minute of the smoke campaign (configs/campaigns/smoke.yaml)
under ``hil campaign`` with 1 and 2 local Ray workers, against a plain loop of ``hil sim`` +
``hil check`` subprocesses on the same runs, side by side; then Ray's own task overhead, and
from it and the measured per-run cost the figure for a cluster, on paper.

    python bench/campaign.py [--seeds 1] [--machines 10] [--cores 2] [--profile DIR] [--json]

``--seeds N`` repeats the smoke grid over N seeds (4 N runs) for a steadier figure. Each
``hil campaign`` starts and stops its own local Ray, and that start is in its wall time.
``--profile DIR`` writes a cProfile of one in-process run (the task body) to DIR.
"""

from __future__ import annotations

import cProfile
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import yaml
from _common import ROOT, emit, parser, say, table

from runtime.campaign import spec as spec_mod
from runtime.campaign.command import jobs_of
from runtime.campaign.run import execute
from runtime.cli import find_config

SMOKE = ROOT / "configs" / "campaigns" / "smoke.yaml"
HIL = [sys.executable, "-m", "runtime.cli"]


def campaign_file(folder: Path, seeds: int) -> Path:
    """The smoke campaign over ``seeds`` seeds."""
    raw = yaml.safe_load(SMOKE.read_text())
    raw["seeds"] = list(range(1, seeds + 1))
    raw["base"] = str(find_config(raw["base"]))
    path = folder / "smoke.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


def timed_campaign(path: Path, out: Path, workers: int) -> dict[str, Any]:
    """``hil campaign`` as a subprocess: its wall time and its rows' per-run wall times."""
    start = time.monotonic()
    done = subprocess.run(
        [*HIL, "campaign", str(path), "--out", str(out), "--workers", str(workers)],
        capture_output=True,
        text=True,
        check=False,
        cwd=ROOT,
    )
    wall = time.monotonic() - start
    if done.returncode != 0:
        raise SystemExit(f"hil campaign failed ({done.returncode}): {done.stderr[-2000:]}")
    import csv

    with open(out / "results.csv") as stream:
        rows = list(csv.DictReader(stream))
    per_run = [float(r["wall_time_s"]) for r in rows]
    return {"runs": len(rows), "wall_s": wall, "per_run_s": statistics.median(per_run)}


def timed_loop(campaign: spec_mod.Campaign, out: Path) -> dict[str, Any]:
    """The plain loop: ``hil sim`` then ``hil check`` as subprocesses, one run after another."""
    jobs = jobs_of(campaign, out, "sim")
    out.mkdir(parents=True, exist_ok=True)
    (out / "spec.yaml").write_text(yaml.safe_dump(campaign.check))
    start = time.monotonic()
    for job in jobs:
        subprocess.run([*HIL, "sim", *job.argv(), "--quiet"], capture_output=True, check=True)
        subprocess.run(
            [*HIL, "check", str(job.mcap), "--json", "--spec", job.spec],
            capture_output=True,
            check=False,
        )
    wall = time.monotonic() - start
    return {"runs": len(jobs), "wall_s": wall, "per_run_s": wall / len(jobs)}


def ray_overhead(tasks: int = 200) -> dict[str, float]:
    """Ray's cost of one empty task round trip, and of starting a local Ray (2 CPUs)."""
    import logging

    import ray

    start = time.monotonic()
    ray.init(num_cpus=2, include_dashboard=False, logging_level=logging.ERROR, log_to_driver=False)
    started = time.monotonic() - start

    @ray.remote(num_cpus=1)
    def empty() -> None:
        return None

    ray.get([empty.remote() for _ in range(10)])  # warm the workers
    start = time.monotonic()
    for _ in range(tasks):
        ray.get(empty.remote())
    serial = (time.monotonic() - start) / tasks
    start = time.monotonic()
    ray.get([empty.remote() for _ in range(tasks)])
    batched = (time.monotonic() - start) / tasks
    ray.shutdown()
    return {"start_s": started, "task_round_trip_s": serial, "task_batched_s": batched}


def main() -> None:
    p = parser(__doc__)
    p.add_argument("--seeds", type=int, default=1, help="repeat the smoke grid over N seeds")
    p.add_argument("--machines", type=int, default=10, help="cluster size for the paper figure")
    p.add_argument("--cores", type=int, default=2, help="cores per cluster machine")
    p.add_argument("--profile", metavar="DIR", help="cProfile one in-process run to DIR")
    args = p.parse_args()
    folder = Path(tempfile.mkdtemp(prefix="bench-campaign-"))
    path = campaign_file(folder, args.seeds)
    campaign = spec_mod.load(path, find_config)
    rows = []
    say(f"plain loop of hil sim + hil check over {len(campaign.runs)} runs")
    loop = timed_loop(campaign, folder / "loop")
    rows.append({"how": "loop of hil sim + hil check", **loop})
    for workers in (1, 2):
        say(f"hil campaign --workers {workers}")
        rows.append({"how": f"hil campaign --workers {workers}", **timed_campaign(
            path, folder / f"ray{workers}", workers
        )})  # fmt: skip
    for row in rows:
        row["runs_per_min"] = 60.0 * row["runs"] / row["wall_s"]
        row["vs_loop"] = row["runs_per_min"] / rows[0]["runs_per_min"]
    say("Ray task overhead")
    overhead = ray_overhead()
    per_run = min(r["per_run_s"] for r in rows[1:])
    slots = args.machines * args.cores
    cluster = {
        "machines": args.machines,
        "cores": args.cores,
        "per_run_s": per_run,
        "runs_per_min": 60.0 * slots / (per_run + overhead["task_round_trip_s"]),
        "dispatch_limit_runs_per_min": 60.0 / overhead["task_batched_s"],
    }
    if args.profile:
        Path(args.profile).mkdir(parents=True, exist_ok=True)
        job = jobs_of(campaign, folder / "profile", "sim")[0]
        cProfile.runctx(
            "execute(job)", globals(), {"execute": execute, "job": job},
            str(Path(args.profile) / "campaign_run.prof"),
        )  # fmt: skip
    emit(args, {"rows": rows, "ray": overhead, "cluster": cluster}, render)


def render(result: dict[str, Any]) -> str:
    columns = [
        ("how", "how"),
        ("runs", "runs"),
        ("wall_s", "wall [s]"),
        ("per_run_s", "per run [s]"),
        ("runs_per_min", "runs/min"),
        ("vs_loop", "x loop"),
    ]
    ray = result["ray"]
    c = result["cluster"]
    return "\n".join([
        table(result["rows"], columns),
        "",
        f"Ray: local start {ray['start_s']:.1f} s; empty task {ray['task_round_trip_s'] * 1e3:.2f}"
        f" ms one at a time, {ray['task_batched_s'] * 1e3:.2f} ms each in a batch",
        f"on paper, {c['machines']} machines x {c['cores']} cores at {c['per_run_s']:.2f} s per "
        f"run: {c['runs_per_min']:.0f} runs/min (the driver dispatches at most "
        f"{c['dispatch_limit_runs_per_min']:.0f} tasks/min)",
    ])  # fmt: skip


if __name__ == "__main__":
    main()
