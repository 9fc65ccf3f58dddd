"""Whether a local address can be bound, asked before a listener opens it.

One probe for every listener: ``config check`` asks it of the Zenoh listen
endpoints and the MAVLink ``udpin`` port, and the MAVLink link asks it again as
it opens (pymavlink binds with ``SO_REUSEADDR`` and would share a held port
silently, the other process taking the stream).
"""

from __future__ import annotations

import contextlib
import errno
import os
import random
import socket
from dataclasses import dataclass
from typing import Optional, Sequence


@dataclass(frozen=True)
class BindProblem:
    """Why an address cannot be bound: in words, and whether another process holds it."""

    text: str
    in_use: bool = False


def bind_problem(kind: int, host: str, port: int) -> Optional[BindProblem]:
    """Why ``host:port`` cannot be bound for ``kind`` (``socket.SOCK_STREAM`` or
    ``SOCK_DGRAM``) — the port held by another process, the address not ours, the name
    unresolved — or None when it can. An empty host is every address."""
    try:
        infos = socket.getaddrinfo(host or "0.0.0.0", port, type=kind)
    except socket.gaierror as error:
        return BindProblem(f"{host} does not resolve ({error.strerror})")
    family, _, _, _, address = infos[0]
    try:
        probe = socket.socket(family, kind)
    except OSError as error:
        return BindProblem(f"cannot be bound: {error.strerror}")
    try:
        if kind == socket.SOCK_STREAM:
            # A listener in TIME_WAIT is no obstacle; a live one is. (Never for UDP:
            # with SO_REUSEADDR a datagram socket would share a port that is held.)
            probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        probe.bind(address)
    except OSError as error:
        if error.errno == errno.EADDRINUSE:
            return BindProblem(f"port {port} is in use by another process", in_use=True)
        return BindProblem(f"cannot be bound: {error.strerror}")
    finally:
        probe.close()
    return None


def grow_receive_buffer(sock: socket.socket, wanted_bytes: int) -> int:
    """Ask the kernel for a receive buffer of ``wanted_bytes`` on ``sock``; returns what it
    granted (Linux grants at most ``net.core.rmem_max`` and reports twice the size it
    books). Never fails: the buffer it has stays."""
    with contextlib.suppress(OSError):
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, wanted_bytes)
    try:
        return int(sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF))
    except OSError:
        return 0


def kernel_drops(
    sock: socket.socket, tables: Sequence[str] = ("/proc/net/udp", "/proc/net/udp6")
) -> Optional[int]:
    """Datagrams the kernel dropped for ``sock`` because its receive buffer was full (the
    ``drops`` column of ``/proc/net/udp`` for the socket's inode); None where the system
    does not say (not Linux, or the table unreadable)."""
    try:
        inode = str(os.fstat(sock.fileno()).st_ino)
    except OSError:
        return None
    for table in tables:
        try:
            with open(table, encoding="ascii", errors="replace") as rows:
                next(rows, None)  # the header
                for row in rows:
                    fields = row.split()
                    if len(fields) >= 13 and fields[9] == inode:
                        return int(fields[-1])
        except (OSError, ValueError):
            continue
    return None


#: Ports handed out by :func:`free_port`: below Linux's ephemeral range (32768-60999), so
#: that no socket the kernel numbers itself — another test's probe, a client's source
#: port — takes one between the choosing and the binding, and above the registered
#: services most machines run.
FREE_PORTS = (20000, 32767)


def free_port(kind: int = socket.SOCK_DGRAM, host: str = "127.0.0.1") -> int:
    """A port of ``host`` that nothing holds now, for tests and benchmarks (never a
    default such as 7447 or 14550), drawn at random from ``FREE_PORTS``: a port the kernel
    picked for a probe (port 0) was often picked again for someone else's socket before
    the child bound it."""
    draw = random.SystemRandom()
    for _ in range(200):
        port = draw.randint(*FREE_PORTS)
        if bind_problem(kind, host, port) is None:
            return port
    raise OSError(f"no free port of {host} within {FREE_PORTS[0]}-{FREE_PORTS[1]}")
