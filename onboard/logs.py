"""Flight logs as files: what kind a file is (MCAP, tlog, DataFlash, ULog, by its first
bytes), MCAP read within bounds, ``onboard log info`` and ``recover`` (what a log holds; a
cut-short log made whole).

Reads the file front to back (the same path for a whole file and for one cut
short by a crash: a truncated file is read up to its last whole chunk, and
the answer says where it ended). A file that is not MCAP, or not readable, is
a one-line :class:`~onboard.errors.OnboardError`.
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import IO, Any, Dict, Iterator, List, Optional, Tuple

import lz4.frame
from mcap.exceptions import EndOfFile, InvalidMagic
from mcap.records import Channel, Chunk, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import Writer

from onboard.adapters.protocols import McapWriter
from onboard.core.dji_srt import is_srt
from onboard.errors import OnboardError
from onboard.files import FileRefused, open_stream

#: The first bytes that tell a log's kind (:func:`kind_of`).
ULOG_MAGIC = b"ULog\x01\x12\x35"
DATAFLASH_HEAD = b"\xa3\x95"
MCAP_MAGIC = b"\x89MCAP0\r\n"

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


#: The largest record a log may hold on disk (a frame is ~0.3 MB, a chunk a few MB), and
#: the most a chunk may declare, or inflate to, uncompressed: a 65 KB log whose zstd
#: chunk inflates to 2 GiB took 4.2 GB of RSS to read.
MAX_RECORD_BYTES = 256 * 1024 * 1024
MAX_CHUNK_BYTES = 256 * 1024 * 1024


def bounded_records(stream: IO[bytes]) -> Iterator[Any]:
    """Every MCAP record of ``stream``, the records of each chunk in their place. A record
    or a chunk larger than the limits ends the reading (raised as damage, so that what came
    before it is kept): nothing is allocated past MAX_CHUNK_BYTES."""
    reader = StreamReader(stream, emit_chunks=True, record_size_limit=MAX_RECORD_BYTES)
    for record in reader.records:
        if not isinstance(record, Chunk):
            yield record
            continue
        if record.uncompressed_size > MAX_CHUNK_BYTES:
            raise ValueError(
                f"a chunk declares {record.uncompressed_size:,} bytes uncompressed, more than "
                f"{MAX_CHUNK_BYTES:,}: not inflated"
            )
        if record.compression == "lz4":
            # lz4 would inflate to whatever the frame holds, whatever the chunk declares.
            inflated = lz4.frame.LZ4FrameDecompressor().decompress(
                record.data, max_length=record.uncompressed_size + 1
            )
            if len(inflated) != record.uncompressed_size:
                raise ValueError(
                    f"an lz4 chunk inflates past the {record.uncompressed_size:,} bytes it "
                    "declares: not read"
                )
            record = replace(record, compression="", data=inflated)
        # zstd inflates to at most the declared (now bounded) size.
        yield from breakup_chunk(record)


def bounded_messages(stream: IO[bytes]) -> Iterator[Tuple[Any, Any, Any]]:
    """(schema or None, channel, message) of every message, as ``NonSeekingReader`` gives
    them in file order, read through :func:`bounded_records`."""
    schemas: Dict[int, Any] = {}
    channels: Dict[int, Any] = {}
    for record in bounded_records(stream):
        if isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            channels[record.id] = record
        elif isinstance(record, Message):
            channel = channels.get(record.channel_id)
            if channel is None:
                raise ValueError(f"a message on channel {record.channel_id}, never declared")
            yield schemas.get(channel.schema_id), channel, record


def kind_of(path: str) -> Optional[str]:
    """ "mcap", "ulog", "dataflash", "tlog", "dji-srt" or None, from the file's first
    bytes."""
    try:
        with open_stream(path, "log", "log") as stream:
            head = stream.read(64)
    except (FileRefused, OSError):
        return None
    if head.startswith(MCAP_MAGIC):
        return "mcap"
    if head.startswith(ULOG_MAGIC):
        return "ulog"
    if head.startswith(DATAFLASH_HEAD) and len(head) > 2 and head[2] == 0x80:
        return "dataflash"  # the first record is a FMT (type 128)
    if is_srt(head):
        return "dji-srt"
    if len(head) >= 10 and head[8] in (0xFE, 0xFD):
        (t_us,) = struct.unpack(">Q", head[:8])
        if 946_684_800_000_000 < t_us < 4_102_444_800_000_000:  # 2000–2100
            return "tlog"
    return None


def foreign_log_hint(path: str) -> Optional[str]:
    """For a flight log that is not MCAP, what to run instead (None: not one of those)."""
    kind = kind_of(path)
    names = {"tlog": "a MAVLink telemetry log", "dataflash": "an ArduPilot DataFlash log"}
    names["ulog"] = "a PX4 ULog"
    names["dji-srt"] = "a DJI telemetry subtitle file"
    if kind not in names:
        return None
    return (
        f"{path}: {names[kind]}, not an onboard MCAP log; bring it in with "
        f"`onboard log import {path} OUT.mcap [--video FILE]`, then use OUT.mcap"
    )


def not_mcap(path: str) -> str:
    """The one-line error for a file that is no MCAP: what to run instead where it is a
    flight log of another kind (tlog, DataFlash, ULog)."""
    return foreign_log_hint(path) or f"{path}: not an MCAP file (no MCAP magic bytes)"


def why_it_ends(error: Exception) -> str:
    """What cut a log's reading short, in words (mcap's EndOfFile says nothing)."""
    if isinstance(error, EndOfFile):
        return (
            "no summary and no footer after its last whole record, as a killed process leaves "
            "a log; `onboard log recover` rewrites it whole"
        )
    return (f"{type(error).__name__}: {error}" if str(error) else type(error).__name__)[:200]


def read_summary(path: str) -> LogSummary:
    """Every message's channel and time, counted; stops (and says why) at a damaged end."""
    file = Path(path)
    if not file.is_file():
        raise OnboardError(f"{path}: no such file")
    summary = LogSummary(str(file), file.stat().st_size)
    with open_stream(str(file), "log", "log") as stream:
        try:
            for schema, channel, message in bounded_messages(stream):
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
            raise OnboardError(not_mcap(path)) from None
        except Exception as error:
            if summary.messages == 0 and file.stat().st_size < 16:
                raise OnboardError(f"{path}: not an MCAP file (too short)") from None
            summary.truncated = why_it_ends(error)
    with open(file, "rb") as stream:
        try:
            for record in bounded_records(stream):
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
    source = read_summary(path)
    if Path(out_path).resolve() == Path(path).resolve():
        raise OnboardError(f"{out_path}: the recovered log must be a new file, not the source")
    written = 0
    with open(path, "rb") as stream, open(out_path, "wb") as target:
        writer: McapWriter = Writer(target)
        writer.start(profile="", library="onboard-detector (log recover)")
        try:
            for record in bounded_records(stream):
                if isinstance(record, Metadata):
                    writer.add_metadata(record.name, dict(record.metadata))
        except Exception:
            pass
        stream.seek(0)
        schemas: Dict[int, int] = {}
        channels: Dict[int, int] = {}
        try:
            for schema, channel, message in bounded_messages(stream):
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
            raise OnboardError(not_mcap(path)) from None
        except Exception:
            pass
        writer.finish()
    return source, written
