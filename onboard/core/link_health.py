"""Link health: what arrived, what was lost or broken, and whether the link is up.

Pure bookkeeping fed by the link adapter: message arrivals with their
sequence numbers, bad frames, messages of other systems. MAVLink numbers
every frame per sender (0–255), so a gap in a sender's sequence is frames
lost on the way.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Deque, Dict, List, Optional, Tuple

RATE_WINDOW_NS = 5_000_000_000


@dataclass(frozen=True)
class LinkHealth:
    """A snapshot of the link, for status messages and the telemetry view."""

    state: str  # "waiting" (no autopilot yet), "ok", "lost"
    system_id: Optional[int]
    messages: int
    rates_hz: Tuple[Tuple[str, float], ...]
    bad_frames: int
    unknown_ids: int
    other_systems: int
    lost_packets: int
    loss_fraction: float
    reboots: int
    link_losses: int
    last_message_age_ms: Optional[float]
    queue_drops: int
    #: Frames refused, by reason: "before the lock", "other system", "other component",
    #: "another address", "unsigned" (with a signing key), "signature: <why>" (a signed
    #: frame refused by onboard.core.signing: a wrong signature, a replay, a stale new
    #: stream); each refused frame is counted once.
    refused: Tuple[Tuple[str, int], ...] = ()
    #: Frames that carried a MAVLink 2 signature no key was configured to verify.
    signed_unverified: int = 0
    #: Autopilot times that stepped back without making a reboot (not used).
    time_travel: int = 0
    #: Locks and re-locks, newest last (the last 20), and how many there were in all.
    events: Tuple[str, ...] = ()
    event_count: int = 0
    #: Datagrams the kernel dropped on the link's UDP socket, its receive buffer full (a
    #: flood, or a service too slow to read); None where the system does not say.
    kernel_drops: Optional[int] = None
    #: The UDP socket's receive buffer the kernel granted (bytes; 0: not UDP).
    receive_buffer_bytes: int = 0

    @property
    def ok(self) -> bool:
        return self.state == "ok"


class LinkStats:
    """Counters of one link; ``snapshot(now)`` turns them into a LinkHealth."""

    def __init__(self, timeout_ns: int) -> None:
        self.timeout_ns = timeout_ns
        self.system_id: Optional[int] = None
        self.messages = 0
        self.bad_frames = 0
        self.unknown_ids = 0
        self.other_systems = 0
        self.lost_packets = 0
        self.reboots = 0
        self.link_losses = 0
        self.queue_drops = 0
        self.refused: Dict[str, int] = {}
        self.signed_unverified = 0
        self.time_travel = 0
        self.events: List[str] = []
        self.event_count = 0
        self.kernel_drops: Optional[int] = None
        self.receive_buffer_bytes = 0
        self._lost_before_reset = 0
        # Per sender: [first, newest] unwrapped sequence numbers, and frames received.
        self._sequences: Dict[Tuple[int, int], List[int]] = {}
        self._recent: Deque[Tuple[int, str]] = deque()
        self._last_ns: Optional[int] = None
        self._was_lost = False

    def refuse(self, reason: str) -> None:
        """Count one frame refused for ``reason``."""
        self.refused[reason] = self.refused.get(reason, 0) + 1

    def note_event(self, text: str) -> None:
        """A lock or re-lock, kept with the last 20."""
        self.events = [*self.events, text][-20:]
        self.event_count += 1

    def note_message(
        self, t_ns: int, sender: Tuple[int, int], seq: Optional[int], msg_type: str
    ) -> bool:
        """Count one message of the locked system; True when it ends a lost link.

        ``seq`` None: the backend gives no sequence numbers, so no loss is counted.
        """
        self.messages += 1
        if seq is not None:
            self._count_sequence(sender, seq)
        self._recent.append((t_ns, msg_type))
        while self._recent and self._recent[0][0] < t_ns - RATE_WINDOW_NS:
            self._recent.popleft()
        recovered = self._was_lost
        self._was_lost = False
        self._last_ns = t_ns
        return recovered

    def _count_sequence(self, sender: Tuple[int, int], seq: int) -> None:
        # Unwrap the 8-bit counter around the newest seen, so that frames the
        # jitter reordered count as received, not as 255 lost.
        entry = self._sequences.get(sender)
        if entry is None:
            self._sequences[sender] = [seq, seq, 1]
            return
        first, newest, received = entry
        unwrapped = newest + (seq - newest + 128) % 256 - 128
        entry[0] = min(first, unwrapped)
        entry[1] = max(newest, unwrapped)
        entry[2] = received + 1
        self._update_lost()

    def _update_lost(self) -> None:
        lost = 0
        for first, newest, received in self._sequences.values():
            lost += max(0, newest - first + 1 - received)
        self.lost_packets = self._lost_before_reset + lost

    def reset_sequences(self) -> None:
        """After a reboot the sender counts from 0 again: that is no loss."""
        self._lost_before_reset = self.lost_packets
        self._sequences.clear()

    def check(self, now_ns: int) -> bool:
        """True the first time the link is found lost (no message for the timeout)."""
        if self._last_ns is None or self._was_lost:
            return False
        if now_ns - self._last_ns > self.timeout_ns:
            self._was_lost = True
            self.link_losses += 1
            return True
        return False

    def snapshot(self, now_ns: int) -> LinkHealth:
        counts: Dict[str, int] = {}
        for t_ns, msg_type in self._recent:
            if t_ns >= now_ns - RATE_WINDOW_NS:
                counts[msg_type] = counts.get(msg_type, 0) + 1
        seconds = RATE_WINDOW_NS / 1e9
        if self._last_ns is None:
            state, age = "waiting", None
        else:
            age = (now_ns - self._last_ns) / 1e6
            state = "lost" if now_ns - self._last_ns > self.timeout_ns else "ok"
        expected = self.messages + self.lost_packets
        return LinkHealth(
            state=state,
            system_id=self.system_id,
            messages=self.messages,
            rates_hz=tuple(sorted((k, v / seconds) for k, v in counts.items())),
            bad_frames=self.bad_frames,
            unknown_ids=self.unknown_ids,
            other_systems=self.other_systems,
            lost_packets=self.lost_packets,
            loss_fraction=self.lost_packets / expected if expected else 0.0,
            reboots=self.reboots,
            link_losses=self.link_losses,
            last_message_age_ms=age,
            queue_drops=self.queue_drops,
            refused=tuple(sorted(self.refused.items())),
            signed_unverified=self.signed_unverified,
            time_travel=self.time_travel,
            events=tuple(self.events),
            event_count=self.event_count,
            kernel_drops=self.kernel_drops,
            receive_buffer_bytes=self.receive_buffer_bytes,
        )
