//! Flight-log format v1 (service.md): round trips at full precision in every encoding, and
//! every refusal naming its line (or record) and field.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    clippy::cast_possible_truncation,
    reason = "a test reports by failing; the crate's lints are for its own code"
)]

use recal::log::compress::CompressedWriter;
use recal::log::truth::{TruthRow, TruthWriter, read_truth};
use recal::log::{
    FlightLog, LogErrorKind, LogFormat, LogHeader, LogWriter, ReadOptions, Row, read_log,
    read_log_file, read_log_threaded,
};
use recal::nav::samples::SampleKind;
use std::io::Write;

fn header(kind: SampleKind) -> LogHeader {
    let mut h = LogHeader::new(
        "SN-000123",
        time::macros::datetime!(2026-12-01 06:00:00 UTC),
        100.0,
        50.345,
        30.895,
    );
    h.sample_kind = kind;
    h.aircraft = Some("UR-PSA".into());
    h.unit_hour_meter_h = Some(12345.5);
    h.compensation_version = Some(7);
    h.extra.push(("firmware".into(), "4.2.1".into()));
    h
}

/// Awkward values: tiny drifts on large rates, negative zero, subnormals, long mantissas.
fn rows(n: usize) -> Vec<Row> {
    (0..n)
        .map(|k| {
            let x = k as f64;
            Row {
                t_s: x / 100.0,
                gyro: [
                    4.6e-5 + 1e-12 * x,
                    -0.1 + 1e-9 / 3.0,
                    if k % 2 == 0 { -0.0 } else { 5e-324 },
                ],
                accel: [0.011 * x.sin(), 9.806_650_000_000_001, -(1.0 / 3.0)],
                baro_alt_m: 130.0 + x * 0.123_456_789_012_345_6,
                baro_vs_m_s: Some(std::f64::consts::PI * x),
            }
        })
        .collect()
}

fn write_to_file(path: &std::path::Path, h: &LogHeader, rows: &[Row], with_vs: bool) {
    let sink = CompressedWriter::create(path).unwrap();
    let mut w = LogWriter::new(sink, h, LogFormat::for_path(path), with_vs).unwrap();
    for r in rows {
        w.write_row(r).unwrap();
    }
    w.finish().unwrap().finish().unwrap();
}

fn assert_bit_identical(log: &FlightLog, rows: &[Row]) {
    let s = &log.samples;
    assert_eq!(s.len(), rows.len());
    for (k, r) in rows.iter().enumerate() {
        assert_eq!(s.t_s[k].to_bits(), r.t_s.to_bits());
        for i in 0..3 {
            assert_eq!(s.gyro[k][i].to_bits(), r.gyro[i].to_bits(), "gyro {k} {i}");
            assert_eq!(
                s.accel[k][i].to_bits(),
                r.accel[i].to_bits(),
                "accel {k} {i}"
            );
        }
        assert_eq!(s.baro_alt_m[k].to_bits(), r.baro_alt_m.to_bits());
        assert_eq!(
            s.baro_vs_m_s.as_ref().unwrap()[k].to_bits(),
            r.baro_vs_m_s.unwrap().to_bits()
        );
    }
}

#[test]
fn a_log_written_and_read_back_gives_bit_identical_values_in_every_encoding() {
    let dir = tempfile::tempdir().unwrap();
    let rows = rows(2_000);
    for kind in [SampleKind::Rate, SampleKind::Increment] {
        let h = header(kind);
        for name in [
            "f.csv",
            "f.csv.gz",
            "f.csv.zst",
            "f.rlog",
            "f.rlog.gz",
            "f.rlog.zst",
        ] {
            let path = dir.path().join(name);
            write_to_file(&path, &h, &rows, true);
            let log = read_log_file(&path).unwrap();
            assert_eq!(log.header, h, "{name}");
            assert_eq!(log.samples.kind, kind);
            assert_bit_identical(&log, &rows);
        }
    }
}

fn csv(header_lines: &str, columns: &str, body: &str) -> Vec<u8> {
    format!("{header_lines}{columns}\n{body}").into_bytes()
}

const HEADER: &str = "# recal-log: 1\n# unit_serial: SN-1\n# started_at: 2026-12-01T06:00:00Z\n# sample_rate_hz: 100\n# initial_lat_deg: 50.3450000\n# initial_lon_deg: 30.8950000\n";
const COLUMNS: &str =
    "t_s,gyro_x_rad_s,gyro_y_rad_s,gyro_z_rad_s,accel_x_m_s2,accel_y_m_s2,accel_z_m_s2,baro_alt_m";

fn good_rows(n: usize) -> String {
    (0..n)
        .map(|k| {
            format!(
                "{},4.6e-05,5.6e-05,1.2e-07,0.011,9.806,-0.004,130.0\n",
                k as f64 / 100.0
            )
        })
        .collect()
}

fn parse(bytes: &[u8]) -> Result<FlightLog, recal::log::LogError> {
    read_log(bytes, ReadOptions::default())
}

#[test]
fn bom_crlf_any_column_order_and_any_decimal_form_are_accepted() {
    let mut text = String::from("\u{feff}");
    text.push_str(
        &HEADER
            .replace("50.3450000", "5.0345e1")
            .replace('\n', "\r\n"),
    );
    text.push_str("baro_alt_m,t_s,accel_z_m_s2,accel_y_m_s2,accel_x_m_s2,gyro_z_rad_s,gyro_y_rad_s,gyro_x_rad_s\r\n");
    text.push_str("130,0.00,-4e-3,9.806,.011,1.2e-07,5.6e-05,+4.6e-05\r\n");
    text.push_str("130.,0.01,-0.004,9.806,0.011,1.2E-07,5.6e-05,4.6e-05\r\n");
    let log = parse(text.as_bytes()).unwrap();
    assert_eq!(log.header.initial_lat_deg, 50.345);
    assert_eq!(log.samples.len(), 2);
    assert_eq!(log.samples.gyro[0], [4.6e-5, 5.6e-5, 1.2e-7]);
    assert_eq!(log.samples.accel[0], [0.011, 9.806, -0.004]);
    assert_eq!(log.samples.baro_alt_m[1], 130.0);
    assert!(log.samples.baro_vs_m_s.is_none());
}

#[test]
fn times_within_the_microsecond_tolerance_pass() {
    let body = "0.0,0,0,0,0,9.8,0,1\n0.0100009,0,0,0,0,9.8,0,1\n0.0199991,0,0,0,0,9.8,0,1\n";
    assert_eq!(parse(&csv(HEADER, COLUMNS, body)).unwrap().samples.len(), 3);
}

/// One refusal: the bytes, the kind, the line and the column it must name.
struct Case {
    name: &'static str,
    bytes: Vec<u8>,
    kind: LogErrorKind,
    line: u64,
    column: Option<&'static str>,
    says: &'static str,
}

fn refusal_cases() -> Vec<Case> {
    let rows3 = good_rows(3);
    let mut long_line = csv(HEADER, COLUMNS, &good_rows(2));
    long_line.extend(vec![b'1'; 70_000]);
    long_line.push(b'\n');
    vec![
        Case {
            name: "empty",
            bytes: vec![],
            kind: LogErrorKind::Empty,
            line: 1,
            column: None,
            says: "empty log",
        },
        Case {
            name: "not a log",
            bytes: b"hello,world\n1,2\n".to_vec(),
            kind: LogErrorKind::NotALog,
            line: 1,
            column: None,
            says: "recal-log",
        },
        Case {
            name: "binary junk",
            bytes: vec![0, 159, 146, 150, 255, 10, 1, 2],
            kind: LogErrorKind::NotALog,
            line: 1,
            column: None,
            says: "UTF-8",
        },
        Case {
            name: "wrong first key",
            bytes: csv(&HEADER.replace("# recal-log: 1\n", ""), COLUMNS, &rows3),
            kind: LogErrorKind::NotALog,
            line: 1,
            column: None,
            says: "first line",
        },
        Case {
            name: "wrong version",
            bytes: csv(
                &HEADER.replace("recal-log: 1", "recal-log: 2"),
                COLUMNS,
                &rows3,
            ),
            kind: LogErrorKind::Version,
            line: 1,
            column: Some("recal-log"),
            says: "version `2`",
        },
        Case {
            name: "missing key",
            bytes: csv(
                &HEADER.replace("# sample_rate_hz: 100\n", ""),
                COLUMNS,
                &rows3,
            ),
            kind: LogErrorKind::Header,
            line: 6,
            column: Some("sample_rate_hz"),
            says: "required key `sample_rate_hz`",
        },
        Case {
            name: "duplicated key",
            bytes: csv(&format!("{HEADER}# unit_serial: SN-2\n"), COLUMNS, &rows3),
            kind: LogErrorKind::Header,
            line: 7,
            column: Some("unit_serial"),
            says: "first given at line 2",
        },
        Case {
            name: "bad time",
            bytes: csv(
                &HEADER.replace("2026-12-01T06:00:00Z", "yesterday"),
                COLUMNS,
                &rows3,
            ),
            kind: LogErrorKind::Header,
            line: 3,
            column: Some("started_at"),
            says: "RFC 3339",
        },
        Case {
            name: "latitude out of range",
            bytes: csv(&HEADER.replace("50.3450000", "95"), COLUMNS, &rows3),
            kind: LogErrorKind::Header,
            line: 5,
            column: Some("initial_lat_deg"),
            says: "[−90, 90]",
        },
        Case {
            name: "bad earth model",
            bytes: csv(&format!("{HEADER}# earth_model: flat\n"), COLUMNS, &rows3),
            kind: LogErrorKind::Header,
            line: 7,
            column: Some("earth_model"),
            says: "`flat`",
        },
        Case {
            name: "malformed header line",
            bytes: csv(&format!("{HEADER}#oops\n"), COLUMNS, &rows3),
            kind: LogErrorKind::Header,
            line: 7,
            column: None,
            says: "# key: value",
        },
        Case {
            name: "endless header",
            bytes: csv(
                &format!(
                    "{HEADER}{}",
                    (0..2000)
                        .map(|i| format!("# k{i}: v\n"))
                        .collect::<String>()
                ),
                COLUMNS,
                &rows3,
            ),
            kind: LogErrorKind::Header,
            line: 1025,
            column: None,
            says: "more than 1024",
        },
        Case {
            name: "header only",
            bytes: csv(HEADER, COLUMNS, ""),
            kind: LogErrorKind::NoSamples,
            line: 8,
            column: None,
            says: "no samples",
        },
        Case {
            name: "no column row",
            bytes: HEADER.as_bytes().to_vec(),
            kind: LogErrorKind::Columns,
            line: 7,
            column: None,
            says: "column row",
        },
        Case {
            name: "unknown column",
            bytes: csv(HEADER, &format!("{COLUMNS},temp_c"), &rows3),
            kind: LogErrorKind::Columns,
            line: 7,
            column: Some("temp_c"),
            says: "unknown columns `temp_c`",
        },
        Case {
            name: "missing column",
            bytes: csv(HEADER, &COLUMNS.replace(",baro_alt_m", ""), &rows3),
            kind: LogErrorKind::Columns,
            line: 7,
            column: Some("baro_alt_m"),
            says: "missing columns `baro_alt_m`",
        },
        Case {
            name: "duplicated column",
            bytes: csv(HEADER, &format!("{COLUMNS},t_s"), &rows3),
            kind: LogErrorKind::Columns,
            line: 7,
            column: Some("t_s"),
            says: "twice",
        },
        Case {
            name: "columns of the other kind",
            bytes: csv(
                HEADER,
                &COLUMNS.replace("gyro_x_rad_s", "dtheta_x_rad"),
                &rows3,
            ),
            kind: LogErrorKind::Columns,
            line: 7,
            column: Some("dtheta_x_rad"),
            says: "sample_kind: increment",
        },
        Case {
            name: "extra field",
            bytes: csv(
                HEADER,
                COLUMNS,
                &format!("{}0.02,0,0,0,0,9.8,0,1,7\n", good_rows(2)),
            ),
            kind: LogErrorKind::Value,
            line: 10,
            column: None,
            says: "expected 8 fields",
        },
        Case {
            name: "missing field",
            bytes: csv(
                HEADER,
                COLUMNS,
                &format!("{}0.02,0,0,0,0,9.8,0\n", good_rows(2)),
            ),
            kind: LogErrorKind::Value,
            line: 10,
            column: None,
            says: "found 7",
        },
        Case {
            name: "not a number",
            bytes: csv(
                HEADER,
                COLUMNS,
                &format!("{}0.02,0,abc,0,0,9.8,0,1\n", good_rows(2)),
            ),
            kind: LogErrorKind::Value,
            line: 10,
            column: Some("gyro_y_rad_s"),
            says: "found `abc`",
        },
        Case {
            name: "NaN",
            bytes: csv(
                HEADER,
                COLUMNS,
                &format!("{}0.02,0,0,0,NaN,9.8,0,1\n", good_rows(2)),
            ),
            kind: LogErrorKind::Value,
            line: 10,
            column: Some("accel_x_m_s2"),
            says: "finite",
        },
        Case {
            name: "inf",
            bytes: csv(HEADER, COLUMNS, "0.00,0,0,0,0,9.8,0,inf\n"),
            kind: LogErrorKind::Value,
            line: 8,
            column: Some("baro_alt_m"),
            says: "finite",
        },
        Case {
            name: "empty line",
            bytes: csv(
                HEADER,
                COLUMNS,
                &format!("{}\n{}", good_rows(1), good_rows(1)),
            ),
            kind: LogErrorKind::Value,
            line: 9,
            column: None,
            says: "empty line",
        },
        Case {
            name: "time backwards",
            bytes: csv(
                HEADER,
                COLUMNS,
                "0.00,0,0,0,0,9.8,0,1\n0.01,0,0,0,0,9.8,0,1\n0.005,0,0,0,0,9.8,0,1\n",
            ),
            kind: LogErrorKind::Time,
            line: 10,
            column: Some("t_s"),
            says: "backwards",
        },
        Case {
            name: "gap",
            bytes: csv(
                HEADER,
                COLUMNS,
                "0.00,0,0,0,0,9.8,0,1\n0.01,0,0,0,0,9.8,0,1\n0.05,0,0,0,0,9.8,0,1\n",
            ),
            kind: LogErrorKind::Time,
            line: 10,
            column: Some("t_s"),
            says: "3 sample(s) missing",
        },
        Case {
            name: "gap longer than bridged",
            bytes: csv(HEADER, COLUMNS, &{
                let mut rows = String::new();
                for k in 0..10 {
                    rows.push_str(&format!("{},0,0,0,0,9.8,0,1\n", k as f64 / 100.0));
                }
                rows.push_str("1.2,0,0,0,0,9.8,0,1\n");
                rows
            }),
            kind: LogErrorKind::Time,
            line: 18,
            column: Some("t_s"),
            says: "longer than the 1.000 s bridged",
        },
        Case {
            name: "wrong rate",
            bytes: csv(
                HEADER,
                COLUMNS,
                "0.00,0,0,0,0,9.8,0,1\n0.02,0,0,0,0,9.8,0,1\n",
            ),
            kind: LogErrorKind::Time,
            line: 9,
            column: Some("t_s"),
            says: "gap",
        },
        Case {
            name: "off grid",
            bytes: csv(
                HEADER,
                COLUMNS,
                "0.00,0,0,0,0,9.8,0,1\n0.0115,0,0,0,0,9.8,0,1\n",
            ),
            kind: LogErrorKind::Time,
            line: 9,
            column: Some("t_s"),
            says: "expected t_s = 0.01",
        },
        Case {
            name: "line over 64 KiB",
            bytes: long_line,
            kind: LogErrorKind::LineTooLong,
            line: 10,
            column: None,
            says: "65536",
        },
    ]
}

#[test]
fn each_refusal_names_its_line_and_field() {
    for c in refusal_cases() {
        let e = parse(&c.bytes).expect_err(c.name);
        // The worker's path — compressed, decoded on a second thread — refuses it the same
        // way at the same place.
        let zst = zstd::encode_all(c.bytes.as_slice(), 1).unwrap();
        let threaded =
            read_log_threaded(std::io::Cursor::new(zst), ReadOptions::default()).expect_err(c.name);
        assert_eq!(
            (threaded.kind, threaded.line(), threaded.column.as_deref()),
            (e.kind, e.line(), e.column.as_deref()),
            "{}: {threaded}",
            c.name
        );
        let shown = e.to_string();
        assert_eq!(e.kind, c.kind, "{}: {shown}", c.name);
        assert_eq!(e.line(), Some(c.line), "{}: {shown}", c.name);
        assert!(
            shown.starts_with(&format!("line {}", c.line)),
            "{}: {shown}",
            c.name
        );
        assert_eq!(e.column.as_deref(), c.column, "{}: {shown}", c.name);
        if let Some(col) = c.column {
            // Named once: by the location, or by the message where it names it itself.
            assert_eq!(
                shown.matches(&format!("`{col}`")).count(),
                1,
                "{}: {shown}",
                c.name
            );
            assert!(shown.contains(&format!("`{col}`")), "{}: {shown}", c.name);
        }
        assert!(
            shown.contains(c.says),
            "{}: `{shown}` lacks `{}`",
            c.name,
            c.says
        );
    }
}

fn compress_gzip(b: &[u8]) -> Vec<u8> {
    let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
    e.write_all(b).unwrap();
    e.finish().unwrap()
}

#[test]
fn truncated_gzip_and_zstd_streams_are_refused_as_corrupt_not_read_as_shorter_logs() {
    let log = csv(HEADER, COLUMNS, &good_rows(3000));
    let gz = compress_gzip(&log);
    let zst = zstd::encode_all(log.as_slice(), 3).unwrap();
    for (name, bytes) in [("gzip", gz), ("zstd", zst)] {
        assert_eq!(parse(&bytes).unwrap().samples.len(), 3000, "{name}");
        for cut in [bytes.len() / 2, bytes.len() - 3] {
            let cut_off = bytes[..cut].to_vec();
            let threaded = read_log_threaded(std::io::Cursor::new(cut_off), ReadOptions::default());
            for e in [
                parse(&bytes[..cut]).expect_err(name),
                threaded.expect_err(name),
            ] {
                assert_eq!(
                    e.kind,
                    LogErrorKind::Compression,
                    "{name} cut at {cut}: {e}"
                );
                assert!(e.to_string().contains(name), "{e}");
                assert!(e.line().is_some());
            }
        }
    }
}

#[test]
fn a_decompression_bomb_stops_at_the_decoded_size_cap() {
    let log = csv(HEADER, COLUMNS, &good_rows(200_000));
    let zst = zstd::encode_all(log.as_slice(), 9).unwrap();
    assert!(zst.len() * 10 < log.len(), "{} of {}", zst.len(), log.len());
    assert_eq!(parse(&zst).unwrap().samples.len(), 200_000);
    let capped = ReadOptions {
        max_decoded_bytes: 1 << 20,
        ..Default::default()
    };
    let e = read_log(zst.as_slice(), capped).unwrap_err();
    assert_eq!(e.kind, LogErrorKind::TooLarge, "{e}");
    // Decoded on a second thread, the cap still holds (the thread is only a few blocks ahead).
    let whole = read_log_threaded(std::io::Cursor::new(zst.clone()), ReadOptions::default());
    assert_eq!(whole.unwrap().samples.len(), 200_000);
    let e = read_log_threaded(std::io::Cursor::new(zst), capped).unwrap_err();
    assert_eq!(e.kind, LogErrorKind::TooLarge, "{e}");
}

#[test]
fn binary_refusals_name_the_record_byte_and_column() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("f.rlog");
    let h = header(SampleKind::Rate);
    let mut rs = rows(10);
    rs[4].accel[1] = f64::NAN;
    write_to_file(&path, &h, &rs, false);
    let bytes = std::fs::read(&path).unwrap();
    let e = parse(&bytes).unwrap_err();
    assert_eq!(e.kind, LogErrorKind::Value);
    assert_eq!(e.column.as_deref(), Some("accel_y_m_s2"));
    let shown = e.to_string();
    assert!(shown.starts_with("record 4 (byte "), "{shown}");

    write_to_file(&path, &h, &rows(10), false);
    let bytes = std::fs::read(&path).unwrap();
    let e = parse(&bytes[..bytes.len() - 5]).unwrap_err();
    assert_eq!(e.kind, LogErrorKind::Truncated);
    assert!(e.to_string().starts_with("record 9 (byte "), "{e}");
    assert!(e.to_string().contains("59 of 64 bytes"), "{e}");
}

#[test]
fn the_truth_file_round_trips_at_full_precision() {
    let rows: Vec<TruthRow> = (0..100)
        .map(|k| {
            let x = k as f64;
            TruthRow {
                t_s: x / 100.0,
                lat_deg: 50.345 + x * 1e-9 / 7.0,
                lon_deg: -30.895 - x / 3.0,
                alt_m: 130.0 + x.sqrt(),
                v_north_m_s: x.sin(),
                v_up_m_s: -x.cos(),
                v_east_m_s: 1e-300 * x,
                heading_deg: 179.999_999_999_9,
                pitch_deg: -0.2,
                roll_deg: 0.123_456_789_012_345_67,
            }
        })
        .collect();
    let mut w = TruthWriter::new(Vec::new(), &[("earth_model", "wgs84".into())]).unwrap();
    for r in &rows {
        w.write_row(r).unwrap();
    }
    let bytes = w.finish().unwrap();
    let back = read_truth(bytes.as_slice()).unwrap();
    assert_eq!(back.rows, rows);
    assert_eq!(back.meta[0], ("recal-truth".to_string(), "1".to_string()));
}

#[test]
fn jitter_within_one_percent_of_the_period_and_a_short_gap_are_read_for_the_core_to_bridge() {
    let mut rows = String::new();
    for k in 0..40u32 {
        if (20..25).contains(&k) {
            continue; // a 50 ms dropout
        }
        // The grid is anchored at the first sample (its own stamp defines t_0).
        let jitter = match k % 3 {
            _ if k == 0 => 0.0,
            0 => 0.9e-4,
            _ => -0.5e-4,
        };
        rows.push_str(&format!("{},0,0,0,0,9.8,0,1\n", k as f64 / 100.0 + jitter));
    }
    let s = parse(&csv(HEADER, COLUMNS, &rows))
        .expect("jitter and a short gap are read")
        .samples;
    assert_eq!(s.len(), 35);
    let (grid, gaps) =
        recal::nav::recorder::regularise(&s, &recal::nav::recorder::RecorderOptions::default())
            .expect("the core bridges the gap");
    assert_eq!(grid.len(), 40);
    assert_eq!(gaps.len(), 1);
    assert_eq!((gaps[0].first, gaps[0].missing), (20, 5));
}

/// An endless valid CSV log that signals when it is dropped.
struct EndlessLog {
    head: std::io::Cursor<Vec<u8>>,
    k: u64,
    line: Vec<u8>,
    at: usize,
    dropped: std::sync::mpsc::Sender<()>,
}

impl std::io::Read for EndlessLog {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.head.read(buf)?;
        if n > 0 {
            return Ok(n);
        }
        if self.at == self.line.len() {
            self.line = format!(
                "{},4.6e-05,5.6e-05,1.2e-07,0.011,9.806,-0.004,130.0\n",
                self.k as f64 / 100.0
            )
            .into_bytes();
            self.k += 1;
            self.at = 0;
        }
        let n = buf.len().min(self.line.len() - self.at);
        buf[..n].copy_from_slice(&self.line[self.at..self.at + n]);
        self.at += n;
        Ok(n)
    }
}

impl Drop for EndlessLog {
    fn drop(&mut self) {
        let _ = self.dropped.send(());
    }
}

#[test]
fn dropping_a_reader_on_threads_stops_its_threads_and_lets_go_of_the_source() {
    let (dropped, signal) = std::sync::mpsc::channel();
    let source = EndlessLog {
        head: std::io::Cursor::new(format!("{HEADER}{COLUMNS}\n").into_bytes()),
        k: 0,
        line: Vec::new(),
        at: 0,
        dropped,
    };
    let mut reader = recal::log::LogReader::new_threaded(source, ReadOptions::default()).unwrap();
    // Well past the first blocks, so that every thread has worked.
    for k in 0..100_000 {
        let row = reader.next_row().unwrap().unwrap();
        assert_eq!(row.t_s, k as f64 / 100.0);
    }
    drop(reader);
    signal
        .recv_timeout(std::time::Duration::from_secs(10))
        .expect("the reading thread ends, and drops the source, once its reader is gone");
}

#[test]
fn a_refusal_deep_in_a_long_log_is_the_same_on_threads_and_names_its_line() {
    let rows = good_rows(20_000);
    let lines: Vec<&str> = rows.lines().collect();
    let first_row_line = HEADER.lines().count() + 2;
    let with = |edits: &[(usize, &str)]| {
        let mut l: Vec<String> = lines.iter().map(|s| (*s).to_string()).collect();
        for &(k, text) in edits {
            l[k] = text.to_string();
        }
        csv(HEADER, COLUMNS, &(l.join("\r\n") + "\r\n"))
    };
    let long = "1".repeat(70_000);
    let cases: Vec<(&str, Vec<u8>, LogErrorKind, usize)> = vec![
        (
            "a bad value",
            with(&[(15_000, "150,x,0,0,0,9.8,0,130")]),
            LogErrorKind::Value,
            15_000,
        ),
        (
            "a time error before a bad value",
            with(&[
                (12_000, "999,0,0,0,0,9.8,0,130"),
                (15_000, "150,x,0,0,0,9.8,0,130"),
            ]),
            LogErrorKind::Time,
            12_000,
        ),
        (
            "a line over the cap",
            with(&[(14_000, &long)]),
            LogErrorKind::LineTooLong,
            14_000,
        ),
    ];
    for (name, bytes, kind, row) in cases {
        let zst = zstd::encode_all(bytes.as_slice(), 1).unwrap();
        let outcomes = [
            read_log(bytes.as_slice(), ReadOptions::default()),
            read_log_threaded(std::io::Cursor::new(bytes.clone()), ReadOptions::default()),
            read_log_threaded(std::io::Cursor::new(zst), ReadOptions::default()),
        ];
        for e in outcomes {
            let e = e.expect_err(name);
            assert_eq!(e.kind, kind, "{name}: {e}");
            assert_eq!(e.line(), Some((first_row_line + row) as u64), "{name}: {e}");
        }
    }
    // And the same log without the edits reads whole, CRLF and all.
    let log = read_log_threaded(std::io::Cursor::new(with(&[])), ReadOptions::default()).unwrap();
    assert_eq!(log.samples.len(), 20_000);
}
