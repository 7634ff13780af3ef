//! Checks that an MCAP record's length prefixes fit the record before the mcap crate parses
//! it: the crate (0.26) allocates whatever a string's, map's or byte array's `u32` prefix
//! says, so a 23 kB file whose schema name claims 4 GiB made it ask for gigabytes. Pure:
//! bytes in, a verdict out.
//!
//! The layouts follow the MCAP specification's records (opcode, then the fields in order):
//! fixed-size integers, `String` (u32 length + UTF-8), `Bytes` (u32 length + bytes),
//! `Map<K, V>` (u32 length in bytes, then entries), `Array` (u32 length in bytes), and for
//! the records that end in their data, a u64-prefixed tail (attachments, chunks) or the
//! rest of the record (messages, schema data, unknown records).

/// One field of a record layout.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Field {
    /// A fixed number of bytes (integers).
    Fixed(usize),
    /// u32 length prefix, then that many bytes (a string or a byte array).
    Prefixed32,
    /// u64 length prefix, then that many bytes.
    Prefixed64,
    /// u32 byte length, then `string → string` entries within it.
    StringMap,
    /// u32 byte length, then fixed-size entries of this many bytes.
    FixedEntries(usize),
}

use Field::{Fixed, FixedEntries, Prefixed32, Prefixed64, StringMap};

/// The fields to check for `opcode`; `None` for records with no length prefix inside (a
/// message's data is the rest of the record).
fn layout(opcode: u8) -> Option<&'static [Field]> {
    Some(match opcode {
        // Header: profile, library.
        0x01 => &[Prefixed32, Prefixed32],
        // Schema: id, name, encoding, data.
        0x03 => &[Fixed(2), Prefixed32, Prefixed32, Prefixed32],
        // Channel: id, schema id, topic, message encoding, metadata.
        0x04 => &[Fixed(2), Fixed(2), Prefixed32, Prefixed32, StringMap],
        // Chunk: start, end, uncompressed size, CRC, compression, records.
        0x06 => &[
            Fixed(8),
            Fixed(8),
            Fixed(8),
            Fixed(4),
            Prefixed32,
            Prefixed64,
        ],
        // Message index: channel id, (log time, offset) pairs.
        0x07 => &[Fixed(2), FixedEntries(16)],
        // Chunk index: times, offset, length, message index offsets (u16 → u64), index
        // length, compression, compressed and uncompressed size.
        0x08 => &[
            Fixed(8),
            Fixed(8),
            Fixed(8),
            Fixed(8),
            FixedEntries(10),
            Fixed(8),
            Prefixed32,
            Fixed(8),
            Fixed(8),
        ],
        // Attachment: log and create time, name, media type, data, CRC.
        0x09 => &[
            Fixed(8),
            Fixed(8),
            Prefixed32,
            Prefixed32,
            Prefixed64,
            Fixed(4),
        ],
        // Attachment index: offset, length, log and create time, data size, name, type.
        0x0A => &[
            Fixed(8),
            Fixed(8),
            Fixed(8),
            Fixed(8),
            Fixed(8),
            Prefixed32,
            Prefixed32,
        ],
        // Statistics: counts and times, then channel message counts (u16 → u64).
        0x0B => &[
            Fixed(8),
            Fixed(2),
            Fixed(4),
            Fixed(4),
            Fixed(4),
            Fixed(4),
            Fixed(8),
            Fixed(8),
            FixedEntries(10),
        ],
        // Metadata: name, entries.
        0x0C => &[Prefixed32, StringMap],
        // Metadata index: offset, length, name.
        0x0D => &[Fixed(8), Fixed(8), Prefixed32],
        _ => return None,
    })
}

/// Whether every length prefix of the record `opcode` with `body` fits inside it; the
/// reason when one does not.
pub(crate) fn fields_fit(opcode: u8, body: &[u8]) -> Result<(), String> {
    let Some(fields) = layout(opcode) else {
        return Ok(());
    };
    let mut at = 0usize;
    for (k, field) in fields.iter().enumerate() {
        let fail = |what: &str| format!("record 0x{opcode:02x}, field {k}: {what}");
        let left = body.len() - at;
        let take = match *field {
            Fixed(n) => n,
            Prefixed32 | StringMap | FixedEntries(_) => {
                let n = read_u32(body, at).ok_or_else(|| fail("ends before its length"))?;
                4 + usize::try_from(n).unwrap_or(usize::MAX)
            }
            Prefixed64 => {
                let n = read_u64(body, at).ok_or_else(|| fail("ends before its length"))?;
                8usize.saturating_add(usize::try_from(n).unwrap_or(usize::MAX))
            }
        };
        if take > left {
            return Err(fail(&format!(
                "claims {take} bytes and {left} are left in the record"
            )));
        }
        let inner = &body[at..at + take];
        match *field {
            StringMap => string_map_fits(&inner[4..]).map_err(|e| fail(&e))?,
            FixedEntries(size) if !(inner.len() - 4).is_multiple_of(size) => {
                return Err(fail(&format!(
                    "holds {} bytes, not whole entries of {size}",
                    inner.len() - 4
                )));
            }
            _ => {}
        }
        at += take;
    }
    Ok(())
}

/// Entries of `u32 length + bytes` twice (key, value), filling `map` exactly.
fn string_map_fits(map: &[u8]) -> Result<(), String> {
    let mut at = 0usize;
    while at < map.len() {
        for part in ["key", "value"] {
            let n =
                read_u32(map, at).ok_or_else(|| format!("a map {part} ends before its length"))?;
            let take = 4usize.saturating_add(usize::try_from(n).unwrap_or(usize::MAX));
            if take > map.len() - at {
                return Err(format!(
                    "a map {part} claims {take} bytes and {} are left in the map",
                    map.len() - at
                ));
            }
            at += take;
        }
    }
    Ok(())
}

fn read_u32(bytes: &[u8], at: usize) -> Option<u32> {
    let b = bytes.get(at..at.checked_add(4)?)?;
    Some(u32::from_le_bytes(b.try_into().ok()?))
}

fn read_u64(bytes: &[u8], at: usize) -> Option<u64> {
    let b = bytes.get(at..at.checked_add(8)?)?;
    Some(u64::from_le_bytes(b.try_into().ok()?))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn string(s: &str) -> Vec<u8> {
        let mut v = (s.len() as u32).to_le_bytes().to_vec();
        v.extend_from_slice(s.as_bytes());
        v
    }

    /// A channel record's body: id, schema id, topic, encoding, metadata {a: b}.
    fn channel() -> Vec<u8> {
        let mut body = vec![1, 0, 2, 0];
        body.extend(string("/imu0"));
        body.extend(string("json"));
        let map: Vec<u8> = [string("a"), string("b")].concat();
        body.extend((map.len() as u32).to_le_bytes());
        body.extend(map);
        body
    }

    #[test]
    fn records_as_the_writer_makes_them_fit() {
        assert_eq!(fields_fit(0x04, &channel()), Ok(()));
        let mut metadata = string("gaze.run");
        metadata.extend(0u32.to_le_bytes());
        assert_eq!(fields_fit(0x0C, &metadata), Ok(()));
        // A message has no length prefix: anything goes.
        assert_eq!(fields_fit(0x05, &[1, 2, 3]), Ok(()));
    }

    #[test]
    fn the_same_records_written_by_the_mcap_crate_fit() {
        let mut out = std::io::Cursor::new(Vec::new());
        let mut w = mcap::Writer::new(&mut out).unwrap();
        let schema = w.add_schema("gaze.X", "jsonschema", b"{}").unwrap();
        let meta = std::collections::BTreeMap::from([("k".to_string(), "v".to_string())]);
        let channel = w.add_channel(schema, "/x", "json", &meta).unwrap();
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: 0,
            log_time: 1,
            publish_time: 1,
        };
        w.write_to_known_channel(&header, b"{}").unwrap();
        w.write_metadata(&mcap::records::Metadata {
            name: "m".into(),
            metadata: meta.clone(),
        })
        .unwrap();
        w.finish().unwrap();
        drop(w);
        let bytes = out.into_inner();
        // Every top-level record of the file, from its framing.
        let mut at = 8;
        let mut checked = 0;
        while at + 9 <= bytes.len() - 8 {
            let opcode = bytes[at];
            let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap()) as usize;
            let body = &bytes[at + 9..at + 9 + len];
            assert_eq!(fields_fit(opcode, body), Ok(()), "opcode 0x{opcode:02x}");
            checked += 1;
            at += 9 + len;
        }
        assert!(checked > 8, "{checked} records checked");
    }

    #[test]
    fn a_prefix_beyond_the_record_is_refused() {
        let mut body = channel();
        // The topic's length: 4 GiB − 1.
        body[4..8].copy_from_slice(&u32::MAX.to_le_bytes());
        let e = fields_fit(0x04, &body).unwrap_err();
        assert!(e.contains("field 2: claims 4294967299 bytes"), "{e}");
        // A map entry's value inside a map that itself fits.
        let mut body = channel();
        let value_at = body.len() - 5;
        body[value_at..value_at + 4].copy_from_slice(&1000u32.to_le_bytes());
        let e = fields_fit(0x04, &body).unwrap_err();
        assert!(e.contains("a map value claims 1004 bytes"), "{e}");
        // Cut short.
        assert!(fields_fit(0x04, &channel()[..3]).is_err());
        assert!(fields_fit(0x0B, &[0; 10]).is_err());
    }
}
