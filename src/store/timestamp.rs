//! An instant as the store keeps it and the API serves it: an `OffsetDateTime` in UTC at
//! millisecond resolution, parsed once at the boundary.
//!
//! Stored as fixed-width RFC 3339 TEXT (`2026-03-01T06:00:00.000Z`), so that the stored times
//! sort as text in the same order as in time (`ORDER BY received_at`, the page cursors). Why
//! not sqlx's own `time` encoding: it writes a variable number of fraction digits and keeps
//! the offset, and neither sorts as text. Served (JSON, pages) in RFC 3339's shortest form,
//! as before this type existed: `2026-03-01T06:00:00Z`, `2026-03-01T06:00:00.25Z`.

use std::fmt;
use time::format_description::well_known::Rfc3339;
use time::{OffsetDateTime, UtcOffset};

/// An instant in UTC at millisecond resolution.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Timestamp(OffsetDateTime);

/// Why a text is not a timestamp.
#[derive(Debug, thiserror::Error)]
#[error("not an RFC 3339 date-time ({0})")]
pub struct NotATimestamp(#[from] time::error::Parse);

/// The stored form: RFC 3339 with exactly three fraction digits and `Z`.
const STORED: &[time::format_description::FormatItem<'static>] = time::macros::format_description!(
    "[year]-[month]-[day]T[hour]:[minute]:[second].[subsecond digits:3]Z"
);

impl Timestamp {
    /// The current instant.
    pub fn now() -> Self {
        Self::at(OffsetDateTime::now_utc())
    }

    /// `t` in UTC, to the nearest millisecond (as SQLite's `strftime` rounds, which migration
    /// 0011 used on the times stored before).
    pub fn at(t: OffsetDateTime) -> Self {
        let t = t.to_offset(UtcOffset::UTC);
        let t = t
            .checked_add(time::Duration::microseconds(500))
            .unwrap_or(t);
        let ms = u32::from(t.millisecond()) * 1_000_000;
        Self(t.replace_nanosecond(ms).unwrap_or(t))
    }

    /// Parses RFC 3339 (any offset, any fraction) — the boundary's one parser.
    pub fn parse(text: &str) -> Result<Self, NotATimestamp> {
        Ok(Self::at(OffsetDateTime::parse(text.trim(), &Rfc3339)?))
    }

    /// The instant `ms` milliseconds after the Unix epoch, clamped to the calendar (years
    /// −9999 to 9999): a derived or stored millisecond count always reads as some instant.
    pub fn from_unix_ms(ms: i64) -> Self {
        let first = time::PrimitiveDateTime::MIN.assume_utc();
        let last = time::PrimitiveDateTime::MAX.assume_utc();
        let ms = ms.clamp(
            crate::fleet::calendar::unix_ms(first),
            crate::fleet::calendar::unix_ms(last),
        );
        Self::at(crate::fleet::calendar::time_of_ms(ms).unwrap_or(first))
    }

    pub fn unix_ms(self) -> i64 {
        crate::fleet::calendar::unix_ms(self.0)
    }

    pub fn unix_s(self) -> i64 {
        self.0.unix_timestamp()
    }

    pub fn time(self) -> OffsetDateTime {
        self.0
    }

    /// The fixed-width stored form (sorts as text).
    pub fn stored(self) -> String {
        // Formatting a UTC date-time with these components cannot fail for years 0–9999; a
        // year outside would also fail RFC 3339 itself, and the shortest form is the fallback.
        self.0.format(STORED).unwrap_or_else(|_| self.to_string())
    }
}

impl From<OffsetDateTime> for Timestamp {
    fn from(t: OffsetDateTime) -> Self {
        Self::at(t)
    }
}

impl std::ops::Add<time::Duration> for Timestamp {
    type Output = Timestamp;
    fn add(self, d: time::Duration) -> Timestamp {
        Timestamp::at(self.0 + d)
    }
}

impl std::ops::Sub<time::Duration> for Timestamp {
    type Output = Timestamp;
    fn sub(self, d: time::Duration) -> Timestamp {
        Timestamp::at(self.0 - d)
    }
}

/// RFC 3339's shortest form (the served one).
impl fmt::Display for Timestamp {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.0.format(&Rfc3339) {
            Ok(s) => f.write_str(&s),
            Err(_) => write!(f, "{}", self.0),
        }
    }
}

impl std::str::FromStr for Timestamp {
    type Err = NotATimestamp;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::parse(s)
    }
}

impl serde::Serialize for Timestamp {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> serde::Deserialize<'de> for Timestamp {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let text = <std::borrow::Cow<'de, str>>::deserialize(d)?;
        Self::parse(&text).map_err(serde::de::Error::custom)
    }
}

super::text_column::stored_as_text!(Timestamp, |t: &Timestamp| t.stored(), Timestamp::parse);

#[cfg(test)]
mod tests {
    use super::*;

    fn ts(s: &str) -> Timestamp {
        Timestamp::parse(s).unwrap()
    }

    #[test]
    fn any_offset_and_fraction_is_read_as_the_same_utc_millisecond() {
        let t = ts("2026-03-01T08:00:00.123456+02:00");
        assert_eq!(t, ts("2026-03-01T06:00:00.123Z"));
        assert_eq!(t.stored(), "2026-03-01T06:00:00.123Z");
        assert_eq!(t.to_string(), "2026-03-01T06:00:00.123Z");
        assert_eq!(
            ts("2026-03-01T06:00:00.9996Z").stored(),
            "2026-03-01T06:00:01.000Z"
        );
    }

    #[test]
    fn the_stored_form_is_fixed_width_and_the_served_form_is_the_shortest() {
        let t = ts("2026-03-01T06:00:00Z");
        assert_eq!(t.stored(), "2026-03-01T06:00:00.000Z");
        assert_eq!(t.to_string(), "2026-03-01T06:00:00Z");
        assert_eq!(
            ts("2026-03-01T06:00:00.25Z").stored(),
            "2026-03-01T06:00:00.250Z"
        );
        assert_eq!(
            ts("2026-03-01T06:00:00.25Z").to_string(),
            "2026-03-01T06:00:00.25Z"
        );
    }

    #[test]
    fn stored_forms_sort_as_text_in_time_order() {
        // The shortest forms do not: "…00Z" > "…00.5Z" and "…00.1Z" > "…00.12Z" as text.
        let mut times: Vec<Timestamp> = [
            "2026-03-01T06:00:00.12Z",
            "2026-03-01T06:00:00.1Z",
            "2026-03-01T06:00:00Z",
            "2026-03-01T06:00:00.5Z",
            "2026-03-01T07:59:59+02:00",
            "2025-12-31T23:59:59.999Z",
        ]
        .into_iter()
        .map(ts)
        .collect();
        let mut by_text = times.clone();
        by_text.sort_by_key(|t| t.stored());
        times.sort();
        assert_eq!(by_text, times);
        let shortest_sorted = {
            let mut v: Vec<String> = times.iter().map(|t| t.to_string()).collect();
            v.sort();
            v
        };
        let in_time: Vec<String> = times.iter().map(|t| t.to_string()).collect();
        assert_ne!(
            shortest_sorted, in_time,
            "the shortest form alone would misorder"
        );
    }

    #[test]
    fn text_that_is_not_a_date_time_is_refused() {
        for bad in [
            "",
            "yesterday",
            "2026-02-30T00:00:00Z",
            "2026-03-01 06:00:00",
        ] {
            assert!(Timestamp::parse(bad).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn serde_reads_and_writes_the_served_form() {
        let t = ts("2026-03-01T06:00:00.5Z");
        let json = serde_json::to_string(&t).unwrap();
        assert_eq!(json, "\"2026-03-01T06:00:00.5Z\"");
        assert_eq!(serde_json::from_str::<Timestamp>(&json).unwrap(), t);
        assert!(serde_json::from_str::<Timestamp>("\"soon\"").is_err());
    }

    #[test]
    fn unix_milliseconds_round_trip() {
        let t = ts("2026-03-01T06:00:00.007Z");
        assert_eq!(Timestamp::from_unix_ms(t.unix_ms()), t);
        assert_eq!(
            Timestamp::from_unix_ms(i64::MAX).to_string(),
            "9999-12-31T23:59:59.999Z"
        );
        assert!(Timestamp::from_unix_ms(i64::MIN) < t);
    }
}
