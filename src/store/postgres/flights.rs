//! Flights, estimates, tracks and the work queue in PostgreSQL.

use super::fleet::{apply_fleet, apply_summary};
use super::*;
use std::collections::HashMap;

#[async_trait]
impl FlightStore for PgStore {
    async fn insert_flight(&self, f: &NewFlight) -> StoreResult<Inserted> {
        let id = uuid::Uuid::now_v7().to_string();
        let now = Timestamp::now();
        let mut tx = self.begin_write().await?;
        // A different log of the same unit whose time span overlaps this one is flagged.
        let overlap: Option<String> = sqlx::query_scalar(
            "SELECT id FROM flights WHERE unit_id = $1 AND samples_sha256 != $2 \
             AND started_at::timestamptz < $3::text::timestamptz + make_interval(secs => $4) \
             AND $3::text::timestamptz < started_at::timestamptz + make_interval(secs => duration_s) LIMIT 1",
        )
        .bind(f.unit_id)
        .bind(&f.samples_sha256)
        .bind(f.started_at)
        .bind(f.duration_s)
        .fetch_optional(&mut *tx)
        .await?;
        let inserted = sqlx::query(
            "INSERT INTO flights (id, unit_id, aircraft_registration, started_at, unit_hour_meter_h, compensation_version, \
             samples_sha256, log_sha256, log_size_bytes, sample_count, duration_s, sample_kind, earth_model, status, \
             attempts, overlaps_flight_id, received_at, updated_at) \
             VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12, $13, 'queued', 0, $14, $15, $15) \
             ON CONFLICT (unit_id, started_at, samples_sha256) DO NOTHING",
        )
        .bind(&id)
        .bind(f.unit_id)
        .bind(&f.aircraft_registration)
        .bind(f.started_at)
        .bind(f.unit_hour_meter_h)
        .bind(f.compensation_version)
        .bind(&f.samples_sha256)
        .bind(&f.log_sha256)
        .bind(f.log_size_bytes)
        .bind(f.sample_count)
        .bind(f.duration_s)
        .bind(&f.sample_kind)
        .bind(&f.earth_model)
        .bind(overlap)
        .bind(now)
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
        let existing: String = sqlx::query_scalar(
            "SELECT id FROM flights WHERE unit_id = $1 AND started_at = $2 AND samples_sha256 = $3",
        )
        .bind(f.unit_id)
        .bind(f.started_at)
        .bind(&f.samples_sha256)
        .fetch_one(&self.pool)
        .await?;
        let row = self.flight_by_id(&existing).await?;
        row.map(Inserted::Existing)
            .ok_or_else(|| StoreError::Corrupt("flight vanished".into()))
    }

    async fn referenced_logs_among(&self, hashes: &[String]) -> StoreResult<Vec<String>> {
        Ok(
            sqlx::query_scalar(
                "SELECT DISTINCT log_sha256 FROM flights WHERE log_sha256 = ANY($1)",
            )
            .bind(hashes)
            .fetch_all(&self.pool)
            .await?,
        )
    }

    fn referenced_logs(&self) -> futures_util::stream::BoxStream<'_, StoreResult<String>> {
        use futures_util::StreamExt;
        sqlx::query_scalar("SELECT DISTINCT log_sha256 FROM flights")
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
        let (started_at, id) = before.unzip();
        Ok(sqlx::query_as(concat!(
            select_flights!(),
            "WHERE f.unit_id = $1 AND ($2::text IS NULL OR (f.started_at, f.id) < ($2, $3)) \
             ORDER BY f.started_at DESC, f.id DESC LIMIT $4"
        ))
        .bind(unit_id)
        .bind(started_at)
        .bind(id)
        .bind(limit)
        .fetch_all(&self.pool)
        .await?)
    }

    async fn estimate(&self, flight_id: &str) -> StoreResult<Option<crate::wire::EstimateJson>> {
        let form: Option<Vec<u8>> =
            sqlx::query_scalar("SELECT form FROM estimates WHERE flight_id = $1")
                .bind(flight_id)
                .fetch_optional(&self.pool)
                .await?;
        form.map(|form| {
            estimate_form::decode(&form)
                .map_err(|e| StoreError::Corrupt(format!("flight {flight_id}: {e}")))
        })
        .transpose()
    }

    async fn upgrade_estimate_forms(
        &self,
        after: i64,
        batch: i64,
    ) -> StoreResult<(usize, usize, Option<i64>)> {
        let mut tx = self.begin_write().await?;
        let rows: Vec<(i64, Vec<u8>)> = sqlx::query_as(
            "SELECT id, form FROM estimates WHERE substring(form FROM 1 FOR 1) = '\\x00'::bytea AND id > $1 ORDER BY id LIMIT $2",
        )
        .bind(after)
        .bind(batch)
        .fetch_all(&mut *tx)
        .await?;
        let (mut rewritten, mut unreadable) = (0, 0);
        for (id, form) in &rows {
            match estimate_form::decode(form) {
                Ok(e) => {
                    let form = estimate_form::encode(&e).map_err(estimate_form::not_storable)?;
                    sqlx::query("UPDATE estimates SET form = $1 WHERE id = $2")
                        .bind(form)
                        .bind(id)
                        .execute(&mut *tx)
                        .await?;
                    rewritten += 1;
                }
                Err(err) => {
                    tracing::warn!(estimate = id, error = %err, "stored estimate unreadable: left in its legacy form");
                    unreadable += 1;
                }
            }
        }
        tx.commit().await?;
        Ok((rewritten, unreadable, rows.last().map(|r| r.0)))
    }

    async fn queue_depth(&self) -> StoreResult<i64> {
        Ok(sqlx::query_scalar(
            "SELECT COALESCE(SUM(n), 0)::bigint FROM flight_counts WHERE status IN ('queued', 'processing')",
        )
        .fetch_one(&self.pool)
        .await?)
    }

    async fn status_counts(&self) -> StoreResult<Vec<(String, i64)>> {
        Ok(
            sqlx::query_as("SELECT status, SUM(n)::bigint FROM flight_counts GROUP BY status")
                .fetch_all(&self.pool)
                .await?,
        )
    }

    async fn requeue_processing(&self) -> StoreResult<u64> {
        let r = sqlx::query(
            "UPDATE flights SET status = 'queued', lease_token = NULL, lease_expires_at = NULL, \
             updated_at = $1 WHERE status = 'processing'",
        )
        .bind(Timestamp::now())
        .execute(&self.pool)
        .await?;
        Ok(r.rows_affected())
    }

    async fn claim_next(&self, lease: &Lease) -> StoreResult<Option<Flight>> {
        // SKIP LOCKED: a flight another worker is claiming is passed over, not waited on.
        // The expiry from the database's clock (docs/scale-out.md §1).
        let claimed: Option<String> = sqlx::query_scalar(concat!(
            "UPDATE flights SET status = 'processing', updated_at = $1, lease_token = $2, lease_expires_at = ",
            db_clock_plus!("$3::double precision"),
            " WHERE id = (SELECT id FROM flights WHERE status = 'queued' ORDER BY received_at, id \
               LIMIT 1 FOR UPDATE SKIP LOCKED) \
             AND status = 'queued' RETURNING id"
        ))
        .bind(Timestamp::now())
        .bind(&lease.token)
        .bind(lease.ttl_s)
        .fetch_optional(&self.pool)
        .await?;
        match claimed {
            Some(id) => self.flight_by_id(&id).await,
            None => Ok(None),
        }
    }

    async fn renew_lease(&self, flight_id: &str, lease: &Lease) -> StoreResult<bool> {
        let r = sqlx::query(concat!(
            "UPDATE flights SET lease_expires_at = ",
            db_clock_plus!("$3::double precision"),
            " WHERE id = $1 AND lease_token = $2 AND status = 'processing'"
        ))
        .bind(flight_id)
        .bind(&lease.token)
        .bind(lease.ttl_s)
        .execute(&self.pool)
        .await?;
        Ok(r.rows_affected() == 1)
    }

    async fn requeue_expired(&self, lost: &LostWorker<'_>) -> StoreResult<ExpiredLeases> {
        let statuses: Vec<FlightStatus> = sqlx::query_scalar(concat!(
            "UPDATE flights SET lost_leases = lost_leases + 1, lease_token = NULL, \
             lease_expires_at = NULL, updated_at = $1, \
             status = CASE WHEN lost_leases + 1 >= $2 THEN 'failed' ELSE 'queued' END, \
             problem_type = CASE WHEN lost_leases + 1 >= $2 THEN $3 ELSE problem_type END, \
             reason = CASE WHEN lost_leases + 1 >= $2 THEN $4 ELSE reason END \
             WHERE status = 'processing' AND lease_expires_at < ",
            db_clock_plus!("0"),
            " RETURNING status"
        ))
        .bind(Timestamp::now())
        .bind(lost.max_lost)
        .bind(lost.problem_type)
        .bind(lost.reason)
        .fetch_all(&self.pool)
        .await?;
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
        let mut tx = self.begin_write().await?;
        if let Some(w) = fleet {
            apply_fleet(&mut tx, w).await?;
        }
        let form = estimate_form::encode(&e.estimate).map_err(estimate_form::not_storable)?;
        sqlx::query(
            "INSERT INTO estimates (flight_id, verdict, form, created_at) VALUES ($1, $2, $3, $4) \
             ON CONFLICT (flight_id) DO NOTHING",
        )
        .bind(flight_id)
        .bind(&e.estimate.quality.verdict)
        .bind(form)
        .bind(now)
        .execute(&mut *tx)
        .await?;
        sqlx::query(
            "INSERT INTO flight_tracks (flight_id, points) VALUES ($1, $2) \
             ON CONFLICT (flight_id) DO UPDATE SET points = EXCLUDED.points",
        )
        .bind(flight_id)
        .bind(encode_track(&e.ground_track_deg))
        .execute(&mut *tx)
        .await?;
        let held = sqlx::query(
            "UPDATE flights SET status = 'done', problem_type = NULL, reason = NULL, updated_at = $1, \
             lease_token = NULL, lease_expires_at = NULL \
             WHERE id = $2 AND lease_token = $3 AND status = 'processing'",
        )
        .bind(now)
        .bind(flight_id)
        .bind(&lease.token)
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
            sqlx::query_scalar("SELECT points FROM flight_tracks WHERE flight_id = $1")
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
        let mut tx = self.begin_write().await?;
        let ids: Vec<String> = flights
            .iter()
            .map(|_| uuid::Uuid::now_v7().to_string())
            .collect();
        for (chunk, chunk_ids) in flights
            .chunks(ROWS_PER_STATEMENT)
            .zip(ids.chunks(ROWS_PER_STATEMENT))
        {
            let rows: Vec<_> = chunk.iter().zip(chunk_ids).collect();
            let mut q = sqlx::QueryBuilder::<Postgres>::new(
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
            let forms = rows
                .iter()
                .map(|((_, e), _)| {
                    estimate_form::encode(&e.estimate).map_err(estimate_form::not_storable)
                })
                .collect::<StoreResult<Vec<_>>>()?;
            let mut q = sqlx::QueryBuilder::<Postgres>::new(
                "INSERT INTO estimates (flight_id, verdict, form, created_at) ",
            );
            q.push_values(rows.iter().zip(forms), |mut b, (((_, e), id), form)| {
                b.push_bind(id.as_str())
                    .push_bind(e.estimate.quality.verdict.as_str())
                    .push_bind(form)
                    .push_bind(now);
            });
            q.build().execute(&mut *tx).await?;
            let mut q = sqlx::QueryBuilder::<Postgres>::new(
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
        let held = sqlx::query(
            "UPDATE flights SET status = 'rejected', problem_type = $1, reason = $2, updated_at = $3, \
             lease_token = NULL, lease_expires_at = NULL \
             WHERE id = $4 AND lease_token = $5 AND status = 'processing'",
        )
        .bind(problem_type)
        .bind(reason)
        .bind(Timestamp::now())
        .bind(flight_id)
        .bind(&lease.token)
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
        let status: Option<FlightStatus> = sqlx::query_scalar(
            "UPDATE flights SET attempts = attempts + 1, reason = $1, updated_at = $2, \
             lease_token = NULL, lease_expires_at = NULL, \
             status = CASE WHEN attempts + 1 >= $3 THEN 'failed' ELSE 'queued' END \
             WHERE id = $4 AND lease_token = $5 AND status = 'processing' \
             RETURNING status",
        )
        .bind(reason)
        .bind(Timestamp::now())
        .bind(max_attempts)
        .bind(flight_id)
        .bind(&lease.token)
        .fetch_optional(&self.pool)
        .await?;
        status.ok_or_else(|| StoreError::LeaseLost(flight_id.to_string()))
    }

    async fn unit_estimates(&self, unit_id: i64) -> StoreResult<Vec<(Flight, Vec<u8>)>> {
        // One snapshot: the flights and their forms as of the same instant.
        let mut tx = self.pool.begin().await?;
        sqlx::query("SET TRANSACTION ISOLATION LEVEL REPEATABLE READ READ ONLY")
            .execute(&mut *tx)
            .await?;
        let flights: Vec<Flight> = sqlx::query_as(concat!(
            select_flights!(),
            "WHERE f.unit_id = $1 AND f.status = 'done' ORDER BY f.started_at, f.id"
        ))
        .bind(unit_id)
        .fetch_all(&mut *tx)
        .await?;
        let mut forms: HashMap<String, Vec<u8>> = sqlx::query_as::<_, (String, Vec<u8>)>(
            "SELECT e.flight_id, e.form FROM estimates e JOIN flights f ON f.id = e.flight_id \
             WHERE f.unit_id = $1 AND f.status = 'done'",
        )
        .bind(unit_id)
        .fetch_all(&mut *tx)
        .await?
        .into_iter()
        .collect();
        tx.commit().await?;
        Ok(flights
            .into_iter()
            .filter_map(|f| forms.remove(&f.id).map(|form| (f, form)))
            .collect())
    }
}
