#!/usr/bin/env python3
"""Rewrites an MCAP file with one message's log time changed, with the independent MCAP
library (PyPI `mcap`): everything else (header, schemas, channels, every other message,
metadata, attachments) is copied as it is, and the new file has a correct summary, so a
reader sees the changed log time and nothing else wrong.

    tests/mutate_log_time.py IN.mcap OUT.mcap TOPIC INDEX VALUE

INDEX counts the messages of TOPIC from 0 in file order; VALUE is a log time in ns, or
`backwards` for one second before the message that precedes it on TOPIC (at least 0).
"""

import sys

from mcap.reader import make_reader
from mcap.writer import Writer


def main() -> None:
    source, target, topic, index, value = sys.argv[1:]
    index = int(index)
    with open(source, "rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
        messages = list(reader.iter_messages(log_time_order=False))
        metadata = list(reader.iter_metadata())
        attachments = list(reader.iter_attachments())
    on_topic = [k for k, (_, channel, _) in enumerate(messages) if channel.topic == topic]
    if index >= len(on_topic):
        sys.exit(f"{source}: {topic} has {len(on_topic)} messages, no index {index}")
    changed = on_topic[index]
    if value == "backwards":
        before = messages[on_topic[index - 1]][2].log_time if index > 0 else 0
        new_log_time = max(before - 1_000_000_000, 0)
    else:
        new_log_time = int(value)
    with open(target, "wb") as out:
        writer = Writer(out)
        writer.start(profile=header.profile, library=header.library)
        schema_ids = {}
        for schema in summary.schemas.values():
            schema_ids[schema.id] = writer.register_schema(
                schema.name, schema.encoding, schema.data
            )
        channel_ids = {}
        for channel in summary.channels.values():
            channel_ids[channel.id] = writer.register_channel(
                channel.topic,
                channel.message_encoding,
                schema_ids.get(channel.schema_id, 0),
                dict(channel.metadata),
            )
        for k, (_, channel, message) in enumerate(messages):
            log_time = new_log_time if k == changed else message.log_time
            writer.add_message(
                channel_ids[channel.id],
                log_time,
                message.data,
                message.publish_time,
                message.sequence,
            )
        for m in metadata:
            writer.add_metadata(m.name, dict(m.metadata))
        for a in attachments:
            writer.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
        writer.finish()
    print(new_log_time)


if __name__ == "__main__":
    main()
