"""A telemetry log's packets on the autopilot's own clock, not on their receive times.

A tlog stamps each packet with the time the ground station received it. A link that
buffers delivers late and in bursts: the shared ArduPlane tlog gets 1.2 s of reports
within 20 ms, then nothing for 1.2 s; the shared 2016 flight got its first eight minutes
of the autopilot's time within 19 s, at 25 times real time. Values interpolated on those
times are values the autopilot never had at those instants. The autopilot stamped most
messages itself (``time_boot_ms``); that clock is the log's truth.

:func:`autopilot_timeline` places every packet on it, on the receiver's scale:

- a timed packet at ``time_boot + offset``, where ``offset`` is the lower envelope of
  ``arrival - time_boot`` over the boot (latency only ever adds to it: the fastest
  message's arrival is nearest its sending);
- an untimed one (HEARTBEAT, TERRAIN_REPORT, RANGEFINDER) delayed as much as the timed
  packet received before it (the first timed one, before any), as it was sent with it;
- a reboot (the autopilot's time back by more than
  :data:`~onboard.core.clock.REBOOT_BACKSTEP_NS`) starts a new boot with its own offset.

Over one boot the two clocks' drift (tens of ppm) is left in: 20 ms over a 10-minute
flight. Pure: integer nanoseconds in, integer nanoseconds out.
"""

from __future__ import annotations

from typing import Dict, List, Optional, Sequence

#: The autopilot's time going back by more than this is a reboot.
REBOOT_BACKSTEP_NS = 1_000_000_000


def boots(boot_ns: Sequence[Optional[int]]) -> List[int]:
    """The boot each packet belongs to (0, 1, ...): a new one where the autopilot's time
    steps back by more than REBOOT_BACKSTEP_NS from the newest of the boot so far."""
    found: List[int] = []
    boot = 0
    newest: Optional[int] = None
    for t in boot_ns:
        if t is not None:
            if newest is not None and t < newest - REBOOT_BACKSTEP_NS:
                boot += 1
                newest = None
            newest = t if newest is None else max(newest, t)
        found.append(boot)
    return found


def autopilot_timeline(arrival_ns: Sequence[int], boot_ns: Sequence[Optional[int]]) -> List[int]:
    """Each packet's time on the autopilot's clock (see the module), for packets given in
    the order received: ``arrival_ns`` their receive times, ``boot_ns`` the autopilot's
    time each carries (None: none). Where no packet of a boot is timed, its arrivals."""
    if len(arrival_ns) != len(boot_ns):
        raise ValueError("one boot time (or None) for each arrival")
    which = boots(boot_ns)
    offsets: Dict[int, int] = {}
    for arrival, boot, k in zip(arrival_ns, boot_ns, which):
        if boot is not None:
            delay = arrival - boot
            offsets[k] = delay if k not in offsets else min(offsets[k], delay)
    times: List[int] = []
    delays: List[Optional[int]] = []
    for arrival, boot, k in zip(arrival_ns, boot_ns, which):
        t = arrival if boot is None else boot + offsets[k]
        times.append(t)
        delays.append(None if boot is None else arrival - t)
    # An untimed packet: the delay of the timed one received before it in its boot;
    # before the first of its boot, that first one's.
    for order in (range(len(delays)), range(len(delays) - 1, -1, -1)):
        carried: Optional[int] = None
        current = -1
        for i in order:
            if which[i] != current:
                carried, current = None, which[i]
            if delays[i] is not None:
                carried = delays[i]
            elif carried is not None:
                times[i] = arrival_ns[i] - carried
                delays[i] = carried  # placed: the second pass leaves it
    return times
