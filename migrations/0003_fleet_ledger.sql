-- recal calibration database, version 3: the fleet state, stored (issue 11; docs/fleet-state.md).
-- Each done flight and each reset is one entry of its unit's ledger, with the filter state
-- after it; reads answer from these rows and never replay a history.

-- A unit's ledger, clustered by unit in time order: a unit's history is one range scan.
-- `source` is `f:<flight id>` or `r:<reset id>`; the blobs are `fleet::stored`'s versioned form.
CREATE TABLE fleet_ledger (
    unit_id       INTEGER NOT NULL REFERENCES units(id),
    at_ms         INTEGER NOT NULL,
    source        TEXT NOT NULL,
    flight_id     TEXT REFERENCES flights(id),
    reset_id      INTEGER REFERENCES reset_events(id),
    hours         REAL NOT NULL,
    duration_h    REAL NOT NULL,
    meter_h       REAL,
    core_suspect  INTEGER NOT NULL CHECK (core_suspect IN (0, 1)),
    -- The filter input: the estimate and its covariance (flights), or the reset.
    input         BLOB NOT NULL,
    nis           REAL,
    suspect       INTEGER NOT NULL CHECK (suspect IN (0, 1)),
    step_change   INTEGER NOT NULL CHECK (step_change IN (0, 1)),
    -- The unit's whole filter state after this entry (every entry is a checkpoint).
    state         BLOB NOT NULL,
    -- Smoothed biases and their σ.
    smoothed      BLOB NOT NULL,
    PRIMARY KEY (unit_id, at_ms, source),
    CHECK ((flight_id IS NULL) <> (reset_id IS NULL))
) WITHOUT ROWID;

-- The latest fleet state of a unit, with the watermark that says whether it is current
-- (`flights_done`, `resets` against the stored flights and events) and the revision that
-- makes every write a compare-and-swap.
CREATE TABLE unit_fleet (
    unit_id                   INTEGER PRIMARY KEY REFERENCES units(id),
    revision                  INTEGER NOT NULL,
    flights_done              INTEGER NOT NULL,
    resets                    INTEGER NOT NULL,
    entries                   INTEGER NOT NULL,
    state                     BLOB NOT NULL,
    -- The newest entry: a flight's outcome, or a reset (which closes the flight alerts).
    last_entry_is_reset       INTEGER NOT NULL CHECK (last_entry_is_reset IN (0, 1)),
    last_suspect              INTEGER NOT NULL CHECK (last_suspect IN (0, 1)),
    last_core_suspect         INTEGER NOT NULL CHECK (last_core_suspect IN (0, 1)),
    last_step_change          INTEGER NOT NULL CHECK (last_step_change IN (0, 1)),
    last_nis                  REAL,
    -- The newest flight on the ledger.
    last_flight_id            TEXT REFERENCES flights(id),
    last_flight_at            TEXT,
    last_flight_hours         REAL,
    last_flight_version       INTEGER,
    last_flight_has_meter     INTEGER NOT NULL CHECK (last_flight_has_meter IN (0, 1)),
    utilisation_h_per_day     REAL,
    updated_at                TEXT NOT NULL
);
