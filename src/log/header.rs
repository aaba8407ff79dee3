//! The flight-log header (service.md, log format v1): `# key: value` lines, required and
//! optional keys, validation with the line of every problem.

use super::columns::ColumnMap;
use super::compress::Compression;
use super::error::{Location, LogError, LogErrorKind, excerpt, io_error};
use super::lines::LineReader;
use crate::nav::earth::EarthModel;
use crate::nav::samples::SampleKind;
use std::io::Read;
use time::OffsetDateTime;
use time::format_description::well_known::Rfc3339;

/// The only log version this reader knows.
pub const LOG_VERSION: u32 = 1;
/// Most header lines a log may have (unknown keys are kept, so their number is bounded).
pub const MAX_HEADER_LINES: usize = 1024;

/// A parsed log header.
#[derive(Clone, Debug, PartialEq)]
pub struct LogHeader {
    pub unit_serial: String,
    pub aircraft: Option<String>,
    /// Power-on time, normalised to UTC.
    pub started_at: OffsetDateTime,
    pub sample_rate_hz: f64,
    pub initial_lat_deg: f64,
    pub initial_lon_deg: f64,
    pub earth_model: EarthModel,
    pub sample_kind: SampleKind,
    pub unit_hour_meter_h: Option<f64>,
    pub compensation_version: Option<u64>,
    pub initial_position_sigma_m: Option<f64>,
    /// Keys this version does not know, kept in order and otherwise ignored.
    pub extra: Vec<(String, String)>,
}

impl LogHeader {
    /// A header with the required keys and defaults for the rest.
    pub fn new(
        unit_serial: &str,
        started_at: OffsetDateTime,
        sample_rate_hz: f64,
        initial_lat_deg: f64,
        initial_lon_deg: f64,
    ) -> Self {
        Self {
            unit_serial: unit_serial.to_string(),
            aircraft: None,
            started_at,
            sample_rate_hz,
            initial_lat_deg,
            initial_lon_deg,
            earth_model: EarthModel::default(),
            sample_kind: SampleKind::default(),
            unit_hour_meter_h: None,
            compensation_version: None,
            initial_position_sigma_m: None,
            extra: Vec::new(),
        }
    }

    /// `started_at` in RFC 3339 (UTC, `Z`).
    pub fn started_at_rfc3339(&self) -> String {
        self.started_at
            .format(&Rfc3339)
            .unwrap_or_else(|_| self.started_at.to_string())
    }

    /// The header lines, each `# key: value` (no terminator), `recal-log` first.
    pub fn lines(&self) -> Vec<String> {
        let mut out = vec![
            format!("# recal-log: {LOG_VERSION}"),
            format!("# unit_serial: {}", self.unit_serial),
        ];
        if let Some(a) = &self.aircraft {
            out.push(format!("# aircraft: {a}"));
        }
        out.push(format!("# started_at: {}", self.started_at_rfc3339()));
        out.push(format!(
            "# sample_rate_hz: {}",
            fmt_f64(self.sample_rate_hz)
        ));
        out.push(format!(
            "# initial_lat_deg: {}",
            fmt_f64(self.initial_lat_deg)
        ));
        out.push(format!(
            "# initial_lon_deg: {}",
            fmt_f64(self.initial_lon_deg)
        ));
        out.push(format!("# earth_model: {}", self.earth_model));
        out.push(format!("# sample_kind: {}", self.sample_kind));
        if let Some(h) = self.unit_hour_meter_h {
            out.push(format!("# unit_hour_meter_h: {}", fmt_f64(h)));
        }
        if let Some(v) = self.compensation_version {
            out.push(format!("# compensation_version: {v}"));
        }
        if let Some(s) = self.initial_position_sigma_m {
            out.push(format!("# initial_position_sigma_m: {}", fmt_f64(s)));
        }
        for (k, v) in &self.extra {
            out.push(format!("# {k}: {v}"));
        }
        out
    }
}

/// Shortest text that reads back as the same f64.
pub fn fmt_f64(x: f64) -> String {
    let mut b = ryu::Buffer::new();
    b.format(x).to_string()
}

/// Collects `# key: value` lines and validates them into a [`LogHeader`].
#[derive(Default)]
pub struct HeaderParser {
    entries: Vec<(String, String, u64)>,
}

impl HeaderParser {
    /// Takes one header line (starting with `#`). The first must be `# recal-log: 1`.
    pub fn push(&mut self, line: &str, line_no: u64) -> Result<(), LogError> {
        let err = |kind, msg: String| LogError::at_line(kind, line_no, msg);
        if self.entries.len() >= MAX_HEADER_LINES {
            return Err(err(
                LogErrorKind::Header,
                format!("the header has more than {MAX_HEADER_LINES} lines"),
            ));
        }
        let Some(body) = line.strip_prefix("# ") else {
            return Err(err(
                LogErrorKind::Header,
                format!(
                    "expected a header line `# key: value`, found `{}`",
                    excerpt(line)
                ),
            ));
        };
        let Some((key, value)) = body.split_once(':') else {
            return Err(err(
                LogErrorKind::Header,
                format!(
                    "expected `# key: value`, found `{}` (no `:`)",
                    excerpt(line)
                ),
            ));
        };
        let key = key.trim();
        let value = value.trim();
        let valid_key = !key.is_empty()
            && key
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
        if !valid_key {
            return Err(err(
                LogErrorKind::Header,
                format!(
                    "header key `{}` is not a word of letters, digits, `_` or `-`",
                    excerpt(key)
                ),
            ));
        }
        if self.entries.is_empty() && key != "recal-log" {
            return Err(err(
                LogErrorKind::NotALog,
                format!(
                    "expected `# recal-log: {LOG_VERSION}` as the first line, found `{}`",
                    excerpt(line)
                ),
            ));
        }
        if let Some((_, _, first)) = self.entries.iter().find(|(k, _, _)| k == key) {
            return Err(err(
                LogErrorKind::Header,
                format!("duplicated key `{key}` (first given at line {first})"),
            )
            .with_column(key));
        }
        if key == "recal-log" && value != LOG_VERSION.to_string() {
            return Err(err(
                LogErrorKind::Version,
                format!(
                    "unsupported recal-log version `{}`, this reader supports {LOG_VERSION}",
                    excerpt(value)
                ),
            )
            .with_column(key));
        }
        self.entries
            .push((key.to_string(), value.to_string(), line_no));
        Ok(())
    }

    pub fn is_started(&self) -> bool {
        !self.entries.is_empty()
    }

    /// Validates the collected keys. `columns_line` is where the header ended (for missing keys).
    pub fn finish(self, columns_line: u64) -> Result<LogHeader, LogError> {
        let mut b = Builder::default();
        for (key, value, line) in self.entries {
            b.take(&key, value, line)?;
        }
        b.build(columns_line)
    }
}

#[derive(Default)]
struct Builder {
    unit_serial: Option<String>,
    aircraft: Option<String>,
    started_at: Option<OffsetDateTime>,
    sample_rate_hz: Option<f64>,
    lat: Option<f64>,
    lon: Option<f64>,
    earth: Option<EarthModel>,
    kind: Option<SampleKind>,
    hours: Option<f64>,
    comp: Option<u64>,
    sigma: Option<f64>,
    extra: Vec<(String, String)>,
}

impl Builder {
    fn take(&mut self, key: &str, value: String, line: u64) -> Result<(), LogError> {
        let bad = |what: String| {
            Err(LogError::at_line(LogErrorKind::Header, line, what).with_column(key))
        };
        match key {
            "recal-log" => {}
            "unit_serial" | "aircraft" => {
                if !is_identifier(&value) {
                    return bad(format!(
                        "expected an identifier of 1–64 letters, digits, `-`, `_` or `.`, found `{}`",
                        excerpt(&value)
                    ));
                }
                if key == "unit_serial" {
                    self.unit_serial = Some(value);
                } else {
                    self.aircraft = Some(value);
                }
            }
            "started_at" => match OffsetDateTime::parse(&value, &Rfc3339) {
                Ok(t) => self.started_at = Some(t.to_offset(time::UtcOffset::UTC)),
                Err(_) => {
                    return bad(format!(
                        "expected an RFC 3339 time such as `2026-12-01T06:00:00Z`, found `{}`",
                        excerpt(&value)
                    ));
                }
            },
            "sample_rate_hz" => match parse_f64(&value) {
                Some(r) if r > 0.0 && r <= 100_000.0 => self.sample_rate_hz = Some(r),
                _ => {
                    return bad(format!(
                        "expected a rate in Hz in (0, 100000], found `{}`",
                        excerpt(&value)
                    ));
                }
            },
            "initial_lat_deg" => match parse_f64(&value) {
                Some(v) if (-90.0..=90.0).contains(&v) => self.lat = Some(v),
                _ => {
                    return bad(format!(
                        "expected a latitude in degrees in [−90, 90], found `{}`",
                        excerpt(&value)
                    ));
                }
            },
            "initial_lon_deg" => match parse_f64(&value) {
                Some(v) if (-180.0..=180.0).contains(&v) => self.lon = Some(v),
                _ => {
                    return bad(format!(
                        "expected a longitude in degrees in [−180, 180], found `{}`",
                        excerpt(&value)
                    ));
                }
            },
            "earth_model" => match value.parse() {
                Ok(e) => self.earth = Some(e),
                Err(m) => return bad(m),
            },
            "sample_kind" => match value.parse() {
                Ok(k) => self.kind = Some(k),
                Err(m) => return bad(m),
            },
            "unit_hour_meter_h" => match parse_f64(&value) {
                Some(v) if (0.0..=MAX_HOUR_METER_H).contains(&v) => self.hours = Some(v),
                _ => {
                    return bad(format!(
                        "expected operating hours in [0, {MAX_HOUR_METER_H}], found `{}`",
                        excerpt(&value)
                    ));
                }
            },
            "compensation_version" => match value.parse::<u64>() {
                Ok(v) => self.comp = Some(v),
                Err(_) => {
                    return bad(format!(
                        "expected a version number (unsigned integer), found `{}`",
                        excerpt(&value)
                    ));
                }
            },
            "initial_position_sigma_m" => match parse_f64(&value) {
                Some(v) if v >= 0.0 => self.sigma = Some(v),
                _ => {
                    return bad(format!(
                        "expected a distance in metres ≥ 0, found `{}`",
                        excerpt(&value)
                    ));
                }
            },
            _ => self.extra.push((key.to_string(), value)),
        }
        Ok(())
    }

    fn build(self, line: u64) -> Result<LogHeader, LogError> {
        let missing = |k: &str| {
            LogError::at_line(
                LogErrorKind::Header,
                line,
                format!("the header ended without the required key `{k}`"),
            )
            .with_column(k)
        };
        Ok(LogHeader {
            unit_serial: self.unit_serial.ok_or_else(|| missing("unit_serial"))?,
            aircraft: self.aircraft,
            started_at: self.started_at.ok_or_else(|| missing("started_at"))?,
            sample_rate_hz: self
                .sample_rate_hz
                .ok_or_else(|| missing("sample_rate_hz"))?,
            initial_lat_deg: self.lat.ok_or_else(|| missing("initial_lat_deg"))?,
            initial_lon_deg: self.lon.ok_or_else(|| missing("initial_lon_deg"))?,
            earth_model: self.earth.unwrap_or_default(),
            sample_kind: self.kind.unwrap_or_default(),
            unit_hour_meter_h: self.hours,
            compensation_version: self.comp,
            initial_position_sigma_m: self.sigma,
            extra: self.extra,
        })
    }
}

/// What [`is_identifier`] accepts, as a regular expression (for the OpenAPI document).
pub const IDENTIFIER_PATTERN: &str = "^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$";

/// Serials and registrations: they appear in URLs and file names, so a conservative alphabet,
/// starting with a letter or digit (no `.`, `..` or hidden names).
pub fn is_identifier(s: &str) -> bool {
    (1..=64).contains(&s.len())
        && s.bytes().next().is_some_and(|b| b.is_ascii_alphanumeric())
        && s.bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_' || b == b'.')
}

/// The largest hour-meter reading a log may give [h] (a century of continuous running):
/// beyond it the reading is a corrupt field, and it would drive the fleet's time base.
pub const MAX_HOUR_METER_H: f64 = 1e6;

/// A finite f64 in any decimal form Rust reads (`1`, `1.`, `.5`, `+2e-3`).
pub fn parse_f64(s: &str) -> Option<f64> {
    s.trim().parse::<f64>().ok().filter(|v| v.is_finite())
}

/// Reads the `#` lines and the column row of a text log (also the header block of a binary log).
pub(super) fn read_text_header<R: Read>(
    lines: &mut LineReader<R>,
    compression: Compression,
) -> Result<(LogHeader, ColumnMap), LogError> {
    let mut parser = HeaderParser::default();
    loop {
        let next = lines.next_line(|e, l| io_error(e, Location::Line(l), compression))?;
        let Some((no, raw)) = next else {
            let after = lines.line_number() + 1;
            return Err(if parser.is_started() {
                LogError::at_line(
                    LogErrorKind::Columns,
                    after,
                    "the log ended before its column row (expected `t_s,...` after the header)",
                )
            } else {
                LogError::at_line(
                    LogErrorKind::Empty,
                    1,
                    "empty log: expected `# recal-log: 1` on the first line",
                )
            });
        };
        let raw = if no == 1 {
            raw.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(raw)
        } else {
            raw
        };
        let Ok(text) = std::str::from_utf8(raw) else {
            let kind = if no == 1 {
                LogErrorKind::NotALog
            } else {
                LogErrorKind::Header
            };
            return Err(LogError::at_line(
                kind,
                no,
                "not UTF-8 text: expected `# key: value` header lines",
            ));
        };
        if text.starts_with('#') {
            parser.push(text, no)?;
            continue;
        }
        if !parser.is_started() {
            return Err(LogError::at_line(
                LogErrorKind::NotALog,
                no,
                format!(
                    "expected `# recal-log: 1` as the first line, found `{}`",
                    excerpt(text)
                ),
            ));
        }
        let header = parser.finish(no)?;
        let columns = ColumnMap::parse(text, header.sample_kind, no)?;
        return Ok((header, columns));
    }
}
