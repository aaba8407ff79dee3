//! The stored form of a unit's fleet state: ledger rows to ledger entries and back, and the
//! Unix-millisecond time key the ledger and the summaries share.

use crate::fleet::filter::{FilterModel, Input, UnitState};
use crate::fleet::ledger::{self, Entry, Outcome, Smoothed, Source};
use crate::fleet::stored::{self, StoredError};
use crate::store::{LedgerRow, StoreError};

/// Why the stored fleet state could not be used.
#[derive(Debug, thiserror::Error)]
pub enum FleetStateError {
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error(transparent)]
    Stored(#[from] StoredError),
    #[error("{0}")]
    Input(String),
}

/// What a stored ledger row is: a flight with its filter input, or a reset.
pub fn source_of_row(r: &LedgerRow) -> Result<Source, FleetStateError> {
    match (&r.flight_id, r.reset_id, stored::decode_input(&r.input)?) {
        (Some(id), None, Input::Flight { z, cov, .. }) => Ok(Source::Flight {
            id: id.clone(),
            duration_h: r.duration_h,
            meter_h: r.meter_h,
            z,
            cov,
            core_suspect: r.core_suspect,
        }),
        (None, Some(id), Input::Reset { .. }) => Ok(Source::Reset { id }),
        _ => Err(FleetStateError::Input(format!(
            "ledger entry {} names neither a flight with an estimate nor a reset",
            r.source
        ))),
    }
}

/// Stored ledger rows (consecutive, ascending) as the pure domain's entries. A row stored
/// without its state (between checkpoints) gets the state of the entry before it advanced
/// by its own input — `seed` before the first row — by the step that made it.
pub fn entries_of_rows(
    model: &FilterModel,
    seed: Option<&UnitState>,
    rows: &[LedgerRow],
) -> Result<Vec<Entry>, FleetStateError> {
    let mut out: Vec<Entry> = Vec::with_capacity(rows.len());
    for r in rows {
        let stored_state = r.state.as_deref().map(stored::decode_state).transpose()?;
        let before = out.last().map(|e| e.state).or(seed.copied());
        let Some(state) = stored_state.or(before) else {
            return Err(FleetStateError::Input(format!(
                "ledger entry {} has no state and no checkpoint before it",
                r.source
            )));
        };
        let mut e = Entry {
            at_ms: r.at_ms,
            source: source_of_row(r)?,
            hours: r.hours,
            outcome: Outcome {
                nis: r.nis,
                suspect: r.suspect,
                step_change: r.step_change,
            },
            state,
            smoothed: stored::decode_biases(&r.smoothed)?,
        };
        if stored_state.is_none() {
            // `state` is the entry before's: advance it by this entry's input.
            e.state = ledger::step(model, &e.state, &e).0;
        }
        out.push(e);
    }
    Ok(out)
}

/// The filtered biases and σ of a stored row, without replaying: stored on every row since
/// migration 0008, read from the state on rows written before (which all have one).
pub fn filtered_of_row(r: &LedgerRow) -> Result<Smoothed, FleetStateError> {
    match (&r.filtered, &r.state) {
        (Some(bytes), _) => Ok(stored::decode_biases(bytes)?),
        (None, Some(state)) => Ok(ledger::filtered_biases(&stored::decode_state(state)?)),
        (None, None) => Err(FleetStateError::Input(format!(
            "ledger entry {} has neither filtered values nor a state",
            r.source
        ))),
    }
}

/// The pure domain's entry as a ledger row; its whole state only when it is a checkpoint.
pub fn row_of_entry(e: &Entry, checkpoint: bool) -> LedgerRow {
    let (flight_id, reset_id, duration_h, meter_h, core_suspect, input) = match &e.source {
        Source::Flight {
            id,
            duration_h,
            meter_h,
            z,
            cov,
            core_suspect,
        } => (
            Some(id.clone()),
            None,
            *duration_h,
            *meter_h,
            *core_suspect,
            Input::Flight {
                hours: e.hours,
                z: *z,
                cov: *cov,
            },
        ),
        Source::Reset { id } => (
            None,
            Some(*id),
            0.0,
            None,
            false,
            Input::Reset { hours: e.hours },
        ),
    };
    LedgerRow {
        at_ms: e.at_ms,
        source: e.source.key(),
        flight_id,
        reset_id,
        hours: e.hours,
        duration_h,
        meter_h,
        core_suspect,
        input: stored::encode_input(&input),
        nis: e.outcome.nis,
        suspect: e.outcome.suspect,
        step_change: e.outcome.step_change,
        state: checkpoint.then(|| stored::encode_state(&e.state)),
        filtered: Some(stored::encode_biases(&ledger::filtered_biases(&e.state))),
        smoothed: stored::encode_biases(&e.smoothed),
    }
}

/// Ledger rows of `entries`, which follow `since_checkpoint` entries stored without a state
/// after the last checkpoint (`None`: they start the ledger): every
/// [`ledger::CHECKPOINT_EVERY`]-th is stored as a checkpoint, the first of a ledger too.
pub fn rows_of_entries(entries: &[Entry], since_checkpoint: Option<usize>) -> Vec<LedgerRow> {
    let mut since = since_checkpoint.unwrap_or(ledger::CHECKPOINT_EVERY - 1);
    entries
        .iter()
        .map(|e| {
            since += 1;
            let checkpoint = ledger::is_checkpoint(since);
            if checkpoint {
                since = 0;
            }
            row_of_entry(e, checkpoint)
        })
        .collect()
}
