-- Proposals have a life cycle, and publishes an as-found record (issue 16): `superseded` used to mean "formerly published"; that
-- state is `retired` now, and `superseded` means a proposal that was never published and can
-- no longer be: a newer version was published (versions only grow), or — for a fused proposal
-- nobody asked to publish — a newer fused proposal replaced it. `superseded_by` names the
-- version that did, so a refusal can say which. SQLite cannot change a CHECK constraint in
-- place: the table is rebuilt (nothing references it; its one index is its UNIQUE key).

CREATE TABLE compensation_sets_new (
    id                INTEGER PRIMARY KEY,
    unit_id           INTEGER NOT NULL REFERENCES units(id),
    version           INTEGER NOT NULL CHECK (version >= 1),
    status            TEXT NOT NULL CHECK (status IN ('proposed', 'published', 'retired', 'superseded', 'revoked')),
    gyro_x_deg_h      REAL NOT NULL,
    gyro_y_deg_h      REAL NOT NULL,
    gyro_z_deg_h      REAL NOT NULL,
    accel_x_ug        REAL NOT NULL,
    accel_y_ug        REAL NOT NULL,
    accel_z_ug        REAL NOT NULL,
    source            TEXT NOT NULL,
    method            TEXT NOT NULL,
    source_flight_id  TEXT REFERENCES flights(id),
    content_sha256    TEXT NOT NULL,
    proposed_by       TEXT NOT NULL,
    proposed_at       TEXT NOT NULL,
    published_by      TEXT,
    published_at      TEXT,
    work_order        TEXT,
    note              TEXT,
    approval_requested_by TEXT,
    approval_requested_at TEXT,
    approval_work_order   TEXT,
    approved_by       TEXT,
    gates_json        TEXT,
    approval_requested_by_id TEXT,
    approved_by_id    TEXT,
    -- For a superseded proposal: the version that replaced it.
    superseded_by     INTEGER,
    -- For a published set: what the unit was found at when it was published (the fleet
    -- filter's fused state and the last flight's estimate, with σ; JSON `AsFoundJson`).
    as_found_json     TEXT,
    UNIQUE (unit_id, version),
    CHECK ((status = 'superseded') = (superseded_by IS NOT NULL)),
    CHECK (status IN ('proposed', 'superseded') OR published_at IS NOT NULL)
);

INSERT INTO compensation_sets_new (id, unit_id, version, status, gyro_x_deg_h, gyro_y_deg_h, gyro_z_deg_h,
    accel_x_ug, accel_y_ug, accel_z_ug, source, method, source_flight_id, content_sha256, proposed_by, proposed_at,
    published_by, published_at, work_order, note, approval_requested_by, approval_requested_at, approval_work_order,
    approved_by, gates_json, approval_requested_by_id, approved_by_id, superseded_by, as_found_json)
SELECT id, unit_id, version, CASE status WHEN 'superseded' THEN 'retired' ELSE status END,
    gyro_x_deg_h, gyro_y_deg_h, gyro_z_deg_h, accel_x_ug, accel_y_ug, accel_z_ug, source, method, source_flight_id,
    content_sha256, proposed_by, proposed_at, published_by, published_at, work_order, note, approval_requested_by,
    approval_requested_at, approval_work_order, approved_by, gates_json, approval_requested_by_id, approved_by_id, NULL, NULL
FROM compensation_sets;

DROP TABLE compensation_sets;
ALTER TABLE compensation_sets_new RENAME TO compensation_sets;

-- The proposals history left behind. First those older than a published version: superseded
-- by the first version published after them.
UPDATE compensation_sets AS p
SET status = 'superseded',
    superseded_by = (SELECT MIN(q.version) FROM compensation_sets q
                     WHERE q.unit_id = p.unit_id AND q.version > p.version AND q.published_at IS NOT NULL)
WHERE p.status = 'proposed'
  AND EXISTS (SELECT 1 FROM compensation_sets q
              WHERE q.unit_id = p.unit_id AND q.version > p.version AND q.published_at IS NOT NULL);

-- Then fused proposals nobody asked to publish, replaced by a newer fused proposal.
UPDATE compensation_sets AS p
SET status = 'superseded',
    superseded_by = (SELECT MIN(q.version) FROM compensation_sets q
                     WHERE q.unit_id = p.unit_id AND q.version > p.version AND q.source = 'fused')
WHERE p.status = 'proposed' AND p.source = 'fused' AND p.approval_requested_at IS NULL
  AND EXISTS (SELECT 1 FROM compensation_sets q
              WHERE q.unit_id = p.unit_id AND q.version > p.version AND q.source = 'fused');

-- A unit's versions without its superseded proposals (the unit page): the fleet filter
-- proposes after every flight, so most versions of a long-lived unit end superseded.
CREATE INDEX compensation_sets_not_superseded ON compensation_sets(unit_id, version) WHERE status <> 'superseded';
