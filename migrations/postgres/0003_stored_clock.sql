-- The database clock as a stored time (`Timestamp::stored`'s fixed-width UTC form), `secs`
-- seconds on: the lease times and the change feed's, which every process must read from one
-- clock (docs/scale-out.md §1). One definition for every statement that writes or compares
-- them, and for the change feed's default. No SQLite counterpart: its statements use
-- `strftime` on its own clock.
CREATE FUNCTION stored_clock(secs bigint) RETURNS text LANGUAGE sql VOLATILE AS $$
    SELECT to_char((clock_timestamp() AT TIME ZONE 'UTC') + make_interval(secs => secs),
                   'YYYY-MM-DD"T"HH24:MI:SS.MS"Z"')
$$;
ALTER TABLE changes ALTER COLUMN at SET DEFAULT stored_clock(0);
