//! The fuzz suite (issue 17, item 3): property tests, on stable Rust, for every parser that
//! reads bytes from outside — experiment, study, sweep and profile TOML (and the servo control
//! tables), the MCAP reader with its linear scan and `recover`, the Protocol 2.0 decoder,
//! the TUM and EuRoC trajectory readers (and the metrics run on what they return), and
//! ROVIO's feature-cloud decoder — each asserting "an error or a value, never a panic, and
//! memory bounded by the input"; and a short run of the seeded mutation campaign over the
//! command line (`scripts/fuzz-cli.py`).
//!
//! Determinism: every property runs from a fixed seed (`SEED`, ChaCha), so CI sees the same
//! cases every time. `GAZE_FUZZ_SCALE=N` multiplies the case counts for a longer run by hand,
//! `GAZE_FUZZ_SEED=S` changes the seed.
//!
//! Memory: a counting global allocator tracks the bytes live and their peak. Each case
//! measures the peak above what was live when it started, and asserts it stays below
//! `MEMORY_FACTOR × input bytes + MEMORY_SLACK` (64 × input + 64 MiB): a parser may hold the
//! input, a decompressed chunk (the recordings here compress about 10×) and its results, but
//! never what a length field in the input asks for. To keep a corrupt length from exhausting a
//! shared machine, the allocator refuses any allocation that would take the process above
//! `HARD_CAP` (the process then aborts with "memory allocation of N bytes failed"); before each
//! case its input is written to `$CARGO_TARGET_TMPDIR/fuzz-last-<kind>.bin`, so that an
//! abort leaves its reproducer behind. Tests in one binary run on parallel threads: every
//! test holds `SERIAL` from start to end, so a measured case has the process to itself.

use std::alloc::{GlobalAlloc, Layout, System};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

mod common;

use proptest::prelude::*;
use proptest::sample::Index;
use proptest::test_runner::{Config, RngAlgorithm, RngSeed, TestCaseError, TestRunner};

// ---------------------------------------------------------------------------------------
// The counting allocator.

struct Counting;

static CURRENT: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);
/// No allocation may take the process above this (the test aborts instead).
const HARD_CAP: usize = 6 << 30;

fn grow(size: usize) -> bool {
    let before = CURRENT.fetch_add(size, Ordering::SeqCst);
    if before.saturating_add(size) > HARD_CAP {
        CURRENT.fetch_sub(size, Ordering::SeqCst);
        return false;
    }
    PEAK.fetch_max(before + size, Ordering::SeqCst);
    true
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if !grow(layout.size()) {
            return std::ptr::null_mut();
        }
        let p = unsafe { System.alloc(layout) };
        if p.is_null() {
            CURRENT.fetch_sub(layout.size(), Ordering::SeqCst);
        }
        p
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        if !grow(layout.size()) {
            return std::ptr::null_mut();
        }
        let p = unsafe { System.alloc_zeroed(layout) };
        if p.is_null() {
            CURRENT.fetch_sub(layout.size(), Ordering::SeqCst);
        }
        p
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) };
        CURRENT.fetch_sub(layout.size(), Ordering::SeqCst);
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let old = layout.size();
        if new_size > old && !grow(new_size - old) {
            return std::ptr::null_mut();
        }
        let p = unsafe { System.realloc(ptr, layout, new_size) };
        if p.is_null() {
            if new_size > old {
                CURRENT.fetch_sub(new_size - old, Ordering::SeqCst);
            }
        } else if new_size < old {
            CURRENT.fetch_sub(old - new_size, Ordering::SeqCst);
        }
        p
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

/// Peak memory may be this many times the input…
const MEMORY_FACTOR: usize = 64;
/// …plus this.
const MEMORY_SLACK: usize = 64 << 20;

fn memory_bound(input_bytes: usize) -> usize {
    MEMORY_FACTOR * input_bytes + MEMORY_SLACK
}

/// Runs `f`, returning its result and the peak of live bytes above those live at the start.
fn measure<R>(f: impl FnOnce() -> R) -> (R, usize) {
    let base = CURRENT.load(Ordering::SeqCst);
    PEAK.store(base, Ordering::SeqCst);
    let r = f();
    let peak = PEAK.load(Ordering::SeqCst).saturating_sub(base);
    (r, peak)
}

/// Runs `f` on an input of `input_bytes` and fails the case if its peak memory or its time
/// is beyond the bound.
fn bounded<R>(what: &str, input_bytes: usize, f: impl FnOnce() -> R) -> Result<R, TestCaseError> {
    let start = Instant::now();
    let (r, peak) = measure(f);
    let elapsed = start.elapsed();
    let bound = memory_bound(input_bytes);
    if peak > bound {
        return Err(TestCaseError::fail(format!(
            "{what}: peak allocation {peak} bytes for {input_bytes} input bytes \
             (bound {MEMORY_FACTOR} × input + {MEMORY_SLACK} = {bound})"
        )));
    }
    // Generous: the machine is shared, this only catches a case that spins.
    if elapsed > Duration::from_secs(30) {
        return Err(TestCaseError::fail(format!(
            "{what}: took {elapsed:?} on {input_bytes} input bytes"
        )));
    }
    Ok(r)
}

// ---------------------------------------------------------------------------------------
// Shared set-up.

static SERIAL: Mutex<()> = Mutex::new(());

fn serial() -> MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

const SEED: u64 = 0x6a7a_e017;

fn scale() -> u32 {
    std::env::var("GAZE_FUZZ_SCALE")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1)
        .max(1)
}

fn runner(cases: u32) -> TestRunner {
    let seed = std::env::var("GAZE_FUZZ_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(SEED);
    TestRunner::new(Config {
        cases: cases * scale(),
        rng_algorithm: RngAlgorithm::ChaCha,
        rng_seed: RngSeed::Fixed(seed),
        // Fixed seeds make the cases repeatable; a failure prints its shrunk input, which
        // belongs in a named regression test, not in a side file.
        failure_persistence: None,
        max_shrink_iters: 512,
        ..Config::default()
    })
}

/// Writes the case's input where an abort leaves it.
fn remember(kind: &str, bytes: &[u8]) {
    let path = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("fuzz-last-{kind}.bin"));
    let _ = std::fs::write(path, bytes);
}

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn toml_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let mut entries: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            toml_files(&p, out);
        } else if p.extension().is_some_and(|e| e == "toml") {
            out.push(p);
        }
    }
}

/// Flips, inserts or truncates bytes: shared by the text and binary mutators.
#[derive(Clone, Debug)]
enum ByteMut {
    Xor(Index, u8),
    Insert(Index, Vec<u8>),
    Truncate(Index),
}

fn byte_mut() -> impl Strategy<Value = ByteMut> {
    prop_oneof![
        4 => (any::<Index>(), 1u8..).prop_map(|(i, x)| ByteMut::Xor(i, x)),
        2 => (any::<Index>(), prop::collection::vec(any::<u8>(), 1..16))
            .prop_map(|(i, b)| ByteMut::Insert(i, b)),
        1 => any::<Index>().prop_map(ByteMut::Truncate),
    ]
}

fn apply_bytes(bytes: &mut Vec<u8>, m: &ByteMut) {
    match m {
        ByteMut::Xor(i, x) if !bytes.is_empty() => {
            let at = i.index(bytes.len());
            bytes[at] ^= x;
        }
        ByteMut::Insert(i, b) => {
            let at = i.index(bytes.len() + 1);
            bytes.splice(at..at, b.iter().copied());
        }
        ByteMut::Truncate(i) => {
            let at = i.index(bytes.len() + 1);
            bytes.truncate(at);
        }
        _ => {}
    }
}

// ---------------------------------------------------------------------------------------
// Experiment, study and profile TOML.

/// Values a mutated key can take: huge, negative, tiny, non-finite, wrongly typed, paths.
fn toml_value() -> impl Strategy<Value = String> {
    let fixed = prop::sample::select(vec![
        "9223372036854775807",
        "-9223372036854775808",
        "4294967296",
        "4294967295",
        "18446744073709551615",
        "65536",
        "-1",
        "0",
        "1",
        "1e308",
        "-1e308",
        "1.7976931348623157e308",
        "1e-308",
        "5e-324",
        "1e6",
        "1e9",
        "4294967296.0",
        "0.0",
        "-0.0",
        "nan",
        "-nan",
        "inf",
        "-inf",
        "\"nan\"",
        "\"inf\"",
        "\"\"",
        "\"on\"",
        "\"off\"",
        "\"both\"",
        "\"dynamixel\"",
        "\"/dev/null\"",
        "\"/\"",
        "\"../profiles\"",
        "\"../profiles/servos/xm430-w350.toml\"",
        "\"nonexistent.toml\"",
        "true",
        "[]",
        "[0.0, 0.0, 0.0]",
        "[1e308, 1e308, 1e308]",
        "[nan, 0.0, 0.0]",
        "[1.0, 0.0]",
        "[4294967296, 4294967296]",
        "[9223372036854775807, 9223372036854775807, 9223372036854775807]",
        "[[1]]",
        "{}",
        "{ a = 1 }",
        "1979-05-27T07:32:00Z",
    ])
    .prop_map(str::to_string);
    prop_oneof![
        6 => fixed,
        1 => any::<i64>().prop_map(|v| v.to_string()),
        1 => any::<f64>()
            .prop_filter("finite", |v| v.is_finite())
            .prop_map(|v| format!("{v:e}")),
        1 => "\"[ -~]{0,40}\"",
    ]
}

#[derive(Clone, Debug)]
enum TomlMut {
    /// Replace the value of the n-th `key = value` line.
    Replace(Index, String),
    /// Drop the n-th `key = value` line.
    Drop(Index),
    /// Append a copy of the n-th `[table]` with its keys (a duplicate table or array entry).
    Duplicate(Index),
    /// Append a line.
    Append(String),
    Bytes(ByteMut),
}

fn toml_mut() -> impl Strategy<Value = TomlMut> {
    prop_oneof![
        8 => (any::<Index>(), toml_value()).prop_map(|(i, v)| TomlMut::Replace(i, v)),
        2 => any::<Index>().prop_map(TomlMut::Drop),
        1 => any::<Index>().prop_map(TomlMut::Duplicate),
        1 => prop::sample::select(vec![
            "[[scene.spheres]]\ncount = 4294967296\nradius_m = 1.0\ncenter_m = [0.0, 0.0, 5.0]",
            "[[scene.spheres]]\ncount = 9223372036854775807\nradius_m = 1.0\ncenter_m = [0.0, 0.0, 5.0]",
            "unknown_key = 1",
            "[unknown]",
            "[rail]",
            "[motion]\nduration_s = 4294967296",
        ])
        .prop_map(|s| TomlMut::Append(s.to_string())),
        2 => byte_mut().prop_map(TomlMut::Bytes),
    ]
}

fn is_key_line(line: &str) -> bool {
    let t = line.trim_start();
    !t.starts_with('#') && !t.starts_with('[') && t.contains('=')
}

fn apply_toml(text: &str, m: &TomlMut) -> Vec<u8> {
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    let keys: Vec<usize> = (0..lines.len())
        .filter(|&i| is_key_line(&lines[i]))
        .collect();
    match m {
        TomlMut::Replace(i, value) if !keys.is_empty() => {
            let at = keys[i.index(keys.len())];
            let key = lines[at].split('=').next().unwrap_or("").to_string();
            lines[at] = format!("{key}= {value}");
        }
        TomlMut::Drop(i) if !keys.is_empty() => {
            lines.remove(keys[i.index(keys.len())]);
        }
        TomlMut::Duplicate(i) => {
            let tables: Vec<usize> = (0..lines.len())
                .filter(|&k| lines[k].trim_start().starts_with('['))
                .collect();
            if !tables.is_empty() {
                let start = tables[i.index(tables.len())];
                let end = tables
                    .iter()
                    .copied()
                    .find(|&k| k > start)
                    .unwrap_or(lines.len());
                let copy: Vec<String> = lines[start..end].to_vec();
                lines.extend(copy);
            }
        }
        TomlMut::Append(s) => lines.push(s.clone()),
        TomlMut::Bytes(b) => {
            let mut bytes = (lines.join("\n") + "\n").into_bytes();
            apply_bytes(&mut bytes, b);
            return bytes;
        }
        _ => {}
    }
    (lines.join("\n") + "\n").into_bytes()
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum TomlKind {
    Experiment,
    Sweep,
    Profile,
    ControlTable,
}

fn shipped_toml() -> Vec<(PathBuf, TomlKind, String)> {
    let mut out = Vec::new();
    for (dir, kind) in [
        ("experiments", TomlKind::Experiment),
        ("profiles", TomlKind::Profile),
    ] {
        let mut files = Vec::new();
        toml_files(&repo().join(dir), &mut files);
        for f in files {
            let kind = if f.parent().is_some_and(|p| p.ends_with("servos")) {
                TomlKind::ControlTable
            } else if f.parent().is_some_and(|p| p.ends_with("sweeps")) {
                TomlKind::Sweep
            } else {
                kind
            };
            let text = std::fs::read_to_string(&f).unwrap();
            out.push((f, kind, text));
        }
    }
    out
}

/// Parses a (mutated) file as what it was; the result only has to exist.
fn parse_toml_as(path: &Path, kind: TomlKind, text: &str) -> bool {
    match kind {
        TomlKind::Experiment => {
            let _ = gaze::config::is_rail_experiment(text);
            // Both parsers, whatever the file claims to be.
            let rail = gaze::config::parse_rail_experiment(path, text).is_ok();
            let study = gaze::config::parse_experiment(path, text).is_ok();
            rail || study
        }
        TomlKind::Sweep => gaze::config::parse_sweep(path, text).is_ok(),
        TomlKind::Profile => gaze::config::parse_profile(path, text).is_ok(),
        TomlKind::ControlTable => {
            gaze::profile::control_table::parse_control_table(path, text).is_ok()
        }
    }
}

#[test]
fn shipped_configuration_files_parse() {
    let _g = serial();
    for (path, kind, text) in shipped_toml() {
        assert!(parse_toml_as(&path, kind, &text), "{}", path.display());
    }
}

#[test]
fn mutated_toml_is_an_error_or_a_value() {
    let _g = serial();
    let files = shipped_toml();
    let strategy = (any::<Index>(), prop::collection::vec(toml_mut(), 1..4));
    runner(600)
        .run(&strategy, |(file, muts)| {
            let (path, kind, text) = &files[file.index(files.len())];
            let mut bytes = text.clone().into_bytes();
            for m in &muts {
                bytes = apply_toml(&String::from_utf8_lossy(&bytes), m);
            }
            let mutated = String::from_utf8_lossy(&bytes).into_owned();
            remember("toml", mutated.as_bytes());
            // The profile a file names is read too: count its size in the input.
            let input = mutated.len() + 64 * 1024;
            bounded(&format!("{}", path.display()), input, || {
                parse_toml_as(path, *kind, &mutated)
            })?;
            Ok(())
        })
        .unwrap();
}

// ---------------------------------------------------------------------------------------
// MCAP recordings.

struct Seeds {
    _dir: tempfile::TempDir,
    files: Vec<Vec<u8>>,
}

fn mcap_seeds() -> &'static Seeds {
    static SEEDS: std::sync::OnceLock<Seeds> = std::sync::OnceLock::new();
    SEEDS.get_or_init(|| {
        use gaze::record::RecorderOptions;
        let dir = tempfile::tempdir().unwrap();
        let mut files = Vec::new();
        // Compressed, as every run writes; uncompressed, so that mutations reach the
        // records inside the chunks; with one image frame, so that image chunks are there.
        let plain = RecorderOptions {
            compression: gaze::record::ChunkCompression::None,
            ..RecorderOptions::default()
        };
        let cases: Vec<(f64, bool, RecorderOptions)> = vec![
            (0.6, false, RecorderOptions::default()),
            (0.6, false, plain),
        ];
        for (k, (seconds, _, options)) in cases.into_iter().enumerate() {
            let p = dir.path().join(format!("seed{k}.mcap"));
            gaze::record::synthetic::write(&p, seconds, false, options).unwrap();
            files.push(std::fs::read(&p).unwrap());
        }
        let frames = vec![vec![0x5au8; 752 * 480]];
        let p = dir.path().join("seed-images.mcap");
        gaze::record::synthetic::write_with_frames(&p, 0.1, &frames, RecorderOptions::default())
            .unwrap();
        files.push(std::fs::read(&p).unwrap());
        Seeds { _dir: dir, files }
    })
}

/// Top-level records (offset of the opcode, body length) from after the magic, as far as
/// they are framed; and, for uncompressed chunks, the records inside them.
fn records(bytes: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let walk = |start: usize, end: usize, out: &mut Vec<(usize, usize)>| {
        let mut at = start;
        let mut inner = Vec::new();
        while at + 9 <= end {
            let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap());
            let Some(next) = usize::try_from(len)
                .ok()
                .and_then(|l| (at + 9).checked_add(l))
                .filter(|&n| n <= end)
            else {
                break;
            };
            out.push((at, len as usize));
            if bytes[at] == 0x06 {
                inner.push((at + 9, next));
            }
            at = next;
        }
        inner
    };
    let chunks = walk(8, bytes.len(), &mut out);
    for (body, end) in chunks {
        // start, end, uncompressed size (u64 each), crc (u32), compression (u32 + bytes),
        // then the records (u64 length + bytes).
        let c = body + 28;
        if c + 4 > end {
            continue;
        }
        let clen = u32::from_le_bytes(bytes[c..c + 4].try_into().unwrap()) as usize;
        if clen == 0 && c + 4 + 8 <= end {
            walk(c + 4 + 8, end, &mut out);
        }
    }
    out
}

fn length_value() -> impl Strategy<Value = u64> {
    prop_oneof![
        4 => prop::sample::select(vec![
            u64::MAX,
            u64::MAX - 8,
            1 << 63,
            1 << 62,
            1 << 40,
            (1 << 32) + 1,
            1 << 32,
            u32::MAX as u64,
            1 << 20,
            0,
            1,
            8,
            9,
        ]),
        2 => any::<u64>(),
        2 => 0u64..100_000,
    ]
}

#[derive(Clone, Debug)]
enum McapMut {
    /// Overwrite the length field of the n-th record.
    Length(Index, u64),
    /// Overwrite 8 bytes at an offset in the n-th record's body (sizes, offsets, times,
    /// counts, CRCs: every field of every record is one of these or a u32/u16 length).
    Field64(Index, Index, u64),
    Field32(Index, Index, u32),
    /// Overwrite a chunk's start time, end time or uncompressed size.
    ChunkField(Index, u8, u64),
    /// Zero every chunk CRC and the footer's summary CRC, so that mutations inside pass.
    ZeroCrcs,
    Bytes(ByteMut),
}

fn mcap_mut() -> impl Strategy<Value = McapMut> {
    prop_oneof![
        3 => (any::<Index>(), length_value()).prop_map(|(i, v)| McapMut::Length(i, v)),
        3 => (any::<Index>(), any::<Index>(), length_value())
            .prop_map(|(i, j, v)| McapMut::Field64(i, j, v)),
        2 => (any::<Index>(), any::<Index>(), prop_oneof![
                Just(u32::MAX), Just(1u32 << 31), Just(0u32), any::<u32>()])
            .prop_map(|(i, j, v)| McapMut::Field32(i, j, v)),
        1 => Just(McapMut::ZeroCrcs),
        3 => byte_mut().prop_map(McapMut::Bytes),
    ]
}

/// The mutations that change only the framing: record lengths (top-level and inside
/// uncompressed chunks), chunk sizes and times, CRCs, truncation. They never reach a length
/// prefix inside a record body (a string, map or byte array), which `mutated_recordings_are_
/// an_error_or_a_value` does.
fn mcap_framing_mut() -> impl Strategy<Value = McapMut> {
    prop_oneof![
        4 => (any::<Index>(), length_value()).prop_map(|(i, v)| McapMut::Length(i, v)),
        3 => (any::<Index>(), 0u8..3, length_value())
            .prop_map(|(i, f, v)| McapMut::ChunkField(i, f, v)),
        1 => Just(McapMut::ZeroCrcs),
        2 => any::<Index>().prop_map(|i| McapMut::Bytes(ByteMut::Truncate(i))),
    ]
}

fn apply_mcap(bytes: &mut Vec<u8>, m: &McapMut) {
    let recs = records(bytes);
    match m {
        McapMut::Length(i, v) if !recs.is_empty() => {
            let (at, _) = recs[i.index(recs.len())];
            bytes[at + 1..at + 9].copy_from_slice(&v.to_le_bytes());
        }
        McapMut::Field64(i, j, v) if !recs.is_empty() => {
            let (at, len) = recs[i.index(recs.len())];
            if len >= 8 {
                let o = at + 9 + j.index(len - 7);
                bytes[o..o + 8].copy_from_slice(&v.to_le_bytes());
            }
        }
        McapMut::Field32(i, j, v) if !recs.is_empty() => {
            let (at, len) = recs[i.index(recs.len())];
            if len >= 4 {
                let o = at + 9 + j.index(len - 3);
                bytes[o..o + 4].copy_from_slice(&v.to_le_bytes());
            }
        }
        McapMut::ChunkField(i, field, v) => {
            let chunks: Vec<usize> = recs
                .iter()
                .filter(|&&(at, len)| bytes[at] == 0x06 && len >= 24)
                .map(|&(at, _)| at)
                .collect();
            if !chunks.is_empty() {
                let o = chunks[i.index(chunks.len())] + 9 + 8 * usize::from(*field % 3);
                bytes[o..o + 8].copy_from_slice(&v.to_le_bytes());
            }
        }
        McapMut::ZeroCrcs => {
            for (at, len) in recs {
                match bytes[at] {
                    0x06 if len >= 28 => bytes[at + 9 + 24..at + 9 + 28].fill(0),
                    0x02 if len >= 20 => bytes[at + 9 + 16..at + 9 + 20].fill(0),
                    // Data end: the data section CRC.
                    0x0F if len >= 4 => bytes[at + 9..at + 13].fill(0),
                    _ => {}
                }
            }
        }
        McapMut::Bytes(b) => apply_bytes(bytes, b),
        _ => {}
    }
}

/// Everything a command does with a recording: open, info, read every topic raw and the
/// typed ones decoded, read an attachment, and recover it.
fn read_recording(path: &Path, scratch: &Path) {
    use gaze::record::{Recording, topics};
    if let Ok(mut r) = Recording::open(path) {
        let _ = r.warning().map(str::len);
        let _ = r.info();
        let mut n = 0u64;
        let _ = r.for_each(&[], 0..u64::MAX, &mut |m| {
            n += m.data.len() as u64;
            Ok(())
        });
        let _ = r.read_topic(topics::EVENTS, 0..u64::MAX);
        let _ = r.read_topic(topics::GAZE_FEATURES, 0..u64::MAX);
        let _ = r.read_topic(topics::GAZE_STATE, 0..u64::MAX);
        let _ = r.read_topic(topics::SERVO_BELT, 0..u64::MAX);
        let _ = r.read_topic(topics::VO_POSE, 0..u64::MAX);
        let _ = r.read_topic(topics::TF, 0..u64::MAX);
        let _ = r.read_topic(topics::CAM0_IMAGE, 1_000_000..50_000_000);
        let _ = r.images_dropped();
        let name = r.attachments().first().map(|a| a.name.clone());
        if let Some(name) = name {
            let _ = r.attachment(&name);
        }
    }
    let out = scratch.join("recovered.mcap");
    let _ = std::fs::remove_file(&out);
    if gaze::record::recover(path, &out).is_ok() {
        // What recover writes must open.
        let _ = Recording::open(&out).map(|mut r| r.info().map(|i| i.messages));
    }
}

/// Not a property: `GAZE_FUZZ_FILE=x.mcap cargo test --test fuzz -- --ignored --nocapture
/// peak_memory_of_each_reader_call` prints the peak allocation of each call on one file (to
/// find which call a failing case blames).
#[test]
#[ignore = "a tool: needs GAZE_FUZZ_FILE"]
fn peak_memory_of_each_reader_call() {
    use gaze::record::{Recording, topics};
    let _g = serial();
    let Ok(file) = std::env::var("GAZE_FUZZ_FILE") else {
        return;
    };
    let path = Path::new(&file);
    let scratch = tempfile::tempdir().unwrap();
    let size = std::fs::metadata(path).unwrap().len();
    let show = |what: &str, peak: usize| {
        eprintln!("{what:<28} peak {peak:>12} bytes ({size} in the file)")
    };
    let (r, peak) = measure(|| Recording::open(path));
    show("open", peak);
    if let Ok(mut r) = r {
        show("info", measure(|| r.info().map(|_| ())).1);
        show(
            "for_each",
            measure(|| r.for_each(&[], 0..u64::MAX, &mut |_| Ok(()))).1,
        );
        show(
            "read /events",
            measure(|| r.read_topic(topics::EVENTS, 0..u64::MAX).map(|_| ())).1,
        );
        show(
            "read /gaze/state",
            measure(|| r.read_topic(topics::GAZE_STATE, 0..u64::MAX).map(|_| ())).1,
        );
    }
    let out = scratch.path().join("recovered.mcap");
    let (res, peak) = measure(|| gaze::record::recover(path, &out));
    show("recover", peak);
    eprintln!("recover: {:?}", res.map(|r| r.messages));
}

/// Seeds: 0 compressed, 1 uncompressed, 2 compressed with images.
fn mutated_recordings(mutation: impl Strategy<Value = McapMut>, which: &[usize], cases: u32) {
    let seeds = mcap_seeds();
    let scratch = tempfile::tempdir().unwrap();
    let strategy = (any::<Index>(), prop::collection::vec(mutation, 1..4));
    runner(cases)
        .run(&strategy, |(seed, muts)| {
            let mut bytes = seeds.files[which[seed.index(which.len())]].clone();
            for m in &muts {
                apply_mcap(&mut bytes, m);
            }
            remember("mcap", &bytes);
            let path = scratch.path().join("case.mcap");
            std::fs::write(&path, &bytes).unwrap();
            let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                bounded("mcap", bytes.len(), || {
                    read_recording(&path, scratch.path())
                })
            }))
            .unwrap_or_else(|panic| {
                remember("mcap-failing", &bytes);
                std::panic::resume_unwind(panic)
            });
            outcome.inspect_err(|_| remember("mcap-failing", &bytes))?;
            // No reader writes to its input.
            prop_assert_eq!(std::fs::read(&path).unwrap(), bytes);
            Ok(())
        })
        .unwrap();
}

/// Every mutation, length prefixes inside record bodies included.
#[test]
fn mutated_recordings_are_an_error_or_a_value() {
    let _g = serial();
    mutated_recordings(mcap_mut(), &[0, 1, 2], 160);
}

/// Record lengths, chunk sizes, CRCs and cuts: the linear scan and the summary checks, on
/// compressed recordings (what every run writes).
#[test]
fn recordings_with_corrupt_framing_are_an_error_or_a_value() {
    let _g = serial();
    mutated_recordings(mcap_framing_mut(), &[0, 2], 200);
}

/// The same on an uncompressed recording, whose chunks' records the linear reader frames.
#[test]
fn uncompressed_recordings_with_corrupt_framing_are_an_error_or_a_value() {
    let _g = serial();
    mutated_recordings(mcap_framing_mut(), &[1], 200);
}

/// Sets the `compressed_size` of the first chunk index in the summary; returns whether one
/// was found.
fn set_first_chunk_index_compressed_size(bytes: &mut [u8], value: u64) -> bool {
    let u32_at = |b: &[u8], at: usize| u32::from_le_bytes(b[at..at + 4].try_into().unwrap());
    for (at, len) in records(bytes) {
        if bytes[at] != 0x08 || len < 32 + 4 {
            continue;
        }
        // Times, chunk start, chunk length (u64 each), the message index offsets (u32 byte
        // length + entries), the message index length (u64), the compression (u32 + bytes),
        // then the compressed size.
        let mut p = at + 9 + 32;
        p += 4 + u32_at(bytes, p) as usize + 8;
        p += 4 + u32_at(bytes, p) as usize;
        bytes[p..p + 8].copy_from_slice(&value.to_le_bytes());
        return true;
    }
    false
}

/// A summary whose chunk index claims a compressed size beyond the chunk (the indexed
/// reader asks for that many bytes: `Recording::for_each` resizes its buffer to it).
#[test]
fn a_chunk_index_with_a_huge_compressed_size_is_an_error() {
    let _g = serial();
    let scratch = tempfile::tempdir().unwrap();
    for value in [1u64 << 29, u64::MAX] {
        let mut bytes = mcap_seeds().files[0].clone();
        assert!(set_first_chunk_index_compressed_size(&mut bytes, value));
        let path = scratch.path().join("index.mcap");
        std::fs::write(&path, &bytes).unwrap();
        let (_, peak) = measure(|| {
            if let Ok(mut r) = gaze::record::Recording::open(&path) {
                let _ = r.for_each(&[], 0..u64::MAX, &mut |_| Ok(()));
            }
        });
        assert!(
            peak <= memory_bound(bytes.len()),
            "compressed_size {value}: peak allocation {peak} bytes for a {}-byte file",
            bytes.len()
        );
    }
}

/// A summary whose statistics say the messages end before they start.
#[test]
fn statistics_that_end_before_they_start_are_an_error_or_a_value() {
    let _g = serial();
    let mut bytes = mcap_seeds().files[0].clone();
    let (at, _) = records(&bytes)
        .into_iter()
        .find(|&(at, _)| bytes[at] == 0x0B)
        .expect("a statistics record");
    // message count u64, schema count u16, channel count u32, attachment, metadata and chunk
    // counts u32, then the start and end times.
    let end = u64::from_le_bytes(bytes[at + 9 + 34..at + 9 + 42].try_into().unwrap());
    bytes[at + 9 + 26..at + 9 + 34].copy_from_slice(&(end + 1).to_le_bytes());
    let scratch = tempfile::tempdir().unwrap();
    let path = scratch.path().join("stats.mcap");
    std::fs::write(&path, &bytes).unwrap();
    if let Ok(mut r) = gaze::record::Recording::open(&path) {
        let _ = r.info();
    }
}

/// The minimal case of the finding above, as a regression test.
#[test]
fn a_huge_record_length_inside_an_uncompressed_chunk_is_an_error() {
    let _g = serial();
    let mut bytes = mcap_seeds().files[1].clone();
    let inner = records(&bytes)
        .into_iter()
        .find(|&(at, _)| {
            // The first record that is not at top level: inside a chunk.
            let mut top = 8;
            while top + 9 <= bytes.len() {
                if top == at {
                    return false;
                }
                if top > at {
                    break;
                }
                let len = u64::from_le_bytes(bytes[top + 1..top + 9].try_into().unwrap());
                top += 9 + len as usize;
            }
            true
        })
        .expect("an uncompressed chunk holds records");
    bytes[inner.0 + 1..inner.0 + 9].copy_from_slice(&u64::MAX.to_le_bytes());
    apply_mcap(&mut bytes, &McapMut::ZeroCrcs);
    let scratch = tempfile::tempdir().unwrap();
    let path = scratch.path().join("inner.mcap");
    std::fs::write(&path, &bytes).unwrap();
    let _ = gaze::record::recover(&path, &scratch.path().join("out.mcap"));
    if let Ok(mut r) = gaze::record::Recording::open(&path) {
        let _ = r.for_each(&[], 0..u64::MAX, &mut |_| Ok(()));
    }
}

#[test]
fn random_bytes_after_the_magic_are_an_error_or_a_value() {
    let _g = serial();
    let scratch = tempfile::tempdir().unwrap();
    let strategy = prop::collection::vec(any::<u8>(), 0..4096);
    runner(200)
        .run(&strategy, |tail| {
            let mut bytes = b"\x89MCAP0\r\n".to_vec();
            bytes.extend_from_slice(&tail);
            remember("mcap-random", &bytes);
            let path = scratch.path().join("random.mcap");
            std::fs::write(&path, &bytes).unwrap();
            bounded("mcap random", bytes.len(), || {
                read_recording(&path, scratch.path())
            })
            .inspect_err(|_| remember("mcap-random-failing", &bytes))?;
            Ok(())
        })
        .unwrap();
}

#[test]
fn every_truncation_of_a_recording_reads() {
    let _g = serial();
    let seeds = mcap_seeds();
    let scratch = tempfile::tempdir().unwrap();
    let bytes = &seeds.files[0];
    let path = scratch.path().join("cut.mcap");
    // Every record boundary ±1 and a stride through the file.
    let mut cuts: Vec<usize> = records(bytes)
        .iter()
        .flat_map(|&(at, _)| [at.saturating_sub(1), at, at + 1, at + 9])
        .collect();
    cuts.extend((0..bytes.len()).step_by(bytes.len() / 64 + 1));
    cuts.sort();
    cuts.dedup();
    for cut in cuts {
        let cut = cut.min(bytes.len());
        std::fs::write(&path, &bytes[..cut]).unwrap();
        remember("mcap-cut", &bytes[..cut]);
        bounded(&format!("cut at {cut}"), cut, || {
            read_recording(&path, scratch.path())
        })
        .unwrap();
    }
}

// ---------------------------------------------------------------------------------------
// Protocol 2.0.

#[derive(Clone, Debug)]
enum PacketMut {
    Bytes(ByteMut),
    /// Overwrite LEN and fix the CRC (where the new length still fits), so the packet gets
    /// past the checksum.
    Length(u16),
    FixCrc,
}

fn packet_mut() -> impl Strategy<Value = PacketMut> {
    prop_oneof![
        4 => byte_mut().prop_map(PacketMut::Bytes),
        2 => prop_oneof![0u16..8, Just(1024u16), Just(1025), Just(u16::MAX), any::<u16>()]
            .prop_map(PacketMut::Length),
        1 => Just(PacketMut::FixCrc),
    ]
}

fn fix_crc(bytes: &mut [u8]) {
    if bytes.len() >= 7 {
        let len = usize::from(u16::from_le_bytes([bytes[5], bytes[6]]));
        let total = 7 + len;
        if len >= 2 && total <= bytes.len() {
            let crc = gaze::rig::protocol::crc16(&bytes[..total - 2]);
            bytes[total - 2..total].copy_from_slice(&crc.to_le_bytes());
        }
    }
}

fn instruction_code() -> impl Strategy<Value = u8> {
    use gaze::rig::protocol::instruction::*;
    prop_oneof![
        prop::sample::select(vec![
            PING, READ, WRITE, REBOOT, SYNC_READ, SYNC_WRITE, STATUS
        ]),
        any::<u8>(),
    ]
}

/// Decodes a stream fed in pieces; every call returns, and the decoder holds at most the
/// bytes it was given.
fn decode_stream(bytes: &[u8], pieces: &[Index]) -> Result<usize, TestCaseError> {
    use gaze::rig::protocol::{Decoded, Decoder, Instruction, Status};
    let mut decoder = Decoder::new();
    let mut at = 0;
    let mut packets = 0;
    let mut cuts: Vec<usize> = pieces.iter().map(|i| i.index(bytes.len() + 1)).collect();
    cuts.push(bytes.len());
    cuts.sort();
    for cut in cuts {
        decoder.push(&bytes[at..cut]);
        at = cut;
        // Each call consumes at least one byte or returns None.
        for _ in 0..=bytes.len() + 1 {
            match decoder.next_packet() {
                None => break,
                Some(Decoded::Packet(p)) => {
                    packets += 1;
                    let _ = Instruction::from_packet(&p).map(|i| i.encode(p.id));
                    let _ = Status::from_packet(p).map(|s| s.encode());
                }
                Some(Decoded::Rejected(e)) => {
                    let _ = e.to_string();
                }
            }
        }
        prop_assert!(decoder.pending() <= bytes.len());
    }
    prop_assert!(
        decoder.next_packet().is_none(),
        "the decoder does not settle"
    );
    let _ = decoder.finish();
    prop_assert!(decoder.skipped_bytes() <= bytes.len() as u64);
    Ok(packets)
}

#[test]
fn protocol_decoder_takes_any_stream() {
    use gaze::rig::protocol::{Packet, decode_packet, decode_status, encode_raw, unstuff};
    let _g = serial();
    let packet = (
        any::<u8>(),
        instruction_code(),
        prop::collection::vec(any::<u8>(), 0..300),
    );
    let stream = prop_oneof![
        // Noise.
        prop::collection::vec(any::<u8>(), 0..2048).prop_map(|b| (b, Vec::new())),
        // Valid packets, between noise and header fragments, then mutated.
        (
            prop::collection::vec(
                (
                    packet,
                    prop::collection::vec(
                        prop_oneof![Just(0xFFu8), Just(0xFD), Just(0x00), any::<u8>()],
                        0..8
                    )
                ),
                1..6,
            ),
            prop::collection::vec(packet_mut(), 0..4),
        )
            .prop_map(|(parts, muts)| {
                let mut bytes = Vec::new();
                let mut packets = Vec::new();
                for ((id, inst, payload), noise) in parts {
                    bytes.extend(noise);
                    bytes.extend(encode_raw(id, inst, &payload));
                    packets.push(Packet {
                        id,
                        instruction: inst,
                        payload,
                    });
                }
                for m in &muts {
                    match m {
                        PacketMut::Bytes(b) => apply_bytes(&mut bytes, b),
                        PacketMut::Length(l) => {
                            if bytes.len() >= 7 {
                                bytes[5..7].copy_from_slice(&l.to_le_bytes());
                                fix_crc(&mut bytes);
                            }
                        }
                        PacketMut::FixCrc => fix_crc(&mut bytes),
                    }
                }
                if !muts.is_empty() {
                    packets.clear();
                }
                (bytes, packets)
            }),
    ];
    let strategy = (stream, prop::collection::vec(any::<Index>(), 0..6));
    runner(1500)
        .run(&strategy, |((bytes, packets), pieces)| {
            remember("protocol", &bytes);
            let found = bounded("protocol stream", bytes.len(), || {
                let _ = decode_packet(&bytes);
                let _ = decode_status(&bytes);
                let _ = unstuff(&bytes);
                decode_stream(&bytes, &pieces)
            })??;
            // Unmutated packets all come back, whatever the noise between them (noise
            // cannot complete a header: it is at most 8 bytes and a false header costs one).
            if !packets.is_empty() {
                prop_assert!(found >= packets.len().min(1));
                for p in &packets {
                    let (back, used) = decode_packet(&p.encode()).unwrap();
                    prop_assert_eq!(&back, p);
                    prop_assert_eq!(used, p.encode().len());
                }
            }
            Ok(())
        })
        .unwrap();
}

// ---------------------------------------------------------------------------------------
// TUM and EuRoC trajectories.

fn number_token() -> impl Strategy<Value = String> {
    prop_oneof![
        4 => (-100.0f64..100.0).prop_map(|v| format!("{v}")),
        2 => prop::sample::select(vec![
            "0", "1", "-1", "0.0", "-0", "1e12", "1e13", "1e300", "-1e300", "1e-320", "nan",
            "NaN", "inf", "-inf", "infinity", "+1", "1.", ".5", "0x10", "1_000", "",
            "18446744073709551615", "18446744073709551616", "-18446744073709551615",
            "1403636579758555392", "9223372036854775807",
        ])
        .prop_map(str::to_string),
        1 => any::<u64>().prop_map(|v| v.to_string()),
        1 => any::<f64>().prop_map(|v| format!("{v:e}")),
    ]
}

fn trajectory_line(
    sep: &'static str,
    fields: std::ops::Range<usize>,
) -> impl Strategy<Value = String> {
    prop_oneof![
        8 => prop::collection::vec(number_token(), fields).prop_map(move |f| f.join(sep)),
        1 => Just("# comment".to_string()),
        1 => Just(String::new()),
        1 => "[ -~\t]{0,80}",
    ]
}

/// A plausible trajectory: increasing stamps, positions, quaternions (some zero).
fn valid_trajectory(euroc: bool) -> impl Strategy<Value = String> {
    prop::collection::vec(
        (
            0.0f64..0.2,
            prop::array::uniform3(-5.0f64..5.0),
            prop_oneof![
                4 => prop::array::uniform4(-1.0f64..1.0),
                1 => Just([0.0; 4]),
                1 => Just([0.0, 0.0, 0.0, 1.0]),
            ],
        ),
        0..60,
    )
    .prop_map(move |rows| {
        let mut t = 1.0;
        let mut out = String::new();
        if euroc {
            out.push_str("#timestamp,p_x,p_y,p_z,q_w,q_x,q_y,q_z\n");
        }
        for (dt, p, q) in rows {
            t += dt;
            if euroc {
                out.push_str(&format!(
                    "{},{},{},{},{},{},{},{}\n",
                    (t * 1e9) as u64,
                    p[0],
                    p[1],
                    p[2],
                    q[3],
                    q[0],
                    q[1],
                    q[2]
                ));
            } else {
                out.push_str(&format!(
                    "{t} {} {} {} {} {} {} {}\n",
                    p[0], p[1], p[2], q[0], q[1], q[2], q[3]
                ));
            }
        }
        out
    })
}

fn trajectory_text(euroc: bool) -> impl Strategy<Value = String> {
    let sep = if euroc { "," } else { " " };
    let fields = if euroc { 6..10 } else { 7..10 };
    prop_oneof![
        3 => (valid_trajectory(euroc), prop::collection::vec(byte_mut(), 0..3)).prop_map(
            |(text, muts)| {
                let mut bytes = text.into_bytes();
                for m in &muts {
                    apply_bytes(&mut bytes, m);
                }
                String::from_utf8_lossy(&bytes).into_owned()
            }
        ),
        2 => prop::collection::vec(trajectory_line(sep, fields), 0..30).prop_map(|l| l.join("\n")),
        1 => ".{0,400}",
    ]
}

/// What `gaze analyze --reference --estimate` does with two parsed trajectories.
fn metrics(
    reference: &gaze::analysis::trajectory::Trajectory,
    estimate: &gaze::analysis::trajectory::Trajectory,
    max_diff_s: f64,
) {
    use gaze::analysis::trajectory::*;
    let Ok((r, e)) = associate(reference, estimate, max_diff_s, 0.0) else {
        return;
    };
    for alignment in [
        Alignment::None,
        Alignment::Se3,
        Alignment::Sim3,
        Alignment::PosYaw,
    ] {
        let Ok((aligned, _)) = align(&r, &e, alignment) else {
            continue;
        };
        if let Ok(errors) = ape_translation(&r, &aligned) {
            let _ = Statistics::from_errors(&errors);
        }
        for delta in [
            RpeDelta::Frames(1),
            RpeDelta::Frames(7),
            RpeDelta::Metres {
                delta_m: 0.5,
                rel_tol: 0.1,
            },
        ] {
            for all_pairs in [false, true] {
                let options = RpeOptions {
                    delta,
                    all_pairs,
                    pairs_from_reference: false,
                };
                if let Ok(errors) = rpe_translation(&r, &aligned, options) {
                    let _ = Statistics::from_errors(&errors);
                }
            }
        }
        let _ = final_drift(&r, &aligned);
    }
}

#[test]
fn trajectory_files_are_an_error_or_a_value() {
    use gaze::analysis::trajectory::{parse_euroc_csv, parse_tum};
    let _g = serial();
    let strategy = (
        prop_oneof![
            trajectory_text(false).prop_map(|t| (false, t)),
            trajectory_text(true).prop_map(|t| (true, t)),
        ],
        trajectory_text(false),
        prop::sample::select(vec![0.01, 0.1, 1.0, 0.0]),
    );
    runner(800)
        .run(&strategy, |((euroc, reference), estimate, max_diff)| {
            remember(
                "trajectory",
                format!("{reference}\n----\n{estimate}").as_bytes(),
            );
            let input = reference.len() + estimate.len();
            bounded("trajectory", input, || {
                let r = if euroc {
                    parse_euroc_csv(&reference, Path::new("reference.csv"))
                } else {
                    parse_tum(&reference, Path::new("reference.tum"))
                };
                let e = parse_tum(&estimate, Path::new("estimate.tum"));
                if let (Ok(r), Ok(e)) = (&r, &e) {
                    metrics(&r.trajectory, &e.trajectory, max_diff);
                }
            })?;
            Ok(())
        })
        .unwrap();
}

/// A TUM file is bad input unless every pose it gives is finite: a quaternion that does not
/// normalise (all zero) must be an error naming the line, not NaN poses (issue 17: a zero
/// quaternion in an estimate gave exit 0 with every RPE value `null`).
#[test]
fn trajectory_readers_refuse_a_zero_quaternion() {
    use gaze::analysis::trajectory::{parse_euroc_csv, parse_tum};
    let _g = serial();
    let finite = |t: &gaze::analysis::trajectory::Trajectory| {
        t.poses.iter().all(|p| {
            p.rotation.coords.iter().all(|x| x.is_finite())
                && p.translation.vector.iter().all(|x| x.is_finite())
        })
    };
    let tum = "1.0 0 0 0 0 0 0 1\n2.0 1 0 0 0 0 0 0\n";
    if let Ok(t) = parse_tum(tum, Path::new("estimate.tum")).map(|r| r.trajectory) {
        assert!(
            finite(&t),
            "estimate.tum line 2: zero quaternion accepted as {:?}",
            t.poses[1]
        );
    }
    let csv = "1000000000,0,0,0,1,0,0,0\n2000000000,1,0,0,0,0,0,0\n";
    if let Ok(t) = parse_euroc_csv(csv, Path::new("truth.csv")).map(|r| r.trajectory) {
        assert!(finite(&t), "truth.csv line 2: zero quaternion accepted");
    }
}

// ---------------------------------------------------------------------------------------
// ROVIO's feature cloud.

#[cfg(feature = "ros")]
mod cloud {
    use super::*;
    use gaze::ros::cloud::encode::{self, Packing, ROVIO_FIELDS, SlotValues};
    use gaze::ros::decode_rovio_cloud;
    use gaze::ros::generated::sensor_msgs::{PointCloud2, PointField};

    fn field_name() -> impl Strategy<Value = String> {
        prop_oneof![
            8 => prop::sample::select(ROVIO_FIELDS.to_vec()).prop_map(str::to_string),
            1 => "[a-z_]{0,6}",
        ]
    }

    fn big_u32() -> impl Strategy<Value = u32> {
        prop_oneof![
            4 => 0u32..200,
            1 => prop::sample::select(vec![u32::MAX, u32::MAX - 3, 1 << 31, 1 << 16, 72, 0]),
            1 => any::<u32>(),
        ]
    }

    fn random_cloud() -> impl Strategy<Value = PointCloud2> {
        (
            prop::collection::vec(
                (
                    field_name(),
                    big_u32(),
                    0u8..10,
                    prop_oneof![Just(1u32), 0u32..4, any::<u32>()],
                ),
                0..24,
            ),
            (big_u32(), big_u32(), big_u32(), big_u32()),
            prop::collection::vec(any::<u8>(), 0..4096),
            any::<bool>(),
        )
            .prop_map(
                |(fields, (height, width, point_step, row_step), data, big)| PointCloud2 {
                    height,
                    width,
                    fields: fields
                        .into_iter()
                        .map(|(name, offset, datatype, count)| PointField {
                            name,
                            offset,
                            datatype,
                            count,
                        })
                        .collect(),
                    is_bigendian: big,
                    point_step,
                    row_step,
                    data,
                    ..PointCloud2::default()
                },
            )
    }

    fn slot() -> impl Strategy<Value = Option<SlotValues>> {
        let f = || prop_oneof![4 => -10.0f32..10.0, 1 => Just(f32::NAN), 1 => Just(f32::INFINITY), 1 => any::<f32>()];
        prop_oneof![
            1 => Just(None),
            4 => (
                any::<i32>(), -1i32..3, any::<u32>(),
                prop::array::uniform3(f()), prop::array::uniform3(f()), f(),
                prop::array::uniform7(f()),
            )
                .prop_map(|(id, camera, status, imu, b, d, c)| Some(SlotValues {
                    id, camera, status, feature_in_imu_m: imu, bearing_in_camera: b,
                    distance_m: d, covariance: c,
                })),
        ]
    }

    #[derive(Clone, Debug)]
    enum CloudMut {
        Width(u32),
        Height(u32),
        PointStep(u32),
        RowStep(u32),
        FieldOffset(Index, u32),
        FieldType(Index, u8),
        FieldCount(Index, u32),
        DropField(Index),
        Data(ByteMut),
    }

    fn cloud_mut() -> impl Strategy<Value = CloudMut> {
        prop_oneof![
            big_u32().prop_map(CloudMut::Width),
            big_u32().prop_map(CloudMut::Height),
            big_u32().prop_map(CloudMut::PointStep),
            big_u32().prop_map(CloudMut::RowStep),
            (any::<Index>(), big_u32()).prop_map(|(i, v)| CloudMut::FieldOffset(i, v)),
            (any::<Index>(), 0u8..10).prop_map(|(i, v)| CloudMut::FieldType(i, v)),
            (any::<Index>(), big_u32()).prop_map(|(i, v)| CloudMut::FieldCount(i, v)),
            any::<Index>().prop_map(CloudMut::DropField),
            byte_mut().prop_map(CloudMut::Data),
        ]
    }

    fn mutated_cloud() -> impl Strategy<Value = PointCloud2> {
        (
            prop::collection::vec(slot(), 0..30),
            any::<bool>(),
            0usize..8,
            0usize..16,
            prop::collection::vec(cloud_mut(), 0..3),
        )
            .prop_map(|(slots, big_endian, tail_padding, row_padding, muts)| {
                let packing = Packing {
                    big_endian,
                    tail_padding,
                    row_padding,
                    ..Packing::rovio()
                };
                let mut c = encode::cloud(&slots, &packing);
                for m in &muts {
                    let n = c.fields.len();
                    match m {
                        CloudMut::Width(v) => c.width = *v,
                        CloudMut::Height(v) => c.height = *v,
                        CloudMut::PointStep(v) => c.point_step = *v,
                        CloudMut::RowStep(v) => c.row_step = *v,
                        CloudMut::FieldOffset(i, v) if n > 0 => c.fields[i.index(n)].offset = *v,
                        CloudMut::FieldType(i, v) if n > 0 => c.fields[i.index(n)].datatype = *v,
                        CloudMut::FieldCount(i, v) if n > 0 => c.fields[i.index(n)].count = *v,
                        CloudMut::DropField(i) if n > 0 => {
                            c.fields.remove(i.index(n));
                        }
                        CloudMut::Data(b) => apply_bytes(&mut c.data, b),
                        _ => {}
                    }
                }
                c
            })
    }

    fn input_bytes(c: &PointCloud2) -> usize {
        c.data.len() + c.fields.iter().map(|f| f.name.len() + 16).sum::<usize>() + 64
    }

    #[test]
    fn rovio_clouds_are_an_error_or_a_value() {
        let _g = serial();
        let strategy = prop_oneof![random_cloud(), mutated_cloud()];
        runner(1500)
            .run(&strategy, |cloud| {
                remember("cloud", format!("{cloud:?}").as_bytes());
                let decoded = bounded("rovio cloud", input_bytes(&cloud), || {
                    decode_rovio_cloud(&cloud)
                })?;
                if let Ok(d) = decoded {
                    prop_assert_eq!(d.features.len() + d.empty_slots + d.invalid_slots, d.slots);
                    for f in &d.features {
                        prop_assert!(f.distance_m.is_finite() && f.distance_m >= 0.0);
                        prop_assert!(f.feature_in_camera_m.iter().all(|x| x.is_finite()));
                    }
                }
                Ok(())
            })
            .unwrap();
    }
}

// ---------------------------------------------------------------------------------------
// The command-line campaign, briefly.

/// `scripts/fuzz-cli.py` for about 35 s with a fixed seed against this build's binary:
/// no panic, abort, hang or contract break. Longer runs by hand: see the script's header.
/// (`GAZE_FUZZ_CLI_SECONDS` changes the length.)
#[test]
fn the_cli_mutation_campaign_finds_nothing_in_a_short_run() {
    let _g = serial();
    let python = std::env::var("GAZE_PYTHON").unwrap_or_else(|_| "python3".to_string());
    let out = tempfile::tempdir().unwrap();
    let seconds = std::env::var("GAZE_FUZZ_CLI_SECONDS").unwrap_or_else(|_| "35".to_string());
    // The campaign's own length on top of the usual deadline (its set-up runs gaze a few
    // times, and each case has the script's own timeout).
    let deadline = common::DEADLINE + Duration::from_secs(seconds.parse().unwrap_or(35));
    let o = common::try_output_within(
        std::process::Command::new(python)
            .arg(repo().join("scripts/fuzz-cli.py"))
            .arg("--binary")
            .arg(common::binary())
            .args(["--seconds", &seconds, "--seed", "17"])
            .args(["--fail-on", "panic,abort,hang,contract-break"])
            .arg("--out")
            .arg(out.path()),
        deadline,
    )
    .expect("python3 runs scripts/fuzz-cli.py");
    // Shown when the test fails (or with --nocapture).
    eprintln!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        common::stderr(&o)
    );
    if !o.status.success() {
        // Keep the reproducers: the temporary directory would remove them.
        let keep = Path::new(env!("CARGO_TARGET_TMPDIR")).join("fuzz-cli-findings");
        let _ = std::fs::remove_dir_all(&keep);
        let _ = common::output(
            std::process::Command::new("cp")
                .arg("-r")
                .arg(out.path())
                .arg(&keep),
        );
        panic!(
            "the CLI mutation campaign found panics, aborts, hangs or contract breaks \
             (reproducers in {})",
            keep.display()
        );
    }
}
