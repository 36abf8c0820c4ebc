"""The one place that builds and parses Zenoh key expressions.

Data lives at ``hil/<vehicle>/<topic>``. Runtime plumbing lives under verbatim ``@`` chunks
(``hil/<vehicle>/@clock/...``, ``hil/<vehicle>/@node/<name>``), which Zenoh's ``**`` never
matches, so a recorder of ``hil/<vehicle>/**`` sees data and node statistics, not the clock.
"""

from __future__ import annotations

import re

ROOT = "hil"
_CHUNK = re.compile(r"^[A-Za-z0-9_.\-]+$")


def check_name(kind: str, name: str) -> str:
    """Return ``name`` if it is a legal single key chunk, else raise ValueError."""
    if not isinstance(name, str) or not _CHUNK.match(name):
        raise ValueError(f"{kind} {name!r}: use letters, digits, '_', '-' or '.'")
    return name


def check_topic(topic: str) -> str:
    """Return ``topic`` if it is one or more legal chunks joined by '/', else raise ValueError."""
    if not isinstance(topic, str) or not topic:
        raise ValueError(f"topic {topic!r}: must be a non-empty string")
    for chunk in topic.split("/"):
        check_name("topic chunk", chunk)
    return topic


def data(vehicle: str, topic: str) -> str:
    """Key of a data topic."""
    return f"{ROOT}/{vehicle}/{topic}"


def all_data(vehicle: str) -> str:
    """Key expression matching every data topic of one vehicle."""
    return f"{ROOT}/{vehicle}/**"


def all_vehicles() -> str:
    """Key expression matching every data topic of every vehicle."""
    return f"{ROOT}/**"


def topic_of(vehicle: str, key: str) -> str | None:
    """The topic of a data key of ``vehicle``, or None when the key is not one."""
    prefix = f"{ROOT}/{vehicle}/"
    if not key.startswith(prefix):
        return None
    topic = key[len(prefix) :]
    return None if topic.startswith("@") else topic


def split(key: str) -> tuple[str, str] | None:
    """(vehicle, topic) of any data key, or None."""
    parts = key.split("/", 2)
    if len(parts) < 3 or parts[0] != ROOT or parts[2].startswith("@"):
        return None
    return parts[1], parts[2]


def stats(name: str) -> str:
    """Data topic on which node ``name`` publishes its timing and reject counters."""
    return f"stats/{name}"


def node_token(vehicle: str, name: str) -> str:
    """Liveliness token a running node holds."""
    return f"{ROOT}/{vehicle}/@node/{name}"


def node_tokens(vehicle: str) -> str:
    """Key expression matching every node's liveliness token."""
    return f"{ROOT}/{vehicle}/@node/*"


def node_of_token(key: str) -> str:
    """Node name of a liveliness token key."""
    return key.rsplit("/", 1)[-1]


def clock(vehicle: str, what: str) -> str:
    """Clock plumbing: ``info`` (queryable), ``stop``, ``finish``."""
    return f"{ROOT}/{vehicle}/@clock/{what}"


def stop_request(vehicle: str, process: str) -> str:
    """Where process ``process`` asks the orchestrator to end a real-time run (mission complete
    or failed): one key per process, so that the access policy lets each put only its own."""
    return f"{ROOT}/{vehicle}/@clock/request/{process}"


def stop_requests(vehicle: str) -> str:
    """Key expression matching every process's stop requests."""
    return f"{ROOT}/{vehicle}/@clock/request/*"


def progress(vehicle: str, process: str) -> str:
    """Lockstep progress of process ``process``: the run time its nodes have stepped through."""
    return f"{ROOT}/{vehicle}/@clock/progress/{process}"


def progresses(vehicle: str) -> str:
    """Key expression matching every process's lockstep progress."""
    return f"{ROOT}/{vehicle}/@clock/progress/*"


def ack(vehicle: str, name: str) -> str:
    """Final acknowledgement of process ``name`` (or the recorder): what it published in all."""
    return f"{ROOT}/{vehicle}/@clock/ack/{name}"


def acks(vehicle: str) -> str:
    """Key expression matching every final acknowledgement."""
    return f"{ROOT}/{vehicle}/@clock/ack/*"


HEALTH = "health/nodes"
"""Data topic on which the orchestrator publishes every node's liveliness, deaths and restarts."""


def fault_request(vehicle: str) -> str:
    """Queryable of the orchestrator that takes run-time fault requests (``hil fault``)."""
    return f"{ROOT}/{vehicle}/@fault"


def fault_inject(name: str) -> str:
    """Data topic on which the orchestrator hands node ``name`` an accepted fault request."""
    return f"faults/inject/{name}"


def fault_events(name: str) -> str:
    """Data topic on which node ``name`` logs every fault it starts, ends or refuses."""
    return f"faults/events/{name}"


def runtime_type(topic: str) -> str | None:
    """Message type of a data topic the runtime itself publishes (not a node), else None."""
    if topic == HEALTH:
        return "hil.NodeHealth"
    if topic.startswith("faults/inject/"):
        return "hil.FaultCommand"
    return None
