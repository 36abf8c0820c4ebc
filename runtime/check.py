"""``hil check``: did this run do what it should? Figures read from the MCAP file, held to a spec.

Per topic: message count, achieved rate against the rate configured in the recorded ``graph``,
period jitter p50/p99/max, the longest gap (silence before the end of the file included),
``seq`` gaps, payloads that fail to decode against the channel's own schema, and the transport
latency ``log_time - publish_time`` p50/p99. Per run: the file's hygiene (summary, chunk and
message indexes, statistics, one clock domain), whether it was cut short, and the figures that
node types add through a ``check_figures(stack, path) -> dict`` classmethod (the AUV supervisor
adds the mission criteria). A spec file bounds any of them; ``hil check`` exits 0 when every
bound holds and 1 with the failing lines otherwise.

Times are seconds and rates hertz in every figure; the file stores integer nanoseconds.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import struct
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Metadata, Schema

from runtime import keys
from runtime.codec import Registry, Reject
from runtime.config import ConfigError, find_spec, read_yaml, shipped_specs
from runtime.errors import UnreadableRun
from runtime.mcap_log import Scanned, run_files, scan
from runtime.node import NS, resolve_type
from runtime.schema import SchemaError

EXIT_PASS = 0
EXIT_FAIL = 1

CLOCK_SKEW_MAX_S = 60.0
"""|log_time - publish_time| above this means two clock domains are mixed in one file [s]."""


@dataclass
class TopicLog:
    """What one channel holds: its type and schema, and per message the three times and seq."""

    topic: str
    type: str
    log_time: list[int] = field(default_factory=list)
    publish_time: list[int] = field(default_factory=list)
    sequence: list[int] = field(default_factory=list)
    failures: dict[str, int] = field(default_factory=dict)
    first_failure: str = ""
    stream: Any = None
    """A sha256 of its messages' stamps, seq and payloads in order (``RunLog.digest``); None
    for the ``stats/*`` topics, wall-clock diagnostics."""


@dataclass
class RunLog:
    """A run file read once from front to back; ``truncated`` says why reading stopped early."""

    path: Path
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    topics: dict[str, TopicLog] = field(default_factory=dict)
    truncated: str | None = None
    hygiene: dict[str, Any] = field(default_factory=dict)

    def digest(self) -> str:
        """A hash of the recorded stream: per data topic its messages' stamps, seq and payload
        bytes in order, the topics in name order. ``stats/*`` and the file's own headers are
        left out, so equal streams give equal digests whoever recorded them, in one file or
        split."""
        total = hashlib.sha256()
        for topic in sorted(self.topics):
            log = self.topics[topic]
            if log.stream is not None and log.sequence:
                total.update(topic.encode() + b"\0" + log.stream.digest())
        return total.hexdigest()

    @property
    def config(self) -> dict:
        """The resolved stack config recorded in the ``config`` metadata (empty if absent)."""
        return json.loads(self.metadata.get("config", {}).get("yaml", "{}"))

    @property
    def graph(self) -> dict:
        """The recorded node graph: name -> {type, rate, inputs, outputs}."""
        return json.loads(self.metadata.get("graph", {}).get("json", "{}"))

    def nominal_rates(self) -> dict[str, float]:
        """Configured rate of every topic [Hz]: the output's own rate, else none (on change)."""
        rates: dict[str, float] = {}
        stats_period = self.config.get("clock", {}).get("stats_period", 1.0)
        for name, node in self.graph.items():
            for topic, port in node.get("outputs", {}).items():
                if port.get("rate"):
                    rates[topic] = float(port["rate"])
            rates[f"stats/{name}"] = 1.0 / stats_period
        return rates


class _Validator:
    """Decodes payloads against the schema each channel carries in the file itself."""

    def __init__(self) -> None:
        self.registry = Registry()
        self.registry.types.clear()
        self.broken: dict[str, str] = {}

    def add(self, schema: Schema) -> None:
        if schema.encoding != "jsonschema":
            self.broken[schema.name] = f"schema encoding {schema.encoding!r}"
            return
        try:
            self.registry.add(schema.name, json.loads(schema.data), schema.data)
        except (ValueError, SchemaError) as error:
            self.broken[schema.name] = str(error)[:120]

    def check(self, type_name: str, data: bytes) -> Reject | None:
        if not type_name:
            return Reject("no-schema", "channel has no schema")
        if type_name in self.broken:
            return Reject("bad-schema", self.broken[type_name])
        return self.registry.validator(type_name)(data)


def read_run(path: Path, validate: bool = True) -> RunLog:
    """Read every record of ``path`` in file order (every file of a split run in turn, when
    ``path`` is a folder or a glob); a file cut short yields what it holds."""
    run = RunLog(Path(path))
    files = run_files(path)
    hygiene = []
    for one in files:
        before = sum(len(t.log_time) for t in run.topics.values())
        cut = _read_file(run, one, validate)
        run.truncated = run.truncated or cut
        count = sum(len(t.log_time) for t in run.topics.values()) - before
        hygiene.append(_hygiene(one, count, cut))
    run.hygiene = {
        "summary": all(h["summary"] for h in hygiene),
        "chunk_indexes": sum(h["chunk_indexes"] for h in hygiene),
        "message_indexes": all(h["message_indexes"] for h in hygiene),
        "statistics": all(h["statistics"] for h in hygiene),
    }
    if len(files) > 1:
        run.hygiene["files"] = len(files)
    return run


_STREAM_HEAD = struct.Struct("<QQQ")
"""What the digest hashes before a payload: its stamp, seq and length."""

_STATS = keys.stats("")
"""The prefix of the ``stats/*`` topics, which the digest leaves out."""


def _read_file(run: RunLog, path: Path, validate: bool) -> str | None:
    """The records of one file into ``run`` (``scan``: what mcap's stream reader gives, faster);
    why reading stopped early, or None."""
    channels: dict[int, tuple[TopicLog, str]] = {}
    type_of: dict[int, str] = {}
    """Schema id -> its name, the message type."""
    validator = _Validator()
    try:
        for record in scan(path):
            if record.__class__ is Scanned:
                channel_id, sequence, log_time, publish_time, data = record
                log, type_name = channels[channel_id]
                log.log_time.append(log_time)
                log.publish_time.append(publish_time)
                log.sequence.append(sequence)
                if log.stream is not None:
                    log.stream.update(_STREAM_HEAD.pack(publish_time, sequence, len(data)))
                    log.stream.update(data)
                if validate:
                    reject = validator.check(type_name, data)
                    if reject is not None:
                        log.failures[reject.reason] = log.failures.get(reject.reason, 0) + 1
                        log.first_failure = log.first_failure or reject.detail[:120]
            elif isinstance(record, Channel):
                type_name = type_of.get(record.schema_id, "")
                log = run.topics.setdefault(record.topic, TopicLog(record.topic, type_name))
                if log.stream is None and not record.topic.startswith(_STATS):
                    log.stream = hashlib.sha256()
                channels[record.id] = (log, type_name)
            elif isinstance(record, Schema):
                type_of[record.id] = record.name
                validator.add(record)
            elif isinstance(record, Metadata):
                run.metadata[record.name] = dict(record.metadata)
    except (McapError, EOFError, ValueError, KeyError, OSError, struct.error) as error:
        return f"{type(error).__name__}: {error}"[:160] or "truncated"
    return None


def _hygiene(path: Path, count: int, cut: str | None) -> dict[str, Any]:
    """Summary, chunk and message indexes and statistics of one file (``count`` messages read),
    read through the index."""
    out: dict[str, Any] = {
        "summary": False,
        "chunk_indexes": 0,
        "message_indexes": False,
        "statistics": False,
    }
    if cut:
        return out
    try:
        with open(path, "rb") as stream:
            summary = make_reader(stream).get_summary()
    except (McapError, EOFError, ValueError, OSError, struct.error):
        return out
    if summary is None:
        return out
    out["summary"] = True
    out["chunk_indexes"] = len(summary.chunk_indexes)
    out["message_indexes"] = bool(summary.chunk_indexes) and all(
        c.message_index_offsets for c in summary.chunk_indexes
    )
    stats = summary.statistics
    out["statistics"] = stats is not None and stats.message_count == count
    return out


def _percentile(values: np.ndarray, q: float) -> float | None:
    return float(np.percentile(values, q)) if values.size else None


def topic_figures(
    log: TopicLog, nominal_hz: float | None, t_end_ns: int, basis: str = "log_time"
) -> dict[str, Any]:
    """The figures of one topic; ``t_end_ns`` is the end of the file on the ``basis`` clock.

    Periods, jitter and gaps are measured on ``basis``: ``log_time`` (arrival at the recorder)
    in real time, ``publish_time`` (the stamp) where the log time is only the recorder's view
    of a simulated clock (lockstep, in-process). There, ``log_time - publish_time`` says how
    many ticks the recorder's data lagged its clock subscription, not how long the transport
    took, so it is reported as ``recorder_lag_p99_s`` and the latency figures stay empty.
    """
    n = len(log.log_time)
    recv = np.asarray(log.log_time, dtype=np.int64)
    pub = np.asarray(log.publish_time, dtype=np.int64)
    when = recv if basis == "log_time" else pub
    figures: dict[str, Any] = {
        "type": log.type,
        "count": n,
        "nominal_hz": nominal_hz,
        "rate_hz": None,
        "rate_ratio": None,
        "jitter_p50_s": None,
        "jitter_p99_s": None,
        "jitter_max_s": None,
        "longest_gap_s": None,
        "longest_gap_periods": None,
        "seq_gaps": 0,
        "decode_failures": sum(log.failures.values()),
        "failure_reasons": dict(log.failures),
        "latency_p50_s": None,
        "latency_p99_s": None,
    }
    if log.first_failure:
        figures["first_failure"] = log.first_failure
    if n == 0:
        return figures
    latency = (recv - pub) / NS
    if basis == "log_time":
        figures["latency_p50_s"] = _percentile(latency, 50)
        figures["latency_p99_s"] = _percentile(latency, 99)
    else:  # the log time is the recorder's last tick: its lag, not a transport latency
        figures["recorder_lag_p99_s"] = _percentile(latency, 99)
    seq = np.asarray(log.sequence, dtype=np.int64)
    steps = np.diff(seq)
    figures["seq_gaps"] = int(np.sum(steps[steps > 1] - 1))
    periods = np.diff(np.sort(when)) / NS
    tail = (t_end_ns - int(when.max())) / NS
    figures["longest_gap_s"] = float(max([tail, *periods.tolist()]))
    if n >= 2:
        span = (int(when.max()) - int(when.min())) / NS
        figures["rate_hz"] = (n - 1) / span if span > 0 else None
    if nominal_hz:
        period = 1.0 / nominal_hz
        figures["longest_gap_periods"] = figures["longest_gap_s"] / period
        if figures["rate_hz"] is not None:
            figures["rate_ratio"] = figures["rate_hz"] / nominal_hz
        if periods.size:
            jitter = np.abs(periods - period)
            figures["jitter_p50_s"] = _percentile(jitter, 50)
            figures["jitter_p99_s"] = _percentile(jitter, 99)
            figures["jitter_max_s"] = float(jitter.max())
    return figures


def run_figures(run: RunLog) -> dict[str, Any]:
    """Whole-file figures: size, duration, truncation, hygiene and the clock domain."""
    meta = run.metadata.get("run", {})
    logs = [t for t in run.topics.values() if t.log_time]
    times = [v for t in logs for v in (min(t.log_time), max(t.log_time))]
    pubs = [v for t in logs for v in (min(t.publish_time), max(t.publish_time))]
    epoch = int(meta["epoch_ns"]) if meta.get("epoch_ns", "").isdigit() else None
    failure = None
    with contextlib.suppress(ValueError, TypeError):
        failure = json.loads(run.metadata.get("recording", {}).get("failure", "null"))
    figures: dict[str, Any] = {
        "name": meta.get("name", ""),
        "clock_mode": meta.get("clock_mode", ""),
        "seed": meta.get("seed", ""),
        "epoch_ns": epoch,
        "messages": sum(len(t.log_time) for t in run.topics.values()),
        "digest": run.digest(),
        "topics": len(run.topics),
        "truncated": run.truncated is not None or failure is not None,
        "truncated_reason": run.truncated,
        "truncated_at_s": None,
        "recording_failure": failure,
        "complete": "recording" in run.metadata,
        "duration_s": None,
        "clock_skew_max_s": None,
        "one_clock_domain": None,
        **run.hygiene,
    }
    if times:
        figures["duration_s"] = (max(times) - (epoch if epoch is not None else min(times))) / NS
        if figures["truncated"]:
            figures["truncated_at_s"] = figures["duration_s"]
        skew = max(
            int(np.max(np.abs(np.asarray(t.log_time) - np.asarray(t.publish_time)))) for t in logs
        )
        figures["clock_skew_max_s"] = skew / NS
        lowest = min(times + pubs)
        figures["one_clock_domain"] = skew / NS <= CLOCK_SKEW_MAX_S and (
            epoch is None or lowest >= epoch - NS
        )
    return figures


def plugin_figures(run: RunLog) -> dict[str, dict[str, Any]]:
    """Figures that node types of the recorded graph add, by node name (e.g. the mission)."""
    out: dict[str, dict[str, Any]] = {}
    config = run.config
    for name, node in run.graph.items():
        try:
            cls = resolve_type(node.get("type", name))
        except (LookupError, ImportError):
            continue
        hook = getattr(cls, "check_figures", None)
        if hook is None:
            continue
        figures = hook(config, run.path)
        if figures:
            out[name] = dict(figures)
    return out


SIMULATED_CLOCKS = ("lockstep", "inprocess")


def collect(run: RunLog) -> dict[str, Any]:
    """Every figure of a run: ``run``, ``topics`` (by topic) and one section per plug-in."""
    rates = run.nominal_rates()
    figures = run_figures(run)
    basis = "publish_time" if figures["clock_mode"] in SIMULATED_CLOCKS else "log_time"
    figures["timing"] = basis
    t_end = max((max(getattr(t, basis)) for t in run.topics.values() if t.log_time), default=0)
    topics = {
        topic: topic_figures(log, rates.get(topic), t_end, basis)
        for topic, log in sorted(run.topics.items())
    }
    for topic in sorted(set(rates) - set(topics)):
        topics[topic] = topic_figures(TopicLog(topic, ""), rates[topic], t_end, basis)
    return {"run": figures, "topics": topics, **plugin_figures(run)}


# --- specs ---


def load_spec(path: Path) -> dict:
    """A spec file, with ``extends: other.yaml`` (relative to it) merged underneath."""
    path = Path(path)
    spec = read_yaml(path) or {}
    if not isinstance(spec, dict):
        raise ConfigError(f"{path}: a spec must be a mapping")
    base_name = spec.pop("extends", None)
    if base_name is None:
        return spec
    return _merge(load_spec(path.parent / base_name), spec)


def _merge(base: dict, top: Mapping[str, Any]) -> dict:
    out = dict(base)
    for key, value in top.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def default_spec(run_name: str) -> Path:
    """``configs/specs/<run name>.yaml`` if it ships, else ``configs/specs/default.yaml``."""
    folder = shipped_specs()
    named = folder / f"{run_name}.yaml"
    return named if run_name and named.exists() else folder / "default.yaml"


def spec_for(config: Mapping[str, Any]) -> tuple[Path, str]:
    """The spec a run of the resolved stack ``config`` is held to, and why: its ``check.spec``
    (named in the stack, or the spec of the shipped scenario it extends, chosen at load); for a
    stack that decides nothing, the shipped spec named after the run, else the default one."""
    chosen = config.get("check") or {}
    if chosen.get("spec"):
        return find_spec(chosen["spec"]), chosen.get("reason") or "check.spec of the stack"
    name = str(config.get("name") or "")
    path = default_spec(name)
    if path.stem == name:
        return path, f"the shipped spec named after the run ({name})"
    return path, "the default spec: the stack names none and extends no shipped scenario"


@dataclass(frozen=True)
class Verdict:
    """One bound held against one figure: ``where`` is its dotted path in the spec."""

    where: str
    value: Any
    bound: Any
    ok: bool

    def line(self) -> str:
        status = "ok  " if self.ok else "FAIL"
        return f"{status} {self.where} = {_show(self.value)}  (bound: {_show_bound(self.bound)})"


def _show(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    return json.dumps(value) if isinstance(value, list | dict) else str(value)


def _show_bound(bound: Any) -> str:
    if isinstance(bound, Mapping):
        return ", ".join(f"{k} {_show(v)}" for k, v in bound.items())
    return f"== {_show(bound)}"


def holds(value: Any, bound: Any) -> bool:
    """True when ``value`` satisfies ``bound``: a literal (equal), or {min, max, abs_max}."""
    if not isinstance(bound, Mapping):
        return value == bound
    if not isinstance(value, int | float) or isinstance(value, bool) or not math.isfinite(value):
        return False
    if "min" in bound and value < bound["min"]:
        return False
    if "max" in bound and value > bound["max"]:
        return False
    return not ("abs_max" in bound and abs(value) > bound["abs_max"])


def _bounds_of(section: Mapping[str, Any] | None) -> dict[str, Any]:
    return {k: v for k, v in (section or {}).items() if v is not None}


def evaluate(figures: Mapping[str, Any], spec: Mapping[str, Any]) -> list[Verdict]:
    """Hold every bound of ``spec`` against ``figures``, in spec order.

    ``topics."*"`` applies to every topic; a figure it bounds that a topic does not have (no
    configured rate, say) is skipped for that topic. A bound named for one topic or section
    whose figure is missing fails.
    """
    verdicts: list[Verdict] = []
    for section, bounds in spec.items():
        if section == "topics":
            verdicts += _evaluate_topics(figures.get("topics", {}), bounds or {})
            continue
        have = figures.get(section)
        for name, bound in _bounds_of(bounds).items():
            where = f"{section}.{name}"
            if have is None or name not in have or have[name] is None:
                verdicts.append(Verdict(where, "missing", bound, False))
            else:
                verdicts.append(Verdict(where, have[name], bound, holds(have[name], bound)))
    return verdicts


def _evaluate_topics(topics: Mapping[str, dict], spec: Mapping[str, Any]) -> list[Verdict]:
    verdicts: list[Verdict] = []
    every = spec.get("*") or {}
    for topic, have in topics.items():
        own = spec.get(topic) or {}
        merged = {**every, **own}
        for name, bound in merged.items():
            where = f"topics.{topic}.{name}"
            if bound is None:
                continue
            value = have.get(name)
            if value is None:
                if name in own:
                    verdicts.append(Verdict(where, "missing", bound, False))
                continue
            verdicts.append(Verdict(where, value, bound, holds(value, bound)))
    for topic in sorted(set(spec) - set(topics) - {"*"}):
        verdicts.append(Verdict(f"topics.{topic}", "absent", spec[topic], False))
    return verdicts


# --- output ---


def _ms(value: float | None) -> str:
    return "-" if value is None else f"{value * 1e3:.1f}"


def _num(value: float | None, digits: int = 2) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def truncation_line(run: Mapping[str, Any]) -> str:
    """Where and why a run file stops short, in one line."""
    at = run.get("truncated_at_s")
    where = f" at t = {at:.1f} s" if at is not None else ""
    failure = run.get("recording_failure")
    if failure:
        kept = "closed and indexed" if failure.get("closed") else "cut short"
        why = f"{failure.get('reason', '?')} (the recording stopped; the file is {kept})"
    else:
        why = f"{run['truncated_reason']} (the file ends without its summary)"
    return f"TRUNCATED{where}: {why}; figures are of what was read"


def table(figures: Mapping[str, Any], verdicts: list[Verdict], path: Path) -> str:
    """The readable report: run line, topic table, plug-in figures, failing and passing bounds."""
    run = figures["run"]
    lines = [
        f"{path}: run {run['name'] or '?'} ({run['clock_mode'] or '?'}, seed {run['seed']}), "
        f"{run['messages']} messages on {run['topics']} topics over {_num(run['duration_s'], 1)} s",
    ]
    if run["truncated"]:
        lines.append(truncation_line(run))
    lines.append(
        f"file: summary {run['summary']}, chunk indexes {run['chunk_indexes']}, message indexes "
        f"{run['message_indexes']}, statistics {run['statistics']}, recording metadata "
        f"{run['complete']}, one clock domain {run['one_clock_domain']} "
        f"(epoch_ns {run['epoch_ns']}, max |log - publish| {_ms(run['clock_skew_max_s'])} ms)"
    )
    head = (
        f"{'topic':<20} {'count':>6} {'rate':>7} {'conf':>6} {'jit50':>6} {'jit99':>6} "
        f"{'jitmax':>6} {'gap':>7} {'seqgap':>6} {'bad':>4} {'lat50':>6} {'lat99':>6}"
    )
    lines += [
        "",
        f"periods, jitter and gaps on {run['timing']}",
        head,
        f"{'':<20} {'':>6} {'[Hz]':>7} {'[Hz]':>6} {'[ms]':>6} {'[ms]':>6} "
        f"{'[ms]':>6} {'[s]':>7} {'':>6} {'':>4} {'[ms]':>6} {'[ms]':>6}",
    ]
    for topic, f in figures["topics"].items():
        lines.append(
            f"{topic:<20} {f['count']:>6} {_num(f['rate_hz']):>7} {_num(f['nominal_hz'], 1):>6} "
            f"{_ms(f['jitter_p50_s']):>6} {_ms(f['jitter_p99_s']):>6} {_ms(f['jitter_max_s']):>6} "
            f"{_num(f['longest_gap_s'], 3):>7} {f['seq_gaps']:>6} {f['decode_failures']:>4} "
            f"{_ms(f['latency_p50_s']):>6} {_ms(f['latency_p99_s']):>6}"
        )
    for section, values in figures.items():
        if section in ("run", "topics"):
            continue
        lines += ["", f"{section}:"]
        for name, value in values.items():
            lines.append(f"  {name:<28} {_show(value)}")
    failed = [v for v in verdicts if not v.ok]
    lines += ["", f"bounds: {len(verdicts) - len(failed)} of {len(verdicts)} hold"]
    lines += [v.line() for v in failed]
    return "\n".join(lines)


@dataclass
class CheckResult:
    """The outcome of one check: figures, verdicts, the spec file used and why that one."""

    figures: dict[str, Any]
    verdicts: list[Verdict]
    spec_path: Path
    spec_reason: str = ""

    @property
    def ok(self) -> bool:
        return all(v.ok for v in self.verdicts)

    def to_json(self) -> dict[str, Any]:
        return {
            "ok": self.ok,
            "spec": str(self.spec_path),
            "spec_reason": self.spec_reason,
            "figures": self.figures,
            "failures": [v.line() for v in self.verdicts if not v.ok],
            "verdicts": [
                {"where": v.where, "value": v.value, "bound": v.bound, "ok": v.ok}
                for v in self.verdicts
            ],
        }


def check(path: Path, spec_path: Path | None = None) -> CheckResult:
    """Read ``path``, collect every figure and hold them against ``spec_path``, or else the
    spec the recorded stack is held to (``spec_for``)."""
    run = read_run(Path(path))
    figures = collect(run)
    if spec_path:
        spec_path, reason = Path(spec_path), "given with --spec"
    else:
        spec_path, reason = spec_for({"name": figures["run"]["name"], **run.config})
    verdicts = evaluate(figures, load_spec(spec_path))
    return CheckResult(figures, verdicts, spec_path, reason)


def write_plots(path: Path, folder: Path) -> list[Path]:
    """PNG figures from every node type of the recorded graph with a ``check_plots`` hook."""
    run = read_run(Path(path), validate=False)
    written: list[Path] = []
    for name, node in run.graph.items():
        try:
            cls = resolve_type(node.get("type", name))
        except (LookupError, ImportError):
            continue
        hook = getattr(cls, "check_plots", None)
        if hook is not None:
            written += hook(run.config, Path(path), Path(folder))
    return written


def run_cli(path: Path, spec: str | None, plots: str | None, as_json: bool) -> int:
    """``hil check``: print the table (or JSON), write plots if asked, return the exit code."""
    try:
        files = run_files(path)
    except UnreadableRun as error:
        print(f"hil check: {error}")
        return EXIT_FAIL
    if not files[0].exists():
        print(f"hil check: {path}: no such file")
        return EXIT_FAIL
    result = check(Path(path), Path(spec) if spec else None)
    written: list[Path] = []
    if plots:
        written = write_plots(Path(path), Path(plots))
    if as_json:
        out = result.to_json()
        out["plots"] = [str(p) for p in written]
        print(json.dumps(out, indent=1, default=str))
    else:
        print(table(result.figures, result.verdicts, Path(path)))
        print(f"spec: {result.spec_path} ({result.spec_reason})")
        for png in written:
            print(f"wrote {png}")
    return EXIT_PASS if result.ok else EXIT_FAIL
