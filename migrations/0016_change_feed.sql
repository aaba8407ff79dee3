-- The change feed (issue 15, docs/scale-out.md §2): every write that another process's caches
-- hold a copy of leaves a row here, in the writing transaction, so that each process can
-- bring its caches up to date by reading what is newer than the last row it saw: a set that
-- became the served one (its unit's power-up set), and a revoked key (its key id). Trimmed by
-- age; a process that finds itself behind the oldest row reloads whole.
CREATE TABLE changes (
    seq      INTEGER PRIMARY KEY AUTOINCREMENT,
    kind     TEXT NOT NULL CHECK (kind IN ('set', 'key')),
    subject  TEXT NOT NULL,
    at       TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
);
CREATE INDEX changes_by_age ON changes(at);

CREATE TRIGGER changes_on_set_published AFTER UPDATE OF status ON compensation_sets
WHEN NEW.status = 'published' AND OLD.status IS NOT 'published' BEGIN
    INSERT INTO changes (kind, subject) SELECT 'set', serial FROM units WHERE id = NEW.unit_id;
END;
CREATE TRIGGER changes_on_set_inserted_published AFTER INSERT ON compensation_sets
WHEN NEW.status = 'published' BEGIN
    INSERT INTO changes (kind, subject) SELECT 'set', serial FROM units WHERE id = NEW.unit_id;
END;
CREATE TRIGGER changes_on_key_revoked AFTER UPDATE OF revoked_at ON api_keys
WHEN NEW.revoked_at IS NOT NULL AND OLD.revoked_at IS NULL BEGIN
    INSERT INTO changes (kind, subject) VALUES ('key', NEW.id);
END;
