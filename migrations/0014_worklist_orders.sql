-- The worklist sorts by any of its columns (issue 16 item 5), each order served by an index:
-- every key below is written exactly as `store::sqlite::fleet` sorts by it (SQLite uses an
-- index on an expression only for that same expression), ascending, the serial last. Counts and
-- biases sort largest first through their negation; an absent value sorts last.

-- Rejected flights per unit, kept here by the database itself from `flight_counts` (a worker
-- rejects a flight without a fleet change, so no summary rewrite follows); a rewrite of the
-- row re-reads it.
ALTER TABLE unit_summary ADD COLUMN flights_rejected INTEGER NOT NULL DEFAULT 0;
UPDATE unit_summary SET flights_rejected = ifnull(
    (SELECT c.n FROM flight_counts c WHERE c.status = 'rejected' AND c.unit_id = unit_summary.unit_id), 0);
CREATE TRIGGER unit_summary_rejected_on_insert AFTER INSERT ON flight_counts
WHEN NEW.status = 'rejected' BEGIN
    UPDATE unit_summary SET flights_rejected = NEW.n WHERE unit_id = NEW.unit_id;
END;
CREATE TRIGGER unit_summary_rejected_on_update AFTER UPDATE OF n ON flight_counts
WHEN NEW.status = 'rejected' BEGIN
    UPDATE unit_summary SET flights_rejected = NEW.n WHERE unit_id = NEW.unit_id;
END;

-- Installed units by aircraft then position, spares last; and by position then aircraft.
CREATE INDEX unit_summary_by_aircraft_position ON unit_summary(
    (aircraft_registration IS NULL), ifnull(aircraft_registration, ''), ifnull(position, 0), serial);
CREATE INDEX unit_summary_by_position ON unit_summary(
    (position IS NULL), ifnull(position, 0), ifnull(aircraft_registration, ''), serial);
CREATE INDEX unit_summary_by_class ON unit_summary(sensor_class, part_number, serial);
-- No published set first, then the oldest publish (times are fixed-width text).
CREATE INDEX unit_summary_by_published ON unit_summary(ifnull(published_at, ''), serial);
CREATE INDEX unit_summary_by_approvals ON unit_summary(-pending_approvals, serial);
CREATE INDEX unit_summary_by_flagged_flights ON unit_summary(-(flights_suspect + flights_rejected), serial);
-- Nearest its limit first: replaces (sort_worst, serial), which could serve the descending
-- order of the worst only with a sort of the ties.
DROP INDEX unit_summary_by_worst;
CREATE INDEX unit_summary_by_worst ON unit_summary(-sort_worst, serial);
CREATE INDEX unit_summary_by_bias_0 ON unit_summary(-ifnull(abs_bias_0, -1), serial);
CREATE INDEX unit_summary_by_bias_1 ON unit_summary(-ifnull(abs_bias_1, -1), serial);
CREATE INDEX unit_summary_by_bias_2 ON unit_summary(-ifnull(abs_bias_2, -1), serial);
CREATE INDEX unit_summary_by_bias_3 ON unit_summary(-ifnull(abs_bias_3, -1), serial);
CREATE INDEX unit_summary_by_bias_4 ON unit_summary(-ifnull(abs_bias_4, -1), serial);
-- Most alert kinds held first (the bits of `alert_mask` counted).
CREATE INDEX unit_summary_by_alert_count ON unit_summary(
    -((alert_mask & 1) + ((alert_mask >> 1) & 1) + ((alert_mask >> 2) & 1) + ((alert_mask >> 3) & 1)
      + ((alert_mask >> 4) & 1) + ((alert_mask >> 5) & 1) + ((alert_mask >> 6) & 1) + ((alert_mask >> 7) & 1)),
    serial);
