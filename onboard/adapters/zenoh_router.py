"""A Zenoh router for a fleet: the Zenoh library's own router mode, from ``[router]``.

Owns one session in ``router`` mode. Vehicles and ground stations connect to
it as clients; its access control (:func:`onboard.core.fleet.access_control`)
is enforced by Zenoh on what each node sends. No multicast scouting: nodes are
told the router's endpoints.
"""

from __future__ import annotations

import json
from typing import Any, Dict, List, Optional, Tuple

import zenoh

from onboard.adapters.protocols import Closable
from onboard.adapters.zenoh_bus import (
    ZenohBusError,
    file_problems,
    first_line,
    security_entries,
    zenoh_config,
)
from onboard.core.fleet import access_control, dictionary_users, roles_problem
from onboard.files import FileRefused, read_text_bounded
from onboard.sections import RouterConfig


def router_entries(config: RouterConfig) -> List[Tuple[str, str]]:
    """(key, JSON5 value) pairs for the router's ``zenoh.Config``; ZenohBusError when the
    roles cannot run (the user:password file read here, to say which user lacks a line)."""
    problems = file_problems(config, "router")
    if problems:
        raise ZenohBusError(problems[0])
    users: Optional[List[str]] = None
    if config.usrpwd_dictionary:
        path = config.usrpwd_dictionary
        try:
            users = dictionary_users(
                read_text_bounded(path, "dictionary", "router.usrpwd_dictionary")
            )
        except FileRefused as error:
            raise ZenohBusError(str(error)) from None
        if users is None:
            raise ZenohBusError(
                f"router: usrpwd_dictionary {path}: every line must be user:password"
            )
    problem = roles_problem(config.access_control, config.vehicles, config.ground_stations, users)
    if problem is not None:
        raise ZenohBusError(f"router: {problem}")
    entries = [
        ("mode", '"router"'),
        ("scouting/multicast/enabled", "false"),
        ("listen/endpoints", json.dumps(list(config.listen))),
        ("connect/endpoints", "[]"),
    ]
    tls = (config.tls_root_ca, config.tls_certificate, config.tls_private_key, config.tls_mutual)
    entries += security_entries(tls, ("", ""), config.usrpwd_dictionary)
    if config.access_control:
        acl = access_control(config.vehicles, config.ground_stations)
        entries.append(("access_control", json.dumps(acl)))
    return entries


def zenohd_config(config: RouterConfig) -> str:
    """The router's configuration as one JSON document for ``zenohd -c FILE`` (JSON is
    JSON5): the same keys ``onboard router`` inserts, nested by their paths."""
    tree: Dict[str, Any] = {}
    for path, value in router_entries(config):
        *parents, leaf = path.split("/")
        node = tree
        for name in parents:
            node = node.setdefault(name, {})
        node[leaf] = json.loads(value)
    return json.dumps(tree, indent=2)


class ZenohRouter:
    """The router's session: ``with`` opens it (ZenohBusError in one line when it cannot:
    a port in use, a bad certificate) and closes it."""

    def __init__(self, config: RouterConfig) -> None:
        self.config = config
        self._session: Optional[zenoh.Session] = None

    def __enter__(self) -> ZenohRouter:
        zconfig = zenoh_config(router_entries(self.config))
        try:
            self._session = zenoh.open(zconfig)
        except Exception as error:  # zenoh.ZError: the port, the files
            raise ZenohBusError(
                f"router: cannot listen on {list(self.config.listen)}: {first_line(error)}"
            ) from None
        return self

    def nodes(self) -> Tuple[int, int]:
        """(routers, peers) connected now (clients are not listed by Zenoh's session info)."""
        assert self._session is not None
        info = self._session.info
        return len(list(info.routers_zid())), len(list(info.peers_zid()))

    def __exit__(self, *exc: object) -> None:
        if self._session is not None:
            session: Closable = self._session
            session.close()
            self._session = None
