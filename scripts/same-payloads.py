#!/usr/bin/env python3
"""Compares the message payloads of two MCAP recordings, or of two directories of them.

A refactoring must not change what gaze records. This script reads both files with the
reference Python reader (PyPI `mcap`, linear stream read with CRCs checked) and compares,
in file order per topic:

  * the channels: topic, message encoding, schema name, schema encoding, schema bytes and
    the channel metadata;
  * every message: topic, log time, publish time, sequence and the payload bytes;
  * the attachments: name, media type and bytes.

Metadata records are left out (they carry the tool version and the resolved configuration,
whose layout may change without changing the run). Chunking and compression are left out
too: the same messages may be grouped differently.

Usage: same-payloads.py [--ignore-publish-time] A B
                                   (two .mcap files, or two directories: every *.mcap of A
                                    is compared with the file of the same name in B)

--ignore-publish-time leaves the publish time out: a paced or hardware run stamps it with
the wall time each message was logged at, so a paced run and an unpaced one of the same
seed differ there and nowhere else.
Exit 0 when everything is identical, 1 at the first difference (printed), 2 for bad usage.
"""

import sys
from pathlib import Path

from mcap.stream_reader import StreamReader
from mcap.records import Attachment, Channel, Message, Schema


def read(path, publish_time=True):
    schemas, channels, topics, attachments = {}, {}, {}, []
    messages = {}
    with open(path, "rb") as f:
        for record in StreamReader(f, skip_magic=False, emit_chunks=False).records:
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                s = schemas.get(record.schema_id)
                channels[record.id] = record.topic
                topics[record.topic] = (
                    record.message_encoding,
                    s.name if s else None,
                    s.encoding if s else None,
                    bytes(s.data) if s else None,
                    tuple(sorted(record.metadata.items())),
                )
            elif isinstance(record, Message):
                topic = channels[record.channel_id]
                messages.setdefault(topic, []).append(
                    (
                        record.log_time,
                        record.publish_time if publish_time else None,
                        record.sequence,
                        bytes(record.data),
                    )
                )
            elif isinstance(record, Attachment):
                attachments.append((record.name, record.media_type, bytes(record.data)))
    return topics, messages, attachments


def compare(a, b, publish_time=True):
    ta, ma, aa = read(a, publish_time)
    tb, mb, ab = read(b, publish_time)
    if set(ta) != set(tb):
        return f"topics differ: only in A {sorted(set(ta) - set(tb))}, only in B {sorted(set(tb) - set(ta))}"
    for topic in sorted(ta):
        if ta[topic] != tb[topic]:
            return f"{topic}: the channel or its schema differs"
        xs, ys = ma.get(topic, []), mb.get(topic, [])
        for i, (x, y) in enumerate(zip(xs, ys)):
            if x != y:
                what = "log time" if x[0] != y[0] else "payload" if x[3] != y[3] else "header"
                return f"{topic}: message {i} (log time {x[0]} ns) differs in its {what}"
        if len(xs) != len(ys):
            return f"{topic}: {len(xs)} messages in A, {len(ys)} in B"
    if aa != ab:
        return "attachments differ"
    return None


def main(argv):
    publish_time = "--ignore-publish-time" not in argv
    argv = [a for a in argv if a != "--ignore-publish-time"]
    if len(argv) != 3:
        print(__doc__.strip().splitlines()[0], file=sys.stderr)
        print("usage: same-payloads.py A B", file=sys.stderr)
        return 2
    a, b = Path(argv[1]), Path(argv[2])
    if a.is_dir() != b.is_dir():
        print("same-payloads: give two files or two directories", file=sys.stderr)
        return 2
    pairs = (
        [(p, b / p.relative_to(a)) for p in sorted(a.rglob("*.mcap"))] if a.is_dir() else [(a, b)]
    )
    if not pairs:
        print(f"same-payloads: {a}: no .mcap files", file=sys.stderr)
        return 2
    failed = 0
    for x, y in pairs:
        if not y.exists():
            print(f"{x}: missing in {b}")
            failed += 1
            continue
        difference = compare(x, y, publish_time)
        if difference:
            print(f"{x}: {difference}")
            failed += 1
    total = len(pairs)
    print(f"same-payloads: {total - failed} of {total} recordings identical")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
