"""The router's access-control policy, generated from the node graph: every topic has one owner.

Each identity (a process: by default one per node, named after it) may put exactly the outputs of
the nodes it hosts, their statistics, and its own plumbing (its lockstep acknowledgements, its
``@node/<name>`` liveliness token, its stop requests). The orchestrator's own session is the
router's, so it needs no rule: it alone puts ticks, stop, finish, health and fault injections.
The recorder puts only its acknowledgement and token; the operator (the tools' console) puts
the inputs no node publishes (arm, e-stop) and asks for faults. Everyone logged in may subscribe,
ask the clock and watch liveliness; the router delivers whatever it let in. Whatever no rule
allows is dropped at the router (``default_permission: deny``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import zenoh

from runtime import keys
from runtime.config import Stack

RECORDER = "recorder"
"""Identity of ``hil record`` (the name of its token and acknowledgement, runtime/recorder.py)."""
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


@dataclass(frozen=True)
class Grant:
    """What one identity may send into the router: ``messages`` on ``key_exprs``."""

    identity: str
    what: str
    messages: tuple[str, ...]
    key_exprs: tuple[str, ...]


def default_processes(stack: Stack) -> dict[str, list[str]]:
    """One process per node, named after it (how ``hil up`` runs a stack today)."""
    return {name: [name] for name in stack.nodes}


def node_puts(stack: Stack, name: str) -> list[str]:
    """The keys node ``name`` owns: its outputs (fault events included) and its statistics."""
    topics = [*stack.nodes[name].outputs, keys.stats(name)]
    return [keys.data(stack.vehicle, topic) for topic in dict.fromkeys(topics)]


def node_plumbing(stack: Stack, name: str) -> list[str]:
    """The plumbing keys node ``name`` puts: its acknowledgements and its stop requests."""
    return [keys.ack(stack.vehicle, name), keys.clock(stack.vehicle, "request")]


def operator_puts(stack: Stack) -> list[str]:
    """Inputs that no node of the stack publishes and the runtime does not either (arm, e-stop):
    the operator's console is their one publisher."""
    published = stack.publisher_of()
    topics = {
        topic
        for node in stack.nodes.values()
        for topic in node.inputs
        if topic not in published and keys.runtime_type(topic) is None
    }
    return [keys.data(stack.vehicle, topic) for topic in sorted(topics)]


def grants(stack: Stack, processes: Mapping[str, Sequence[str]] | None = None) -> list[Grant]:
    """Every identity's ingress grants; ``processes`` maps a process (its login) to the nodes
    it hosts (default: one process per node, ``default_processes``)."""
    processes = default_processes(stack) if processes is None else processes
    v = stack.vehicle
    out: list[Grant] = []
    for process, names in processes.items():
        keys.check_name("process", process)
        unknown = [n for n in names if n not in stack.nodes]
        if unknown:
            raise ValueError(f"processes.{process}: no node {unknown[0]!r} in the stack")
        puts = [k for n in names for k in [*node_puts(stack, n), *node_plumbing(stack, n)]]
        out.append(Grant(process, "put", ("put",), tuple(dict.fromkeys(puts))))
        out.append(Grant(process, "alive", ("liveliness_token",), (keys.node_token(v, process),)))
    out.append(Grant(RECORDER, "put", ("put",), (keys.ack(v, RECORDER),)))
    out.append(Grant(RECORDER, "alive", ("liveliness_token",), (keys.node_token(v, RECORDER),)))
    console = operator_puts(stack)
    if console:
        out.append(Grant(OPERATOR, "put", ("put",), tuple(console)))
    out.append(Grant(OPERATOR, "faults", ("query",), (keys.fault_request(v),)))
    return out


def _everyone(vehicle: str) -> list[dict]:
    """Rules of every logged-in session: listen, ask the clock, watch liveliness, be served."""
    plumbing = [
        keys.all_vehicles(),
        keys.all_data(vehicle),
        keys.clock(vehicle, "**"),
        keys.node_tokens(vehicle),
        keys.fault_request(vehicle),
    ]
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
    """The router's ``access_control`` section: default deny, the graph's grants allowed."""
    rules = _everyone(stack.vehicle)
    subjects: list[dict] = [{"id": "anyone"}]
    policies = [{"id": "everyone", "rules": [r["id"] for r in rules], "subjects": ["anyone"]}]
    by_identity: dict[str, list[str]] = {}
    for grant in grants(stack, processes):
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
    usernames matches every session)."""
    return {
        s["id"]
        for s in access_control.get("subjects", [])
        if not s.get("usernames") or identity in s["usernames"]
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


def describe(access_control: Mapping) -> str:
    """The policy as text, one line per rule: who, what, where."""
    usernames = {s["id"]: s.get("usernames") for s in access_control.get("subjects", [])}
    rules = {r["id"]: r for r in access_control.get("rules", [])}
    lines = [f"default: {access_control.get('default_permission', 'deny')}"]
    for pol in access_control.get("policies", []):
        who = ", ".join(
            ",".join(usernames.get(s) or []) or "anyone logged in" for s in pol["subjects"]
        )
        for rule_id in pol["rules"]:
            rule = rules[rule_id]
            flows = "/".join(rule.get("flows", ["ingress", "egress"]))
            lines.append(
                f"{who:<12} {rule['permission']:<5} {flows:<7} {' '.join(rule['messages'])}"
            )
            lines += [f"{'':<12}   {key}" for key in rule["key_exprs"]]
    return "\n".join(lines)
