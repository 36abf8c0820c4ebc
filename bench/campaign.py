"""Campaign throughput against doing it by hand, side by side in one invocation: for each
campaign, a serial shell loop of ``hil sim`` + ``hil check`` subprocesses, ``xargs -P N`` of the
same commands, ``hil campaign --workers 1`` and ``--workers N``, in turn, round after round;
then where a run's time goes, in a worker and by hand.

    python bench/campaign.py [--campaigns current_slice,smoke] [--rounds 3] [--workers 2]
                             [--cluster] [--profile DIR] [--json]

Each figure is the median of ``--rounds`` rounds; the order of the four ways turns each round
so that a drift of the machine's load does not favour one. Every way records every run and
judges it; ``hil campaign``'s start (its worker processes) is in its wall time, as a user waits
for it. ``--cluster`` also runs the first campaign on a two-host Ray cluster built on this
machine (two network namespaces joined by a veth pair, one CPU each; needs root) and gives its
runs/min with Ray's start left out (a cluster is started once for many campaigns).
``--profile DIR`` writes a cProfile of one run as a worker runs it (``campaign_run.prof``).
"""

from __future__ import annotations

import cProfile
import csv
import json
import os
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import yaml
from _common import ROOT, emit, median, parser, say, table

from runtime.campaign import spec as spec_mod
from runtime.campaign.command import jobs_of
from runtime.campaign.results import PHASES as RUN_PHASES
from runtime.campaign.run import Job, execute
from runtime.cli import find_config

HIL = [sys.executable, "-m", "runtime.cli"]
PHASES = list(RUN_PHASES.items())
"""The phases of a run in a worker, in order, with their names."""


def campaign_file(folder: Path, name: str) -> Path:
    """The shipped campaign ``name`` with its base made absolute, beside the bench's files."""
    raw = yaml.safe_load((ROOT / "configs" / "campaigns" / f"{name}.yaml").read_text())
    raw["base"] = str(find_config(raw["base"]))
    path = folder / f"{name}.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


def hand_commands(job: Job) -> tuple[list[str], list[str]]:
    """What a user types for one run: ``hil sim`` recording it, then ``hil check`` of it."""
    sim = [*HIL, "sim", *job.argv(), "--quiet"]
    check = [*HIL, "check", str(job.mcap), "--json", "--spec", job.spec]
    return sim, check


def prepared(campaign: spec_mod.Campaign, out: Path) -> list[Job]:
    """The runs of ``campaign`` recording under ``out``, with its spec written there."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "runs").mkdir(exist_ok=True)
    (out / "spec.yaml").write_text(yaml.safe_dump(campaign.check))
    return jobs_of(campaign, out, "sim")


def timed_loop(campaign: spec_mod.Campaign, out: Path) -> dict[str, Any]:
    """The serial loop, each command timed: ``hil sim`` then ``hil check``, run after run."""
    jobs = prepared(campaign, out)
    sims, checks = [], []
    start = time.monotonic()
    for job in jobs:
        sim, check = hand_commands(job)
        t0 = time.monotonic()
        subprocess.run(sim, capture_output=True, check=True, cwd=ROOT)
        t1 = time.monotonic()
        subprocess.run(check, capture_output=True, check=False, cwd=ROOT)
        sims.append(t1 - t0)
        checks.append(time.monotonic() - t1)
    wall = time.monotonic() - start
    return {"runs": len(jobs), "wall_s": wall, "sim_s": median(sims), "check_s": median(checks)}


def timed_xargs(campaign: spec_mod.Campaign, out: Path, workers: int) -> dict[str, Any]:
    """``xargs -P N`` of the same commands, one shell line per run (sim, then check)."""
    jobs = prepared(campaign, out)
    lines = []
    for job in jobs:
        sim, check = hand_commands(job)
        lines.append(f"{shlex.join(sim)} >/dev/null 2>&1; {shlex.join(check)} >/dev/null 2>&1")
    start = time.monotonic()
    subprocess.run(
        ["xargs", "-P", str(workers), "-d", "\n", "-n", "1", "sh", "-c"],
        input="\n".join(lines),
        text=True,
        check=False,  # hil check exits 1 for a run that fails a bound: xargs then says 123
        cwd=ROOT,
    )
    wall = time.monotonic() - start
    missing = [job.id for job in jobs if not job.mcap.exists()]
    if missing:
        raise SystemExit(f"xargs: runs not recorded: {missing}")
    return {"runs": len(jobs), "wall_s": wall}


def timed_campaign(path: Path, out: Path, argv: list[str]) -> dict[str, Any]:
    """``hil campaign PATH --out OUT ARGV`` as a subprocess: wall time, and the median of each
    phase of its runs (their rows' ``timing``)."""
    start = time.monotonic()
    done = subprocess.run(
        [*HIL, "campaign", str(path), "--out", str(out), *argv],
        capture_output=True,
        text=True,
        check=False,
        cwd=ROOT,
    )
    wall = time.monotonic() - start
    if done.returncode != 0:
        raise SystemExit(f"hil campaign failed ({done.returncode}): {done.stderr[-2000:]}")
    with open(out / "results.csv") as stream:
        rows = list(csv.DictReader(stream))
    timings = json.loads((out / "timing.json").read_text()).values()
    phases = {key: median(t.get(key, float("nan")) for t in timings) for key, _ in PHASES}
    hosts = sorted({r["host"] for r in rows})
    return {"runs": len(rows), "wall_s": wall, "phases": phases, "hosts": hosts}


def one_round(path: Path, folder: Path, workers: int, turn: int) -> dict[str, dict[str, Any]]:
    """The four ways once each, starting at the ``turn``-th."""
    campaign = spec_mod.load(path, find_config)
    ways = [
        ("shell loop", lambda out: timed_loop(campaign, out)),
        (f"xargs -P {workers}", lambda out: timed_xargs(campaign, out, workers)),
        ("hil campaign --workers 1", lambda out: timed_campaign(path, out, ["--workers", "1"])),
        (f"hil campaign --workers {workers}",
         lambda out: timed_campaign(path, out, ["--workers", str(workers)])),
    ]  # fmt: skip
    turn %= len(ways)
    out: dict[str, dict[str, Any]] = {}
    for i, (name, run) in enumerate(ways[turn:] + ways[:turn]):
        say(f"  {name}")
        out[name] = run(folder / f"{turn}-{i}")
    return out


def measure(name: str, folder: Path, rounds: int, workers: int) -> dict[str, Any]:
    """Every way over ``rounds`` rounds: medians, and the two ratios the issue holds."""
    path = campaign_file(folder, name)
    results: list[dict[str, dict[str, Any]]] = []
    for turn in range(rounds):
        say(f"{name}: round {turn + 1} of {rounds}")
        results.append(one_round(path, folder / f"{name}-r{turn}", workers, turn))
    ways = list(results[0])
    rows = []
    for way in ways:
        walls = [r[way]["wall_s"] for r in results]
        row = {"how": way, "runs": results[0][way]["runs"], "wall_s": median(walls)}
        row["walls"] = walls
        row["runs_per_min"] = 60.0 * row["runs"] / row["wall_s"]
        rows.append(row)
    by = {r["how"]: r for r in rows}
    loop, xargs = by["shell loop"], by[f"xargs -P {workers}"]
    one, many = by["hil campaign --workers 1"], by[f"hil campaign --workers {workers}"]
    ratios = {
        "one_vs_loop": [
            r["shell loop"]["wall_s"] / r["hil campaign --workers 1"]["wall_s"] for r in results
        ],
        "many_vs_xargs": [
            r[f"xargs -P {workers}"]["wall_s"] / r[f"hil campaign --workers {workers}"]["wall_s"]
            for r in results
        ],
    }
    for row in rows:
        row["vs_loop"] = loop["wall_s"] / row["wall_s"]
        row["vs_xargs"] = xargs["wall_s"] / row["wall_s"]
    phases = {
        way: {k: median(r[way]["phases"][k] for r in results) for k, _ in PHASES}
        for way in (one["how"], many["how"])
    }
    by_hand = {
        "sim_s": median(r["shell loop"]["sim_s"] for r in results),
        "check_s": median(r["shell loop"]["check_s"] for r in results),
    }
    return {
        "campaign": name,
        "rows": rows,
        "ratios": {k: {"each": v, "median": median(v)} for k, v in ratios.items()},
        "phases": phases,
        "by_hand": by_hand,
    }


def cluster_runs_per_min(name: str, folder: Path) -> dict[str, Any]:
    """The campaign on a two-host Ray cluster on this machine (one CPU per host)."""
    sys.path.insert(0, str(ROOT / "tests"))
    from netns_kit import make_pair, remove

    folder.mkdir(parents=True, exist_ok=True)
    pid = os.getpid()
    a, b = f"hilba{pid}", f"hilbb{pid}"
    ray = str(Path(sys.executable).with_name("ray"))
    dirs = [tempfile.mkdtemp(prefix="ra"), tempfile.mkdtemp(prefix="rb")]
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0"}
    try:
        pair = make_pair(a, b, f"10.214.{pid % 256}.0")
        address = f"{pair.addr_a}:6379"
        head = ["--head", "--node-ip-address", pair.addr_a, "--port", "6379",
                "--include-dashboard", "false", "--temp-dir", dirs[0]]  # fmt: skip
        worker = ["--address", address, "--node-ip-address", pair.addr_b, "--temp-dir", dirs[1]]
        for ns, args in ((a, head), (b, worker)):
            subprocess.run(["ip", "netns", "exec", ns, ray, "start", "--num-cpus", "1", *args],
                           env=env, capture_output=True, check=True)  # fmt: skip
        path = campaign_file(folder, name)
        out = folder / "cluster"
        start = time.monotonic()
        subprocess.run(
            ["ip", "netns", "exec", a, *HIL, "campaign", str(path), "--out", str(out),
             "--address", address],
            capture_output=True, check=True, cwd=ROOT,
        )  # fmt: skip
        wall = time.monotonic() - start
        with open(out / "results.csv") as stream:
            rows = list(csv.DictReader(stream))
        hosts = sorted({r["host"] for r in rows})
        return {"runs": len(rows), "wall_s": wall, "runs_per_min": 60 * len(rows) / wall,
                "hosts": hosts}  # fmt: skip
    finally:
        for ns in (a, b):
            remove(ns)


def main() -> None:
    p = parser(__doc__)
    p.add_argument("--campaigns", default="current_slice,smoke", help="shipped campaign names")
    p.add_argument("--rounds", type=int, default=3, help="rounds of the four ways (median)")
    p.add_argument(
        "--workers", type=int, default=os.cpu_count() or 2, help="N for -P and --workers"
    )
    p.add_argument("--cluster", action="store_true", help="also on a two-host Ray cluster")
    p.add_argument("--profile", metavar="DIR", help="cProfile one run as a worker runs it")
    args = p.parse_args()
    folder = Path(tempfile.mkdtemp(prefix="bench-campaign-"))
    names = [n for n in args.campaigns.split(",") if n]
    result: dict[str, Any] = {
        "workers": args.workers,
        "campaigns": [measure(n, folder, args.rounds, args.workers) for n in names],
    }
    if args.cluster:
        say("the first campaign on a two-host Ray cluster")
        result["cluster"] = cluster_runs_per_min(names[0], folder / "cluster-run")
    if args.profile:
        Path(args.profile).mkdir(parents=True, exist_ok=True)
        campaign = spec_mod.load(campaign_file(folder, names[0]), find_config)
        job = prepared(campaign, folder / "profile")[0]
        cProfile.runctx(
            "execute(job)", globals(), {"execute": execute, "job": job},
            str(Path(args.profile) / "campaign_run.prof"),
        )  # fmt: skip
    emit(args, result, render)


def render(result: dict[str, Any]) -> str:
    columns = [
        ("how", "how"),
        ("runs", "runs"),
        ("wall_s", "wall [s]"),
        ("runs_per_min", "runs/min"),
        ("vs_loop", "x loop"),
        ("vs_xargs", "x xargs"),
    ]
    out = []
    n = result["workers"]
    for c in result["campaigns"]:
        r = c["ratios"]
        out += [
            f"\n{c['campaign']}: medians of {len(c['rows'][0]['walls'])} rounds",
            table(c["rows"], columns),
            f"--workers 1 / shell loop: {r['one_vs_loop']['median']:.2f}x "
            f"(each: {', '.join(f'{v:.2f}' for v in r['one_vs_loop']['each'])}); "
            f"--workers {n} / xargs -P {n}: {r['many_vs_xargs']['median']:.2f}x "
            f"(each: {', '.join(f'{v:.2f}' for v in r['many_vs_xargs']['each'])})",
            "",
            "where a run's time goes, median per run [s]:",
            table(
                [{"how": way, **phases} for way, phases in c["phases"].items()],
                [("how", "how"), *PHASES],
                3,
            ),
            f"by hand: the hil sim process {c['by_hand']['sim_s']:.3f} s, the hil check "
            f"process {c['by_hand']['check_s']:.3f} s per run (interpreter start and imports "
            "included)",
        ]
    if "cluster" in result:
        c = result["cluster"]
        out.append(
            f"\ntwo-host Ray cluster (1 CPU each, hosts {', '.join(c['hosts'])}): {c['runs']} runs "
            f"in {c['wall_s']:.1f} s, {c['runs_per_min']:.1f} runs/min"
        )
    return "\n".join(out)


if __name__ == "__main__":
    main()
