-- The summary tables are small (one row per unit, one per active alert) and rewritten by
-- every flight: each rewrite leaves a dead row version in every one of unit_summary's
-- twenty indexes and clears its page's visibility bit, after which the fleet views'
-- index-only counts visit the rows again. Autovacuum's default (20 % of the table dead)
-- lets that grow to a fifth of the fleet; vacuum them after every 500 dead rows instead
-- (cheap: a 10 000-unit table is 27 MB). No SQLite counterpart: SQLite rewrites in place.
ALTER TABLE unit_summary SET (autovacuum_vacuum_scale_factor = 0, autovacuum_vacuum_threshold = 500,
                              autovacuum_analyze_scale_factor = 0.05);
ALTER TABLE unit_alerts SET (autovacuum_vacuum_scale_factor = 0, autovacuum_vacuum_threshold = 500);
