"""The ``hil campaign`` subcommand: load the campaign, fan its runs out, write the results."""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from runtime.campaign import EXECUTORS
from runtime.executors import EXIT_INTERRUPTED, EXIT_OK, EXIT_RUNTIME

if TYPE_CHECKING:
    from runtime.campaign.run import Job
    from runtime.campaign.spec import Campaign


def jobs_of(campaign: Campaign, out: Path, executor: str, writer: str = "inline") -> list[Job]:
    """One job per run of ``campaign``, recording under ``out`` (``writer``: see ``Job``)."""
    from runtime.campaign.run import Job

    return [
        Job(
            id=run.id,
            base=str(campaign.base),
            overrides=run.overrides(campaign.fixed),
            seed=run.seed,
            epoch_ns=campaign.epoch_ns,
            spec=str(out / "spec.yaml"),
            figures=campaign.figures,
            out=str(out),
            executor=executor,
            writer=writer,
        )
        for run in campaign.runs
    ]


def run_campaign(
    path: Path,
    out: Path | None = None,
    workers: int | None = None,
    address: str | None = None,
    executor: str = "sim",
    resume: bool = False,
) -> int:
    """``hil campaign``: every run recorded and checked; results.csv and report.md in ``out``."""
    import yaml

    from runtime.campaign import spec as spec_mod
    from runtime.campaign.execute import Progress, check_workers, run_all
    from runtime.campaign.results import complete_rows, warm_up, write_csv, write_report
    from runtime.campaign.run import finished_row
    from runtime.scenarios import find_config

    campaign = spec_mod.load(Path(path), find_config)
    cores = os.cpu_count() or 1
    if workers is None:  # one per core
        workers = cores
    check_workers(workers, address)
    out = Path(out or Path("campaigns") / campaign.name).resolve()
    (out / "runs").mkdir(parents=True, exist_ok=True)
    (out / "spec.yaml").write_text(yaml.safe_dump(campaign.check, sort_keys=False))
    shutil.copyfile(campaign.source, out / "campaign.yaml")
    spare = not address and workers < cores  # a core for each run's MCAP writer
    jobs = jobs_of(campaign, out, executor, "process" if spare else "inline")
    rows: dict[str, dict] = {}
    if resume:
        for job in jobs:
            row = finished_row(job)
            if row is not None:
                rows[job.id] = row
    todo = [job for job in jobs if job.id not in rows]
    if resume:
        print(f"resume: {len(rows)} runs already complete, {len(todo)} to run", file=sys.stderr)
    progress = Progress(len(jobs), skipped=len(rows))

    def on_row(row: dict) -> None:
        rows[row["id"]] = row
        progress.count(row)

    events: list[str] = []
    """What happened on the way (a host lost, runs run again), for the report too."""

    def say(text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    def note(text: str) -> None:
        say(text)
        events.append(text)

    finished = True
    plotting = warm_up()
    try:
        if todo:
            finished = run_all(todo, campaign.time_limit, workers, address, on_row, say, note)
    except KeyboardInterrupt:
        finished = False
    finally:
        progress.close()
        table = complete_rows(campaign, rows)
        note = "" if finished else "; interrupted, `--resume` runs the rest"
        write_csv(out / "results.csv", campaign, table)
        timing = {r["id"]: r["timing"] for r in table if r.get("timing")}
        (out / "timing.json").write_text(json.dumps(timing, indent=1))
        plotting.join()
        write_report(out, campaign, table, {j.id: j for j in jobs}, note, events)
    passed = sum(r["result"] == "pass" for r in table)
    errors = sum(r["result"] == "error" for r in table)
    print(
        f"{campaign.name}: {len(table)}/{len(jobs)} runs, {passed} pass, "
        f"{len(table) - passed - errors} fail, {errors} did not finish; "
        f"{out / 'results.csv'}, {out / 'report.md'}"
    )
    if not finished:
        return EXIT_INTERRUPTED
    return EXIT_RUNTIME if errors else EXIT_OK


def cmd_campaign(args: argparse.Namespace) -> int:
    return run_campaign(
        Path(args.spec),
        Path(args.out) if args.out else None,
        args.workers,
        args.address,
        args.executor,
        args.resume,
    )


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``hil campaign`` on the ``hil`` subcommands (an ``auv_hil.commands`` entry
    point: the CLI knows no campaign, a campaign runs ``hil sim`` through the CLI)."""
    p = sub.add_parser("campaign", help="Monte Carlo sweep of a stack on Ray, every run checked")
    p.add_argument("spec", help="campaign YAML (configs/campaigns/...)")
    p.add_argument("--out", help="results folder (default campaigns/<name>)")
    p.add_argument(
        "--workers", type=_positive, help="worker processes on this machine (default: one per "
        "core; 1: the runs one after another in this process)",
    )  # fmt: skip
    p.add_argument("--address", help="run on this Ray cluster instead (head:6379, "
                   "ray://head:10001 or auto); --out must be a folder every host sees")  # fmt: skip
    p.add_argument("--executor", choices=EXECUTORS, default="sim", help="hil sim (default) or "
                   "a lockstep hil up on its own port per run")  # fmt: skip
    p.add_argument("--resume", action="store_true", help="skip runs already complete in --out")
    p.set_defaults(func=cmd_campaign)


def _positive(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value
