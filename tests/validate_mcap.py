#!/usr/bin/env python3
"""Independent validator for MCAP files, built on the reference Python libraries.

gaze writes MCAP with the Rust `mcap` crate; this script checks the result with a
second, unrelated implementation (the PyPI packages `mcap`, `mcap-protobuf-support`
and `jsonschema`), so that a file gaze writes is known to be readable by other tools,
not just by the code that wrote it.  Create an environment holding those packages
with `scripts/python-venv.sh DIR` and run this script with DIR/bin/python.

Usage: validate_mcap.py FILE.mcap [--allow-truncated]

What it checks:
  * every record of the file is read in order with `mcap.stream_reader.StreamReader`
    with CRC validation on (chunk CRCs and the data-section CRC in DataEnd);
  * every channel has a schema (schema id != 0) that is defined in the file, and a
    schema or channel id is never redefined with different content;
  * every message on a "protobuf" channel decodes with
    `mcap_protobuf.decoder.DecoderFactory` against the schema's FileDescriptorSet and
    leaves no unknown fields (which would mean the schema does not describe the data);
  * every message on a "json" channel (schema encoding must be "jsonschema") is
    strict JSON and validates against its schema, with `jsonschema`;
  * any other message encoding is an error ("unknown message encoding");
  * for a complete file, the seeking reader (`mcap.reader.make_reader` with
    `validate_crcs=True`) reads the summary section and every message through the
    chunk indexes, and must agree with the linear read: message counts per channel,
    metadata and attachment names, and the Statistics record if there is one.

With --allow-truncated, a file that ends early (no footer, e.g. the recorder was
killed) is read as far as its complete records go, and `"truncated": true` is
reported instead of an error.  Without it, truncation is an error.

On success one JSON object is printed to stdout and the exit code is 0:
  {"messages": N, "per_topic": {topic: count}, "protobuf_decoded": n,
   "json_validated": n, "truncated": bool, "metadata": [names],
   "attachments": [names]}
On any error the errors are printed to stderr, nothing to stdout, and the exit
code is 1.  (Exit code 2 means a usage error.)
"""

import argparse
import json
import sys
import traceback
import zlib
from collections import Counter

try:
    import jsonschema
    import jsonschema.exceptions
    import jsonschema.validators
    from google.protobuf import unknown_fields
    from google.protobuf.descriptor import FieldDescriptor
    from mcap.exceptions import EndOfFile
    from mcap.reader import make_reader
    from mcap.records import Attachment, Channel, Message, Metadata, Schema, Statistics
    from mcap.stream_reader import CRCValidationError, StreamReader
    from mcap_protobuf.decoder import DecoderFactory
except ImportError as exc:  # pragma: no cover - environment problem, not a file problem
    sys.stderr.write(
        f"validate_mcap.py: missing Python package ({exc}); create an environment with "
        "scripts/python-venv.sh DIR and run this script with DIR/bin/python\n"
    )
    sys.exit(1)

# Per-message problems (decode or schema failures) are collected so one run shows
# several of them; past this many, only the count is kept.
MAX_REPORTED_ERRORS = 50


class ValidationFailed(Exception):
    """A problem that stops the validation (the file cannot be read further)."""


class Truncated(EndOfFile):
    """The file ended in the middle of a record (or before the closing magic)."""

    def __init__(self, offset: int, wanted: int, got: int):
        super().__init__(
            f"it ends at byte {offset + got}, inside a record or before the closing magic "
            f"(a read wanted {wanted} bytes and got {got})"
        )
        self.offset = offset


class StrictFile:
    """Wraps a binary file so that a short read raises Truncated.

    The mcap library only notices the end of the file when a read returns no bytes at
    all; a record cut in the middle would otherwise be parsed from a short buffer and
    fail later with an unrelated error (bad decompression, struct errors).  With this
    wrapper, every record is either read whole or the read stops with Truncated.
    """

    def __init__(self, raw):
        self._raw = raw
        self.position = 0

    def read(self, n: int = -1) -> bytes:
        data = self._raw.read(n)
        if n is not None and n > 0 and len(data) < n:
            raise Truncated(self.position, n, len(data))
        self.position += len(data)
        return data

    def seekable(self) -> bool:
        return False


def _strict_json_constant(name: str):
    raise ValueError(f"{name} is not valid JSON")


def _is_repeated(field) -> bool:
    # protobuf >= 7 dropped FieldDescriptor.label in favour of is_repeated.
    if hasattr(field, "is_repeated"):
        return field.is_repeated
    return field.label == FieldDescriptor.LABEL_REPEATED


def _unknown_field_paths(msg, path: str):
    """Yields the paths of (sub)messages of msg that hold fields unknown to the schema."""
    if len(unknown_fields.UnknownFieldSet(msg)) > 0:
        yield path or "<root>"
    for field, value in msg.ListFields():
        if field.type != FieldDescriptor.TYPE_MESSAGE:
            continue
        sub = f"{path}.{field.name}" if path else field.name
        if field.message_type.GetOptions().map_entry:
            value_field = field.message_type.fields_by_name["value"]
            if value_field.type == FieldDescriptor.TYPE_MESSAGE:
                for key, item in value.items():
                    yield from _unknown_field_paths(item, f"{sub}[{key!r}]")
        elif _is_repeated(field):
            for i, item in enumerate(value):
                yield from _unknown_field_paths(item, f"{sub}[{i}]")
        else:
            yield from _unknown_field_paths(value, sub)


def _describe(record) -> str:
    """A short description of a Schema or Channel record for error messages."""
    if isinstance(record, Schema):
        return (
            f"Schema(id={record.id}, name={record.name!r}, encoding={record.encoding!r}, "
            f"{len(record.data)} bytes of data, crc32 {zlib.crc32(record.data):08x})"
        )
    return repr(record)


class Validator:
    def __init__(self, path: str, allow_truncated: bool):
        self.path = path
        self.allow_truncated = allow_truncated
        self.errors: list[str] = []
        self.error_count = 0

        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.per_channel: Counter = Counter()
        self.messages = 0
        self.protobuf_decoded = 0
        self.json_validated = 0
        self.min_log_time = None
        self.max_log_time = None
        self.metadata: list[str] = []
        self.attachments: list[str] = []
        self.statistics = None
        self.truncated = False
        self.truncation_note = ""

        self._protobuf_factory = DecoderFactory()
        # channel id -> callable(message) that decodes/validates, or raises ValidationFailed
        self._checkers: dict[int, object] = {}
        # schema id -> jsonschema validator instance
        self._json_validators: dict[int, object] = {}

    # ----------------------------------------------------------------- errors

    def error(self, text: str):
        self.error_count += 1
        if len(self.errors) < MAX_REPORTED_ERRORS:
            self.errors.append(text)

    # ----------------------------------------------------------- linear pass

    def linear_pass(self):
        """Reads every record in file order, with CRC validation on."""
        with open(self.path, "rb") as raw:
            strict = StrictFile(raw)
            self._position = lambda: strict.position
            reader = StreamReader(strict, validate_crcs=True)
            try:
                for record in reader.records:
                    try:
                        self._record(record)
                    except ValidationFailed:
                        raise
                    except Exception as exc:
                        # A bug in this script, not a problem of the file: say so.
                        traceback.print_exc()
                        raise ValidationFailed(
                            f"internal error of the validator on a {type(record).__name__} "
                            f"record: {type(exc).__name__}: {exc}"
                        ) from None
            except EndOfFile as exc:
                where = (
                    str(exc)
                    if isinstance(exc, Truncated)
                    else f"it ends at byte {strict.position}, before the footer"
                )
                if not self.allow_truncated:
                    raise ValidationFailed(
                        f"file is truncated: {where}; pass --allow-truncated to accept "
                        "a truncated file"
                    ) from None
                self.truncated = True
                self.truncation_note = (
                    f"note: file is truncated: {where}; {self.messages} messages read "
                    "from its complete records"
                )
            except CRCValidationError as exc:
                raise ValidationFailed(
                    f"CRC check failed in the record read up to byte {strict.position}: {exc}"
                ) from None
            except ValidationFailed:
                raise
            except Exception as exc:
                raise ValidationFailed(
                    f"cannot read the record ending near byte {strict.position}: "
                    f"{type(exc).__name__}: {exc}"
                ) from None

    def _record(self, record):
        if isinstance(record, Schema):
            self._define("schema", self.schemas, record)
        elif isinstance(record, Channel):
            if self._define("channel", self.channels, record):
                # Checked once per channel id; a channel that fails here is reported once
                # and its messages are counted but not decoded.
                try:
                    self._checkers[record.id] = self._make_checker(record)
                except ValidationFailed as exc:
                    self._checkers[record.id] = None
                    self.error(str(exc))
        elif isinstance(record, Message):
            self._message(record)
        elif isinstance(record, Metadata):
            self.metadata.append(record.name)
        elif isinstance(record, Attachment):
            self.attachments.append(record.name)
        elif isinstance(record, Statistics):
            self.statistics = record

    def _define(self, kind: str, table: dict, record):
        # Schema and Channel records are repeated (in chunks, in the summary); the
        # spec requires every record with one id to be identical.
        previous = table.get(record.id)
        if previous is not None and previous != record:
            raise ValidationFailed(
                f"{kind} id {record.id} is defined again, in the record ending near byte "
                f"{self._position()}, with different content: {_describe(previous)}, "
                f"then {_describe(record)}"
            )
        table[record.id] = record
        return previous is None

    def _message(self, message: Message):
        channel = self.channels.get(message.channel_id)
        if channel is None:
            raise ValidationFailed(
                f"message at log_time {message.log_time} refers to channel "
                f"{message.channel_id}, which is not defined before it"
            )
        self.messages += 1
        self.per_channel[message.channel_id] += 1
        if self.min_log_time is None or message.log_time < self.min_log_time:
            self.min_log_time = message.log_time
        if self.max_log_time is None or message.log_time > self.max_log_time:
            self.max_log_time = message.log_time

        checker = self._checkers[message.channel_id]
        if checker is None:
            return
        try:
            checker(message)
        except ValidationFailed as exc:
            self.error(f"topic {channel.topic!r}, log_time {message.log_time}: {exc}")

    def _make_checker(self, channel: Channel):
        if channel.schema_id == 0:
            raise ValidationFailed(
                f"channel {channel.id} (topic {channel.topic!r}) has no schema (schema id 0)"
            )
        schema = self.schemas.get(channel.schema_id)
        if schema is None:
            raise ValidationFailed(
                f"channel {channel.id} (topic {channel.topic!r}) refers to schema "
                f"{channel.schema_id}, which is not defined before the channel"
            )
        where = f"channel {channel.id} (topic {channel.topic!r}, schema {schema.name!r})"
        if channel.message_encoding == "protobuf":
            return self._protobuf_checker(where, schema)
        if channel.message_encoding == "json":
            return self._json_checker(where, schema)
        raise ValidationFailed(
            f"{where}: unknown message encoding {channel.message_encoding!r} "
            "(expected 'protobuf' or 'json')"
        )

    def _protobuf_checker(self, where: str, schema: Schema):
        if schema.encoding != "protobuf":
            raise ValidationFailed(
                f"{where}: message encoding 'protobuf' needs schema encoding 'protobuf', "
                f"not {schema.encoding!r}"
            )
        try:
            decode = self._protobuf_factory.decoder_for("protobuf", schema)
        except Exception as exc:
            raise ValidationFailed(
                f"{where}: the schema is not a usable FileDescriptorSet: "
                f"{type(exc).__name__}: {exc}"
            ) from None
        if decode is None:
            raise ValidationFailed(f"{where}: mcap_protobuf found no decoder for the schema")

        def check(message: Message):
            try:
                decoded = decode(message.data)
            except Exception as exc:
                raise ValidationFailed(
                    f"protobuf decoding as {schema.name} failed: {type(exc).__name__}: {exc}"
                ) from None
            unknown = list(_unknown_field_paths(decoded, ""))
            if unknown:
                raise ValidationFailed(
                    f"protobuf message decoded as {schema.name} has fields unknown to the "
                    f"schema (at {', '.join(unknown)}): the schema does not describe the data"
                )
            missing = decoded.FindInitializationErrors()
            if missing:
                raise ValidationFailed(
                    f"protobuf message {schema.name} lacks required fields {missing}"
                )
            self.protobuf_decoded += 1

        return check

    def _json_checker(self, where: str, schema: Schema):
        if schema.encoding != "jsonschema":
            raise ValidationFailed(
                f"{where}: message encoding 'json' needs schema encoding 'jsonschema', "
                f"not {schema.encoding!r}"
            )
        validator = self._json_validators.get(schema.id)
        if validator is None:
            try:
                schema_doc = json.loads(
                    schema.data.decode("utf-8"), parse_constant=_strict_json_constant
                )
            except (UnicodeDecodeError, ValueError) as exc:
                raise ValidationFailed(f"{where}: the schema is not JSON: {exc}") from None
            try:
                cls = jsonschema.validators.validator_for(schema_doc)
                cls.check_schema(schema_doc)
            except jsonschema.exceptions.SchemaError as exc:
                raise ValidationFailed(
                    f"{where}: the schema is not a valid JSON Schema: {exc.message}"
                ) from None
            except Exception as exc:
                raise ValidationFailed(
                    f"{where}: the schema is not a valid JSON Schema: "
                    f"{type(exc).__name__}: {exc}"
                ) from None
            validator = cls(schema_doc, format_checker=cls.FORMAT_CHECKER)
            self._json_validators[schema.id] = validator

        def check(message: Message):
            try:
                doc = json.loads(
                    message.data.decode("utf-8"), parse_constant=_strict_json_constant
                )
            except (UnicodeDecodeError, ValueError) as exc:
                raise ValidationFailed(f"message is not JSON: {exc}") from None
            failure = jsonschema.exceptions.best_match(validator.iter_errors(doc))
            if failure is not None:
                at = failure.json_path
                raise ValidationFailed(
                    f"JSON message does not match schema {schema.name!r} at {at}: "
                    f"{failure.message}"
                )
            self.json_validated += 1

        return check

    # ---------------------------------------------------------- seeking pass

    def seeking_pass(self):
        """Reads the file again through its summary and chunk indexes and cross-checks."""
        try:
            with open(self.path, "rb") as f:
                reader = make_reader(f, validate_crcs=True)
                summary = reader.get_summary()
                per_channel: Counter = Counter()
                for _schema, channel, _message in reader.iter_messages(log_time_order=False):
                    per_channel[channel.id] += 1
                metadata = [m.name for m in reader.iter_metadata()]
                attachments = [a.name for a in reader.iter_attachments()]
        except CRCValidationError as exc:
            raise ValidationFailed(f"CRC check failed (seeking reader): {exc}") from None
        except Exception as exc:
            raise ValidationFailed(
                f"the seeking reader (summary and indexes) failed: {type(exc).__name__}: "
                f"{str(exc) or 'unexpected end of data'}"
            ) from None

        if per_channel != self.per_channel:
            raise ValidationFailed(
                "reading through the chunk indexes gives other message counts per channel "
                f"({dict(sorted(per_channel.items()))}) than reading the file in order "
                f"({dict(sorted(self.per_channel.items()))})"
            )
        if summary is not None and summary.metadata_indexes and sorted(metadata) != sorted(
            self.metadata
        ):
            raise ValidationFailed(
                f"metadata through the index {metadata} differ from those in the file "
                f"{self.metadata}"
            )
        if summary is not None and summary.attachment_indexes and sorted(attachments) != sorted(
            self.attachments
        ):
            raise ValidationFailed(
                f"attachments through the index {attachments} differ from those in the file "
                f"{self.attachments}"
            )
        if summary is not None:
            for cid, channel in summary.channels.items():
                if self.channels.get(cid) != channel:
                    raise ValidationFailed(
                        f"summary channel {cid} {channel!r} differs from the data section's "
                        f"{self.channels.get(cid)!r}"
                    )
            for sid, schema in summary.schemas.items():
                if self.schemas.get(sid) != schema:
                    raise ValidationFailed(
                        f"summary schema {sid} ({schema.name!r}) differs from the data "
                        "section's"
                    )
            if summary.statistics is not None:
                self._check_statistics(summary.statistics)

    def _check_statistics(self, stats: Statistics):
        def differ(what, recorded, actual):
            self.error(f"Statistics record: {what} is {recorded}, but the file has {actual}")

        if stats.message_count != self.messages:
            differ("message_count", stats.message_count, self.messages)
        if stats.schema_count != len(self.schemas):
            differ("schema_count", stats.schema_count, len(self.schemas))
        if stats.channel_count != len(self.channels):
            differ("channel_count", stats.channel_count, len(self.channels))
        if stats.metadata_count != len(self.metadata):
            differ("metadata_count", stats.metadata_count, len(self.metadata))
        if stats.attachment_count != len(self.attachments):
            differ("attachment_count", stats.attachment_count, len(self.attachments))
        if stats.channel_message_counts:
            recorded = {k: v for k, v in stats.channel_message_counts.items() if v}
            if recorded != dict(self.per_channel):
                differ("channel_message_counts", recorded, dict(self.per_channel))
        if self.messages:
            if stats.message_start_time != self.min_log_time:
                differ("message_start_time", stats.message_start_time, self.min_log_time)
            if stats.message_end_time != self.max_log_time:
                differ("message_end_time", stats.message_end_time, self.max_log_time)

    # ----------------------------------------------------------------- result

    def result(self) -> dict:
        per_topic: Counter = Counter()
        for cid, channel in self.channels.items():
            per_topic[channel.topic] += self.per_channel.get(cid, 0)
        return {
            "messages": self.messages,
            "per_topic": dict(sorted(per_topic.items())),
            "protobuf_decoded": self.protobuf_decoded,
            "json_validated": self.json_validated,
            "truncated": self.truncated,
            "metadata": self.metadata,
            "attachments": self.attachments,
        }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        description="Validate an MCAP file with the reference Python MCAP libraries."
    )
    parser.add_argument("file", metavar="FILE.mcap")
    parser.add_argument(
        "--allow-truncated",
        action="store_true",
        help="accept a file that ends early (no footer); report truncated=true",
    )
    args = parser.parse_args(argv)

    v = Validator(args.file, args.allow_truncated)
    try:
        v.linear_pass()
        if not v.truncated and v.error_count == 0:
            v.seeking_pass()
    except ValidationFailed as exc:
        v.error(str(exc))
    except OSError as exc:
        v.error(f"cannot read {args.file}: {exc}")

    if v.error_count:
        for text in v.errors:
            sys.stderr.write(f"{args.file}: error: {text}\n")
        if v.error_count > len(v.errors):
            sys.stderr.write(
                f"{args.file}: ... and {v.error_count - len(v.errors)} more errors\n"
            )
        sys.stderr.write(f"{args.file}: INVALID ({v.error_count} errors)\n")
        return 1
    if v.truncation_note:
        sys.stderr.write(f"{args.file}: {v.truncation_note}\n")
    json.dump(v.result(), sys.stdout)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
