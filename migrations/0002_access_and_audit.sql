-- recal calibration database, version 2: access control, sessions, the audit trail and the
-- compensation policy (service.md "Access", "Publishing"; fleet.md "Compensation policy").

-- API keys: only the SHA-256 of a token is stored; the token is shown once, at creation.
CREATE TABLE api_keys (
    id            TEXT PRIMARY KEY NOT NULL,
    token_sha256  TEXT NOT NULL UNIQUE,
    -- The token's first characters, to recognise it in a list ("recal_3f9a…").
    token_prefix  TEXT NOT NULL,
    role          TEXT NOT NULL CHECK (role IN ('admin', 'maintenance', 'viewer', 'unit')),
    -- A `unit` key is bound to one serial; no other role is.
    unit_serial   TEXT,
    -- The person (or unit) the key belongs to: the "who" of the audit trail.
    name          TEXT NOT NULL,
    created_by    TEXT NOT NULL,
    created_at    TEXT NOT NULL,
    revoked_at    TEXT,
    revoked_by    TEXT,
    CHECK ((role = 'unit') = (unit_serial IS NOT NULL))
);

-- Dashboard sessions: the cookie carries a random token, stored here as its SHA-256.
CREATE TABLE sessions (
    token_sha256  TEXT PRIMARY KEY NOT NULL,
    key_id        TEXT NOT NULL REFERENCES api_keys(id),
    csrf_token    TEXT NOT NULL,
    created_at    TEXT NOT NULL,
    expires_at    TEXT NOT NULL
);

-- The audit trail: every proposal, publish request, approval, publish, revoke, reset and key
-- change, written in the same transaction as the change it records. Append-only.
CREATE TABLE audit_events (
    id           INTEGER PRIMARY KEY,
    at           TEXT NOT NULL,
    actor        TEXT NOT NULL,
    action       TEXT NOT NULL,
    unit_serial  TEXT,
    version      INTEGER,
    work_order   TEXT,
    reason       TEXT
);
CREATE INDEX audit_events_by_unit ON audit_events(unit_serial, id);
CREATE TRIGGER audit_events_are_not_updated BEFORE UPDATE ON audit_events
BEGIN
    SELECT RAISE(ABORT, 'the audit trail is append-only');
END;
CREATE TRIGGER audit_events_are_not_deleted BEFORE DELETE ON audit_events
BEGIN
    SELECT RAISE(ABORT, 'the audit trail is append-only');
END;

-- Second-person approval: a publish whose change exceeds the bound is requested here and
-- published only when a different person approves it.
ALTER TABLE compensation_sets ADD COLUMN approval_requested_by TEXT;
ALTER TABLE compensation_sets ADD COLUMN approval_requested_at TEXT;
ALTER TABLE compensation_sets ADD COLUMN approval_work_order TEXT;
ALTER TABLE compensation_sets ADD COLUMN approved_by TEXT;
-- The automatic-publishing gates evaluated on a fused proposal (JSON list), if any.
ALTER TABLE compensation_sets ADD COLUMN gates_json TEXT;
