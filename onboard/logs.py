"""``onboard log info`` and ``recover``: what a flight log holds; a cut-short log made whole.

Reads the file front to back (the same path for a whole file and for one cut
short by a crash: a truncated file is read up to its last whole chunk, and
the answer says where it ended). A file that is not MCAP, or not readable, is
a one-line :class:`~onboard.errors.OnboardError`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, Dict, List, Optional, Tuple

from onboard.adapters.protocols import McapWriter
from onboard.errors import OnboardError

#: A channel silent for longer than this between two of its messages has a gap
#: (twice the period of the slowest stream, the 1 Hz status).
GAP_NS = 2_000_000_000


@dataclass
class ChannelSummary:
    topic: str
    schema: str
    encoding: str
    messages: int = 0
    first_ns: int = 0
    last_ns: int = 0
    largest_gap_ns: int = 0
    gaps: int = 0


@dataclass
class LogSummary:
    path: str
    size_bytes: int
    channels: Dict[str, ChannelSummary] = field(default_factory=dict)
    metadata: List[str] = field(default_factory=list)
    messages: int = 0
    #: Why reading stopped early (a truncated or damaged file), or None.
    truncated: Optional[str] = None

    @property
    def duration_s(self) -> float:
        firsts = [c.first_ns for c in self.channels.values() if c.messages]
        lasts = [c.last_ns for c in self.channels.values() if c.messages]
        return (max(lasts) - min(firsts)) / 1e9 if firsts else 0.0


def read_summary(path: str) -> LogSummary:
    """Every message's channel and time, counted; stops (and says why) at a damaged end."""
    from mcap.exceptions import InvalidMagic
    from mcap.reader import NonSeekingReader
    from mcap.records import Metadata
    from mcap.stream_reader import StreamReader

    file = Path(path)
    if not file.is_file():
        raise OnboardError(f"{path}: no such file")
    summary = LogSummary(str(file), file.stat().st_size)
    with open(file, "rb") as stream:
        reader = NonSeekingReader(stream)
        try:
            for schema, channel, message in reader.iter_messages(log_time_order=False):
                entry = summary.channels.get(channel.topic)
                if entry is None:
                    name = schema.name if schema is not None else ""
                    entry = ChannelSummary(channel.topic, name, channel.message_encoding)
                    summary.channels[channel.topic] = entry
                t_ns = message.publish_time
                if entry.messages:
                    gap = t_ns - entry.last_ns
                    if gap > entry.largest_gap_ns:
                        entry.largest_gap_ns = gap
                    if gap > GAP_NS:
                        entry.gaps += 1
                else:
                    entry.first_ns = t_ns
                entry.last_ns = max(entry.last_ns, t_ns)
                entry.messages += 1
                summary.messages += 1
        except InvalidMagic:
            raise OnboardError(f"{path}: not an MCAP file (no MCAP magic bytes)") from None
        except Exception as error:
            if summary.messages == 0 and file.stat().st_size < 16:
                raise OnboardError(f"{path}: not an MCAP file (too short)") from None
            summary.truncated = f"{type(error).__name__}: {error}"[:200]
    with open(file, "rb") as stream:
        try:
            for record in StreamReader(stream).records:
                if isinstance(record, Metadata):
                    summary.metadata.append(record.name)
        except Exception:
            pass
    return summary


def info_record(summary: LogSummary) -> Dict[str, Any]:
    return {
        "path": summary.path,
        "size_bytes": summary.size_bytes,
        "messages": summary.messages,
        "duration_s": summary.duration_s,
        "truncated": summary.truncated,
        "metadata": summary.metadata,
        "channels": [
            {
                "topic": c.topic,
                "schema": c.schema,
                "encoding": c.encoding,
                "messages": c.messages,
                "largest_gap_s": c.largest_gap_ns / 1e9,
                "gaps": c.gaps,
            }
            for c in sorted(summary.channels.values(), key=lambda c: c.topic)
        ],
    }


def print_info(summary: LogSummary, as_json: bool, out: IO[str]) -> None:
    record = info_record(summary)
    if as_json:
        print(json.dumps(record), file=out)
        return
    print(
        f"{summary.path}: {summary.size_bytes / 1e6:.1f} MB, {summary.messages} messages "
        f"over {summary.duration_s:.1f} s",
        file=out,
    )
    if summary.truncated:
        print(f"  truncated: read up to the last whole chunk ({summary.truncated})", file=out)
    print(f"  metadata: {', '.join(summary.metadata) or 'none'}", file=out)
    print(
        f"  {'topic':24s} {'schema':28s} {'messages':>9s} {'largest gap':>12s} {'gaps>2s':>8s}",
        file=out,
    )
    for channel in record["channels"]:
        print(
            f"  {channel['topic']:24s} {channel['schema'] or channel['encoding']:28s} "
            f"{channel['messages']:9d} {channel['largest_gap_s']:10.2f} s {channel['gaps']:8d}",
            file=out,
        )


def recover(path: str, out_path: str) -> Tuple[LogSummary, int]:
    """Rewrite a log cut short (no footer, a torn last chunk) as a whole file: every message
    up to the damage, its schemas, channels and metadata, then a summary and footer.
    Returns the source's summary and the messages written."""
    from mcap.exceptions import InvalidMagic
    from mcap.reader import NonSeekingReader
    from mcap.records import Metadata
    from mcap.stream_reader import StreamReader
    from mcap.writer import Writer

    source = read_summary(path)
    if Path(out_path).resolve() == Path(path).resolve():
        raise OnboardError(f"{out_path}: the recovered log must be a new file, not the source")
    written = 0
    with open(path, "rb") as stream, open(out_path, "wb") as target:
        writer: McapWriter = Writer(target)
        writer.start(profile="", library="onboard-detector (log recover)")
        try:
            for record in StreamReader(stream).records:
                if isinstance(record, Metadata):
                    writer.add_metadata(record.name, dict(record.metadata))
        except Exception:
            pass
        stream.seek(0)
        schemas: Dict[int, int] = {}
        channels: Dict[int, int] = {}
        try:
            for schema, channel, message in NonSeekingReader(stream).iter_messages(
                log_time_order=False
            ):
                if channel.id not in channels:
                    schema_id = 0
                    if schema is not None:
                        if schema.id not in schemas:
                            schemas[schema.id] = writer.register_schema(
                                schema.name, schema.encoding, schema.data
                            )
                        schema_id = schemas[schema.id]
                    channels[channel.id] = writer.register_channel(
                        channel.topic, channel.message_encoding, schema_id, channel.metadata
                    )
                writer.add_message(
                    channels[channel.id],
                    log_time=message.log_time,
                    data=message.data,
                    publish_time=message.publish_time,
                    sequence=message.sequence,
                )
                written += 1
        except InvalidMagic:
            raise OnboardError(f"{path}: not an MCAP file (no MCAP magic bytes)") from None
        except Exception:
            pass
        writer.finish()
    return source, written
