"""Rebuild a valid MCAP file from a truncated or damaged one (`agv log-recover IN OUT`).

A crash leaves a file without summary and footer, often with a half-written last chunk. The
seeking reader refuses such a file, so this reads it sequentially record by record, keeps every
schema, channel, metadata record, attachment and message of every complete chunk up to the
first damage, and writes them into a new file with a fresh summary and footer, plus a
``recovered`` metadata record (source file name, whether it was complete, where it was damaged).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

from mcap.records import Attachment, Channel, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer


class RecoverError(Exception):
    """The input cannot be used at all (missing, unreadable, not MCAP)."""


@dataclass
class RecoverReport:
    messages: int = 0
    channels: int = 0
    schemas: int = 0
    metadata: int = 0
    attachments: int = 0
    orphan_messages: int = 0  # messages whose channel record was lost
    complete: bool = False  # the input had its footer (nothing was lost)
    damage_offset: Optional[int] = None  # byte offset where reading stopped
    damage: Optional[str] = None
    topics: dict[str, int] = field(default_factory=dict)

    def summary(self) -> str:
        text = (f"recovered {self.messages} messages on {self.channels} channels "
                f"({self.schemas} schemas, {self.metadata} metadata, {self.attachments} attachments)")
        if self.complete:
            return text + "; the input was complete"
        text += f"; input damaged at byte {self.damage_offset}: {self.damage}"
        if self.orphan_messages:
            text += f"; {self.orphan_messages} messages without a channel dropped"
        return text


_MAGIC = b"\x89MCAP0\r\n"


def recover(in_path: str | Path, out_path: str | Path, compression: str = "zstd",
            chunk_size: int = 1024 * 1024) -> RecoverReport:
    in_path, out_path = Path(in_path), Path(out_path)
    if in_path.resolve() == out_path.resolve():
        raise RecoverError("the output must be a different file than the input")
    try:
        src = open(in_path, "rb")
    except OSError as exc:
        raise RecoverError(f"cannot read {in_path}: {exc.strerror}") from None
    with src:
        if src.read(len(_MAGIC)) != _MAGIC:
            raise RecoverError(f"{in_path} is not an MCAP file (bad magic at byte 0)")
        src.seek(0)
        size = in_path.stat().st_size
        report = RecoverReport()
        try:
            out = open(out_path, "wb")
        except OSError as exc:
            raise RecoverError(f"cannot write {out_path}: {exc.strerror}") from None
        with out:
            comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}[compression]
            writer = Writer(out, chunk_size=chunk_size, compression=comp)
            started = False
            schema_map: dict[int, int] = {}
            channel_map: dict[int, int] = {}
            topic_of: dict[int, str] = {}
            reader = StreamReader(src, record_size_limit=max(size, 1))
            records = reader.records
            while True:
                try:
                    record = next(records)
                except StopIteration:
                    report.complete = True
                    break
                except Exception as exc:  # truncation shows up as EOF, struct or decompression errors
                    report.damage_offset = _offset(src)
                    report.damage = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
                    break
                if isinstance(record, Header):
                    if not started:
                        writer.start(profile=record.profile, library=record.library or "agv-runtime log-recover")
                        started = True
                    continue
                if not started:
                    writer.start(profile="", library="agv-runtime log-recover")
                    started = True
                if isinstance(record, Schema):
                    if record.id not in schema_map:
                        schema_map[record.id] = writer.register_schema(record.name, record.encoding, record.data)
                        report.schemas += 1
                elif isinstance(record, Channel):
                    if record.id not in channel_map:
                        sid = schema_map.get(record.schema_id, 0) if record.schema_id else 0
                        channel_map[record.id] = writer.register_channel(
                            topic=record.topic, message_encoding=record.message_encoding, schema_id=sid,
                            metadata=dict(record.metadata))
                        topic_of[record.id] = record.topic
                        report.channels += 1
                elif isinstance(record, Message):
                    cid = channel_map.get(record.channel_id)
                    if cid is None:
                        report.orphan_messages += 1
                        continue
                    writer.add_message(cid, log_time=record.log_time, publish_time=record.publish_time,
                                       data=record.data, sequence=record.sequence)
                    report.messages += 1
                    topic = topic_of[record.channel_id]
                    report.topics[topic] = report.topics.get(topic, 0) + 1
                elif isinstance(record, Metadata):
                    writer.add_metadata(record.name, dict(record.metadata))
                    report.metadata += 1
                elif isinstance(record, Attachment):
                    writer.add_attachment(record.create_time, record.log_time, record.name, record.media_type,
                                          record.data)
                    report.attachments += 1
                # Index, statistics and summary records are rebuilt by the writer.
            if not started:
                writer.start(profile="", library="agv-runtime log-recover")
            # Marks the output as rebuilt (`agv logs list` shows it "recovered").
            writer.add_metadata("recovered", {
                "source": in_path.name, "complete": "true" if report.complete else "false",
                "damage_offset": "" if report.damage_offset is None else str(report.damage_offset),
                "damage": report.damage or "", "messages": str(report.messages)})
            writer.finish()
    return report


def _offset(f) -> Optional[int]:
    try:
        return f.tell()
    except (OSError, ValueError):
        return None
