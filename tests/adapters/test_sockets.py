"""onboard.adapters.sockets: the one bind probe, against real sockets on loopback."""

from __future__ import annotations

import socket

from onboard.adapters.sockets import bind_problem


def test_a_held_port_is_in_use_and_a_free_one_has_no_problem() -> None:
    for kind in (socket.SOCK_DGRAM, socket.SOCK_STREAM):
        holder = socket.socket(socket.AF_INET, kind)
        holder.bind(("127.0.0.1", 0))
        if kind == socket.SOCK_STREAM:
            holder.listen()
        port = holder.getsockname()[1]
        try:
            problem = bind_problem(kind, "127.0.0.1", port)
            assert problem is not None
            assert problem.in_use
            assert problem.text == f"port {port} is in use by another process"
        finally:
            holder.close()
        assert bind_problem(kind, "127.0.0.1", port) is None


def test_an_address_not_ours_or_unresolved_is_a_problem_but_not_in_use() -> None:
    foreign = bind_problem(socket.SOCK_DGRAM, "192.0.2.1", 0)  # TEST-NET-1: no interface has it
    assert foreign is not None
    assert not foreign.in_use
    assert foreign.text.startswith("cannot be bound: ")
    unresolved = bind_problem(socket.SOCK_STREAM, "no-such-host.invalid", 0)
    assert unresolved is not None
    assert not unresolved.in_use
    assert unresolved.text.startswith("no-such-host.invalid does not resolve")


def test_free_ports_lie_below_the_kernels_own_range_and_can_be_bound() -> None:
    from onboard.adapters.sockets import FREE_PORTS, free_port

    for kind in (socket.SOCK_DGRAM, socket.SOCK_STREAM):
        port = free_port(kind)
        assert FREE_PORTS[0] <= port <= FREE_PORTS[1]
        assert port not in (7447, 14550)
        with socket.socket(socket.AF_INET, kind) as bound:
            bound.bind(("127.0.0.1", port))  # free when handed out
