"""The paper's five runs (and their noiseless twins) through ``hil sim``, judged from the MCAP
each run wrote; prints the README's table (markdown) and, with ``--json``, the raw figures.

    python bench/paper_runs.py [--json] [--seed N]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import tempfile
import time
from pathlib import Path

from nodes.report import mission_figures
from runtime import cli
from runtime import config as config_mod

RUNS = (
    ("positioning", "Fig. 4-8, Vc = 0", "converges to the target"),
    (
        "positioning_current",
        "Fig. 4-8, Vc = 0.5 m/s at pi/4",
        "converges to the target, psi -> phi_c + pi, u_r -> Vc, V^c -> Vc",
    ),
    (
        "waypoints",
        "Fig. 9-14, U_d = 0.5 m/s, Vc = 0",
        "every ball visited, converges to the last point",
    ),
    (
        "waypoints_current",
        "Fig. 9-14, U_d = 0.5 m/s, Vc = 0.2 m/s at pi/4",
        "every ball visited, converges to the last point",
    ),
    (
        "waypoints_fast",
        "Fig. 9-14, U_d = 1.0 m/s, Vc = 0.2 m/s at pi/4",
        "every ball visited, converges to the last point",
    ),
)


def figures(name: str, folder: Path, seed: int | None) -> dict:
    """Run one shipped scenario with ``hil sim`` and read its figures back from the MCAP."""
    path = folder / f"{name}.mcap"
    argv = ["--log-level", "WARNING", "sim", name, "--record", str(path), "--quiet"]
    if seed is not None:
        argv += ["--seed", str(seed)]
    started = time.perf_counter()
    with contextlib.redirect_stdout(sys.stderr):
        code = cli.main(argv)
    wall = time.perf_counter() - started
    stack = config_mod.load(cli.find_config(name))
    return {"name": name, "exit": code, "wall_s": wall, **mission_figures(stack.config, path)}


def _fmt(value: float | None, digits: int = 2) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def row(f: dict, noise: str, paper: str) -> str:
    """One markdown table row of a run's figures."""
    balls = f"{f['balls_reached']}/{f['balls_total']}" if f["balls_total"] else "-"
    return (
        f"| {f['name'].removesuffix('_noiseless')} | {noise} | {balls} | "
        f"{_fmt(f['final_distance'], 3)} | {_fmt(f['mean_distance_last100'], 3)} | "
        f"{_fmt(f['heading_error_deg'])} | {_fmt(f['u_r_final'], 3)} | "
        f"{_fmt(f.get('V_c_hat_final'), 3)} | {_fmt(f.get('saturation_time_s'), 1)} | {paper} |"
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    parser.add_argument("--seed", type=int, help="override every scenario's seed")
    args = parser.parse_args()
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, _, _ in RUNS:
            for suffix in ("_noiseless", ""):
                results.append(figures(name + suffix, Path(tmp), args.seed))
                print(f"ran {name + suffix} in {results[-1]['wall_s']:.1f} s", file=sys.stderr)
    if args.json:
        print(json.dumps(results, indent=1))
        return 0
    print(
        "| run | noise | balls in order | final distance [m] | mean distance, last 100 s [m] "
        "| psi - (phi_c + pi) [deg] | u_r [m/s] | V^c [m/s] | saturated [s] | the paper |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    papers = {name: f"{figure}: {claim}" for name, figure, claim in RUNS}
    for f in results:
        noiseless = f["name"].endswith("_noiseless")
        paper = "(noiseless twin)" if noiseless else papers[f["name"]]
        print(row(f, "none" if noiseless else "5 % uniform", paper))
    return 0 if all(f["exit"] == 0 for f in results) else 1


if __name__ == "__main__":
    sys.exit(main())
