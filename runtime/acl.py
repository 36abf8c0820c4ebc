"""The router's access-control policy, generated from the node graph: every topic has one owner.

Each identity (a process: by default one per node, named after it) may put exactly the outputs
of the nodes it hosts, their statistics, and its own plumbing (their lockstep acknowledgements,
the ``@node/<name>`` liveliness tokens of the process and of its nodes, stop requests). A
satellite (``hil up --only ... --connect``) logs its router in to the primary's as one identity
(``zenoh.identity``): a process that hosts the satellite's nodes; the satellite's own router
holds the sessions that log in to it to the same rules and lets its link to the primary, told
by protocol, through (``for_satellite``). The orchestrator's session is
the router's own, so it needs no rule: it alone puts ticks, stop, finish, health and fault
injections. The recorder puts only its acknowledgement and token; the operator (the tools'
console) puts the inputs no node publishes (arm, e-stop) and asks for faults. Everyone logged in
may subscribe, ask the clock and watch liveliness; the router delivers whatever it let in.
Whatever no rule allows is dropped at the router (``default_permission: deny``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import zenoh

from runtime import keys
from runtime.config import Stack

RECORDER = "recorder"
"""Identity of ``hil record``: the name of its liveliness token and acknowledgements, which no
node may take (runtime/recorder.py)."""
OPERATOR = "operator"
"""Identity of the tools (``hil fault``, ``hil arm``/``estop``, ``hil topics``...)."""

ALL_MESSAGES = [
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "reply",
    "declare_queryable",
    "liveliness_token",
    "liveliness_query",
    "declare_liveliness_subscriber",
]


NOT_BY_USERNAME = ("interfaces", "link_protocols", "zids", "cert_common_names")
"""Subject fields that match a session by something other than the user it logged in as (where
it comes from, its certificate)."""


@dataclass(frozen=True)
class Grant:
    """What one identity may send into the router: ``messages`` on ``key_exprs``."""

    identity: str
    what: str
    messages: tuple[str, ...]
    key_exprs: tuple[str, ...]


Graph = Mapping[str, Mapping[str, Any]]
"""A node graph as ``Stack.graph()`` gives it (and a run file's metadata keeps it): node name
-> ``{"inputs": {topic: type}, "outputs": {topic: {...}}}``."""


def default_processes(graph: Graph) -> dict[str, list[str]]:
    """One process per node, named after it (how ``hil up`` runs a stack today)."""
    return {name: [name] for name in graph}


def node_puts(vehicle: str, graph: Graph, name: str) -> list[str]:
    """The keys node ``name`` owns: its outputs (fault events included) and its statistics."""
    topics = [*graph[name]["outputs"], keys.stats(name)]
    return [keys.data(vehicle, topic) for topic in dict.fromkeys(topics)]


def process_plumbing(vehicle: str, process: str) -> list[str]:
    """The plumbing keys process ``process`` puts: its lockstep progress, its final
    acknowledgement and its stop requests."""
    return [
        keys.progress(vehicle, process),
        keys.ack(vehicle, process),
        keys.stop_request(vehicle, process),
    ]


def operator_puts(vehicle: str, graph: Graph) -> list[str]:
    """Inputs that no node of the stack publishes and the runtime does not either (arm, e-stop):
    the operator's console is their one publisher."""
    published = {topic for node in graph.values() for topic in node["outputs"]}
    topics = {
        topic
        for node in graph.values()
        for topic in node["inputs"]
        if topic not in published and keys.runtime_type(topic) is None
    }
    return [keys.data(vehicle, topic) for topic in sorted(topics)]


def graph_grants(
    vehicle: str, graph: Graph, processes: Mapping[str, Sequence[str]] | None = None
) -> list[Grant]:
    """Every identity's ingress grants; ``processes`` maps a process (its login) to the nodes
    it hosts (default: one process per node, ``default_processes``)."""
    processes = default_processes(graph) if processes is None else processes
    v = vehicle
    out: list[Grant] = []
    for process, names in processes.items():
        keys.check_name("process", process)
        unknown = [n for n in names if n not in graph]
        if unknown:
            raise ValueError(f"processes.{process}: no node {unknown[0]!r} in the stack")
        puts = [k for n in names for k in node_puts(v, graph, n)]
        puts += process_plumbing(v, process)
        out.append(Grant(process, "put", ("put",), tuple(dict.fromkeys(puts))))
        tokens = dict.fromkeys(keys.node_token(v, n) for n in names)
        out.append(Grant(process, "alive", ("liveliness_token",), tuple(tokens)))
    out.append(Grant(RECORDER, "put", ("put",), (keys.ack(v, RECORDER),)))
    out.append(Grant(RECORDER, "alive", ("liveliness_token",), (keys.node_token(v, RECORDER),)))
    console = operator_puts(v, graph)
    if console:
        out.append(Grant(OPERATOR, "put", ("put",), tuple(console)))
    out.append(Grant(OPERATOR, "faults", ("query",), (keys.fault_request(v),)))
    return out


def grants(stack: Stack, processes: Mapping[str, Sequence[str]] | None = None) -> list[Grant]:
    """Every identity's ingress grants in ``stack`` (``graph_grants`` of its graph), placed as
    ``processes`` says (default: the stack's own ``processes``)."""
    return graph_grants(stack.vehicle, stack.graph(), processes or stack.processes())


def _reach(vehicle: str) -> list[str]:
    """Every key a run of ``vehicle`` uses: its data, its clock, its tokens, its faults."""
    return [
        keys.all_vehicles(),
        keys.all_data(vehicle),
        keys.clock(vehicle, "**"),
        keys.node_tokens(vehicle),
        keys.fault_request(vehicle),
    ]


def _everyone(vehicle: str) -> list[dict]:
    """Rules of every logged-in session: listen, ask the clock, watch liveliness, be served."""
    plumbing = _reach(vehicle)
    return [
        {
            "id": "listen",
            "permission": "allow",
            "flows": ["ingress"],
            "messages": ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"],
            "key_exprs": plumbing,
        },
        {
            "id": "ask-clock",
            "permission": "allow",
            "flows": ["ingress"],
            "messages": ["query"],
            "key_exprs": [keys.clock(vehicle, "info")],
        },
        {
            "id": "deliver",
            "permission": "allow",
            "flows": ["egress"],
            "messages": ALL_MESSAGES,
            "key_exprs": plumbing,
        },
    ]


def policy(stack: Stack, processes: Mapping[str, Sequence[str]] | None = None) -> dict:
    """The router's ``access_control`` section for ``stack``: default deny, the graph's grants
    allowed. ``processes`` maps each process (the identity it logs in as) to the nodes it hosts;
    None: the stack's own ``processes``."""
    return graph_policy(stack.vehicle, stack.graph(), processes or stack.processes())


def graph_policy(
    vehicle: str, graph: Graph, processes: Mapping[str, Sequence[str]] | None = None
) -> dict:
    """``policy`` of a node graph given as data (a run file's, for ``hil replay``)."""
    rules = _everyone(vehicle)
    subjects: list[dict] = [{"id": "anyone"}]
    policies = [{"id": "everyone", "rules": [r["id"] for r in rules], "subjects": ["anyone"]}]
    by_identity: dict[str, list[str]] = {}
    for grant in graph_grants(vehicle, graph, processes):
        rule_id = f"{grant.identity}/{grant.what}"
        rules.append(
            {
                "id": rule_id,
                "permission": "allow",
                "flows": ["ingress"],
                "messages": list(grant.messages),
                "key_exprs": list(grant.key_exprs),
            }
        )
        by_identity.setdefault(grant.identity, []).append(rule_id)
    for identity, rule_ids in by_identity.items():
        subjects.append({"id": identity, "usernames": [identity]})
        policies.append({"id": identity, "rules": rule_ids, "subjects": [identity]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def _matching_subjects(access_control: Mapping, identity: str) -> set[str]:
    """Ids of the subjects that match a session logged in as ``identity`` (a subject naming no
    usernames matches every session; one that matches by something else, where a session
    comes from or its certificate, such as a satellite's link to the primary, matches none)."""
    return {
        s["id"]
        for s in access_control.get("subjects", [])
        if not any(s.get(k) for k in NOT_BY_USERNAME)
        and (not s.get("usernames") or identity in s["usernames"])
    }


def allowed_puts(access_control: Mapping, identity: str) -> list[str]:
    """Key expressions on which ``access_control`` lets ``identity`` put into the router."""
    subjects = _matching_subjects(access_control, identity)
    rules = {r["id"]: r for r in access_control.get("rules", []) if "id" in r}
    out: list[str] = []
    for pol in access_control.get("policies", []):
        if not subjects & set(pol.get("subjects", [])):
            continue
        for rule_id in pol.get("rules", []):
            rule = rules.get(rule_id, {})
            if (
                rule.get("permission") == "allow"
                and "put" in rule.get("messages", [])
                and "ingress" in rule.get("flows", ["ingress"])
            ):
                out += [k for k in rule.get("key_exprs", []) if k not in out]
    return out


def may_put(allowed: Sequence[str], key: str) -> bool:
    """True when one of the ``allowed`` key expressions includes ``key``."""
    return any(zenoh.KeyExpr(a).includes(zenoh.KeyExpr(key)) for a in allowed)


def extra_grants(
    stack: Stack,
    access_control: Mapping,
    processes: Mapping[str, Sequence[str]] | None = None,
) -> list[str]:
    """Warnings for each put a hand-written policy grants that the graph does not."""
    generated = policy(stack, processes)
    names = {s["id"]: s.get("usernames") for s in access_control.get("subjects", []) if "id" in s}
    identities = sorted({u for users in names.values() if users for u in users})
    identities = sorted({*identities, *(g.identity for g in grants(stack, processes))})
    prefix = f"{keys.ROOT}/*/"
    warnings = []
    for identity in identities:
        own = allowed_puts(generated, identity)
        for key in allowed_puts(access_control, identity):
            concrete = key.replace(prefix, f"{keys.ROOT}/{stack.vehicle}/", 1)
            if not may_put(own, concrete):
                warnings.append(
                    f"zenoh.router.access_control: lets {identity} put on {key}, "
                    "which the graph does not give it"
                )
    return warnings


def for_run(
    stack: Stack, processes: Mapping[str, Sequence[str]] | None = None
) -> tuple[dict | None, list[str]]:
    """The policy a run's router gets, and warnings: the generated one when the stack logs
    sessions in (``zenoh.credentials``) and has no hand-written ``zenoh.router.access_control``
    (which wins, and is then merged as it is: None here); no policy for an open stack."""
    zsec = stack.config["zenoh"]
    written = zsec.get("router", {}).get("access_control")
    if written is not None:
        return None, extra_grants(stack, written, processes)
    if not zsec.get("credentials"):
        return None, []
    return policy(stack, processes), []


def for_satellite(
    stack: Stack, connect: Sequence[str], listen: Sequence[str]
) -> tuple[dict | None, list[str]]:
    """The policy a satellite's router gets, and warnings. The sessions that log in to it (its
    own processes, the tools) get the primary's rules (``for_run``); its link to the primary,
    which the primary's router has already filtered, may send anything of the run. The router
    tells that link by its protocol (``connect``'s, e.g. tls) from its own endpoints'
    (``listen``, tcp on loopback by default); where they share one it cannot, and the router
    then enforces no policy, with a warning."""
    generated, warnings = for_run(stack)
    if generated is None:
        return None, warnings
    upstream = sorted({endpoint.partition("/")[0] for endpoint in connect})
    local = sorted({endpoint.partition("/")[0] for endpoint in listen})
    shared = set(upstream) & set(local)
    if shared:
        warnings.append(
            f"no access control at this satellite's router: its link to the primary and its own "
            f"endpoints both use {', '.join(sorted(shared))}, so it cannot tell the primary's "
            "messages from a local session's; connect over tls and listen on tcp (the default)"
        )
        return None, warnings
    generated["rules"].append(
        {
            "id": "primary/all",
            "permission": "allow",
            "flows": ["ingress"],
            "messages": ALL_MESSAGES,
            "key_exprs": _reach(stack.vehicle),
        }
    )
    generated["subjects"].append({"id": "primary", "link_protocols": upstream})
    generated["policies"].append(
        {"id": "primary", "rules": ["primary/all"], "subjects": ["primary"]}
    )
    return generated, warnings


def describe(access_control: Mapping) -> str:
    """The policy as text, one line per rule: who, what, where."""
    usernames = {
        s["id"]: s.get("usernames")
        or [f"{k}:{'/'.join(s[k])}" for k in NOT_BY_USERNAME if s.get(k)]
        for s in access_control.get("subjects", [])
    }
    rules = {r["id"]: r for r in access_control.get("rules", [])}
    lines = [
        f"default: {access_control.get('default_permission', 'deny')} "
        "(anyone: every session that logged in; ingress: what it sends, egress: what it is sent)"
    ]
    for pol in access_control.get("policies", []):
        who = ", ".join(",".join(usernames.get(s) or []) or "anyone" for s in pol["subjects"])
        for rule_id in pol["rules"]:
            rule = rules[rule_id]
            flows = "/".join(rule.get("flows", ["ingress", "egress"]))
            lines.append(
                f"{who:<12} {rule['permission']:<5} {flows:<7} {' '.join(rule['messages'])}"
            )
            lines += [f"{'':<12}   {key}" for key in rule["key_exprs"]]
    return "\n".join(lines)
