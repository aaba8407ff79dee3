//! A unit's ledger: its flights and resets in time order, each with the filter state after it
//! — what is stored per flight so that no read replays a history. A new entry is placed by
//! its time; the entries after it (a late arrival, a late reset) are replayed from the state
//! of the entry before it, never from the first flight. The store keeps whole states on
//! checkpoints ([`CHECKPOINT_EVERY`]) and replays the ones between with [`step`].
//!
//! The operating-hour axis: a flight with an hour-meter reading sits at that reading; one
//! without sits at the end of the entry before it (the sum of logged durations); a reset sits
//! at the end of the flight before it. Entries are ordered by their time (`at_ms`), then by
//! their source, so that a reset and the flight after it share an hour and keep their order.

use super::filter::{FilterModel, Input, Matrix5, Matrix10, UnitState, Vector5, Vector10};

/// Entries of a unit's ledger re-smoothed after each write (the newest ones): the smoother is
/// exact over them; older entries keep the values of their last smoothing.
pub const SMOOTH_WINDOW: usize = 64;

/// A ledger stores the whole filter state on every `CHECKPOINT_EVERY`-th entry only; the
/// states between are replayed from the checkpoint before them by [`step`], the very
/// computation that made them, so they are bit for bit the same (tested).
pub const CHECKPOINT_EVERY: usize = 16;

/// Whether an entry `since_checkpoint` entries after the last checkpoint (1 = the next one)
/// is stored as a checkpoint.
pub fn is_checkpoint(since_checkpoint: usize) -> bool {
    since_checkpoint >= CHECKPOINT_EVERY
}

/// What an entry is.
// Nearly every entry is a flight; boxing its covariance would only add an indirection.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug, PartialEq)]
pub enum Source {
    Flight {
        id: String,
        /// Logged duration [h].
        duration_h: f64,
        /// The unit's hour meter at take-off, when the log gives it.
        meter_h: Option<f64>,
        /// The core's estimate and its covariance (SI).
        z: Vector5,
        cov: Matrix5,
        /// The core marked the estimate suspect: kept on the ledger, never fused.
        core_suspect: bool,
    },
    Reset {
        id: i64,
    },
}

impl Source {
    /// The stable key that orders entries of the same instant.
    pub fn key(&self) -> String {
        match self {
            Source::Flight { id, .. } => format!("f:{id}"),
            Source::Reset { id } => format!("r:{id:012}"),
        }
    }
}

/// An entry not yet on the ledger.
#[derive(Clone, Debug, PartialEq)]
pub struct NewEntry {
    /// Take-off (flights) or occurrence (resets), ms since the epoch.
    pub at_ms: i64,
    pub source: Source,
}

/// What the filter made of an entry.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Outcome {
    /// Normalised innovation squared (fused or gated flights).
    pub nis: Option<f64>,
    /// Not fused: beyond the filter's gate, or marked suspect by the core.
    pub suspect: bool,
    /// Two gated flights in a row ending here.
    pub step_change: bool,
}

/// One entry as stored: its place, what it was, what the filter made of it, the state after
/// it, and its smoothed biases.
#[derive(Clone, Debug, PartialEq)]
pub struct Entry {
    pub at_ms: i64,
    pub source: Source,
    /// Operating hours at the entry.
    pub hours: f64,
    pub outcome: Outcome,
    /// The filter state after this entry.
    pub state: UnitState,
    /// Smoothed biases (SI) and their σ.
    pub smoothed: Smoothed,
}

/// Smoothed biases and their σ (SI), the five sensors.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Smoothed {
    pub value: Vector5,
    pub sigma: Vector5,
}

impl Entry {
    /// Where the next entry without a meter reading starts [h].
    pub fn end_hours(&self) -> f64 {
        match &self.source {
            Source::Flight { duration_h, .. } => self.hours + duration_h,
            Source::Reset { .. } => self.hours,
        }
    }

    /// The sort key of the ledger.
    pub fn order(&self) -> (i64, String) {
        (self.at_ms, self.source.key())
    }

    /// The filter input this entry was (at its hours).
    pub fn input(&self) -> Option<Input> {
        match &self.source {
            Source::Flight {
                z,
                cov,
                core_suspect: false,
                ..
            } => Some(Input::Flight {
                hours: self.hours,
                z: *z,
                cov: *cov,
            }),
            Source::Flight { .. } => None,
            Source::Reset { .. } => Some(Input::Reset { hours: self.hours }),
        }
    }

    pub fn is_flight(&self) -> bool {
        matches!(self.source, Source::Flight { .. })
    }
}

impl NewEntry {
    pub fn order(&self) -> (i64, String) {
        (self.at_ms, self.source.key())
    }
}

/// Places `entry` after `before` (the ledger entry preceding it, `None` at the start) and
/// replays `after` (every entry following it, in order) behind it: the rewritten entries, the
/// new one first. Each entry's hours are recomputed from its predecessor, so a late flight
/// without a meter reading shifts the ones after it. Smoothed values are those of the
/// entries' previous smoothing (the new entry: its filtered state) until [`smooth`] runs.
pub fn place(
    model: &FilterModel,
    before: Option<&Entry>,
    after: &[Entry],
    entry: NewEntry,
) -> Vec<Entry> {
    let mut state = before.map_or_else(|| UnitState::new(model), |b| b.state);
    let mut end = before.map_or(0.0, Entry::end_hours);
    let first = Entry {
        at_ms: entry.at_ms,
        source: entry.source,
        hours: 0.0,
        outcome: Outcome::default(),
        state,
        smoothed: filtered_biases(&state),
    };
    let mut out = Vec::with_capacity(after.len() + 1);
    for mut e in std::iter::once(first).chain(after.iter().cloned()) {
        e.hours = match &e.source {
            Source::Flight {
                meter_h: Some(m), ..
            } => *m,
            _ => end,
        };
        (state, e.outcome) = step(model, &state, &e);
        e.state = state;
        end = e.end_hours();
        out.push(e);
    }
    out
}

/// The filter state after `e` (at its hours) from the state `before` it, and what the filter
/// made of it: the one step by which [`place`] computes every state, and by which a state
/// stored only on a checkpoint is replayed.
pub fn step(model: &FilterModel, before: &UnitState, e: &Entry) -> (UnitState, Outcome) {
    match e.input() {
        Some(input) => {
            let (next, step) = before.advance(model, &input);
            let outcome = Outcome {
                nis: step.nis,
                suspect: step.suspect,
                step_change: step.step_change,
            };
            (next, outcome)
        }
        // Marked suspect by the core: on the ledger, not in the filter.
        None => (
            *before,
            Outcome {
                nis: None,
                suspect: true,
                step_change: false,
            },
        ),
    }
}

/// The filtered biases and σ of a state (a ledger's newest entry is its own smoothing).
pub fn filtered_biases(s: &UnitState) -> Smoothed {
    Smoothed {
        value: s.x.fixed_rows::<5>(0).into_owned(),
        sigma: Vector5::from_fn(|i, _| s.p[(i, i)].max(0.0).sqrt()),
    }
}

/// Rauch–Tung–Striebel over `entries` — the newest entries of a ledger, ending with its last
/// (whose smoothed state is its filtered state): each entry's smoothed biases, exact for
/// the full history since the smoother only ever looks forward. A reset cuts the history.
pub fn smooth(model: &FilterModel, entries: &mut [Entry]) {
    let Some(last) = entries.last_mut() else {
        return;
    };
    last.smoothed = filtered_biases(&last.state);
    let mut next_smoothed: (Vector10, Matrix10) = (last.state.x, last.state.p);
    for k in (0..entries.len() - 1).rev() {
        let (head, tail) = entries.split_at_mut(k + 1);
        let (here, next) = (&mut head[k], &tail[0]);
        let (xf, pf) = (here.state.x, here.state.p);
        let rts = match next.source {
            // Nothing after a reset informs before it.
            Source::Reset { .. } => None,
            _ => super::filter::rts_step(
                model,
                (&xf, &pf),
                // The states' own times: a core-suspect entry keeps its predecessor's state.
                match (here.state.hours, next.state.hours) {
                    (Some(a), Some(b)) => b - a,
                    _ => 0.0,
                },
                (&next_smoothed.0, &next_smoothed.1),
            ),
        };
        next_smoothed = rts.unwrap_or((xf, pf));
        here.smoothed = Smoothed {
            value: next_smoothed.0.fixed_rows::<5>(0).into_owned(),
            sigma: Vector5::from_fn(|i, _| next_smoothed.1[(i, i)].max(0.0).sqrt()),
        };
    }
}
