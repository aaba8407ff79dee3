-- recal calibration database, version 4: each estimated flight's decimated ground track,
-- computed once by the worker (issue 11): the flight page never navigates or reads a log.
-- `points`: version byte 1, then (lat, lon) pairs in degrees as little-endian f32.
CREATE TABLE flight_tracks (
    flight_id  TEXT PRIMARY KEY NOT NULL REFERENCES flights(id),
    points     BLOB NOT NULL
) WITHOUT ROWID;

-- The start-up fleet-state check counts each unit's done flights: from this index alone, not
-- from a million table rows (19 s at 1 M flights without it).
CREATE INDEX flights_by_unit_status ON flights(unit_id, status);
