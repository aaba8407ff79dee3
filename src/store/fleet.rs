//! Fleet state: each unit's ledger of fused flights and resets, its latest filter state, and the summaries and alerts the fleet pages read.

use super::closed::ResetKind;
use super::compensation::CompensationSet;
use super::ids::{Serial, WorkOrder};
use super::registry::{Installation, Unit};
use super::{StoreResult, Timestamp};
use crate::fleet::alerts::AlertKind;
use async_trait::async_trait;

/// A reset event (fleet.md): bench calibration or sensor replaced.
#[derive(Clone, Debug, PartialEq, sqlx::FromRow)]
pub struct ResetEvent {
    pub id: i64,
    pub unit_serial: Serial,
    pub kind: ResetKind,
    pub occurred_at: Timestamp,
    pub note: Option<String>,
    pub created_by: String,
    pub created_at: Timestamp,
}

/// One entry of a unit's fleet ledger as stored (the blobs in `fleet::stored`'s form).
#[derive(Clone, Debug, PartialEq, sqlx::FromRow)]
pub struct LedgerRow {
    pub at_ms: i64,
    /// `f:<flight id>` or `r:<reset id>`: orders entries of the same instant.
    pub source: String,
    pub flight_id: Option<String>,
    pub reset_id: Option<i64>,
    pub hours: f64,
    pub duration_h: f64,
    pub meter_h: Option<f64>,
    pub core_suspect: bool,
    pub input: Vec<u8>,
    pub nis: Option<f64>,
    pub suspect: bool,
    pub step_change: bool,
    /// The whole filter state after the entry: on checkpoints only (every
    /// [`crate::fleet::ledger::CHECKPOINT_EVERY`] entries), the others are replayed from one.
    pub state: Option<Vec<u8>>,
    /// Filtered biases and σ after the entry (`None` on rows written before migration 0008,
    /// which all have their state).
    pub filtered: Option<Vec<u8>>,
    pub smoothed: Vec<u8>,
}

/// The stored rows a unit's summary is computed from.
pub struct SummarySources {
    pub fleet: Option<UnitFleetRow>,
    pub installation: Option<Installation>,
    pub published: Option<CompensationSet>,
    pub pending_approvals: i64,
    /// The alerts stored before, whose since-when carries over while they hold.
    pub prior: Vec<AlertRow>,
}

/// A unit's summary row and the alerts it raises.
pub type Summary = (UnitSummaryRow, Vec<AlertRow>);

/// How a unit's summary is made from its rows: the store reads them inside its write
/// transaction and calls `summarize` (the service's) on them.
#[derive(Clone, Copy)]
pub struct SummaryJob<'a> {
    pub unit: &'a Unit,
    /// The calibration due-date policy the summary's due state is judged by.
    pub due: crate::fleet::due::DuePolicy,
    pub summarize:
        fn(&Unit, &SummarySources, &crate::fleet::due::DuePolicy) -> StoreResult<Summary>,
}

/// What the due-state sweep reads of every unit: the facts its due state is judged from, and
/// the state its summary holds.
#[derive(Clone, Debug, PartialEq)]
pub struct DueRow {
    pub serial: String,
    pub due_state: String,
    pub published_at: Option<Timestamp>,
    pub published_hours: Option<f64>,
    pub last_flight_hours: Option<f64>,
}

impl DueRow {
    /// The facts the due state is judged from.
    pub fn facts(&self) -> crate::fleet::due::DueFacts {
        crate::fleet::due::DueFacts {
            published_at_ms: self.published_at.map(Timestamp::unix_ms),
            hours_at_publish: self.published_hours,
            hours_now: self.last_flight_hours,
        }
    }
}

/// A unit's latest fleet state and the facts every fleet page needs of it.
#[derive(Clone, Debug, PartialEq, sqlx::FromRow)]
pub struct UnitFleetRow {
    pub unit_id: i64,
    /// Bumped by every write: a write names the revision it read (compare-and-swap).
    pub revision: i64,
    /// Watermark: done flights and reset events taken in.
    pub flights_done: i64,
    pub resets: i64,
    pub entries: i64,
    pub state: Vec<u8>,
    pub last_entry_is_reset: bool,
    pub last_suspect: bool,
    pub last_core_suspect: bool,
    pub last_step_change: bool,
    pub last_nis: Option<f64>,
    pub last_flight_id: Option<String>,
    pub last_flight_at: Option<Timestamp>,
    pub last_flight_hours: Option<f64>,
    pub last_flight_version: Option<i64>,
    pub last_flight_has_meter: bool,
    pub utilisation_h_per_day: Option<f64>,
}

/// A unit as the fleet views show it (table `unit_summary`): derived from its fleet state,
/// installation and compensation sets, rewritten whenever one of them changes.
#[derive(Clone, Debug, PartialEq)]
pub struct UnitSummaryRow {
    pub unit_id: i64,
    pub serial: String,
    pub part_number: String,
    pub sensor_class: String,
    pub aircraft_registration: Option<String>,
    pub position: Option<i64>,
    pub last_flight_id: Option<String>,
    pub last_flight_at: Option<Timestamp>,
    /// 0 before the first flight.
    pub last_flight_at_ms: i64,
    /// Bit i: `fleet::alerts::AlertKind::ALL[i]` holds (the silent-unit rule is read-time).
    pub alert_mask: i64,
    /// max |b|/limit (−1 before the first fused flight).
    pub sort_worst: f64,
    /// Operating hours to the earliest forecast crossing ([`NO_FORECAST_H`] when none).
    pub sort_forecast_h: f64,
    pub forecast_date: Option<String>,
    pub published_version: Option<i64>,
    pub published_at: Option<Timestamp>,
    pub pending_approvals: i64,
    /// |b| and ḃ per 1000 h of each of the five sensors, in boundary units.
    pub abs_bias: [Option<f64>; 5],
    pub drift: [Option<f64>; 5],
    /// The sensors' current values and forecasts as served (derived; rewritten at start-up).
    pub sensors_json: String,
    pub fleet_revision: i64,
    /// The calibration due state (`fleet::due::DueState` name) when the summary was written;
    /// the sweep rewrites a summary whose state the clock has moved.
    pub due_state: String,
    /// The smallest fraction of a due interval left (negative: overdue; [`NO_DUE`] without
    /// a published set).
    pub sort_due: f64,
    /// When the calendar interval ends, under a days policy.
    pub due_at: Option<Timestamp>,
    /// Operating hours at the published set's publish and at the last flight.
    pub published_hours: Option<f64>,
    pub last_flight_hours: Option<f64>,
    /// The last flight's verdict (`accepted` / `suspect`).
    pub last_verdict: Option<String>,
    /// Flights kept on the trend but not fused (beyond the gate, or marked by the core).
    pub flights_suspect: i64,
    /// Flights the core refused: kept by the database from the flights' statuses (a summary
    /// write leaves it as the flights say, whatever this holds).
    pub flights_rejected: i64,
}

/// The due sort key of a unit without a published set (last in "what is due" order).
pub const NO_DUE: f64 = 1e300;

/// The sort key of a unit without a forecast crossing.
pub const NO_FORECAST_H: f64 = 1e300;

/// One active alert (table `unit_alerts`); the silent-unit alerts are made at read from
/// `unit_summary` and carry an empty `reason`, which the caller words.
#[derive(Clone, Debug, PartialEq)]
pub struct AlertRow {
    pub serial: String,
    pub kind: AlertKind,
    /// "" for a unit-wide alert.
    pub sensor: String,
    pub unit_id: i64,
    pub part_number: String,
    pub sensor_class: String,
    pub aircraft_registration: Option<String>,
    pub reason: String,
    /// Since when it holds (a silent unit: since its last flight plus the silent span).
    pub since: Timestamp,
}

/// What a fleet list is narrowed to; `None` fields do not narrow.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FleetFilter {
    /// Units whose serial or aircraft registration starts with this (case-insensitive).
    pub search: Option<String>,
    pub aircraft: Option<String>,
    pub part_number: Option<String>,
    pub sensor_class: Option<String>,
    /// Alert kinds; empty: any unit or alert.
    pub kinds: Vec<crate::fleet::alerts::AlertKind>,
    /// The stored kinds of `kinds` as `alert_mask` bits.
    pub kind_mask: i64,
    /// Units whose last flight is before this instant are silent...
    pub silent_before_ms: i64,
    /// ...since that flight plus this.
    pub silent_after_ms: i64,
}

/// What the fleet page's units are ordered by — any of its columns. Every key ends with the
/// serial, so keys are unique; an absent value sorts last, counts and biases largest first.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum UnitSort {
    /// By serial.
    Serial,
    /// Installed units by registration, then position; spares last.
    Aircraft,
    /// By position, then registration; spares last.
    Position,
    /// By sensor class, then part number.
    Class,
    /// No published set first, then the oldest publish.
    Published,
    /// What is due first: the smallest fraction of a due interval left (overdue first).
    Due,
    /// Most proposals waiting for approval first.
    Approvals,
    /// Longest without a flight first.
    LastFlight,
    /// Most suspect and rejected flights first.
    FlaggedFlights,
    /// Nearest its limit first (max |b|/limit, descending).
    Worst,
    /// Soonest forecast crossing first.
    Forecast,
    /// Largest |b| of sensor `i` of [`crate::fleet::SENSORS`] first.
    Bias(usize),
    /// Most alert kinds held first.
    Alerts,
}

impl UnitSort {
    /// Every order, as the page offers them.
    pub const ALL: [UnitSort; 17] = [
        UnitSort::Serial,
        UnitSort::Aircraft,
        UnitSort::Position,
        UnitSort::Class,
        UnitSort::Published,
        UnitSort::Due,
        UnitSort::Approvals,
        UnitSort::LastFlight,
        UnitSort::FlaggedFlights,
        UnitSort::Worst,
        UnitSort::Forecast,
        UnitSort::Bias(0),
        UnitSort::Bias(1),
        UnitSort::Bias(2),
        UnitSort::Bias(3),
        UnitSort::Bias(4),
        UnitSort::Alerts,
    ];

    /// The order's name in a query (`sort=`); a sensor's is its name (`gyro_x`).
    pub fn name(self) -> &'static str {
        match self {
            UnitSort::Serial => "serial",
            UnitSort::Aircraft => "aircraft",
            UnitSort::Position => "position",
            UnitSort::Class => "class",
            UnitSort::Published => "published",
            UnitSort::Due => "due",
            UnitSort::Approvals => "approvals",
            UnitSort::LastFlight => "last_flight",
            UnitSort::FlaggedFlights => "flagged_flights",
            UnitSort::Worst => "worst",
            UnitSort::Forecast => "forecast",
            UnitSort::Bias(i) => crate::fleet::SENSORS.get(i).map_or("bias", |s| s.0),
            UnitSort::Alerts => "alerts",
        }
    }

    /// The order named `name`, if any.
    pub fn named(name: &str) -> Option<UnitSort> {
        UnitSort::ALL.into_iter().find(|s| s.name() == name)
    }

    /// How many values its key has, the serial included (a cursor of another shape is not
    /// one this order issued).
    pub fn key_len(self) -> usize {
        match self {
            UnitSort::Serial => 1,
            UnitSort::Aircraft | UnitSort::Position => 4,
            UnitSort::Class => 3,
            _ => 2,
        }
    }
}

/// A unit order and its direction: `reverse` reads it backwards (the serials too).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct UnitOrder {
    pub sort: UnitSort,
    pub reverse: bool,
}

/// The order of the fleet alert list.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AlertSort {
    /// By unit serial, kind, sensor.
    Unit,
    /// Longest-standing first.
    Since,
}

/// One value of a sort key, as the database compares it.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(untagged)]
pub enum KeyValue {
    Int(i64),
    Real(f64),
    Text(String),
}

/// Where a page of units continues: the key of the last row served, as the store gave it
/// ([`UnitSort::key_len`] values, the serial last).
pub type UnitKey = Vec<KeyValue>;

/// Where a page of alerts continues: (since in Unix ms, serial, kind, sensor) — the first unused
/// when sorting by unit.
pub type AlertKey = (i64, String, String, String);

/// The inputs of the fleet distributions: each unit's part number, class, serial and its
/// sensors' |b| and ḃ (one aggregate read of `unit_summary`).
#[derive(Clone, Debug, PartialEq)]
pub struct SummaryFigures {
    pub serial: String,
    pub part_number: String,
    pub sensor_class: String,
    pub abs_bias: [Option<f64>; 5],
    pub drift: [Option<f64>; 5],
}

/// A change of a unit's fleet state: ledger rows to upsert and the new latest state, applied
/// only if the stored revision is still the one it was computed from.
#[derive(Clone, Debug, PartialEq)]
pub struct FleetWrite {
    /// `None`: computed from no stored state (the unit's first entry, or a rebuild).
    pub expected_revision: Option<i64>,
    /// A rebuild: the unit's ledger is replaced, not amended.
    pub replace_ledger: bool,
    pub rows: Vec<LedgerRow>,
    /// Entries whose smoothed values alone changed.
    pub smoothed: Vec<SmoothedUpdate>,
    pub state: UnitFleetRow,
}

/// A ledger entry's new smoothed values (the rest of the row unchanged).
#[derive(Clone, Debug, PartialEq)]
pub struct SmoothedUpdate {
    pub at_ms: i64,
    pub source: String,
    pub smoothed: Vec<u8>,
}

/// What the start-up check compares: a unit's stored done flights and resets against the
/// watermark of its fleet state.
#[derive(Clone, Debug, PartialEq)]
pub struct FleetWatermark {
    pub unit_id: i64,
    pub flights_done: i64,
    pub resets: i64,
    /// `(flights_done, resets)` of the stored fleet state, if any.
    pub stored: Option<(i64, i64)>,
}

/// The fleet ledger, unit states, resets and the derived summaries and alerts.
impl FleetFilter {
    /// The alert kinds wanted, as `,kind,kind,` (a substring test of `,kind,` per row).
    pub(super) fn kinds_csv(&self) -> Option<String> {
        (!self.kinds.is_empty()).then(|| {
            let names: Vec<&str> = self.kinds.iter().map(|k| k.as_str()).collect();
            format!(",{},", names.join(","))
        })
    }

    /// Whether silent units are among the alerts wanted.
    pub(super) fn wants_silent(&self) -> bool {
        self.kinds.is_empty() || self.kinds.contains(&AlertKind::SilentUnit)
    }

    /// The search as a LIKE prefix pattern (`\` escapes the pattern's own `%`, `_` and `\`).
    pub(super) fn search_pattern(&self) -> Option<String> {
        self.search.as_deref().map(|q| {
            let mut p: String = q
                .chars()
                .flat_map(|c| match c {
                    '%' | '_' | '\\' => vec!['\\', c],
                    c => vec![c],
                })
                .collect();
            p.push('%');
            p
        })
    }
}

/// How a backend words a page of summaries: its column list, its filter's and silent units'
/// narrowing of alias `t`, its test that no alert kinds are asked for, and its parameter sign
/// (`?` or `$`, numbered: 1–8 the filter, 9 the limit, 10… the key to continue after).
pub(super) struct SummaryPageSql {
    pub columns: &'static str,
    pub filter: &'static str,
    pub silent: &'static str,
    pub no_kinds: &'static str,
    pub param: char,
}

impl SummaryPageSql {
    /// The read of a page of summaries in `order`, whose key expressions are `keys` (as the
    /// backend's indexes write them), continuing after a key when `after`.
    pub fn page(&self, keys: &[&str], order: UnitOrder, after: bool) -> String {
        let p = self.param;
        let (after_op, direction) = if order.reverse {
            ("<", " DESC")
        } else {
            (">", "")
        };
        let keyset = if after {
            let places: Vec<String> = (0..keys.len()).map(|i| format!("{p}{}", 10 + i)).collect();
            format!(
                "AND ({}) {after_op} ({})",
                keys.join(", "),
                places.join(", ")
            )
        } else {
            String::new()
        };
        let order_by: Vec<String> = keys.iter().map(|k| format!("{k}{direction}")).collect();
        let selected: Vec<String> = keys
            .iter()
            .enumerate()
            .map(|(i, k)| format!("{k} AS sort_key_{i}"))
            .collect();
        // Parameter 4 (kinds) is bound for the shared binder but only 5–8 narrow units.
        format!(
            "SELECT {}, {} FROM unit_summary t WHERE {} \
             AND ({} OR (t.alert_mask & {p}5) != 0 OR {}) \
             {keyset} ORDER BY {} LIMIT {p}9",
            self.columns,
            selected.join(", "),
            self.filter,
            self.no_kinds,
            self.silent,
            order_by.join(", ")
        )
    }
}

/// The page of alerts from the stored alerts' and the silent units' reads (each in its own
/// keyset order, each at most `limit`): merged, the first `limit` in `sort`'s order. The kind
/// orders by its stored name, as the database ordered each read (not by the enum's
/// declaration order), so that the merged page and its cursor agree with the keyset.
pub(super) fn merge_alert_pages(
    mut out: Vec<AlertRow>,
    sort: AlertSort,
    limit: i64,
) -> Vec<AlertRow> {
    let key = |a: &AlertRow| match sort {
        AlertSort::Unit => (0, a.serial.clone(), a.kind.as_str(), a.sensor.clone()),
        AlertSort::Since => (
            a.since.unix_ms(),
            a.serial.clone(),
            a.kind.as_str(),
            a.sensor.clone(),
        ),
    };
    out.sort_by_key(key);
    out.truncate(usize::try_from(limit).unwrap_or(0));
    out
}

/// A [`UnitSummaryRow`] from a row of any backend with its columns by name.
macro_rules! summary_row_from {
    ($r:expr) => {{
        let r = $r;
        let five = |prefix: &str| -> StoreResult<[Option<f64>; 5]> {
            let mut out = [None; 5];
            for (i, o) in out.iter_mut().enumerate() {
                *o = r.try_get(format!("{prefix}_{i}").as_str())?;
            }
            Ok(out)
        };
        Ok::<_, StoreError>(UnitSummaryRow {
            unit_id: r.try_get("unit_id")?,
            serial: r.try_get("serial")?,
            part_number: r.try_get("part_number")?,
            sensor_class: r.try_get("sensor_class")?,
            aircraft_registration: r.try_get("aircraft_registration")?,
            position: r.try_get("position")?,
            last_flight_id: r.try_get("last_flight_id")?,
            last_flight_at: r.try_get("last_flight_at")?,
            last_flight_at_ms: r.try_get("last_flight_at_ms")?,
            alert_mask: r.try_get("alert_mask")?,
            sort_worst: r.try_get("sort_worst")?,
            sort_forecast_h: r.try_get("sort_forecast_h")?,
            forecast_date: r.try_get("forecast_date")?,
            published_version: r.try_get("published_version")?,
            published_at: r.try_get("published_at")?,
            pending_approvals: r.try_get("pending_approvals")?,
            abs_bias: five("abs_bias")?,
            drift: five("drift")?,
            sensors_json: r.try_get("sensors_json")?,
            fleet_revision: r.try_get("fleet_revision")?,
            due_state: r.try_get("due_state")?,
            sort_due: r.try_get("sort_due")?,
            due_at: r.try_get("due_at")?,
            published_hours: r.try_get("published_hours")?,
            last_flight_hours: r.try_get("last_flight_hours")?,
            last_verdict: r.try_get("last_verdict")?,
            flights_suspect: r.try_get("flights_suspect")?,
            flights_rejected: r.try_get("flights_rejected")?,
        })
    }};
}
pub(super) use summary_row_from;

/// An [`AlertRow`] from a row of any backend with its columns by name.
macro_rules! alert_row_from {
    ($r:expr) => {{
        let r = $r;
        Ok::<_, StoreError>(AlertRow {
            serial: r.try_get("serial")?,
            kind: r.try_get("kind")?,
            sensor: r.try_get("sensor")?,
            unit_id: r.try_get("unit_id")?,
            part_number: r.try_get("part_number")?,
            sensor_class: r.try_get("sensor_class")?,
            aircraft_registration: r.try_get("aircraft_registration")?,
            reason: r.try_get("reason")?,
            // The instant from its millisecond column (the text one is for people reading
            // the database): a silent unit's row carries its last flight's time there.
            since: Timestamp::from_unix_ms(r.try_get("since_ms")?),
        })
    }};
}
pub(super) use alert_row_from;

#[async_trait]
pub trait FleetStore: Send + Sync {
    /// Every unit's due facts and stored due state (one narrow read for the due sweep).
    async fn due_rows(&self) -> StoreResult<Vec<DueRow>>;

    /// Replaces units' summaries and their active alerts, in one transaction.
    async fn write_summaries(&self, rows: &[(UnitSummaryRow, Vec<AlertRow>)]) -> StoreResult<()>;

    /// Every summary was just rewritten (the start-up refresh): the backend may tidy the
    /// summary tables. PostgreSQL vacuums them — a rewrite leaves a dead version of every row
    /// in each of their indexes and clears the visibility map, so that until autovacuum came
    /// by, the fleet views' index-only counts visited every row (at 10 000 units: 23 ms
    /// instead of 4).
    async fn summaries_rewritten(&self) -> StoreResult<()> {
        Ok(())
    }

    /// Rewrites one unit's summary from its rows, read and written in one transaction (so
    /// that two rewrites never interleave one's reads with the other's write).
    async fn refresh_summary(&self, job: &SummaryJob<'_>) -> StoreResult<()>;

    /// A unit's stored active alerts (to keep each one's since-when); every unit's with `None`.
    async fn unit_alerts(&self, serial: Option<&str>) -> StoreResult<Vec<AlertRow>>;

    /// The stored alerts of these units (a fleet page's badges; key lookups).
    async fn alerts_of_units(&self, serials: &[&str]) -> StoreResult<Vec<AlertRow>>;

    /// A page of unit summaries in `order` after `after`, narrowed by `filter`, each with
    /// its key (for the next page's `after`).
    async fn summaries_page(
        &self,
        filter: &FleetFilter,
        order: UnitOrder,
        after: Option<UnitKey>,
        limit: i64,
    ) -> StoreResult<Vec<(UnitSummaryRow, UnitKey)>>;

    /// A page of active alerts (stored ones and silent units) in `sort` order after `after`.
    async fn alerts_page(
        &self,
        filter: &FleetFilter,
        sort: AlertSort,
        after: Option<AlertKey>,
        limit: i64,
    ) -> StoreResult<Vec<AlertRow>>;

    /// Active alerts per kind under `filter` (silent units included).
    async fn alert_counts(&self, filter: &FleetFilter) -> StoreResult<Vec<(String, i64)>>;

    /// Every unit's summary figures (the fleet distributions' one read).
    async fn summary_figures(&self) -> StoreResult<Vec<SummaryFigures>>;

    /// A number that changes with every summary write (what a derived read is valid for).
    async fn summary_generation(&self) -> StoreResult<i64>;

    /// Applies a fleet write on its own (a reset, a rebuild); `Conflict` as above; with
    /// `summary` as [`Store::finish_done`].
    async fn write_fleet(
        &self,
        fleet: &FleetWrite,
        summary: Option<&SummaryJob<'_>>,
    ) -> StoreResult<()>;

    async fn fleet_state(&self, unit_id: i64) -> StoreResult<Option<UnitFleetRow>>;

    /// Every unit's fleet state (one read).
    async fn all_fleet_states(&self) -> StoreResult<Vec<UnitFleetRow>>;

    /// The `n` ledger entries before `key` and, when the first of them is not a checkpoint,
    /// the entries back to the checkpoint before it (ascending); and every entry from `key` on.
    async fn ledger_around(
        &self,
        unit_id: i64,
        key: (i64, &str),
        n: i64,
    ) -> StoreResult<(Vec<LedgerRow>, Vec<LedgerRow>)>;

    /// `(at_ms, hours, duration_h)` of a unit's flight entries at or after `from_ms` and
    /// before `before` (the utilisation's window without the entries' states).
    async fn ledger_flight_times(
        &self,
        unit_id: i64,
        from_ms: i64,
        before: (i64, &str),
    ) -> StoreResult<Vec<(i64, f64, f64)>>;

    /// A unit's ledger in order, with each flight's take-off time; only entries at or after
    /// `from_ms` and before `to_ms` when given (one range scan of the unit's rows).
    async fn ledger(
        &self,
        unit_id: i64,
        from_ms: Option<i64>,
        to_ms: Option<i64>,
    ) -> StoreResult<Vec<LedgerRow>>;

    /// Every unit's counts against its fleet state's watermark.
    async fn fleet_watermarks(&self) -> StoreResult<Vec<FleetWatermark>>;

    async fn add_reset_event(
        &self,
        unit_id: i64,
        kind: ResetKind,
        occurred_at: Timestamp,
        note: Option<&str>,
        by: &str,
        work_order: &WorkOrder,
    ) -> StoreResult<ResetEvent>;

    async fn reset_events(&self, unit_id: i64) -> StoreResult<Vec<ResetEvent>>;
}
