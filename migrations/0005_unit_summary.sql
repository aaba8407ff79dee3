-- recal calibration database, version 5: the stored per-unit fleet summary (issue 11 item 3;
-- docs/fleet-state.md). The fleet page, fleet alerts and fleet trends read these rows — one
-- per unit, or one per active alert — and never a history; every list pages by keyset.

-- One unit as the fleet views show it, rewritten whenever one of its inputs changes (flight,
-- reset, publish, approval, revoke, installation). Sort and filter columns are plain columns.
CREATE TABLE unit_summary (
    unit_id                INTEGER PRIMARY KEY REFERENCES units(id),
    serial                 TEXT NOT NULL UNIQUE,
    part_number            TEXT NOT NULL,
    sensor_class           TEXT NOT NULL,
    aircraft_registration  TEXT,
    position               INTEGER,
    -- The newest flight on the ledger (`last_flight_at_ms` drives the silent-unit alert at read).
    last_flight_id         TEXT,
    last_flight_at         TEXT,
    -- 0 before the first flight.
    last_flight_at_ms      INTEGER NOT NULL,
    -- Bit i set: the alert kind `fleet::alerts::AlertKind::ALL[i]` holds (silent excepted).
    alert_mask             INTEGER NOT NULL,
    -- Sort keys: max |b| / limit over the five sensors (−1 before the first fused flight);
    -- operating hours to the earliest forecast limit crossing (1e300 when none is forecast).
    sort_worst             REAL NOT NULL,
    sort_forecast_h        REAL NOT NULL,
    forecast_date          TEXT,
    published_version      INTEGER,
    published_at           TEXT,
    pending_approvals      INTEGER NOT NULL,
    -- |b| and ḃ per 1000 h of each sensor (gyro x, y, z, accel x, y), for the fleet
    -- distributions' one aggregate read; NULL when not known.
    abs_bias_0 REAL, abs_bias_1 REAL, abs_bias_2 REAL, abs_bias_3 REAL, abs_bias_4 REAL,
    drift_0 REAL, drift_1 REAL, drift_2 REAL, drift_3 REAL, drift_4 REAL,
    -- The sensors' current values, σ and forecasts as the fleet page shows them (JSON).
    sensors_json           TEXT NOT NULL,
    fleet_revision         INTEGER NOT NULL,
    updated_at             TEXT NOT NULL
);
CREATE INDEX unit_summary_by_aircraft ON unit_summary(aircraft_registration, serial);
CREATE INDEX unit_summary_by_part ON unit_summary(part_number, serial);
CREATE INDEX unit_summary_by_worst ON unit_summary(sort_worst, serial);
CREATE INDEX unit_summary_by_forecast ON unit_summary(sort_forecast_h, serial);
CREATE INDEX unit_summary_by_last_flight ON unit_summary(last_flight_at_ms, serial);

-- Each active stored alert of a unit, with since when it holds (the flight at which it first
-- fired and has held at every flight since). Silent units come from `unit_summary` at read.
CREATE TABLE unit_alerts (
    serial                 TEXT NOT NULL,
    kind                   TEXT NOT NULL,
    sensor                 TEXT NOT NULL,
    unit_id                INTEGER NOT NULL REFERENCES units(id),
    part_number            TEXT NOT NULL,
    sensor_class           TEXT NOT NULL,
    aircraft_registration  TEXT,
    reason                 TEXT NOT NULL,
    since                  TEXT NOT NULL,
    since_ms               INTEGER NOT NULL,
    PRIMARY KEY (serial, kind, sensor)
) WITHOUT ROWID;
CREATE INDEX unit_alerts_by_kind ON unit_alerts(kind, serial, sensor);
CREATE INDEX unit_alerts_by_since ON unit_alerts(since_ms, serial, kind, sensor);

-- The key list pages by creation.
CREATE INDEX api_keys_by_created ON api_keys(created_at, id);
