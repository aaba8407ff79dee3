-- recal calibration database, version 6: the stored estimate gets its own versioned form
-- (issue 11 item 5; `store::estimate_form`) instead of the API's JSON text, so that changing
-- the API never makes a stored row unreadable. Existing rows keep their JSON as form 0 (a
-- zero byte, then the text); start-up rewrites them to the current compact form in batches,
-- resumably, and the partial index finds the ones left in O(their number).
CREATE TABLE estimates_v6 (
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
    -- The full estimate as stored: first byte its form (0 = legacy JSON, 1 = compact).
    form                        BLOB NOT NULL CHECK (length(form) > 0),
    created_at                  TEXT NOT NULL
);
INSERT INTO estimates_v6
SELECT id, flight_id, variant, gyro_x_rad_s, gyro_y_rad_s, gyro_z_rad_s, accel_x_m_s2, accel_z_m_s2,
       final_position_error_north_m, final_position_error_east_m, corrected_final_lat_deg,
       corrected_final_lon_deg, condition_number, iterations, initial_rest_s, final_rest_s, verdict,
       CAST(X'00' || CAST(estimate_json AS BLOB) AS BLOB), created_at
FROM estimates;
DROP TABLE estimates;
ALTER TABLE estimates_v6 RENAME TO estimates;
CREATE INDEX estimates_in_legacy_form ON estimates(id) WHERE substr(form, 1, 1) = X'00';
