//! An embedded deployment's records copied into an empty PostgreSQL database
//! (`recal migrate-store --to`): table for table, in one transaction — an interrupted copy
//! leaves nothing, and running it again starts afresh — then every table's rows counted on
//! both sides. A database that already holds exactly the source's row counts is a finished
//! copy (reported, not copied again); one holding anything else is refused.

use super::*;
use sqlx::sqlite::SqlitePool;

/// The tables copied, each after those it refers to. Not copied: `flight_counts` (kept by the
/// flights' triggers as they arrive), `changes` (a feed for running processes: none runs
/// during a migration, and each loads its caches whole at start), `summary_generation`
/// (moved on by every summary write; set to the source's below).
pub const TABLES: [&str; 15] = [
    "aircraft",
    "units",
    "installations",
    "flights",
    "reset_events",
    "api_keys",
    "sessions",
    "audit_events",
    "unit_fleet",
    "flight_tracks",
    "unit_summary",
    "unit_alerts",
    "estimates",
    "fleet_ledger",
    "compensation_sets",
];

/// The tables whose `id` the database numbers: their sequences go past the copied ids.
const NUMBERED: [&str; 7] = [
    "aircraft",
    "units",
    "installations",
    "reset_events",
    "audit_events",
    "estimates",
    "compensation_sets",
];

/// Rows per insert statement (at most 29 columns a row: under PostgreSQL's 65 535 parameters).
const ROWS_PER_INSERT: usize = 1000;

/// What a copy found and did.
#[derive(Debug)]
pub struct Imported {
    /// Each table and its rows (the same on both sides).
    pub tables: Vec<(&'static str, i64)>,
    /// The target already held every row: nothing was copied.
    pub already: bool,
}

/// One column's value, as the target's column type wants it.
enum Cell {
    Int(Option<i64>),
    Real(Option<f64>),
    Text(Option<String>),
    Bytes(Option<Vec<u8>>),
    Flag(Option<bool>),
}

impl PgStore {
    /// Copies every record of the SQLite database `from` into this (empty) one.
    pub async fn import_sqlite(&self, from: &SqlitePool) -> StoreResult<Imported> {
        let source = counts_in_sqlite(from).await?;
        let target = self.table_counts().await?;
        if target.iter().any(|(_, n)| *n > 0) {
            if target == source {
                return Ok(Imported {
                    tables: source,
                    already: true,
                });
            }
            let held: Vec<String> = target
                .iter()
                .filter(|(_, n)| *n > 0)
                .map(|(t, n)| format!("{t} {n}"))
                .collect();
            return Err(StoreError::Conflict(format!(
                "the target database is not empty and is not a finished copy of this one (it holds {}): migrate into an empty database",
                held.join(", ")
            )));
        }
        let mut tx = self.begin_write().await?;
        for table in TABLES {
            copy_table(from, &mut tx, table).await?;
        }
        for table in NUMBERED {
            sqlx::query(sqlx::AssertSqlSafe(format!(
                "SELECT setval(pg_get_serial_sequence('{table}', 'id'), COALESCE((SELECT MAX(id) FROM {table}), 0) + 1, false)"
            )))
            .execute(&mut *tx)
            .await?;
        }
        let generation: i64 = sqlx::query_scalar("SELECT n FROM summary_generation WHERE id = 1")
            .fetch_one(from)
            .await?;
        sqlx::query("UPDATE summary_generation SET n = $1 WHERE id = 1")
            .bind(generation)
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        let copied = self.table_counts().await?;
        if copied != source {
            return Err(StoreError::Corrupt(format!(
                "after the copy the row counts differ: source {source:?}, target {copied:?}"
            )));
        }
        Ok(Imported {
            tables: copied,
            already: false,
        })
    }

    /// Each copied table's rows here.
    async fn table_counts(&self) -> StoreResult<Vec<(&'static str, i64)>> {
        let mut out = Vec::new();
        for table in TABLES {
            let n: i64 =
                sqlx::query_scalar(sqlx::AssertSqlSafe(format!("SELECT COUNT(*) FROM {table}")))
                    .fetch_one(&self.pool)
                    .await?;
            out.push((table, n));
        }
        Ok(out)
    }
}

async fn counts_in_sqlite(from: &SqlitePool) -> StoreResult<Vec<(&'static str, i64)>> {
    let mut out = Vec::new();
    for table in TABLES {
        let n: i64 =
            sqlx::query_scalar(sqlx::AssertSqlSafe(format!("SELECT COUNT(*) FROM {table}")))
                .fetch_one(from)
                .await?;
        out.push((table, n));
    }
    Ok(out)
}

/// The target's columns of `table` and their types, in order.
async fn columns_of(
    tx: &mut sqlx::PgConnection,
    table: &str,
) -> StoreResult<Vec<(String, String)>> {
    Ok(sqlx::query_as(
        "SELECT column_name::text, data_type::text FROM information_schema.columns \
         WHERE table_schema = current_schema() AND table_name = $1 ORDER BY ordinal_position",
    )
    .bind(table)
    .fetch_all(&mut *tx)
    .await?)
}

/// Streams `table`'s rows out of SQLite and inserts them here, a batch at a time (never the
/// table in memory).
async fn copy_table(
    from: &SqlitePool,
    tx: &mut sqlx::PgConnection,
    table: &str,
) -> StoreResult<()> {
    use futures_util::TryStreamExt;
    let columns = columns_of(tx, table).await?;
    let names: Vec<&str> = columns.iter().map(|(n, _)| n.as_str()).collect();
    let list = names.join(", ");
    let mut rows =
        sqlx::query(sqlx::AssertSqlSafe(format!("SELECT {list} FROM {table}"))).fetch(from);
    let mut batch: Vec<Vec<Cell>> = Vec::with_capacity(ROWS_PER_INSERT);
    while let Some(row) = rows.try_next().await? {
        batch.push(cells_of(&row, &columns)?);
        if batch.len() == ROWS_PER_INSERT {
            insert_batch(tx, table, &list, std::mem::take(&mut batch)).await?;
        }
    }
    if !batch.is_empty() {
        insert_batch(tx, table, &list, batch).await?;
    }
    Ok(())
}

/// One SQLite row's values, each read as its target column's type wants.
fn cells_of(row: &sqlx::sqlite::SqliteRow, columns: &[(String, String)]) -> StoreResult<Vec<Cell>> {
    columns
        .iter()
        .map(|(name, ty)| {
            let name = name.as_str();
            Ok(match ty.as_str() {
                "bigint" => Cell::Int(row.try_get(name)?),
                "double precision" => Cell::Real(row.try_get(name)?),
                "text" => Cell::Text(row.try_get(name)?),
                "bytea" => Cell::Bytes(row.try_get(name)?),
                // SQLite keeps the 0/1 flags as integers.
                "boolean" => Cell::Flag(row.try_get::<Option<i64>, _>(name)?.map(|v| v != 0)),
                other => {
                    return Err(StoreError::Corrupt(format!(
                        "column {name} is of type {other}, which the copy does not know"
                    )));
                }
            })
        })
        .collect()
}

async fn insert_batch(
    tx: &mut sqlx::PgConnection,
    table: &str,
    list: &str,
    batch: Vec<Vec<Cell>>,
) -> StoreResult<()> {
    let mut q = sqlx::QueryBuilder::<Postgres>::new(format!("INSERT INTO {table} ({list}) "));
    q.push_values(batch, |mut b, row| {
        for cell in row {
            match cell {
                Cell::Int(v) => b.push_bind(v),
                Cell::Real(v) => b.push_bind(v),
                Cell::Text(v) => b.push_bind(v),
                Cell::Bytes(v) => b.push_bind(v),
                Cell::Flag(v) => b.push_bind(v),
            };
        }
    });
    q.build().execute(&mut *tx).await?;
    Ok(())
}
