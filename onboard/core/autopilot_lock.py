"""Who the autopilot is: which sender the link believes, and when that changes.

Anyone on the link can send a HEARTBEAT. The lock:

- with a configured ``system_id`` (and ``component_id``, 0: any) believes only
  that autopilot;
- with ``system_id = 0`` it locks onto the first autopilot that keeps a steady
  heartbeat — ``STEADY_HEARTBEATS`` in a row, none further apart than the link
  timeout — or a heartbeat and a stream (``STEADY_STREAM`` messages after it,
  within the timeout: a real autopilot streams at tens of Hz, so the lock comes
  a fraction of a second after its first heartbeat); not the first one heard:
  one HEARTBEAT sent first no longer keeps the real autopilot out;
- re-locks only when the locked autopilot has been silent for ``relock_after_ns``
  (far longer than the link timeout: a flood that makes the kernel drop the
  autopilot's datagrams silences it for seconds, and must not hand the lock to
  the flooder) and another one is steady; never onto a source that spoke while
  the locked one was alive (a spoofer that waits for its flood to work);
  ``relock_after_ns = 0``: never; every change is reported as an event;
- with a ``pinned`` address (``[telemetry] autopilot_address``) believes only
  the autopilot at that address, whoever speaks first;
- once locked, takes state only from the locked autopilot's component and the
  configured extra components (gimbals), and only from the address the
  locked autopilot's heartbeats come from (UDP: host and port), so that
  component 99 of the same system, or the same ids from another port, change
  nothing. Every refusal is counted by its reason.

Pure: senders, addresses and times are arguments.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, Hashable, Optional, Sequence, Set, Tuple

#: Heartbeats in a row, each within the link timeout of the one before, that make a
#: sender steady (an autopilot beats at 1 Hz: the lock comes a second after the first;
#: one HEARTBEAT sent first, then silence, locks nothing).
STEADY_HEARTBEATS = 2
#: Messages after a heartbeat, from the same source within the link timeout, that make
#: it steady as well.
STEADY_STREAM = 10

#: Sources remembered as heard while the locked autopilot spoke (a spoofer rotating
#: ports fills it at most this far; one past it is not barred, and still needs the
#: locked autopilot's long silence).
MAX_BARRED = 4096

Sender = Tuple[int, int]
#: A sender at one address: the same ids from another UDP port are another source.
Source = Tuple[Sender, Optional[Hashable]]


@dataclass
class _Candidate:
    beats: int
    last_ns: int
    #: Other messages since its last heartbeat.
    stream: int = 0


class AutopilotLock:
    """The sender the link believes, chosen from the heartbeats it hears."""

    def __init__(
        self,
        system_id: int,
        component_id: int,
        timeout_ns: int,
        extra_components: Sequence[int] = (),
        relock_after_ns: Optional[int] = None,
        pinned: Optional[Hashable] = None,
    ) -> None:
        self._system_id = system_id
        self._component_id = component_id
        self._timeout_ns = timeout_ns
        self._extra = frozenset(extra_components)
        #: The locked autopilot's silence after which another may take the lock (0: never).
        self._relock_after_ns = timeout_ns if relock_after_ns is None else relock_after_ns
        self._pinned = pinned
        self._candidates: Dict[Source, _Candidate] = {}
        #: Sources heard while the locked autopilot was alive: never locked onto.
        self._barred: Set[Source] = set()
        self._locked: Optional[Source] = None
        #: Refusals by reason ("other system", "other component", "another address",
        #: "before the lock").
        self.refused: Dict[str, int] = {}
        #: Locks and re-locks.
        self.changes = 0

    @property
    def locked(self) -> Optional[Sender]:
        """The autopilot believed, or None before the lock."""
        return None if self._locked is None else self._locked[0]

    @property
    def address(self) -> Optional[Hashable]:
        """Where the locked autopilot's heartbeats come from (where replies go)."""
        return None if self._locked is None else self._locked[1]

    def _wanted(self, sender: Sender, address: Optional[Hashable]) -> bool:
        if self._pinned is not None and address != self._pinned:
            return False
        if self._system_id and sender[0] != self._system_id:
            return False
        return not (self._component_id and sender[1] != self._component_id)

    def _alive(self, t_ns: int) -> bool:
        """Whether the locked autopilot has spoken within the link timeout of ``t_ns``."""
        current = None if self._locked is None else self._candidates.get(self._locked)
        return current is not None and t_ns - current.last_ns <= self._timeout_ns

    def _note_stranger(self, source: Source, t_ns: int) -> None:
        # A source speaking while the locked autopilot speaks is not the autopilot come
        # back: it can never take the lock (the book is bounded like the candidates').
        stranger = self._locked is not None and source != self._locked and self._alive(t_ns)
        if stranger and len(self._barred) < MAX_BARRED:
            self._barred.add(source)

    def heartbeat(self, sender: Sender, address: Optional[Hashable], t_ns: int) -> Optional[str]:
        """An autopilot HEARTBEAT from ``sender`` at ``address``: the event text when the
        lock changes (a lock or a re-lock), else None."""
        if not self._wanted(sender, address):
            return None
        source = (sender, address)
        self._note_stranger(source, t_ns)
        candidate = self._candidates.get(source)
        if candidate is None or t_ns - candidate.last_ns > self._timeout_ns:
            candidate = _Candidate(0, t_ns)
            self._candidates[source] = candidate
        candidate.beats += 1
        candidate.last_ns = t_ns
        candidate.stream = 0
        # Forget sources silent for long: a spoofer rotating ports must not grow the book.
        silent_long = 10 * self._timeout_ns
        for gone in [
            s
            for s, c in self._candidates.items()
            if t_ns - c.last_ns > silent_long and s != self._locked  # its silence counts on
        ]:
            del self._candidates[gone]
        if candidate.beats < STEADY_HEARTBEATS:
            return None
        return self._maybe_lock(source, t_ns)

    def message(self, sender: Sender, address: Optional[Hashable], t_ns: int) -> Optional[str]:
        """Any other message from ``sender`` at ``address``: the event text when its stream
        makes a heartbeat not yet steady steady (and the lock changes), else None."""
        self._note_stranger((sender, address), t_ns)
        candidate = self._candidates.get((sender, address))
        if candidate is None or t_ns - candidate.last_ns > self._timeout_ns:
            return None
        candidate.stream += 1
        if candidate.stream != STEADY_STREAM:
            return None
        return self._maybe_lock((sender, address), t_ns)

    def _maybe_lock(self, source: Source, t_ns: int) -> Optional[str]:
        """Lock onto a steady ``source`` unless it is the lock, or the locked one speaks."""
        previous = self._locked
        if source == previous:
            return None
        if previous is not None:
            if not self._relock_after_ns or source in self._barred:
                return None  # never, or a source heard while the locked one spoke
            current = self._candidates.get(previous)
            if current is not None and t_ns - current.last_ns <= self._relock_after_ns:
                return None  # not silent for long enough: it may only be drowned
        self._locked = source
        self.changes += 1
        sender = source[0]
        if previous is None:
            return f"locked onto autopilot {sender[0]}/{sender[1]}"
        gone = self._candidates.get(previous)
        silent = "" if gone is None else f" for {(t_ns - gone.last_ns) / 1e9:.1f} s"
        moved = " at another address" if previous[0] == sender else ""
        return (
            f"autopilot {previous[0][0]}/{previous[0][1]} silent{silent}: locked onto "
            f"{sender[0]}/{sender[1]}{moved}"
        )

    def accepts(self, sender: Sender, address: Optional[Hashable]) -> bool:
        """True when a message from ``sender`` at ``address`` may reach the state; a
        refusal is counted."""
        reason = self._refusal(sender, address)
        if reason is None:
            return True
        self.refused[reason] = self.refused.get(reason, 0) + 1
        return False

    def _refusal(self, sender: Sender, address: Optional[Hashable]) -> Optional[str]:
        if self._locked is None:
            return "before the lock"
        (system, component), locked_address = self._locked
        if sender[0] != system:
            return "other system"
        if sender[1] != component and sender[1] not in self._extra:
            return "other component"
        if address != locked_address:
            return "another address"
        return None
