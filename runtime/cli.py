"""The ``hil`` command: ``sim``, ``up``, ``node``, ``record``, ``check``, ``replay``, ``topics``,
``echo``, ``recover``.

``main()`` parses; each ``cmd_*`` function does the work and returns the exit code.
"""

from __future__ import annotations

import argparse
import faulthandler
import json
import logging
import math
import os
import signal
import sys
import tempfile
import time
import traceback
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

import yaml

from runtime import config as config_mod
from runtime import lifeline
from runtime.config import ConfigError, Stack
from runtime.errors import explain, require_mcap
from runtime.executors import EXIT_CONFIG, EXIT_INTERRUPTED, EXIT_RUNTIME, RunResult
from runtime.progress import ProgressLine
from runtime.scenarios import DEFAULT_SCENARIOS, find_config

if TYPE_CHECKING:
    import zenoh

COMMAND_GROUP = "auv_hil.commands"
"""Entry points that add subcommands: each is called with the subparsers to register on
(``hil campaign`` from runtime/campaign/command.py, the bridge's tools from nodes/bridge/)."""

STACKS_SIGNAL = signal.SIGUSR1
"""``kill -USR1 PID`` makes any ``hil`` process (``hil up``, a node, the recorder) print every
thread's stack on its stderr (a node's: its log) and go on: where a hung one waits."""


PROCESS_COMMANDS = ("node", "record")
"""The commands ``hil up`` starts its processes with. They read no plug-ins: each process
would import every plug-in again (0.1 s of CPU apiece here) and log a broken one's line again,
which ``hil up`` has already said once."""

TOOL_CONNECT_TIMEOUT_S = 3.0
"""How long the tools (topics, echo, fault, arm, estop) wait for a router [s], unless
``HIL_CONNECT_TIMEOUT`` says otherwise: a person is waiting, and a local router answers in ms."""

log = logging.getLogger("hil")


class HilParser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line (and exit 2), for every subcommand."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_CONFIG, f"{self.prog}: {message} (see {self.prog} --help)\n")


def _number(kind: type, low: float, high: float, what: str, low_open: bool = False):
    """An argparse type: a ``kind`` number in [low, high] (or (low, high] when ``low_open``)."""

    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if not math.isfinite(value) or value < low or value > high or (low_open and value == low):
            raise argparse.ArgumentTypeError(f"expected {what}, got {text}")
        return value

    parse.__name__ = what
    return parse


positive = _number(float, 0.0, math.inf, "a positive number", low_open=True)
"""argparse type: a finite number > 0 (durations, timeouts, periods [s])."""
non_negative = _number(float, 0.0, math.inf, "a number >= 0")
"""argparse type: a finite number >= 0 (run times [s], speed factors)."""
positive_int = _number(int, 1, math.inf, "a whole number >= 1")
"""argparse type: an integer >= 1 (counts, divisors)."""
non_negative_int = _number(int, 0, math.inf, "a whole number >= 0")
"""argparse type: an integer >= 0 (seeds, epochs [ns])."""
port = _number(int, 0, 65535, "a port number 0..65535")
"""argparse type: a TCP port (0: any free one)."""
probability = _number(float, 0.0, 1.0, "a probability in [0, 1]")
"""argparse type: a probability."""


def _csv(value: str | None) -> list[str] | None:
    """A comma-separated option (``--connect a,b``) as its list; None when not given."""
    return value.split(",") if value else None


def parse_sets(items: list[str]) -> dict[str, Any]:
    """``--set a.b=value`` pairs, values parsed as YAML scalars."""
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ConfigError(f"--set {item!r}: expected KEY=VALUE")
        out[key] = yaml.safe_load(value)
    return out


def load_stack(args: argparse.Namespace, identity: str | None = None) -> Stack:
    """The stack named by ``args.config`` with ``--seed``, ``--set`` and clock overrides;
    ``identity`` is who this process logs in as when the stack has ``zenoh.credentials``."""
    overrides = parse_sets(getattr(args, "set", None) or [])
    if identity is not None:
        overrides["zenoh.identity"] = identity
    if getattr(args, "seed", None) is not None:
        overrides["seed"] = args.seed
    if getattr(args, "clock", None):
        overrides["clock.mode"] = args.clock
    if getattr(args, "listen", None):
        overrides["zenoh.listen"] = _csv(args.listen)
    if getattr(args, "split_size", None):
        overrides["record.split.size"] = args.split_size
    if getattr(args, "split_duration", None):
        overrides["record.split.duration"] = args.split_duration
    stack = config_mod.load(find_config(args.config), overrides)
    for warning in stack.warnings:
        log.warning("config: %s", warning)
    return stack


def write_resolved(stack: Stack, folder: Path) -> Path:
    """The resolved stack as a file the node processes load (schema paths made absolute)."""
    resolved = json.loads(json.dumps(stack.config))
    resolved["schemas"] = [str(p) for p in stack.schema_dirs()]
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "stack.yaml"
    path.write_text(json.dumps(resolved, indent=1))
    return path


def record_path(stack: Stack, args: argparse.Namespace) -> Path | None:
    """Where the run is recorded: ``--record``, else runs/<name>-<timestamp>.mcap, or nowhere."""
    if getattr(args, "no_record", False) or not stack.config["record"]["enabled"]:
        return None
    if getattr(args, "record", None):
        return Path(args.record)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    return Path(stack.config["record"]["dir"]) / f"{stack.name}-{stamp}.mcap"


def report(result: RunResult, stack: Stack, path: Path | None, summaries: bool = True) -> None:
    """Print how the run ended, and (``summaries``) what each node type has to say about the
    recording."""
    print(f"{stack.name}: {result.reason} (t = {result.t_end:.2f} s, exit {result.code})")
    recorder = result.details.get("recorder")
    failure = (recorder or {}).get("failure")
    files = [Path(f) for f in (recorder or {}).get("files", [])]
    if files:  # a split run: the set reads as one run through a glob
        path = files[0].with_name(f"{path.stem}-*{path.suffix}") if path is not None else None
    if failure:
        print(recording_stopped(failure, files[-1] if files else path))
    if path is not None and files:
        if not failure:
            print(f"recorded {recorder.get('messages')} messages to {len(files)} files: {path}")
        if summaries:
            _summaries(stack, path)
    elif path is not None and path.exists():
        gaps = recorder.get("seq_gaps", {}) if recorder else {}
        count = recorder.get("messages") if recorder else result.messages
        if not failure:
            print(f"recorded {count} messages to {path}" + (f"; seq gaps {gaps}" if gaps else ""))
        if summaries:
            _summaries(stack, path)
    for name, tail in result.details.get("logs", {}).items():
        print(f"--- last lines of {name}'s log ---\n{tail}", file=sys.stderr)


def _summaries(stack: Stack, path: Path) -> None:
    """What each node type has to say about the recorded run, and the spec it is held to."""
    for cls in {type(node) for node in stack.nodes.values()}:
        for line in cls.summarize(stack.config, path):
            print(line)
    from runtime.check import spec_for

    spec, why = spec_for(stack.config)
    print(f"spec (hil check): {spec} ({why})")


def recording_stopped(failure: dict, path: Path | None) -> str:
    """The end-of-run line of a recording that stopped: when, why, and what the file kept."""
    name = path.name if path is not None else "the run file"
    if failure.get("closed"):
        state = "closed and indexed"
    elif path is not None and path.exists():
        state = f"cut short: `hil recover {path}` reads them all"
    else:
        state = "the file is gone"
    until = failure.get("t_kept")
    until_text = f", up to t = {until:.1f} s" if until is not None and failure["kept"] else ""
    return (
        f"recording stopped at t = {failure.get('t', 0):.1f} s: {failure['reason']} "
        f"({failure['kept']:,} messages kept in {name}{until_text}, {state})"
    )


def cmd_sim(args: argparse.Namespace) -> int:
    return simulate(args).code


def simulate(args: argparse.Namespace, summaries: bool = True) -> RunResult:
    """``hil sim``: load, run in this process, record, report (with what each node type says
    of the recording when ``summaries``). ``details["timing"]`` says where the wall time went:
    loading the stack and opening the recorder, the executor's own phases, and the recorder's
    share of them [s]."""
    from runtime.codec import Registry
    from runtime.executors import inprocess
    from runtime.mcap_log import RunLog, SplitLog, WriterProcess, open_log
    from runtime.recorder import run_metadata

    begin = time.perf_counter()
    args.clock = "inprocess"
    stack = load_stack(args)
    duration = args.duration or stack.config["clock"].get("duration")
    if duration is None:
        raise ConfigError("clock.duration: hil sim needs a duration (config or --duration)")
    path = record_path(stack, args)
    epoch = (
        args.epoch_ns
        if args.epoch_ns is not None
        else stack.config["clock"].get("epoch_ns", time.time_ns())
    )
    recorder: RunLog | None = None
    if path is not None:
        chunk, flush = stack.config["record"]["chunk_size"], stack.config["record"]["flush_period"]
        if args.writer == "inline" or stack.config["record"]["split"]:  # one that splits
            registry = Registry(stack.schema_dirs())
            recorder = open_log(path, registry, stack.vehicle, stack.config["record"])
        else:
            recorder = WriterProcess(path, stack.schema_dirs(), stack.vehicle, chunk, flush)
        info = {"mode": "inprocess", "warp": 0, "epoch_ns": epoch}
        for name, values in run_metadata(stack, info).items():
            recorder.metadata(name, values)

    line = ProgressLine(duration)

    def progress(t: float) -> None:
        if not args.quiet:
            line.update(t, f"t = {t:8.1f} / {duration:g} s")

    # a terminal's line every 10 s of run time; a log's at each tenth of the run
    every = inprocess.PROGRESS_EVERY_S if line.tty else duration / line.pace.steps
    loaded = time.perf_counter()
    try:
        result = inprocess.run(stack, duration, recorder, epoch, progress, every)
    finally:
        closing = time.perf_counter()
        if recorder is not None:
            recorder.finish()
    result.details["timing"] = {
        "load_s": loaded - begin,
        **result.details.get("timing", {}),
        "finish_s": time.perf_counter() - closing,
        "recorder_s": recorder.busy_s if recorder is not None else None,
    }
    if not args.quiet:
        line.close(result.t_end, f"t = {result.t_end:8.1f} / {duration:g} s")
    if isinstance(recorder, SplitLog):
        result.details["recorder"] = {
            "files": [str(p) for p in recorder.paths],
            "messages": recorder.count,
        }
    report(result, stack, path, summaries)
    return result


def foxglove_hook(stack: Stack, port: int):
    """A session hook that serves every topic of ``stack`` to Foxglove on ``port``."""
    from runtime.codec import Registry
    from runtime.foxglove_bridge import FoxgloveBridge, stack_schemas
    from runtime.recorder import topic_types

    bridge = FoxgloveBridge(stack_schemas(topic_types(stack), Registry(stack.schema_dirs())), port)
    print(f"Foxglove: open ws://127.0.0.1:{bridge.port}", file=sys.stderr, flush=True)

    def attach(session, vehicle: str) -> FoxgloveBridge:
        bridge.attach(session, vehicle)
        return bridge

    return attach


def cmd_up(args: argparse.Namespace) -> int:
    from runtime.orchestrator import Orchestrator, UpOptions

    stack = load_stack(args)
    if args.processes == config_mod.PER_NODE:
        config_mod.per_node(stack)
    duration = args.duration or stack.config["clock"].get("duration")
    path = record_path(stack, args) if not args.connect or args.record else None
    logs = (
        Path(str(path) + ".logs") if path else Path(tempfile.mkdtemp(prefix=f"hil-{stack.name}-"))
    )
    options = UpOptions(
        clock=stack.config["clock"]["mode"],
        duration=duration,
        record=path,
        only=_csv(args.only),
        connect=_csv(args.connect),
        listen=_csv(args.listen),
        epoch_ns=args.epoch_ns,
        status_period=args.status_period,
        log_dir=logs,
    )
    if args.foxglove is not None:
        options.session_hooks.append(foxglove_hook(stack, args.foxglove))
    orchestrator = Orchestrator(stack, options)
    stack_file = write_resolved(stack, logs)
    signal.signal(signal.SIGINT, lambda *_: orchestrator.interrupted.set())
    signal.signal(signal.SIGTERM, lambda *_: orchestrator.interrupted.set())
    try:
        result = orchestrator.run(stack_file)
    except Exception:
        drop_if_unstarted(logs, stack_file)
        raise
    report(result, stack, path)
    return result.code


def drop_if_unstarted(logs: Path, stack_file: Path) -> None:
    """Remove a run's log folder that holds nothing but the resolved stack: the run failed
    before any process started (a busy port, no router to join), so there is nothing to keep."""
    if logs.is_dir() and [p.name for p in logs.iterdir()] == [stack_file.name]:
        stack_file.unlink()
        logs.rmdir()


def cmd_node(args: argparse.Namespace) -> int:
    lifeline.bind()
    from runtime.executors.dispatch import run_process

    if (args.name is None) == (args.process is None):
        raise ConfigError("hil node: give a node name or --process NAME (one of the two)")
    stack = load_stack(args, identity=args.process or args.name)
    if args.process is not None:
        if args.process not in stack.processes():
            raise ConfigError(
                f"--process: no process {args.process!r} in {stack.name} "
                f"(have {sorted(stack.processes())})"
            )
        name, nodes = args.process, stack.processes()[args.process]
    elif args.name not in stack.nodes:
        raise ConfigError(f"hil node: no node {args.name!r} in {stack.name} "
                          f"(have: {sorted(stack.nodes)})")  # fmt: skip
    else:
        name, nodes = args.name, [args.name]
    return run_process(stack, name, nodes, _csv(args.connect))


def cmd_record(args: argparse.Namespace) -> int:
    lifeline.bind()
    from runtime.recorder import RECORDER, run_recorder

    stack = load_stack(args, identity=RECORDER)
    return run_recorder(stack, Path(args.out), _csv(args.connect))


def cmd_check(args: argparse.Namespace) -> int:
    from runtime.check import run_cli
    from runtime.mcap_log import run_files

    for one in run_files(args.run):
        require_mcap(one)
    return run_cli(Path(args.run), args.spec, args.plots, args.json)


def cmd_acl(args: argparse.Namespace) -> int:
    """Print the access-control policy a run of the stack would use (runtime/acl.py)."""
    from runtime import acl, transport

    stack = load_stack(args)
    if args.connect:  # a satellite's router: its own endpoints default as hil up's do
        connect = _csv(args.connect)
        listen = _csv(args.listen) or [transport.free_local_endpoint()]
        policy, warnings = acl.for_satellite(stack, connect, listen)
        where = f"a satellite's router (linked to {args.connect}, listening on {','.join(listen)})"
    else:
        policy, warnings = acl.for_run(stack)
        where = "the router"
    for warning in warnings:
        print(f"warning: {warning}", file=sys.stderr)
    if policy is None:
        policy = stack.config["zenoh"]["router"].get("access_control")
        if policy is None:
            if stack.config["zenoh"].get("credentials"):
                print(f"{stack.name}: {where} enforces no access control (see the warning)")
            else:
                print(
                    f"{stack.name}: no zenoh.credentials: sessions do not log in, no access control"
                )
            return 0
        print(f"{stack.name}: {where}: the hand-written zenoh.router.access_control")
    else:
        print(f"{stack.name}: {where}: generated from the graph (every topic has one owner)")
    print(json.dumps(policy, indent=1) if args.json else acl.describe(policy))
    return 0


def cmd_recover(args: argparse.Namespace) -> int:
    from runtime.recover import run_cli

    return run_cli(Path(args.run), Path(args.out) if args.out else None)


def cmd_replay(args: argparse.Namespace) -> int:
    from runtime.replay import ReplayOptions, run

    def names(value: str | None) -> list[str]:
        return [n for n in (value or "").split(",") if n]

    from runtime.mcap_log import run_files

    for one in run_files(args.run):
        require_mcap(one)
    options = ReplayOptions(
        rate=args.rate,
        topics=args.topics or None,
        exclude=args.exclude or [],
        start=args.start,
        end=args.end,
        loop=args.loop,
        connect=names(args.connect) or None,
        listen=names(args.listen) or None,
        serve_clock=not args.no_clock,
        wait_for=names(args.wait_for),
        discover=args.discover,
        lead=args.lead,
        foxglove=args.foxglove,
        progress=sys.stderr.isatty() and not args.quiet,
        sets=parse_sets(args.set or []),
    )
    return run(Path(args.run), options)


def tool_client(
    section: dict, connect: str | None, wait: float = TOOL_CONNECT_TIMEOUT_S
) -> zenoh.Session:
    """A tool's client session on the stack's router (or ``--connect``), giving up after
    ``wait`` [s] (or ``HIL_CONNECT_TIMEOUT``) with one line saying where it looked."""
    from runtime import transport

    timeout = transport.connect_timeout(wait)
    return transport.client(section, _csv(connect), timeout=timeout)


def _tool_session(args: argparse.Namespace):
    from runtime import transport

    section = {"listen": ["tcp/127.0.0.1:7447"]}
    if args.config:
        section = load_stack(args).config["zenoh"]
    return tool_client(transport.as_tool(section), args.connect)


def cmd_topics(args: argparse.Namespace) -> int:
    from runtime import keys

    seen: dict[str, list] = {}

    def on_sample(sample) -> None:
        key = str(sample.key_expr)
        entry = seen.setdefault(key, [0, None])
        entry[0] += 1
        try:
            entry[1] = json.loads(sample.payload.to_bytes()).get("stamp")
        except (ValueError, AttributeError):
            pass

    with _tool_session(args) as session:
        sub = session.declare_subscriber(keys.all_vehicles(), on_sample)
        time.sleep(args.duration)
        del sub
    if not seen:
        print(f"no data under {keys.all_vehicles()} within {args.duration:g} s", file=sys.stderr)
        return 1
    print(f"{'key':<40} {'rate [Hz]':>10}  last stamp")
    for key in sorted(seen):
        count, stamp = seen[key]
        last = f"{stamp['sec']}.{stamp['nsec']:09d}" if isinstance(stamp, dict) else "-"
        print(f"{key:<40} {count / args.duration:>10.2f}  {last}")
    return 0


def cmd_echo(args: argparse.Namespace) -> int:
    import queue

    from runtime import keys

    key = args.key if args.key.startswith(keys.ROOT + "/") else keys.data(args.vehicle, args.key)
    samples: queue.Queue = queue.Queue()  # read with a timeout: Orchestrator.requests
    with _tool_session(args) as session:
        sub = session.declare_subscriber(
            key, lambda s: samples.put((str(s.key_expr), s.payload.to_bytes()))
        )
        shown = 0
        deadline = time.monotonic() + args.timeout if args.timeout else None
        try:
            while args.count is None or shown < args.count:
                remaining = None if deadline is None else deadline - time.monotonic()
                if remaining is not None and remaining <= 0:
                    break
                try:
                    got, data = samples.get(timeout=remaining)
                except queue.Empty:
                    break
                try:
                    body = json.dumps(json.loads(data), indent=2)
                except ValueError:
                    body = repr(data[:200])
                print(f"--- {got}\n{body}", flush=True)
                shown += 1
        except KeyboardInterrupt:
            pass
        del sub
    return 0 if shown else 1


FAULT_TYPES = ("off", "stuck", "garbage", "wrong", "slow", "delayed", "intermittent")
"""The fault types of ``hil fault`` (PX4's failure-injection set; see nodes/faults.py)."""


def cmd_fault(args: argparse.Namespace) -> int:
    """Ask the running orchestrator to inject a fault into node ``args.node``."""
    from runtime import keys

    fault: dict[str, Any] = {"type": args.type, "target": args.target}
    for name in ("start", "duration", "offset", "scale", "divisor", "latency", "jitter", "p"):
        if getattr(args, name) is not None:
            fault[name] = getattr(args, name)
    if args.garbage:
        fault["garbage"] = args.garbage
    vehicle = args.vehicle
    if args.config:
        vehicle = load_stack(args).vehicle
    request = json.dumps({"node": args.node, "fault": fault})
    with _tool_session(args) as session:
        for reply in session.get(keys.fault_request(vehicle), payload=request, timeout=5.0):
            if reply.ok is None:
                continue
            answer = json.loads(reply.ok.payload.to_bytes())
            print(("accepted: " if answer["ok"] else "refused: ") + answer["reason"])
            return 0 if answer["ok"] else 1
    print(f"no orchestrator answered on {keys.fault_request(vehicle)}", file=sys.stderr)
    return 1


def tool_login_arg(p: argparse.ArgumentParser) -> None:
    """``--set`` for a tool: e.g. zenoh.identity=NAME (default operator, with credentials)."""
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="override a stack key, e.g. zenoh.identity=NAME (default login: operator)",
    )


def split_args(p: argparse.ArgumentParser) -> None:
    """``--split-size`` and ``--split-duration``: ``record.split`` from the command line."""
    p.add_argument(
        "--split-size", metavar="SIZE", help="start a new file at this size (512MB, 2GiB)"
    )
    p.add_argument(
        "--split-duration", type=positive, metavar="S", help="start a new file every S s"
    )


def foxglove_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--foxglove",
        nargs="?",
        type=port,
        const=8765,
        metavar="PORT",
        help="serve the Foxglove WebSocket protocol on 127.0.0.1 (default port 8765)",
    )


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The ``hil`` parser for ``argv`` (default ``sys.argv[1:]``): the built-in commands, and
    the plug-ins' unless ``argv`` is one of ``PROCESS_COMMANDS``."""
    parser = HilParser(
        prog="hil",
        description="Run, record, check and replay an AUV hardware-in-the-loop stack.",
        epilog="Quick start: `hil up` runs the paper's way-point mission with current.",
    )
    parser.add_argument("--log-level", default="INFO", help="logging level (default INFO)")
    parser.add_argument(
        "--debug", action="store_true", help="print the traceback of a failure (or HIL_DEBUG=1)"
    )
    sub = parser.add_subparsers(dest="command", required=True)

    def stack_args(p: argparse.ArgumentParser, optional: bool = True) -> None:
        if optional:
            p.add_argument(
                "config",
                nargs="?",
                help=f"stack YAML or shipped config name (default: {DEFAULT_SCENARIOS[0]})",
            )
        p.add_argument("--seed", type=non_negative_int, help="override the stack seed")
        p.add_argument(
            "--set",
            action="append",
            metavar="KEY=VALUE",
            help="override a config key, e.g. nodes.controller.rate=25",
        )

    def run_args(p: argparse.ArgumentParser) -> None:
        p.add_argument("--duration", type=positive, help="run time limit [s]")
        p.add_argument(
            "--record", metavar="PATH", help="MCAP output (default runs/<name>-<time>.mcap)"
        )
        p.add_argument("--no-record", action="store_true", help="do not record")
        split_args(p)
        p.add_argument(
            "--epoch-ns", type=non_negative_int, help="time of t = 0 in the log [ns] (default: now)"
        )

    p = sub.add_parser("sim", help="run every node in this process (deterministic, no Zenoh)")
    stack_args(p)
    run_args(p)
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.add_argument(
        "--writer",
        choices=["process", "inline"],
        default="process",
        help="write the MCAP in a child process, on another core (default), or in this one "
        "(where every core runs a simulation of its own, as in a campaign)",
    )
    p.set_defaults(func=cmd_sim)

    p = sub.add_parser("up", help="run the stack as processes over Zenoh (its processes: groups)")
    stack_args(p)
    run_args(p)
    p.add_argument("--clock", help="lockstep | realtime | warp=N (default: the config's)")
    p.add_argument("--only", metavar="NAMES", help="start only these nodes (comma separated)")
    p.add_argument(
        "--processes",
        choices=["config", config_mod.PER_NODE],
        default="config",
        help="where the nodes run: the stack's processes: groups (default) or one per node",
    )
    p.add_argument(
        "--connect",
        metavar="ENDPOINTS",
        help="join another machine's run instead of owning router and clock (a satellite: "
        "own local router linked to that one; records only with --record)",
    )
    p.add_argument(
        "--listen",
        metavar="ENDPOINTS",
        help="router endpoints (default zenoh.listen; a satellite's: a free loopback port)",
    )
    p.add_argument("--status-period", type=positive, default=1.0, help="status refresh [s]")
    foxglove_arg(p)
    p.set_defaults(func=cmd_up)

    p = sub.add_parser("node", help="run one node of a stack by hand")
    p.add_argument("name", nargs="?", help="node name in the stack")
    p.add_argument("--process", help="host this process of the stack's processes: instead")
    p.add_argument("--config", required=True, help="stack YAML or shipped config name")
    stack_args(p, optional=False)
    p.add_argument(
        "--connect", metavar="ENDPOINTS", help="router endpoints (default: the config's)"
    )
    p.set_defaults(func=cmd_node)

    p = sub.add_parser("record", help="record a running stack to MCAP")
    p.add_argument("config", help="stack YAML or shipped config name")
    p.add_argument("--out", required=True, help="MCAP output path")
    split_args(p)
    p.add_argument(
        "--connect", metavar="ENDPOINTS", help="router endpoints (default: the config's)"
    )
    p.set_defaults(func=cmd_record)

    p = sub.add_parser("check", help="figures of a recorded run held against a spec")
    p.add_argument("run", help="the run's MCAP file")
    p.add_argument("--spec", help="spec YAML (default: configs/specs/<run name>.yaml)")
    p.add_argument("--plots", metavar="DIR", help="also write PNG figures to DIR")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=cmd_check)

    p = sub.add_parser("acl", help="print the access-control policy a run would use")
    stack_args(p)
    p.add_argument("--json", action="store_true", help="the policy as Zenoh reads it")
    p.add_argument(
        "--connect",
        metavar="ENDPOINTS",
        help="print the policy of a satellite's router linked to these (hil up --connect)",
    )
    p.add_argument(
        "--listen",
        metavar="ENDPOINTS",
        help="the satellite's own endpoints (default: a loopback tcp one, as hil up)",
    )
    p.set_defaults(func=cmd_acl)

    p = sub.add_parser("recover", help="rewrite a run file cut short into a complete one")
    p.add_argument("run", help="the run's MCAP file (left as it is)")
    p.add_argument("-o", "--out", help="output path (default: RUN.recovered.mcap beside it)")
    p.set_defaults(func=cmd_recover)

    p = sub.add_parser("replay", help="republish a recorded run onto Zenoh")
    p.add_argument("run", help="the run's MCAP file")
    p.add_argument(
        "--rate",
        type=non_negative,
        default=1.0,
        help="speed factor (default 1; 0 = as fast as possible)",
    )
    p.add_argument("--topics", nargs="+", metavar="TOPIC", help="replay only these topics")
    p.add_argument("--exclude", nargs="+", metavar="TOPIC", help="never replay these topics")
    p.add_argument("--start", type=non_negative, help="from this run time [s]")
    p.add_argument("--end", type=non_negative, help="up to this run time [s]")
    p.add_argument("--loop", action="store_true", help="start over at the end")
    p.add_argument("--connect", metavar="ENDPOINTS", help="join this router instead of being one")
    p.add_argument("--listen", metavar="ENDPOINTS", help="router endpoints (default: recorded)")
    p.add_argument("--no-clock", action="store_true", help="do not serve @clock/info")
    p.add_argument("--wait-for", metavar="NAMES", help="wait for these live nodes before starting")
    p.add_argument(
        "--discover", type=non_negative, default=1.0, help="look for live nodes this long [s]"
    )
    p.add_argument(
        "--lead", type=non_negative, default=0.5, help="publish this far ahead of the clock [s]"
    )
    p.add_argument("--quiet", action="store_true", help="no progress line")
    tool_login_arg(p)
    foxglove_arg(p)
    p.set_defaults(func=cmd_replay)

    for name, helptext in (
        ("topics", "list live keys with rate and last stamp"),
        ("echo", "print messages of a key as JSON"),
    ):
        p = sub.add_parser(name, help=helptext)
        if name == "echo":
            p.add_argument("key", help="a topic (e.g. nav/state) or a full key expression")
            p.add_argument("--vehicle", default="sirene", help="vehicle id for a bare topic")
            p.add_argument("--count", type=positive_int, help="stop after N messages")
            p.add_argument("--timeout", type=positive, help="stop after S seconds")
        else:
            p.add_argument("--duration", type=positive, default=2.0, help="listen this long [s]")
        p.add_argument("--config", help="take endpoints from this stack")
        tool_login_arg(p)
        p.add_argument(
            "--connect", metavar="ENDPOINTS", help="router endpoints (default tcp/127.0.0.1:7447)"
        )
        p.set_defaults(func=cmd_topics if name == "topics" else cmd_echo)
    p = sub.add_parser("fault", help="inject a fault into a running stack (nodes/faults.py)")
    p.add_argument("node", help="node name, e.g. sensors or thrusters")
    p.add_argument("type", choices=FAULT_TYPES, help="fault type")
    p.add_argument(
        "--target", required=True, help="sensor name (position, ...) or thruster left/right/both"
    )
    p.add_argument("--start", type=non_negative, help="run time it begins [s] (default: now)")
    p.add_argument("--duration", type=positive, help="how long [s] (default: to the end)")
    p.add_argument("--offset", type=float, help="wrong: added to the value")
    p.add_argument("--scale", type=float, help="wrong: factor on the value")
    p.add_argument("--divisor", type=positive_int, help="slow: rate divided by this")
    p.add_argument("--latency", type=non_negative, help="delayed: latency [s]")
    p.add_argument(
        "--jitter", type=non_negative, help="delayed: extra random latency up to this [s]"
    )
    p.add_argument("--p", type=probability, help="intermittent: probability a sample is lost")
    p.add_argument("--garbage", choices=("bytes", "types"), help="garbage: what goes out")
    p.add_argument("--vehicle", default="sirene", help="vehicle id (or take it from --config)")
    p.add_argument("--config", help="take endpoints and vehicle from this stack")
    tool_login_arg(p)
    p.add_argument(
        "--connect", metavar="ENDPOINTS", help="router endpoints (default tcp/127.0.0.1:7447)"
    )
    p.set_defaults(func=cmd_fault)

    from runtime.scaffold import add_parser as add_new

    add_new(sub)

    words = [word for word in (sys.argv[1:] if argv is None else argv) if word[:1] != "-"]
    if not words or words[0] not in PROCESS_COMMANDS:
        add_plugins(sub)
    for command in sub.choices.values():
        command.add_argument(
            "--debug", action="store_true", default=argparse.SUPPRESS, help="as hil --debug"
        )
    return parser


def add_plugins(sub: argparse._SubParsersAction) -> None:
    """Register the commands of every installed plug-in (``COMMAND_GROUP`` entry points)."""
    from importlib.metadata import entry_points

    for ep in entry_points(group=COMMAND_GROUP):
        try:
            ep.load()(sub)
        except Exception as error:  # a broken plug-in costs its command, not the others
            print(
                f"hil: plug-in command {ep.name!r} ({ep.value}) did not load: "
                f"{type(error).__name__}: {error}",
                file=sys.stderr,
            )


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """``argv`` (default ``sys.argv[1:]``) parsed by the parser built for it (``build_parser``)."""
    return build_parser(argv).parse_args(argv)


def stacks_on_signal() -> None:
    """Print every thread's stack on stderr at ``STACKS_SIGNAL`` (not where stderr is no file:
    ``main`` called in-process by a caller that captures it)."""
    try:
        faulthandler.register(STACKS_SIGNAL, file=sys.stderr, all_threads=True)
    except (AttributeError, ValueError, OSError):
        pass


def main(argv: list[str] | None = None) -> int:
    """Parse the command line and run the subcommand. The one error boundary: a failure a user
    can meet is one line on stderr and its exit code (README); a bug is one line and exit 3;
    the traceback only with ``--debug`` or ``HIL_DEBUG=1``."""
    args = parse_args(argv)
    debug = args.debug or os.environ.get("HIL_DEBUG", "") not in ("", "0")
    logging.basicConfig(
        level=args.log_level.upper(),
        stream=sys.stderr,
        format="%(asctime)s %(name)s %(levelname)s: %(message)s",
    )
    stacks_on_signal()
    try:
        return args.func(args)
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED
    except Exception as error:  # the boundary: every subcommand's failures end here
        known = explain(error)
        if debug:
            traceback.print_exc()
        if known is None:
            hint = "" if debug else " (a bug: run with --debug for the traceback)"
            known = EXIT_RUNTIME, f"unexpected {type(error).__name__}: {error}{hint}"
        code, message = known
        print(f"hil: {' '.join(message.splitlines())}", file=sys.stderr)
        return code


if __name__ == "__main__":
    sys.exit(main())
