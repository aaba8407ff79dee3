//! Flights, estimates, tracks and the work queue in SQLite.

use super::fleet::{apply_fleet, apply_summary};
use super::*;
use std::collections::HashMap;

#[async_trait]
impl FlightStore for SqliteStore {
    async fn insert_flight(&self, f: &NewFlight) -> StoreResult<Inserted> {
        let id = uuid::Uuid::now_v7().to_string();
        let now = Timestamp::now();
        let end_s = f.duration_s;
        let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
        // A different log of the same unit whose time span overlaps this one is flagged.
        let overlap = sqlx::query!(
            "SELECT id FROM flights WHERE unit_id = ? AND samples_sha256 != ? \
             AND julianday(started_at) < julianday(?) + (? / 86400.0) \
             AND julianday(?) < julianday(started_at) + (duration_s / 86400.0) LIMIT 1",
            f.unit_id,
            f.samples_sha256,
            f.started_at,
            end_s,
            f.started_at
        )
        .fetch_optional(&mut *tx)
        .await?
        .map(|r| r.id);
        let inserted = sqlx::query!(
            "INSERT INTO flights (id, unit_id, aircraft_registration, started_at, unit_hour_meter_h, compensation_version, \
             samples_sha256, log_sha256, log_size_bytes, sample_count, duration_s, sample_kind, earth_model, status, \
             attempts, overlaps_flight_id, received_at, updated_at) \
             VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, 'queued', 0, ?, ?, ?) \
             ON CONFLICT (unit_id, started_at, samples_sha256) DO NOTHING",
            id,
            f.unit_id,
            f.aircraft_registration,
            f.started_at,
            f.unit_hour_meter_h,
            f.compensation_version,
            f.samples_sha256,
            f.log_sha256,
            f.log_size_bytes,
            f.sample_count,
            f.duration_s,
            f.sample_kind,
            f.earth_model,
            overlap,
            now,
            now
        )
        .execute(&mut *tx)
        .await?
        .rows_affected();
        crate::crash::point("before-commit");
        tx.commit().await?;
        crate::crash::point("after-commit");
        if inserted == 1 {
            let row = self.flight_by_id(&id).await?;
            return row
                .map(Inserted::New)
                .ok_or_else(|| StoreError::Corrupt("flight vanished".into()));
        }
        let existing = sqlx::query!(
            "SELECT id FROM flights WHERE unit_id = ? AND started_at = ? AND samples_sha256 = ?",
            f.unit_id,
            f.started_at,
            f.samples_sha256
        )
        .fetch_one(&self.pool)
        .await?;
        let row = self.flight_by_id(&existing.id).await?;
        row.map(Inserted::Existing)
            .ok_or_else(|| StoreError::Corrupt("flight vanished".into()))
    }

    async fn referenced_logs_among(&self, hashes: &[String]) -> StoreResult<Vec<String>> {
        let list = serde_json::to_string(hashes)?;
        Ok(sqlx::query_scalar(
            "SELECT DISTINCT log_sha256 FROM flights WHERE log_sha256 IN (SELECT value FROM json_each(?))",
        )
        .bind(list)
        .fetch_all(&self.pool)
        .await?)
    }

    fn referenced_logs(&self) -> futures_util::stream::BoxStream<'_, StoreResult<String>> {
        use futures_util::StreamExt;
        sqlx::query_scalar!("SELECT DISTINCT log_sha256 FROM flights")
            .fetch(&self.pool)
            .map(|r| r.map_err(StoreError::from))
            .boxed()
    }

    async fn get_flight(&self, id: &str) -> StoreResult<Option<Flight>> {
        self.flight_by_id(id).await
    }

    async fn list_flights(
        &self,
        unit_id: i64,
        limit: i64,
        before: Option<(Timestamp, String)>,
    ) -> StoreResult<Vec<Flight>> {
        let rows = match before {
            None => {
                select_flights!(
                    "WHERE f.unit_id = ? ORDER BY f.started_at DESC, f.id DESC LIMIT ?",
                    unit_id,
                    limit
                )
                .fetch_all(&self.pool)
                .await?
            }
            Some((started_at, id)) => {
                select_flights!(
                    "WHERE f.unit_id = ? AND (f.started_at < ? OR (f.started_at = ? AND f.id < ?)) ORDER BY f.started_at DESC, f.id DESC LIMIT ?",
                    unit_id,
                    started_at,
                    started_at,
                    id,
                    limit
                )
                .fetch_all(&self.pool)
                .await?
            }
        };
        Ok(rows)
    }

    async fn estimate(&self, flight_id: &str) -> StoreResult<Option<crate::wire::EstimateJson>> {
        let r = sqlx::query!("SELECT form FROM estimates WHERE flight_id = ?", flight_id)
            .fetch_optional(&self.pool)
            .await?;
        r.map(|r| {
            estimate_form::decode(&r.form)
                .map_err(|e| StoreError::Corrupt(format!("flight {flight_id}: {e}")))
        })
        .transpose()
    }

    async fn upgrade_estimate_forms(
        &self,
        after: i64,
        batch: i64,
    ) -> StoreResult<(usize, usize, Option<i64>)> {
        let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
        let rows = sqlx::query!(
            "SELECT id AS \"id!\", form FROM estimates WHERE substr(form, 1, 1) = X'00' AND id > ? ORDER BY id LIMIT ?",
            after,
            batch
        )
        .fetch_all(&mut *tx)
        .await?;
        let (mut rewritten, mut unreadable) = (0, 0);
        for r in &rows {
            match estimate_form::decode(&r.form) {
                Ok(e) => {
                    let form = estimate_form::encode(&e).map_err(estimate_form::not_storable)?;
                    sqlx::query!("UPDATE estimates SET form = ? WHERE id = ?", form, r.id)
                        .execute(&mut *tx)
                        .await?;
                    rewritten += 1;
                }
                Err(err) => {
                    tracing::warn!(estimate = r.id, error = %err, "stored estimate unreadable: left in its legacy form");
                    unreadable += 1;
                }
            }
        }
        tx.commit().await?;
        Ok((rewritten, unreadable, rows.last().map(|r| r.id)))
    }

    async fn queue_depth(&self) -> StoreResult<i64> {
        let r = sqlx::query!(
            "SELECT COALESCE(SUM(n), 0) AS \"n!: i64\" FROM flight_counts WHERE status IN ('queued', 'processing')"
        )
        .fetch_one(&self.pool)
        .await?;
        Ok(r.n)
    }

    async fn status_counts(&self) -> StoreResult<Vec<(String, i64)>> {
        let rows =
            sqlx::query!("SELECT status, SUM(n) AS \"n!: i64\" FROM flight_counts GROUP BY status")
                .fetch_all(&self.pool)
                .await?;
        Ok(rows.into_iter().map(|r| (r.status, r.n)).collect())
    }

    async fn requeue_processing(&self) -> StoreResult<u64> {
        let now = Timestamp::now();
        let r = sqlx::query!(
            "UPDATE flights SET status = 'queued', lease_token = NULL, lease_expires_at = NULL, \
             updated_at = ? WHERE status = 'processing'",
            now
        )
        .execute(&self.pool)
        .await?;
        Ok(r.rows_affected())
    }

    async fn claim_next(&self, lease: &Lease) -> StoreResult<Option<Flight>> {
        let now = Timestamp::now();
        // The expiry from the database's clock, so that processes on machines whose clocks
        // differ agree on it (docs/scale-out.md §1).
        let claimed = sqlx::query!(
            "UPDATE flights SET status = 'processing', updated_at = ?1, lease_token = ?2, \
             lease_expires_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now', printf('%+d seconds', ?3)) \
             WHERE id = (SELECT id FROM flights WHERE status = 'queued' ORDER BY received_at, id LIMIT 1) \
             AND status = 'queued' RETURNING id",
            now,
            lease.token,
            lease.ttl_s
        )
        .fetch_optional(&self.pool)
        .await?;
        match claimed {
            Some(r) => self.flight_by_id(&r.id).await,
            None => Ok(None),
        }
    }

    async fn renew_lease(&self, flight_id: &str, lease: &Lease) -> StoreResult<bool> {
        let r = sqlx::query!(
            "UPDATE flights SET \
             lease_expires_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now', printf('%+d seconds', ?3)) \
             WHERE id = ?1 AND lease_token = ?2 AND status = 'processing'",
            flight_id,
            lease.token,
            lease.ttl_s
        )
        .execute(&self.pool)
        .await?;
        Ok(r.rows_affected() == 1)
    }

    async fn requeue_expired(&self, lost: &LostWorker<'_>) -> StoreResult<ExpiredLeases> {
        let now = Timestamp::now();
        let (max_lost, problem, reason) = (lost.max_lost, lost.problem_type, lost.reason);
        // The partial index `flights_pending` holds the processing flights: as many rows as
        // claims, never the fleet's flights.
        let rows = sqlx::query!(
            "UPDATE flights SET lost_leases = lost_leases + 1, lease_token = NULL, \
             lease_expires_at = NULL, updated_at = ?1, \
             status = CASE WHEN lost_leases + 1 >= ?2 THEN 'failed' ELSE 'queued' END, \
             problem_type = CASE WHEN lost_leases + 1 >= ?2 THEN ?3 ELSE problem_type END, \
             reason = CASE WHEN lost_leases + 1 >= ?2 THEN ?4 ELSE reason END \
             WHERE status = 'processing' \
             AND lease_expires_at < strftime('%Y-%m-%dT%H:%M:%fZ', 'now') \
             RETURNING status AS \"status: FlightStatus\"",
            now,
            max_lost,
            problem,
            reason
        )
        .fetch_all(&self.pool)
        .await?;
        let statuses: Vec<FlightStatus> = rows.into_iter().map(|r| r.status).collect();
        Ok(ExpiredLeases::of(&statuses))
    }

    async fn finish_done(
        &self,
        flight_id: &str,
        lease: &Lease,
        e: &NewEstimate,
        fleet: Option<&FleetWrite>,
        summary: Option<&SummaryJob<'_>>,
    ) -> StoreResult<()> {
        let now = Timestamp::now();
        let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
        if let Some(w) = fleet {
            apply_fleet(&mut tx, w).await?;
        }
        let form = estimate_form::encode(&e.estimate).map_err(estimate_form::not_storable)?;
        let verdict = &e.estimate.quality.verdict;
        sqlx::query!(
            "INSERT INTO estimates (flight_id, verdict, form, created_at) VALUES (?, ?, ?, ?) \
             ON CONFLICT (flight_id) DO NOTHING",
            flight_id,
            verdict,
            form,
            now
        )
        .execute(&mut *tx)
        .await?;
        sqlx::query("INSERT OR REPLACE INTO flight_tracks (flight_id, points) VALUES (?, ?)")
            .bind(flight_id)
            .bind(encode_track(&e.ground_track_deg))
            .execute(&mut *tx)
            .await?;
        let held = sqlx::query!(
            "UPDATE flights SET status = 'done', problem_type = NULL, reason = NULL, updated_at = ?, \
             lease_token = NULL, lease_expires_at = NULL \
             WHERE id = ? AND lease_token = ? AND status = 'processing'",
            now,
            flight_id,
            lease.token
        )
        .execute(&mut *tx)
        .await?;
        if held.rows_affected() == 0 {
            // Dropping `tx` rolls back the estimate and the fleet write above.
            return Err(StoreError::LeaseLost(flight_id.to_string()));
        }
        if let Some(job) = summary {
            apply_summary(&mut tx, job).await?;
        }
        tx.commit().await?;
        Ok(())
    }

    async fn ground_track(&self, flight_id: &str) -> StoreResult<Option<Vec<[f64; 2]>>> {
        let blob: Option<Vec<u8>> =
            sqlx::query_scalar("SELECT points FROM flight_tracks WHERE flight_id = ?")
                .bind(flight_id)
                .fetch_optional(&self.pool)
                .await?;
        blob.as_deref().map(decode_track).transpose()
    }

    async fn import_estimated(
        &self,
        flights: &[(NewFlight, NewEstimate)],
    ) -> StoreResult<Vec<String>> {
        let now = Timestamp::now();
        let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
        let ids: Vec<String> = flights
            .iter()
            .map(|_| uuid::Uuid::now_v7().to_string())
            .collect();
        // Multi-row statements: a statement is a round trip to sqlx's SQLite thread, which
        // costs more than the rows it carries.
        for (chunk, chunk_ids) in flights
            .chunks(ROWS_PER_STATEMENT)
            .zip(ids.chunks(ROWS_PER_STATEMENT))
        {
            let rows: Vec<_> = chunk.iter().zip(chunk_ids).collect();
            let mut q = sqlx::QueryBuilder::<sqlx::Sqlite>::new(
                "INSERT INTO flights (id, unit_id, aircraft_registration, started_at, unit_hour_meter_h, compensation_version, \
                 samples_sha256, log_sha256, log_size_bytes, sample_count, duration_s, sample_kind, earth_model, status, \
                 attempts, received_at, updated_at) ",
            );
            q.push_values(&rows, |mut b, ((f, _), id)| {
                b.push_bind(id.as_str())
                    .push_bind(f.unit_id)
                    .push_bind(f.aircraft_registration.as_deref())
                    .push_bind(f.started_at)
                    .push_bind(f.unit_hour_meter_h)
                    .push_bind(f.compensation_version)
                    .push_bind(f.samples_sha256.as_str())
                    .push_bind(f.log_sha256.as_str())
                    .push_bind(f.log_size_bytes)
                    .push_bind(f.sample_count)
                    .push_bind(f.duration_s)
                    .push_bind(f.sample_kind.as_str())
                    .push_bind(f.earth_model.as_str())
                    .push_bind(FlightStatus::Done)
                    .push_bind(0_i64)
                    .push_bind(now)
                    .push_bind(now);
            });
            q.build().execute(&mut *tx).await.map_err(|err| {
                conflict_if_unique(err, || {
                    format!(
                        "a flight among those from {} exists",
                        chunk
                            .first()
                            .map_or(String::new(), |(f, _)| f.started_at.to_string())
                    )
                })
            })?;
            let mut q = sqlx::QueryBuilder::<sqlx::Sqlite>::new(
                "INSERT INTO estimates (flight_id, verdict, form, created_at) ",
            );
            let forms = rows
                .iter()
                .map(|((_, e), _)| {
                    estimate_form::encode(&e.estimate).map_err(estimate_form::not_storable)
                })
                .collect::<StoreResult<Vec<_>>>()?;
            q.push_values(rows.iter().zip(forms), |mut b, (((_, e), id), form)| {
                b.push_bind(id.as_str())
                    .push_bind(e.estimate.quality.verdict.as_str())
                    .push_bind(form)
                    .push_bind(now);
            });
            q.build().execute(&mut *tx).await?;
            let mut q = sqlx::QueryBuilder::<sqlx::Sqlite>::new(
                "INSERT INTO flight_tracks (flight_id, points) ",
            );
            q.push_values(&rows, |mut b, ((_, e), id)| {
                b.push_bind(id.as_str())
                    .push_bind(encode_track(&e.ground_track_deg));
            });
            q.build().execute(&mut *tx).await?;
        }
        tx.commit().await?;
        Ok(ids)
    }

    async fn finish_rejected(
        &self,
        flight_id: &str,
        lease: &Lease,
        problem_type: &str,
        reason: &str,
    ) -> StoreResult<()> {
        let now = Timestamp::now();
        let held = sqlx::query!(
            "UPDATE flights SET status = 'rejected', problem_type = ?, reason = ?, updated_at = ?, \
             lease_token = NULL, lease_expires_at = NULL \
             WHERE id = ? AND lease_token = ? AND status = 'processing'",
            problem_type,
            reason,
            now,
            flight_id,
            lease.token
        )
        .execute(&self.pool)
        .await?;
        if held.rows_affected() == 0 {
            return Err(StoreError::LeaseLost(flight_id.to_string()));
        }
        Ok(())
    }

    async fn record_failure(
        &self,
        flight_id: &str,
        lease: &Lease,
        reason: &str,
        max_attempts: i64,
    ) -> StoreResult<FlightStatus> {
        let now = Timestamp::now();
        let r = sqlx::query!(
            "UPDATE flights SET attempts = attempts + 1, reason = ?, updated_at = ?, \
             lease_token = NULL, lease_expires_at = NULL, \
             status = CASE WHEN attempts + 1 >= ? THEN 'failed' ELSE 'queued' END \
             WHERE id = ? AND lease_token = ? AND status = 'processing' \
             RETURNING status AS \"status: FlightStatus\"",
            reason,
            now,
            max_attempts,
            flight_id,
            lease.token
        )
        .fetch_optional(&self.pool)
        .await?;
        r.map(|r| r.status)
            .ok_or_else(|| StoreError::LeaseLost(flight_id.to_string()))
    }

    async fn unit_estimates(&self, unit_id: i64) -> StoreResult<Vec<(Flight, Vec<u8>)>> {
        // One snapshot: the flights and their forms as of the same instant.
        let mut tx = self.pool.begin().await?;
        let flights = select_flights!(
            "WHERE f.unit_id = ? AND f.status = 'done' ORDER BY f.started_at, f.id",
            unit_id
        )
        .fetch_all(&mut *tx)
        .await?;
        let mut forms: HashMap<String, Vec<u8>> = sqlx::query!(
            "SELECT e.flight_id, e.form FROM estimates e JOIN flights f ON f.id = e.flight_id \
             WHERE f.unit_id = ? AND f.status = 'done'",
            unit_id
        )
        .fetch_all(&mut *tx)
        .await?
        .into_iter()
        .map(|r| (r.flight_id, r.form))
        .collect();
        tx.commit().await?;
        // A done flight always has its estimate (one transaction writes both); one without
        // is skipped, as the inner join of one statement would.
        Ok(flights
            .into_iter()
            .filter_map(|f| forms.remove(&f.id).map(|form| (f, form)))
            .collect())
    }
}
