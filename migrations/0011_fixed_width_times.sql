-- Every stored time in one fixed-width form, RFC 3339 in UTC with three fraction digits
-- (`2026-03-01T06:00:00.000Z`), the form `store::Timestamp` writes from now on: so that times
-- sort as text in time order (`ORDER BY started_at`, the page cursors, the session sweep).
-- Before, the shortest RFC 3339 form was stored ("…:00Z", "…:00.5Z", which do not sort as
-- text), and a flight's take-off time kept the offset its log was written with.
-- A value SQLite cannot read as a time is left as it is (strftime gives NULL).
-- The audit trail is append-only and keeps its times as written; it is ordered by id.

UPDATE aircraft SET created_at = strftime('%Y-%m-%dT%H:%M:%fZ', created_at) WHERE strftime('%Y-%m-%dT%H:%M:%fZ', created_at) IS NOT NULL AND created_at IS NOT strftime('%Y-%m-%dT%H:%M:%fZ', created_at);
UPDATE units SET created_at = strftime('%Y-%m-%dT%H:%M:%fZ', created_at) WHERE strftime('%Y-%m-%dT%H:%M:%fZ', created_at) IS NOT NULL AND created_at IS NOT strftime('%Y-%m-%dT%H:%M:%fZ', created_at);
UPDATE installations SET installed_at = strftime('%Y-%m-%dT%H:%M:%fZ', installed_at) WHERE strftime('%Y-%m-%dT%H:%M:%fZ', installed_at) IS NOT NULL AND installed_at IS NOT strftime('%Y-%m-%dT%H:%M:%fZ', installed_at);
UPDATE installations SET removed_at = strftime('%Y-%m-%dT%H:%M:%fZ', removed_at) WHERE strftime('%Y-%m-%dT%H:%M:%fZ', removed_at) IS NOT NULL AND removed_at IS NOT strftime('%Y-%m-%dT%H:%M:%fZ', removed_at);
UPDATE flights SET started_at = strftime('%Y-%m-%dT%H:%M:%fZ', started_at) WHERE strftime('%Y-%m-%dT%H:%M:%fZ', started_at) IS NOT NULL AND started_at IS NOT strftime('%Y-%m-%dT%H:%M:%fZ', started_at);
UPDATE flights SET received_at = strftime('%Y-%m-%dT%H:%M:%fZ', received_at) WHERE strftime('%Y-%m-%dT%H:%M:%fZ', received_at) IS NOT NULL AND received_at IS NOT strftime('%Y-%m-%dT%H:%M:%fZ', received_at);
UPDATE flights SET updated_at = strftime('%Y-%m-%dT%H:%M:%fZ', updated_at) WHERE strftime('%Y-%m-%dT%H:%M:%fZ', updated_at) IS NOT NULL AND updated_at IS NOT strftime('%Y-%m-%dT%H:%M:%fZ', updated_at);
UPDATE estimates SET created_at = strftime('%Y-%m-%dT%H:%M:%fZ', created_at) WHERE strftime('%Y-%m-%dT%H:%M:%fZ', created_at) IS NOT NULL AND created_at IS NOT strftime('%Y-%m-%dT%H:%M:%fZ', created_at);
UPDATE compensation_sets SET proposed_at = strftime('%Y-%m-%dT%H:%M:%fZ', proposed_at) WHERE strftime('%Y-%m-%dT%H:%M:%fZ', proposed_at) IS NOT NULL AND proposed_at IS NOT strftime('%Y-%m-%dT%H:%M:%fZ', proposed_at);
UPDATE compensation_sets SET published_at = strftime('%Y-%m-%dT%H:%M:%fZ', published_at) WHERE strftime('%Y-%m-%dT%H:%M:%fZ', published_at) IS NOT NULL AND published_at IS NOT strftime('%Y-%m-%dT%H:%M:%fZ', published_at);
UPDATE compensation_sets SET approval_requested_at = strftime('%Y-%m-%dT%H:%M:%fZ', approval_requested_at) WHERE strftime('%Y-%m-%dT%H:%M:%fZ', approval_requested_at) IS NOT NULL AND approval_requested_at IS NOT strftime('%Y-%m-%dT%H:%M:%fZ', approval_requested_at);
UPDATE reset_events SET occurred_at = strftime('%Y-%m-%dT%H:%M:%fZ', occurred_at) WHERE strftime('%Y-%m-%dT%H:%M:%fZ', occurred_at) IS NOT NULL AND occurred_at IS NOT strftime('%Y-%m-%dT%H:%M:%fZ', occurred_at);
UPDATE reset_events SET created_at = strftime('%Y-%m-%dT%H:%M:%fZ', created_at) WHERE strftime('%Y-%m-%dT%H:%M:%fZ', created_at) IS NOT NULL AND created_at IS NOT strftime('%Y-%m-%dT%H:%M:%fZ', created_at);
UPDATE api_keys SET created_at = strftime('%Y-%m-%dT%H:%M:%fZ', created_at) WHERE strftime('%Y-%m-%dT%H:%M:%fZ', created_at) IS NOT NULL AND created_at IS NOT strftime('%Y-%m-%dT%H:%M:%fZ', created_at);
UPDATE api_keys SET revoked_at = strftime('%Y-%m-%dT%H:%M:%fZ', revoked_at) WHERE strftime('%Y-%m-%dT%H:%M:%fZ', revoked_at) IS NOT NULL AND revoked_at IS NOT strftime('%Y-%m-%dT%H:%M:%fZ', revoked_at);
UPDATE sessions SET created_at = strftime('%Y-%m-%dT%H:%M:%fZ', created_at) WHERE strftime('%Y-%m-%dT%H:%M:%fZ', created_at) IS NOT NULL AND created_at IS NOT strftime('%Y-%m-%dT%H:%M:%fZ', created_at);
UPDATE sessions SET expires_at = strftime('%Y-%m-%dT%H:%M:%fZ', expires_at) WHERE strftime('%Y-%m-%dT%H:%M:%fZ', expires_at) IS NOT NULL AND expires_at IS NOT strftime('%Y-%m-%dT%H:%M:%fZ', expires_at);
UPDATE unit_fleet SET last_flight_at = strftime('%Y-%m-%dT%H:%M:%fZ', last_flight_at) WHERE strftime('%Y-%m-%dT%H:%M:%fZ', last_flight_at) IS NOT NULL AND last_flight_at IS NOT strftime('%Y-%m-%dT%H:%M:%fZ', last_flight_at);
UPDATE unit_fleet SET updated_at = strftime('%Y-%m-%dT%H:%M:%fZ', updated_at) WHERE strftime('%Y-%m-%dT%H:%M:%fZ', updated_at) IS NOT NULL AND updated_at IS NOT strftime('%Y-%m-%dT%H:%M:%fZ', updated_at);
UPDATE unit_summary SET last_flight_at = strftime('%Y-%m-%dT%H:%M:%fZ', last_flight_at) WHERE strftime('%Y-%m-%dT%H:%M:%fZ', last_flight_at) IS NOT NULL AND last_flight_at IS NOT strftime('%Y-%m-%dT%H:%M:%fZ', last_flight_at);
UPDATE unit_summary SET published_at = strftime('%Y-%m-%dT%H:%M:%fZ', published_at) WHERE strftime('%Y-%m-%dT%H:%M:%fZ', published_at) IS NOT NULL AND published_at IS NOT strftime('%Y-%m-%dT%H:%M:%fZ', published_at);
UPDATE unit_summary SET updated_at = strftime('%Y-%m-%dT%H:%M:%fZ', updated_at) WHERE strftime('%Y-%m-%dT%H:%M:%fZ', updated_at) IS NOT NULL AND updated_at IS NOT strftime('%Y-%m-%dT%H:%M:%fZ', updated_at);
UPDATE unit_alerts SET since = strftime('%Y-%m-%dT%H:%M:%fZ', since) WHERE strftime('%Y-%m-%dT%H:%M:%fZ', since) IS NOT NULL AND since IS NOT strftime('%Y-%m-%dT%H:%M:%fZ', since);
