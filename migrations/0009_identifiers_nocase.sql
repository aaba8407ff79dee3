-- Serials and registrations are unique regardless of case (SN-1 and sn-1 are one unit to a
-- mechanic). The registration statements check this index inside their INSERT; a plain
-- index, not a unique one, so that a database that already holds such a pair still starts.
CREATE INDEX units_serial_nocase ON units (serial COLLATE NOCASE);
CREATE INDEX aircraft_registration_nocase ON aircraft (registration COLLATE NOCASE);
