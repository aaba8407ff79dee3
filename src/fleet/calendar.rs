//! Operating hours and calendar dates: a unit's utilisation, and the date on which a forecast
//! operating hour falls. Pure — every time, "now" included, comes in as an argument — and
//! total: a date beyond the calendar's range is `None`, never a panic.

use time::{Date, Duration, OffsetDateTime};

/// A time as Unix milliseconds (the ledger's and the summary's time key), floored.
pub fn unix_ms(t: OffsetDateTime) -> i64 {
    t.unix_timestamp() * 1000 + i64::from(t.millisecond())
}

/// The time of Unix milliseconds, if within the calendar's range.
pub fn time_of_ms(ms: i64) -> Option<OffsetDateTime> {
    OffsetDateTime::from_unix_timestamp_nanos(i128::from(ms) * 1_000_000).ok()
}

/// The trailing window of the utilisation [days].
pub const UTILISATION_WINDOW_DAYS: i64 = 30;

/// Forecast dates further out than this are not given [days].
const MAX_DATE_DAYS: f64 = 365.0 * 100.0;

/// One flight as the calendar sees it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FlightTime {
    pub started_at: OffsetDateTime,
    /// Operating hours at its start (the trend's time base).
    pub hours: f64,
    pub duration_h: f64,
}

/// Operating hours gained per day over the trailing 30 days before the last flight, counted
/// from the first flight inside the window to the end of the last (flights in time order).
pub fn utilisation_h_per_day(flights: &[FlightTime]) -> Option<f64> {
    let last = flights.last()?;
    let from = last
        .started_at
        .checked_sub(Duration::days(UTILISATION_WINDOW_DAYS))?;
    let first = flights.iter().find(|f| f.started_at > from)?;
    Some((last.hours - first.hours + last.duration_h) / UTILISATION_WINDOW_DAYS as f64)
}

/// The date on which operating hour `at_h` falls, from `now_h` at `last_flight` and the
/// utilisation; `None` without a positive utilisation, beyond 100 years, or off the calendar.
pub fn date_at(
    last_flight: OffsetDateTime,
    now_h: f64,
    at_h: f64,
    utilisation_h_per_day: Option<f64>,
) -> Option<Date> {
    let per_day = utilisation_h_per_day.filter(|u| *u > 0.0 && u.is_finite())?;
    let days = (at_h - now_h) / per_day;
    if !days.is_finite() || days.abs() > MAX_DATE_DAYS {
        return None;
    }
    let at = last_flight.checked_add(Duration::seconds_f64(days * 86_400.0))?;
    Some(at.date())
}

#[cfg(test)]
mod tests {
    use super::*;
    use time::macros::datetime;

    #[test]
    fn utilisation_counts_the_trailing_thirty_days() {
        let day = |d: i64| datetime!(2026-01-01 00:00 UTC) + Duration::days(d);
        // A flight of 2 h every day for 60 days, the meter counting its durations.
        let flights: Vec<FlightTime> = (0..60)
            .map(|d| FlightTime {
                started_at: day(d),
                hours: 2.0 * d as f64,
                duration_h: 2.0,
            })
            .collect();
        let u = utilisation_h_per_day(&flights).unwrap();
        assert!((u - 2.0).abs() < 1e-12, "{u}");
        assert_eq!(utilisation_h_per_day(&[]), None);
    }

    #[test]
    fn a_date_is_the_hours_over_the_utilisation_and_never_panics() {
        let t = datetime!(2026-03-01 12:00 UTC);
        assert_eq!(
            date_at(t, 100.0, 148.0, Some(4.0)),
            Some(time::macros::date!(2026 - 03 - 13))
        );
        assert_eq!(date_at(t, 100.0, 148.0, None), None);
        assert_eq!(date_at(t, 100.0, 148.0, Some(0.0)), None);
        assert_eq!(date_at(t, 0.0, 1e12, Some(1.0)), None);
        // A flight stamped at the end of the calendar: no date, no overflow.
        let end = Date::MAX.with_hms(0, 0, 0).unwrap().assume_utc();
        assert_eq!(date_at(end, 0.0, 1000.0, Some(1.0)), None);
        assert_eq!(
            utilisation_h_per_day(&[FlightTime {
                started_at: Date::MIN.with_hms(0, 0, 0).unwrap().assume_utc(),
                hours: 0.0,
                duration_h: 1.0
            }]),
            None
        );
    }
}
