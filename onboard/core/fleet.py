"""A fleet's roles on its Zenoh router: who may publish, subscribe and query which keys.

Pure: from the vehicles' and ground stations' usernames to Zenoh's
``access_control`` configuration (the router enforces it on what arrives from
each node: ``ingress``). A vehicle (its username is its ``vehicle_id``) may
publish, declare its liveliness token, answer queries only under
``onboard/<vehicle_id>/`` and subscribe only to its own ``target``; a ground
station may subscribe, query and watch liveliness under ``onboard/`` and put
only a target selection (``onboard/<vehicle>/target``). Everything else is
denied. What leaves the router (``egress``) is allowed to every named node:
the checks are on who says what, once.
"""

from __future__ import annotations

from typing import Any, Dict, List, Mapping, Optional, Sequence

#: What a vehicle may send under its own ``onboard/<id>/``.
VEHICLE_MESSAGES = ("put", "delete", "liveliness_token", "declare_queryable", "reply")
#: What a ground station may send under ``onboard/``.
GROUND_STATION_MESSAGES = (
    "declare_subscriber",
    "query",
    "liveliness_query",
    "declare_liveliness_subscriber",
)
#: Everything Zenoh's access control names: allowed out of the router to every node.
ALL_MESSAGES = (
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "declare_queryable",
    "reply",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
)


def _rule(rule_id: str, flow: str, messages: Sequence[str], keys: Sequence[str]) -> Dict[str, Any]:
    return {
        "id": rule_id,
        "permission": "allow",
        "flows": [flow],
        "messages": list(messages),
        "key_exprs": list(keys),
    }


def roles_problem(
    access_control: bool,
    vehicles: Sequence[str],
    ground_stations: Sequence[str],
    users: Optional[Sequence[str]],
) -> Optional[str]:
    """Why these roles cannot run a router (``users``: the usernames of the
    user:password file, None without one); None when they can."""
    if not access_control:
        return None
    if not vehicles and not ground_stations:
        return "access_control needs vehicles or ground_stations to name someone"
    if users is None:
        return "access_control needs usrpwd_dictionary: the roles are the nodes' usernames"
    missing = [name for name in (*vehicles, *ground_stations) if name not in users]
    if missing:
        return f"{missing[0]!r} has no user:password line in usrpwd_dictionary"
    return None


def access_control(vehicles: Sequence[str], ground_stations: Sequence[str]) -> Dict[str, Any]:
    """Zenoh's ``access_control`` object for these roles (default: deny)."""
    rules: List[Dict[str, Any]] = []
    subjects: List[Dict[str, Any]] = []
    policies: List[Dict[str, Any]] = []
    for vehicle in vehicles:
        own = f"onboard/{vehicle}"
        rules += [
            _rule(f"{vehicle} publishes", "ingress", VEHICLE_MESSAGES, [f"{own}/**"]),
            _rule(
                f"{vehicle} hears its target", "ingress", ["declare_subscriber"], [own + "/target"]
            ),
        ]
        subjects.append({"id": f"vehicle {vehicle}", "usernames": [vehicle]})
        policies.append(
            {
                "rules": [f"{vehicle} publishes", f"{vehicle} hears its target"],
                "subjects": [f"vehicle {vehicle}"],
            }
        )
    if ground_stations:
        rules += [
            _rule("ground stations watch", "ingress", GROUND_STATION_MESSAGES, ["onboard/**"]),
            _rule("ground stations select targets", "ingress", ["put"], ["onboard/*/target"]),
        ]
        subjects.append({"id": "ground stations", "usernames": list(ground_stations)})
        policies.append(
            {
                "rules": ["ground stations watch", "ground stations select targets"],
                "subjects": ["ground stations"],
            }
        )
    # Per named subject: zenoh 1.5 (the Python 3.8 wheel) matches no node to a subject
    # without attributes, so "everyone" would deny everything on the way out.
    rules.append(_rule("out to the fleet", "egress", ALL_MESSAGES, ["onboard/**"]))
    policies.append({"rules": ["out to the fleet"], "subjects": [s["id"] for s in subjects]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def dictionary_users(text: str) -> Optional[List[str]]:
    """The usernames of a user:password file; None when a non-empty line has no ':'."""
    users = []
    for line in text.splitlines():
        if not line.strip():
            continue
        name, colon, _ = line.partition(":")
        if not colon or not name:
            return None
        users.append(name)
    return users


def summary(config: Mapping[str, Any]) -> str:
    """One line for the router's start: who may do what."""
    if not config.get("enabled"):
        return "access control off: every authenticated node may publish and subscribe anything"
    vehicles = [s["usernames"][0] for s in config["subjects"] if s["id"].startswith("vehicle ")]
    stations = [
        n for s in config["subjects"] if s["id"] == "ground stations" for n in s["usernames"]
    ]
    return (
        f"access control: vehicles {', '.join(vehicles) or '-'} publish under their own "
        f"onboard/<id>/; ground stations {', '.join(stations) or '-'} subscribe, query and "
        "select targets; everything else refused"
    )
