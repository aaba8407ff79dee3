-- The fleet page as a worklist (issue 16): each unit's calibration due state (policy:
-- `--due-after-hours` / `--due-after-days` since the last publish, `fleet::due`), and the facts
-- it is derived from, so that the clock's transitions (due soon, overdue) are found without
-- reading a history; the last flight's verdict and the unit's suspect flights. Filled by the
-- start-up rewrite of every summary.

ALTER TABLE unit_summary ADD COLUMN due_state TEXT NOT NULL DEFAULT 'no_set';
-- The smallest fraction of a due interval left (negative: overdue; 1e300 without a set).
ALTER TABLE unit_summary ADD COLUMN sort_due REAL NOT NULL DEFAULT 1e300;
ALTER TABLE unit_summary ADD COLUMN due_at TEXT;
-- Operating hours at the published set's publish and at the last flight.
ALTER TABLE unit_summary ADD COLUMN published_hours REAL;
ALTER TABLE unit_summary ADD COLUMN last_flight_hours REAL;
-- `accepted` / `suspect` (NULL before the first flight).
ALTER TABLE unit_summary ADD COLUMN last_verdict TEXT;
ALTER TABLE unit_summary ADD COLUMN flights_suspect INTEGER NOT NULL DEFAULT 0;
CREATE INDEX unit_summary_by_due ON unit_summary(sort_due, serial);
