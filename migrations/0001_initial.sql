-- recal calibration database, version 1 (service.md "Domain").
-- Times are RFC 3339 UTC text; physical values carry their unit in the column name.

CREATE TABLE aircraft (
    id            INTEGER PRIMARY KEY,
    registration  TEXT NOT NULL UNIQUE,
    aircraft_type TEXT NOT NULL,
    created_at    TEXT NOT NULL
);

CREATE TABLE units (
    id                INTEGER PRIMARY KEY,
    serial            TEXT NOT NULL UNIQUE,
    part_number       TEXT NOT NULL,
    sensor_class      TEXT NOT NULL CHECK (sensor_class IN ('navigation', 'intermediate')),
    limit_gyro_deg_h  REAL NOT NULL CHECK (limit_gyro_deg_h > 0),
    limit_accel_ug    REAL NOT NULL CHECK (limit_accel_ug > 0),
    created_at        TEXT NOT NULL
);

-- Installation history: a unit is on at most one aircraft at a time, a position holds one unit.
CREATE TABLE installations (
    id            INTEGER PRIMARY KEY,
    unit_id       INTEGER NOT NULL REFERENCES units(id),
    aircraft_id   INTEGER NOT NULL REFERENCES aircraft(id),
    position      INTEGER NOT NULL CHECK (position BETWEEN 1 AND 3),
    installed_at  TEXT NOT NULL,
    removed_at    TEXT
);
CREATE UNIQUE INDEX installations_one_active_per_unit
    ON installations(unit_id) WHERE removed_at IS NULL;
CREATE UNIQUE INDEX installations_one_active_per_position
    ON installations(aircraft_id, position) WHERE removed_at IS NULL;

-- One uploaded post-flight log. The queue lives here: status queued → processing → done | rejected | failed.
CREATE TABLE flights (
    id                    TEXT PRIMARY KEY NOT NULL,
    unit_id               INTEGER NOT NULL REFERENCES units(id),
    aircraft_registration TEXT,
    started_at            TEXT NOT NULL,
    unit_hour_meter_h     REAL,
    compensation_version  INTEGER,
    -- SHA-256 of the decoded samples; identity = (unit, started_at, samples_sha256).
    samples_sha256        TEXT NOT NULL,
    log_sha256            TEXT NOT NULL,
    log_size_bytes        INTEGER NOT NULL,
    sample_count          INTEGER NOT NULL,
    duration_s            REAL NOT NULL,
    sample_kind           TEXT NOT NULL,
    earth_model           TEXT NOT NULL,
    status                TEXT NOT NULL CHECK (status IN ('queued', 'processing', 'done', 'rejected', 'failed')),
    problem_type          TEXT,
    reason                TEXT,
    attempts              INTEGER NOT NULL DEFAULT 0,
    overlaps_flight_id    TEXT,
    received_at           TEXT NOT NULL,
    updated_at            TEXT NOT NULL,
    UNIQUE (unit_id, started_at, samples_sha256)
);
CREATE INDEX flights_by_status ON flights(status, received_at);
CREATE INDEX flights_by_unit ON flights(unit_id, started_at);

-- The core's result for a flight ("as found"): total errors of the raw outputs.
CREATE TABLE estimates (
    id                          INTEGER PRIMARY KEY,
    flight_id                   TEXT NOT NULL UNIQUE REFERENCES flights(id),
    variant                     TEXT NOT NULL,
    gyro_x_rad_s                REAL NOT NULL,
    gyro_y_rad_s                REAL NOT NULL,
    gyro_z_rad_s                REAL NOT NULL,
    accel_x_m_s2                REAL NOT NULL,
    accel_z_m_s2                REAL NOT NULL,
    final_position_error_north_m REAL NOT NULL,
    final_position_error_east_m  REAL NOT NULL,
    corrected_final_lat_deg     REAL NOT NULL,
    corrected_final_lon_deg     REAL NOT NULL,
    condition_number            REAL NOT NULL,
    iterations                  INTEGER NOT NULL,
    initial_rest_s              REAL NOT NULL,
    final_rest_s                REAL NOT NULL,
    verdict                     TEXT NOT NULL CHECK (verdict IN ('accepted', 'suspect')),
    -- The full estimate as served (EstimateJson), covariance included.
    estimate_json               TEXT NOT NULL,
    created_at                  TEXT NOT NULL
);

-- Compensation sets ("as left"): versioned per unit, append-only; versions only grow.
CREATE TABLE compensation_sets (
    id                INTEGER PRIMARY KEY,
    unit_id           INTEGER NOT NULL REFERENCES units(id),
    version           INTEGER NOT NULL CHECK (version >= 1),
    status            TEXT NOT NULL CHECK (status IN ('proposed', 'published', 'superseded', 'revoked')),
    gyro_x_deg_h      REAL NOT NULL,
    gyro_y_deg_h      REAL NOT NULL,
    gyro_z_deg_h      REAL NOT NULL,
    accel_x_ug        REAL NOT NULL,
    accel_y_ug        REAL NOT NULL,
    accel_z_ug        REAL NOT NULL,
    source            TEXT NOT NULL,
    method            TEXT NOT NULL,
    source_flight_id  TEXT REFERENCES flights(id),
    content_sha256    TEXT NOT NULL,
    proposed_by       TEXT NOT NULL,
    proposed_at       TEXT NOT NULL,
    published_by      TEXT,
    published_at      TEXT,
    work_order        TEXT,
    note              TEXT,
    UNIQUE (unit_id, version)
);

-- Reset events: bench calibration, sensor replaced (fleet.md).
CREATE TABLE reset_events (
    id          INTEGER PRIMARY KEY,
    unit_id     INTEGER NOT NULL REFERENCES units(id),
    kind        TEXT NOT NULL,
    occurred_at TEXT NOT NULL,
    note        TEXT,
    created_by  TEXT NOT NULL,
    created_at  TEXT NOT NULL
);
