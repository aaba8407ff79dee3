-- recal calibration database, version 7: what the fleet summary needs at 10 000 units
-- (`recal bench-scale`). The fleet distributions read every unit's figures from an index
-- alone (≈ 130 B a unit, not the whole summary row); the silent-unit list by serial checks
-- the last flight without visiting rows.
CREATE INDEX unit_summary_figures ON unit_summary(
    part_number, sensor_class, serial,
    abs_bias_0, abs_bias_1, abs_bias_2, abs_bias_3, abs_bias_4,
    drift_0, drift_1, drift_2, drift_3, drift_4
);
CREATE INDEX unit_summary_by_serial_last_flight ON unit_summary(serial, last_flight_at_ms);

-- Bumped by every summary write (in its transaction): a read derived from all summaries (the
-- fleet distributions) is recomputed only when this changed.
CREATE TABLE summary_generation (
    id  INTEGER PRIMARY KEY CHECK (id = 1),
    n   INTEGER NOT NULL
);
INSERT INTO summary_generation (id, n) VALUES (1, 0);
