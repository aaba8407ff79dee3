//! Flights, estimates, tracks and the work queue in PostgreSQL.

use super::fleet::{apply_fleet, apply_summary};
use super::*;
use crate::store::text_column::read;
use std::collections::HashMap;

#[async_trait]
impl FlightStore for PgStore {
    async fn insert_flight(&self, f: &NewFlight) -> StoreResult<Inserted> {
        let id = uuid::Uuid::now_v7().to_string();
        let (now, started_at) = (Timestamp::now().stored(), f.started_at.stored());
        let mut tx = self.begin_write().await?;
        // A different log of the same unit whose time span overlaps this one is flagged.
        let overlap = pg::flights::overlapping(
            &mut *tx,
            f.unit_id,
            &f.samples_sha256,
            (&started_at, f.duration_s),
        )
        .await?;
        let row = pg::flights::NewFlightRow {
            id: &id,
            unit_id: f.unit_id,
            aircraft_registration: f.aircraft_registration.as_deref(),
            started_at: &started_at,
            unit_hour_meter_h: f.unit_hour_meter_h,
            compensation_version: f.compensation_version,
            samples_sha256: &f.samples_sha256,
            log_sha256: &f.log_sha256,
            log_size_bytes: f.log_size_bytes,
            sample_count: f.sample_count,
            duration_s: f.duration_s,
            sample_kind: &f.sample_kind,
            earth_model: &f.earth_model,
            overlaps_flight_id: overlap.as_deref(),
            received_at: &now,
        };
        let inserted = pg::flights::insert_queued(&mut *tx, &row).await?;
        crate::crash::point("before-commit");
        tx.commit().await?;
        crate::crash::point("after-commit");
        if inserted == 1 {
            let row = self.flight_by_id(&id).await?;
            return row
                .map(Inserted::New)
                .ok_or_else(|| StoreError::Corrupt("flight vanished".into()));
        }
        let existing =
            pg::flights::same_log(&self.pool, f.unit_id, &started_at, &f.samples_sha256).await?;
        let row = self.flight_by_id(&existing).await?;
        row.map(Inserted::Existing)
            .ok_or_else(|| StoreError::Corrupt("flight vanished".into()))
    }

    async fn referenced_logs_among(&self, hashes: &[String]) -> StoreResult<Vec<String>> {
        Ok(pg::flights::referenced_logs_among(&self.pool, hashes).await?)
    }

    fn referenced_logs(&self) -> futures_util::stream::BoxStream<'_, StoreResult<String>> {
        use futures_util::StreamExt;
        pg::flights::referenced_logs(&self.pool)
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
        let (started_at, id) = before.map(|(t, id)| (t.stored(), id)).unzip();
        rows::flights(
            pg::flights::flights_page(
                &self.pool,
                unit_id,
                (started_at.as_deref(), id.as_deref()),
                limit,
            )
            .await?,
        )
    }

    async fn estimate(&self, flight_id: &str) -> StoreResult<Option<crate::wire::EstimateJson>> {
        let form = pg::flights::estimate_form(&self.pool, flight_id).await?;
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
        let rows = pg::flights::legacy_forms(&mut *tx, after, batch).await?;
        let (mut rewritten, mut unreadable) = (0, 0);
        for (id, form) in &rows {
            match estimate_form::decode(form) {
                Ok(e) => {
                    let form = estimate_form::encode(&e).map_err(estimate_form::not_storable)?;
                    pg::flights::rewrite_form(&mut *tx, *id, &form).await?;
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
        Ok(pg::flights::queue_depth(&self.pool).await?)
    }

    async fn status_counts(&self) -> StoreResult<Vec<(String, i64)>> {
        Ok(pg::flights::status_counts(&self.pool).await?)
    }

    async fn requeue_processing(&self) -> StoreResult<u64> {
        Ok(pg::flights::requeue_processing(&self.pool, &Timestamp::now().stored()).await?)
    }

    async fn claim_next(&self, lease: &Lease) -> StoreResult<Option<Flight>> {
        // The expiry from the database's clock (docs/scale-out.md §1).
        let claimed = pg::flights::claim_next(
            &self.pool,
            &Timestamp::now().stored(),
            &lease.token,
            lease.ttl_s,
        )
        .await?;
        match claimed {
            Some(id) => self.flight_by_id(&id).await,
            None => Ok(None),
        }
    }

    async fn renew_lease(&self, flight_id: &str, lease: &Lease) -> StoreResult<bool> {
        Ok(pg::flights::renew_lease(&self.pool, flight_id, &lease.token, lease.ttl_s).await?)
    }

    async fn requeue_expired(&self, lost: &LostWorker<'_>) -> StoreResult<ExpiredLeases> {
        let now = Timestamp::now().stored();
        let row = pg::flights::LostRow {
            now: &now,
            max_lost: lost.max_lost,
            problem_type: lost.problem_type,
            reason: lost.reason,
        };
        let statuses = pg::flights::requeue_expired(&self.pool, &row)
            .await?
            .iter()
            .map(|s| read::<FlightStatus>("flight status", s))
            .collect::<StoreResult<Vec<_>>>()?;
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
        let now = Timestamp::now().stored();
        let mut tx = self.begin_write().await?;
        if let Some(w) = fleet {
            apply_fleet(&mut tx, w).await?;
        }
        let form = estimate_form::encode(&e.estimate).map_err(estimate_form::not_storable)?;
        let verdict = &e.estimate.quality.verdict;
        pg::flights::insert_estimate(&mut *tx, flight_id, verdict, &form, &now).await?;
        let track = encode_track(&e.ground_track_deg);
        pg::flights::upsert_track(&mut *tx, flight_id, &track).await?;
        let held = pg::flights::mark_done(&mut *tx, flight_id, &lease.token, &now).await?;
        if held == 0 {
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
        let blob = pg::flights::track(&self.pool, flight_id).await?;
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
        let now = Timestamp::now().stored();
        let refusal = pg::flights::Refusal {
            problem_type,
            reason,
            now: &now,
        };
        let held =
            pg::flights::mark_rejected(&self.pool, flight_id, &lease.token, &refusal).await?;
        if held == 0 {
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
        let now = Timestamp::now().stored();
        let status = pg::flights::record_failure(
            &self.pool,
            (flight_id, &lease.token),
            (reason, &now),
            max_attempts,
        )
        .await?
        .ok_or_else(|| StoreError::LeaseLost(flight_id.to_string()))?;
        read("flight status", &status)
    }

    async fn unit_estimates(&self, unit_id: i64) -> StoreResult<Vec<(Flight, Vec<u8>)>> {
        // One snapshot: the flights and their forms as of the same instant.
        let mut tx = self.pool.begin().await?;
        pg::flights::snapshot(&mut *tx).await?;
        let flights = rows::flights(pg::flights::done_flights(&mut *tx, unit_id).await?)?;
        let mut forms: HashMap<String, Vec<u8>> = pg::flights::done_forms(&mut *tx, unit_id)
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
