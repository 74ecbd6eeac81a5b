"""Zenoh access control for a TLS run: each role may do its own part and nothing else.

Every peer loads the same rules (in peer mode each peer enforces them on its own side), with
`default_permission: deny`. A rule names, for messages coming *from* a role's peers (ingress) and
going *to* them (egress), which kinds (put, subscriber and queryable declarations, queries,
replies) are allowed on which keys. Subjects are the certificates' common names by role, from the
lab's `issued.json`. The keys are the project's own (`workers/topics.py`,
`ms_rcgrasp/teleop/protocol.py`), with the run or session name as a wildcard:

| role | sends (ingress elsewhere) | receives (egress elsewhere) |
|---|---|---|
| learner | puts `weights/*`, `stats`, `control`; answers `config`, `weights/*`; subscribes `trajectory/*/*`, `heartbeat/*/*` | `trajectory/*/*`, `heartbeat/*/*`; queries on `config`, `weights/*`; subscriptions to `weights/*`, `control` |
| worker | puts `trajectory/<its name>/*`, `heartbeat/<its name>/*`; queries `config`, `weights/*`; subscribes `weights/*`, `control` | `weights/*`, `control`; replies on `config`, `weights/*`; queryables and subscriptions of the learner's |
| teleop | puts `state`; subscribes `target` | `target`; subscriptions to `state` |
| operator | puts `target`; subscribes `state` | `state`; subscriptions to `target` |

So a worker's certificate cannot publish `control` or `weights/*` (no peer accepts it), nor a
chunk under another worker certificate's name (the learner then knows who sent each chunk: its
key's certificate chunk), and only a learner's answers a worker's `config` query.
"""

from __future__ import annotations

RUN = "rcgrasp/*"
TELEOP = "rcgrasp/teleop/*"
_LEARNER_OUT = [f"{RUN}/weights/*", f"{RUN}/stats", f"{RUN}/control"]
_ANSWERS = [f"{RUN}/config", f"{RUN}/weights/*"]
_WORKER_OUT = [f"{RUN}/trajectory/*/*", f"{RUN}/heartbeat/*/*"]
_WORKER_IN = [f"{RUN}/weights/*", f"{RUN}/control"]

SENDS = {
    "learner": {"put": _LEARNER_OUT, "reply": _ANSWERS, "declare_queryable": _ANSWERS, "declare_subscriber": _WORKER_OUT},
    "worker": {"query": _ANSWERS, "declare_subscriber": _WORKER_IN},
    "teleop": {"put": [f"{TELEOP}/state"], "declare_subscriber": [f"{TELEOP}/target"]},
    "operator": {"put": [f"{TELEOP}/target"], "declare_subscriber": [f"{TELEOP}/state"]},
}
"""what a role's peers may send: allowed on ingress from them"""
RECEIVES = {
    "learner": {"put": _WORKER_OUT, "query": _ANSWERS, "declare_subscriber": _WORKER_IN},
    "worker": {"put": _WORKER_IN, "reply": _ANSWERS, "declare_queryable": _ANSWERS, "declare_subscriber": _WORKER_OUT},
    "teleop": {"put": [f"{TELEOP}/target"], "declare_subscriber": [f"{TELEOP}/state"]},
    "operator": {"put": [f"{TELEOP}/state"], "declare_subscriber": [f"{TELEOP}/target"]},
}
"""what a role's peers may be sent: allowed on egress to them"""


def _rules(role: str) -> list[dict]:
    rules = []
    for flow, table in (("ingress", SENDS), ("egress", RECEIVES)):
        for message, keys in table[role].items():
            rules.append({"id": f"{role}-{flow}-{message}", "permission": "allow", "flows": [flow],
                          "messages": [message], "key_exprs": keys})
    return rules


def _worker_puts(common_name: str) -> dict:
    """A worker certificate puts chunks and heartbeats under its own name only (`worker/<name>`
    -> `trajectory/<name>/*`): the key a chunk arrives on says which certificate sent it."""
    name = common_name.split("/", 1)[1]
    keys = [f"{RUN}/trajectory/{name}/*", f"{RUN}/heartbeat/{name}/*"]
    return {"id": f"{common_name.replace('/', '-')}-ingress-put", "permission": "allow", "flows": ["ingress"],
            "messages": ["put"], "key_exprs": keys}


def access_control(issued: dict[str, str]) -> dict:
    """The `access_control` section for a lab whose certificates are `issued` (common name -> role)."""
    roles = sorted({role for role in issued.values()})
    rules = [rule for role in roles for rule in _rules(role)]
    subjects = [{"id": role, "cert_common_names": sorted(cn for cn, r in issued.items() if r == role)} for role in roles]
    policies = [{"id": role, "rules": [r["id"] for r in _rules(role)], "subjects": [role]} for role in roles]
    for cn in sorted(cn for cn, role in issued.items() if role == "worker"):
        rule = _worker_puts(cn)
        rules.append(rule)
        subjects.append({"id": rule["id"][: -len("-ingress-put")], "cert_common_names": [cn]})
        policies.append({"id": rule["id"], "rules": [rule["id"]], "subjects": [subjects[-1]["id"]]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}
