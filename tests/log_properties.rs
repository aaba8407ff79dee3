//! Property tests of the log parser (proptest, fixed seed; failures persist to
//! `tests/proptest-regressions/`): on any input — random bytes, and valid CSV and binary logs,
//! plain or compressed, with bytes flipped, inserted, deleted or cut — it never panics, never
//! loops, and every error names a line (or a record and byte). Valid logs with random values
//! read back bit for bit; logs of many blocks read the same on the pipeline of threads as on
//! one; the CSV number fast path agrees with `str::parse`. 6 × 25 000 cases (and 250 of
//! the many-block logs) here; `scripts/proptest-long` runs more.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    clippy::cast_possible_truncation,
    reason = "a test reports by failing; the crate's lints are for its own code"
)]

use proptest::prelude::*;
use proptest::test_runner::{Config, FileFailurePersistence, RngSeed};
use recal::log::body::{parse_number, parse_number_fast};
use recal::log::{
    Location, LogError, LogFormat, LogHeader, LogWriter, ReadOptions, read_log, read_log_threaded,
};
use recal::nav::samples::Samples;
use std::time::Duration;

fn cases() -> u32 {
    std::env::var("RECAL_PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(25_000)
}

fn config() -> Config {
    Config {
        cases: cases(),
        rng_seed: RngSeed::Fixed(
            std::env::var("RECAL_PROPTEST_SEED")
                .ok()
                .and_then(|v| v.parse().ok())
                .unwrap_or(20_261_213),
        ),
        failure_persistence: Some(Box::new(FileFailurePersistence::Direct(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/proptest-regressions/log_properties.txt"
        )))),
        max_shrink_iters: 2000,
        ..Config::default()
    }
}

/// Parses `bytes` on another thread with a deadline: a parser that loops fails the test.
/// Decoded input is capped at 1 MiB (a bomb among the inputs is refused, not expanded).
fn parse(bytes: Vec<u8>) -> Result<recal::log::FlightLog, LogError> {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let r = read_log(
            std::io::Cursor::new(bytes),
            ReadOptions {
                max_decoded_bytes: 1 << 20,
                ..Default::default()
            },
        );
        let _ = tx.send(r);
    });
    match rx.recv_timeout(Duration::from_secs(10)) {
        Ok(r) => r,
        Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {
            panic!("the parser did not finish in 10 s")
        }
        Err(e) => panic!("the parser panicked ({e})"),
    }
}

/// Every refusal says where.
fn names_a_place(e: &LogError) -> bool {
    let text = e.to_string();
    match e.location {
        Location::Line(l) => l >= 1 && text.starts_with(&format!("line {l}")),
        Location::Record { index, byte } => {
            text.starts_with(&format!("record {index} (byte {byte})"))
        }
    }
}

fn samples(n: usize, seed: u64) -> Samples {
    let mut s = Samples {
        rate_hz: 100.0,
        baro_vs_m_s: Some(Vec::new()),
        ..Samples::default()
    };
    let mut x = seed | 1;
    let mut next = || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        (x >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    for k in 0..n {
        s.t_s.push(k as f64 / 100.0);
        s.gyro.push([next() * 0.1, next() * 0.1, next() * 1e-4]);
        s.accel.push([next(), 9.8 + next(), next()]);
        s.baro_alt_m.push(100.0 + next());
        let vs = next();
        if let Some(v) = s.baro_vs_m_s.as_mut() {
            v.push(vs);
        }
    }
    s
}

fn log_bytes(format: LogFormat, compress: u8, n: usize, seed: u64) -> Vec<u8> {
    let started = time::macros::datetime!(2026-12-01 06:00 UTC);
    let h = LogHeader::new("SN-PROP", started, 100.0, 50.345, 30.895);
    let mut w = LogWriter::new(Vec::new(), &h, format, true).unwrap();
    w.write_samples(&samples(n, seed)).unwrap();
    let plain = w.finish().unwrap();
    match compress {
        1 => {
            use std::io::Write;
            let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
            e.write_all(&plain).unwrap();
            e.finish().unwrap()
        }
        2 => zstd::encode_all(&plain[..], 1).unwrap(),
        _ => plain,
    }
}

/// One edit of a byte string.
#[derive(Clone, Debug)]
enum Edit {
    Flip(usize, u8),
    Insert(usize, Vec<u8>),
    Delete(usize, usize),
    Cut(usize),
}

fn edit() -> impl Strategy<Value = Edit> {
    prop_oneof![
        (any::<usize>(), 1u8..=255).prop_map(|(i, b)| Edit::Flip(i, b)),
        (any::<usize>(), prop::collection::vec(any::<u8>(), 1..16))
            .prop_map(|(i, b)| Edit::Insert(i, b)),
        (any::<usize>(), 1usize..64).prop_map(|(i, n)| Edit::Delete(i, n)),
        any::<usize>().prop_map(Edit::Cut),
    ]
}

fn apply(mut b: Vec<u8>, edits: &[Edit]) -> Vec<u8> {
    for e in edits {
        if b.is_empty() {
            break;
        }
        match e {
            Edit::Flip(i, x) => {
                let i = i % b.len();
                b[i] ^= x;
            }
            Edit::Insert(i, bytes) => {
                let i = i % (b.len() + 1);
                b.splice(i..i, bytes.iter().copied());
            }
            Edit::Delete(i, n) => {
                let i = i % b.len();
                let end = (i + n).min(b.len());
                b.drain(i..end);
            }
            Edit::Cut(i) => b.truncate(i % (b.len() + 1)),
        }
    }
    b
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn random_bytes_are_refused_with_a_place_never_a_panic(
        bytes in prop::collection::vec(any::<u8>(), 0..512),
        prefix in 0u8..5,
    ) {
        // Some inputs start like a log (text, binary, gzip, zstd) so that the fuzz goes deep.
        let start: &[u8] = match prefix {
            0 => b"# recal-log: 1\n",
            1 => b"\x89RLOG\r\n\x1a",
            2 => b"\x1f\x8b\x08\x00",
            3 => b"\x28\xb5\x2f\xfd",
            _ => b"",
        };
        let input = [start, &bytes].concat();
        if let Err(e) = parse(input) {
            prop_assert!(names_a_place(&e), "{e}");
        }
    }

    #[test]
    fn edited_text_logs_are_refused_with_a_place_or_read(
        compress in 0u8..3,
        n in 1usize..40,
        seed in any::<u64>(),
        edits in prop::collection::vec(edit(), 1..4),
    ) {
        let input = apply(log_bytes(LogFormat::Csv, compress, n, seed), &edits);
        if let Err(e) = parse(input) {
            prop_assert!(names_a_place(&e), "{e}");
        }
    }

    #[test]
    fn edited_binary_logs_are_refused_with_a_place_or_read(
        compress in 0u8..3,
        n in 1usize..40,
        seed in any::<u64>(),
        edits in prop::collection::vec(edit(), 1..4),
    ) {
        let input = apply(log_bytes(LogFormat::Binary, compress, n, seed), &edits);
        if let Err(e) = parse(input) {
            prop_assert!(names_a_place(&e), "{e}");
        }
    }

    #[test]
    fn valid_logs_read_back_bit_for_bit(
        binary in any::<bool>(),
        compress in 0u8..3,
        n in 1usize..60,
        seed in any::<u64>(),
    ) {
        let format = if binary { LogFormat::Binary } else { LogFormat::Csv };
        let log = parse(log_bytes(format, compress, n, seed)).unwrap();
        prop_assert_eq!(log.samples, samples(n, seed));
    }
}

/// A reading's outcome in a form that compares: the samples, or the refusal's kind, place and
/// column.
type Outcome = Result<Samples, (String, Location, Option<String>)>;

/// The outcome of reading `bytes` on the caller's thread and on the pipeline of threads.
fn both_ways(bytes: &[u8]) -> [Outcome; 2] {
    let outcome = |r: Result<recal::log::FlightLog, LogError>| {
        r.map(|log| log.samples)
            .map_err(|e| (e.kind.slug().to_string(), e.location, e.column))
    };
    let options = ReadOptions {
        max_decoded_bytes: 16 << 20,
        ..Default::default()
    };
    [
        outcome(read_log(bytes, options)),
        outcome(read_log_threaded(
            std::io::Cursor::new(bytes.to_vec()),
            options,
        )),
    ]
}

fn few_cases() -> Config {
    Config {
        cases: (cases() / 100).max(20),
        ..config()
    }
}

proptest! {
    #![proptest_config(few_cases())]

    /// Logs of many blocks, edited anywhere: the pipeline of threads reads exactly what one
    /// thread reads, or refuses at the same place for the same reason.
    #[test]
    fn threads_read_every_edited_log_as_one_thread_does(
        binary in any::<bool>(),
        compress in 0u8..3,
        n in 1usize..12_000,
        seed in any::<u64>(),
        edits in prop::collection::vec(edit(), 0..4),
    ) {
        let format = if binary { LogFormat::Binary } else { LogFormat::Csv };
        let input = apply(log_bytes(format, compress, n, seed), &edits);
        let [one, threads] = both_ways(&input);
        prop_assert_eq!(&one, &threads);
        if edits.is_empty() {
            prop_assert_eq!(one.unwrap(), samples(n, seed));
        }
    }
}

proptest! {
    #![proptest_config(config())]

    /// The CSV fast path reads a field only as `str::parse` does: whatever it accepts has the
    /// same value bit for bit (what it declines goes the slow way).
    #[test]
    fn the_fast_number_path_agrees_with_str_parse(
        field in "[-+]?[0-9]{0,22}(\\.[0-9]{0,22})?([eE][-+]?[0-9]{0,4})?|[-+0-9.eEinfatyINFAN ,_x]{0,12}",
    ) {
        if let Some(v) = parse_number_fast(field.as_bytes()) {
            prop_assert_eq!(Some(v.to_bits()), parse_number(&field).map(f64::to_bits), "{:?}", field);
        }
    }

    /// And it accepts every finite value in the forms a writer gives.
    #[test]
    fn the_fast_number_path_reads_every_finite_value_written(bits in any::<u64>()) {
        let v = f64::from_bits(bits);
        prop_assume!(v.is_finite());
        for text in [ryu::Buffer::new().format(v).to_string(), format!("{v}"), format!("{v:e}"), format!("{v:.17e}")] {
            let exact = text.parse::<f64>().unwrap();
            prop_assert_eq!(parse_number_fast(text.as_bytes()).map(f64::to_bits), Some(exact.to_bits()), "{}", text);
        }
    }
}
