-- Four-eyes compares people by identity, not by free-text name (issue 13 item 4): the key id
-- of whoever asked for a publish above the bound ("key:<id>"), or with access control off the
-- operator named by X-Recal-Operator ("operator:<name>"). Requests recorded before this
-- column existed have NULL here; their approval still compares names, as it did then.
ALTER TABLE compensation_sets ADD COLUMN approval_requested_by_id TEXT;
-- Who approved, the same way (the audit trail names the approver; this binds it to a key).
ALTER TABLE compensation_sets ADD COLUMN approved_by_id TEXT;
