-- recal calibration database, version 8: storage per flight for 10 M flights (issue 11 item 7;
-- docs/fleet-state.md). Nothing a reader needs is lost; what goes is duplication.

-- The estimate: its stored form holds every quantity (migration 0006); the plain columns
-- copied from it were written and never read.
CREATE TABLE estimates_v8 (
    id          INTEGER PRIMARY KEY,
    flight_id   TEXT NOT NULL UNIQUE REFERENCES flights(id),
    verdict     TEXT NOT NULL CHECK (verdict IN ('accepted', 'suspect')),
    -- The full estimate as stored: first byte its form (0 = legacy JSON, 1 = compact).
    form        BLOB NOT NULL CHECK (length(form) > 0),
    created_at  TEXT NOT NULL
);
INSERT INTO estimates_v8 SELECT id, flight_id, verdict, form, created_at FROM estimates;
DROP TABLE estimates;
ALTER TABLE estimates_v8 RENAME TO estimates;
CREATE INDEX estimates_in_legacy_form ON estimates(id) WHERE substr(form, 1, 1) = X'00';

-- Flights by status: counted per unit and status by triggers, so that neither the start-up
-- fleet-state check nor `/metrics` counts the flights table (O(units), not O(flights)); the
-- queue is a partial index over the few flights waiting or in work.
CREATE TABLE flight_counts (
    status   TEXT NOT NULL,
    unit_id  INTEGER NOT NULL REFERENCES units(id),
    n        INTEGER NOT NULL,
    PRIMARY KEY (status, unit_id)
) WITHOUT ROWID;
INSERT INTO flight_counts (status, unit_id, n)
SELECT status, unit_id, COUNT(*) FROM flights GROUP BY status, unit_id;

CREATE TRIGGER flight_counts_on_insert AFTER INSERT ON flights BEGIN
    INSERT INTO flight_counts (status, unit_id, n) VALUES (NEW.status, NEW.unit_id, 1)
    ON CONFLICT (status, unit_id) DO UPDATE SET n = n + 1;
END;
CREATE TRIGGER flight_counts_on_update AFTER UPDATE OF status, unit_id ON flights
WHEN OLD.status IS NOT NEW.status OR OLD.unit_id IS NOT NEW.unit_id BEGIN
    UPDATE flight_counts SET n = n - 1 WHERE status = OLD.status AND unit_id = OLD.unit_id;
    INSERT INTO flight_counts (status, unit_id, n) VALUES (NEW.status, NEW.unit_id, 1)
    ON CONFLICT (status, unit_id) DO UPDATE SET n = n + 1;
END;
CREATE TRIGGER flight_counts_on_delete AFTER DELETE ON flights BEGIN
    UPDATE flight_counts SET n = n - 1 WHERE status = OLD.status AND unit_id = OLD.unit_id;
END;

DROP INDEX flights_by_status;
DROP INDEX flights_by_unit_status;
-- A prefix of the unique (unit_id, started_at, samples_sha256) index, which serves it.
DROP INDEX flights_by_unit;
CREATE INDEX flights_pending ON flights(status, received_at, id)
WHERE status = 'queued' OR status = 'processing';

-- The ledger keeps the whole filter state only every few entries (a checkpoint; the states
-- between are replayed from it by the same step, bit for bit) and, on every entry, the
-- filtered biases and σ that the trend shows. Rows written before this version are all
-- checkpoints and have no `filtered` (it is read from their state).
CREATE TABLE fleet_ledger_v8 (
    unit_id       INTEGER NOT NULL REFERENCES units(id),
    at_ms         INTEGER NOT NULL,
    source        TEXT NOT NULL,
    flight_id     TEXT REFERENCES flights(id),
    reset_id      INTEGER REFERENCES reset_events(id),
    hours         REAL NOT NULL,
    duration_h    REAL NOT NULL,
    meter_h       REAL,
    core_suspect  INTEGER NOT NULL CHECK (core_suspect IN (0, 1)),
    input         BLOB NOT NULL,
    nis           REAL,
    suspect       INTEGER NOT NULL CHECK (suspect IN (0, 1)),
    step_change   INTEGER NOT NULL CHECK (step_change IN (0, 1)),
    -- The unit's whole filter state after this entry, on checkpoints only.
    state         BLOB,
    -- Filtered biases and their σ after this entry.
    filtered      BLOB,
    -- Smoothed biases and their σ.
    smoothed      BLOB NOT NULL,
    PRIMARY KEY (unit_id, at_ms, source),
    CHECK ((flight_id IS NULL) <> (reset_id IS NULL)),
    CHECK (state IS NOT NULL OR filtered IS NOT NULL)
) WITHOUT ROWID;
INSERT INTO fleet_ledger_v8
SELECT unit_id, at_ms, source, flight_id, reset_id, hours, duration_h, meter_h, core_suspect,
       input, nis, suspect, step_change, state, NULL, smoothed
FROM fleet_ledger;
DROP TABLE fleet_ledger;
ALTER TABLE fleet_ledger_v8 RENAME TO fleet_ledger;
