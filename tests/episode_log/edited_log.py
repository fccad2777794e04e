"""A hand edit of an episode log: every record copied with mcap's own writer, some
``visclab.episode`` fields or one topic's messages changed (visclab's writer refuses such
values, a text editor or a script does not). Loaded by path: tests are imported with
``--import-mode=importlib``.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from mcap.reader import make_reader
from mcap.writer import Writer

from visclab.formats.log_schema import METADATA_NAME


def edit_episode_metadata(src: Path, dst: Path, **fields: str) -> Path:
    """Copy ``src`` to ``dst`` with ``fields`` (name → stored string) of its metadata set."""
    return _copy(src, dst, fields, "", lambda data: data)


def rewrite_messages(src: Path, dst: Path, topic: str, edit: Callable[[bytes], bytes]) -> Path:
    """Copy ``src`` to ``dst`` with every message of ``topic`` replaced by ``edit(data)``."""
    return _copy(src, dst, {}, topic, edit)


def _copy(
    src: Path, dst: Path, fields: dict[str, str], topic: str, edit: Callable[[bytes], bytes]
) -> Path:
    with open(src, "rb") as source, open(dst, "wb") as out:
        reader = make_reader(source)
        summary = reader.get_summary()
        assert summary is not None, f"{src} has no summary to copy from"
        writer = Writer(out)
        writer.start(profile=reader.get_header().profile, library="a hand edit")
        schema_ids = {0: 0}
        for old_id, schema in summary.schemas.items():
            schema_ids[old_id] = writer.register_schema(schema.name, schema.encoding, schema.data)
        channel_ids = {
            old_id: writer.register_channel(
                channel.topic,
                channel.message_encoding,
                schema_ids[channel.schema_id],
                dict(channel.metadata),
            )
            for old_id, channel in summary.channels.items()
        }
        for record in reader.iter_metadata():
            values = dict(record.metadata)
            if record.name == METADATA_NAME:
                values.update(fields)
            writer.add_metadata(record.name, values)
        for attachment in reader.iter_attachments():
            writer.add_attachment(
                attachment.create_time,
                attachment.log_time,
                attachment.name,
                attachment.media_type,
                attachment.data,
            )
        for _, channel, message in reader.iter_messages(log_time_order=False):
            writer.add_message(
                channel_ids[channel.id],
                message.log_time,
                edit(message.data) if channel.topic == topic else message.data,
                message.publish_time,
                message.sequence,
            )
        writer.finish()
    return dst
