-- Leased claims (issue 15, docs/scale-out.md §1): a worker holds a claimed flight under a
-- token until an expiry read off the database's clock, and renews it while it works. A claim
-- whose lease expired (its worker died or stalled) goes back to the queue — not an attempt —
-- and a flight that lost its worker three times is `failed`. Every final write of a worker
-- names its token, so a worker that lost its lease can never store a second estimate.
ALTER TABLE flights ADD COLUMN lease_token TEXT;
-- `%Y-%m-%dT%H:%M:%fZ` of the database clock (compared only with itself).
ALTER TABLE flights ADD COLUMN lease_expires_at TEXT;
ALTER TABLE flights ADD COLUMN lost_leases INTEGER NOT NULL DEFAULT 0;
