//! Keyset pagination, shared by every list route: `limit` (default 100, at most 1000) and an
//! opaque `cursor` in, `{"items": […], "next_cursor": "…" | null}` out — or CSV (by `Accept:
//! text/csv`) with the next page in a `Link: <…>; rel="next"` header. A cursor names the route
//! that issued it and the sort key of the last row served, so a page costs one index range
//! scan however deep it is, and rows written meanwhile are neither skipped nor repeated.

use crate::service::http::problem::ApiError;
use axum::Json;
use axum::extract::{FromRequestParts, Query};
use axum::http::request::Parts;
use axum::http::{HeaderMap, HeaderValue, StatusCode, Uri, header};
use axum::response::{IntoResponse, Response};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use serde_json::Value;
use utoipa::{IntoParams, ToSchema};

pub const DEFAULT_LIMIT: i64 = 100;
pub const MAX_LIMIT: i64 = 1000;

/// The page parameters every list route takes.
#[derive(Debug, Default, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct PageQuery {
    /// Page size, 1–1000 (default 100).
    #[param(minimum = 1, maximum = 1000)]
    pub limit: Option<i64>,
    /// `next_cursor` of the previous page (or the `Link` header's, with CSV): opaque, only
    /// what this service issued.
    #[param(min_length = 1)]
    pub cursor: Option<String>,
    /// `csv`: the page as CSV, as `Accept: text/csv` asks (for a link, which cannot send a
    /// header); `json` (default).
    #[param(pattern = "^(json|csv)$")]
    pub format: Option<String>,
}

/// What a list route reads of its request: the page parameters, and the `Accept` header and
/// URI its page answers by (JSON or CSV; the next page's `Link`).
pub struct Listing {
    query: PageQuery,
    headers: HeaderMap,
    uri: Uri,
}

impl<S: Send + Sync> FromRequestParts<S> for Listing {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, state: &S) -> Result<Self, ApiError> {
        let Query(query) = Query::<PageQuery>::from_request_parts(parts, state).await?;
        Ok(Listing {
            query,
            headers: parts.headers.clone(),
            uri: parts.uri.clone(),
        })
    }
}

impl Listing {
    /// The validated page request of route `route` ([`PageQuery::request`]).
    pub fn request<K: DeserializeOwned>(
        &self,
        route: &'static str,
    ) -> Result<PageRequest<K>, ApiError> {
        self.query.request(route)
    }

    /// The page as the client asked for it ([`respond_as`]), `format=csv` counting as
    /// `Accept: text/csv`.
    pub fn respond<T: Serialize>(&self, page: Page<T>) -> Response {
        let csv = self.query.csv_format().unwrap_or(false) || wants_csv(&self.headers);
        respond_as(csv, &self.uri, page)
    }
}

/// One page of a list.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct Page<T> {
    pub items: Vec<T>,
    /// Pass as `cursor` for the next page; `null` on the last page.
    pub next_cursor: Option<String>,
}

/// A validated page request: how many rows, and the sort key to continue after.
#[derive(Debug)]
pub struct PageRequest<K> {
    pub limit: i64,
    pub after: Option<K>,
    route: &'static str,
}

#[derive(Serialize, Deserialize)]
struct Cursor<K> {
    r: String,
    k: K,
}

fn invalid(detail: impl Into<String>) -> ApiError {
    ApiError::bad_request("invalid-query", detail)
}

impl PageQuery {
    /// Checks `limit` and decodes `cursor` for the route `route` (a cursor another route
    /// issued is refused, not misread).
    pub fn request<K: DeserializeOwned>(
        &self,
        route: &'static str,
    ) -> Result<PageRequest<K>, ApiError> {
        self.csv_format()?;
        let limit = self.limit.unwrap_or(DEFAULT_LIMIT);
        if !(1..=MAX_LIMIT).contains(&limit) {
            return Err(invalid(format!(
                "limit must be 1–{MAX_LIMIT}, found {limit}"
            )));
        }
        let after = match &self.cursor {
            None => None,
            Some(c) => Some(decode::<K>(c, route)?),
        };
        Ok(PageRequest {
            limit,
            after,
            route,
        })
    }
}

impl PageQuery {
    /// Whether `format` asks for CSV (`json` or absent: no; anything else, empty included,
    /// refused as the document's pattern says).
    pub fn csv_format(&self) -> Result<bool, ApiError> {
        match self.format.as_deref() {
            None | Some("json") => Ok(false),
            Some("csv") => Ok(true),
            Some(other) => Err(invalid(format!(
                "format must be json or csv, found `{}`",
                crate::log::error::excerpt(other)
            ))),
        }
    }
}

fn decode<K: DeserializeOwned>(c: &str, route: &'static str) -> Result<K, ApiError> {
    let not_ours = || invalid("cursor is not one this service issued");
    if c.len() > 2048 {
        return Err(not_ours());
    }
    let raw = hex::decode(c).map_err(|_| not_ours())?;
    let cur: Cursor<K> = serde_json::from_slice(&raw).map_err(|_| not_ours())?;
    if cur.r != route {
        return Err(invalid(format!(
            "cursor was issued by another list (`{}`), not this one (`{route}`)",
            cur.r
        )));
    }
    Ok(cur.k)
}

impl<K: Serialize> PageRequest<K> {
    /// How many rows to ask the store for: one more than the page, to know whether another
    /// page follows.
    pub fn fetch(&self) -> i64 {
        self.limit + 1
    }

    /// The page of `rows` (fetched with [`fetch`](Self::fetch)), its cursor made from the
    /// sort key of the last row kept.
    pub fn page<R, T>(
        &self,
        mut rows: Vec<R>,
        key: impl Fn(&R) -> K,
        item: impl FnMut(R) -> T,
    ) -> Result<Page<T>, ApiError> {
        let more = rows.len() as i64 > self.limit;
        rows.truncate(usize::try_from(self.limit).unwrap_or(0));
        let next_cursor = match rows.last() {
            Some(r) if more => Some(self.cursor_after(key(r))?),
            _ => None,
        };
        Ok(Page {
            items: rows.into_iter().map(item).collect(),
            next_cursor,
        })
    }

    fn cursor_after(&self, k: K) -> Result<String, ApiError> {
        let c = Cursor {
            r: self.route.to_string(),
            k,
        };
        serde_json::to_vec(&c)
            .map(hex::encode)
            .map_err(|e| ApiError::internal(format!("writing a page cursor: {e}")))
    }
}

/// Whether the request's `Accept` asks for CSV.
pub fn wants_csv(headers: &HeaderMap) -> bool {
    headers
        .get(header::ACCEPT)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.contains("text/csv"))
}

/// The request's own path and query with `cursor` replaced: the next page's relative link.
fn next_link(uri: &Uri, cursor: &str) -> String {
    let mut pairs: Vec<(String, String)> = uri
        .query()
        .map(|q| {
            url_pairs(q)
                .filter(|(k, _)| k != "cursor")
                .collect::<Vec<_>>()
        })
        .unwrap_or_default();
    pairs.push(("cursor".into(), cursor.into()));
    let query = pairs
        .iter()
        .map(|(k, v)| format!("{}={}", encode_component(k), encode_component(v)))
        .collect::<Vec<_>>()
        .join("&");
    format!("{}?{query}", uri.path())
}

fn url_pairs(q: &str) -> impl Iterator<Item = (String, String)> + '_ {
    q.split('&').filter(|p| !p.is_empty()).map(|p| {
        let (k, v) = p.split_once('=').unwrap_or((p, ""));
        (decode_component(k), decode_component(v))
    })
}

fn decode_component(s: &str) -> String {
    let bytes = s.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        match bytes[i] {
            b'+' => out.push(b' '),
            b'%' if i + 2 < bytes.len() => match hex::decode(&bytes[i + 1..i + 3]) {
                Ok(b) => {
                    out.push(b[0]);
                    i += 2;
                }
                Err(_) => out.push(b'%'),
            },
            b => out.push(b),
        }
        i += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}

/// A URL query component, percent-encoded (RFC 3986 unreserved characters kept).
pub fn encode_component(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for b in s.bytes() {
        if b.is_ascii_alphanumeric() || b"-._~".contains(&b) {
            out.push(b as char);
        } else {
            out.push_str(&format!("%{b:02X}"));
        }
    }
    out
}

/// A page as JSON, or as CSV when `csv`, with the next page in a `Link` header (given with
/// JSON too, for clients that follow links).
fn respond_as<T: Serialize>(csv: bool, uri: &Uri, page: Page<T>) -> Response {
    let link = page
        .next_cursor
        .as_deref()
        .map(|c| format!("<{}>; rel=\"next\"", next_link(uri, c)))
        .and_then(|l| HeaderValue::from_str(&l).ok());
    let mut r = if csv {
        match csv_of(&page.items) {
            Ok(csv) => (
                StatusCode::OK,
                [(header::CONTENT_TYPE, "text/csv; charset=utf-8")],
                csv,
            )
                .into_response(),
            Err(e) => return e.into_response(),
        }
    } else {
        Json(page).into_response()
    };
    if let Some(l) = link {
        r.headers_mut().insert(header::LINK, l);
    }
    r
}

/// A CSV document (RFC 4180, through the `csv` crate: a field is quoted when it holds a comma,
/// quote or line break) from its header and rows of text fields.
pub fn csv_table<H, R>(header: H, rows: impl IntoIterator<Item = R>) -> Result<String, ApiError>
where
    H: IntoIterator,
    H::Item: AsRef<[u8]>,
    R: IntoIterator,
    R::Item: AsRef<[u8]>,
{
    let mut w = csv::WriterBuilder::new()
        .terminator(csv::Terminator::Any(b'\n'))
        .from_writer(Vec::new());
    w.write_record(header).map_err(csv_failed)?;
    for row in rows {
        w.write_record(row).map_err(csv_failed)?;
    }
    csv_text(w)
}

/// The text of a finished CSV writer.
pub fn csv_text(w: csv::Writer<Vec<u8>>) -> Result<String, ApiError> {
    let bytes = w
        .into_inner()
        .map_err(|e| ApiError::internal(format!("writing CSV: {}", e.error())))?;
    String::from_utf8(bytes).map_err(|e| ApiError::internal(format!("CSV not UTF-8: {e}")))
}

/// A CSV writer that failed (a bug or out of memory, never the client's doing).
pub fn csv_failed(e: csv::Error) -> ApiError {
    ApiError::internal(format!("writing CSV: {e}"))
}

/// Rows of any serialisable items as CSV: nested objects flattened into dotted column names
/// (`installation.aircraft_registration`), a vector's components named with their unit last
/// (`estimate.gyro_drift_x_deg_h`), lists as their JSON text, `null` as empty. The
/// columns are the fields in the order the first item that has them gives; a field that is
/// `null` in one row and an object in another appears as the object's columns.
pub fn csv_of<T: Serialize>(items: &[T]) -> Result<String, ApiError> {
    let mut rows: Vec<Vec<(String, String)>> = Vec::with_capacity(items.len());
    for it in items {
        let value = serde_json::to_value(it)
            .map_err(|e| ApiError::internal(format!("serialising a CSV row: {e}")))?;
        let mut cells = Vec::new();
        flatten("", &value, &mut cells);
        rows.push(cells);
    }
    let mut columns: Vec<String> = Vec::new();
    for row in &rows {
        for (k, _) in row {
            if !columns.contains(k) {
                columns.push(k.clone());
            }
        }
    }
    // A field that is `null` in one row and an object in another is its sub-columns.
    let parents: Vec<String> = columns
        .iter()
        .filter(|c| columns.iter().any(|d| d.starts_with(&format!("{c}."))))
        .cloned()
        .collect();
    columns.retain(|c| !parents.contains(c));
    let lines = rows.iter().map(|row| {
        columns.iter().map(move |c| {
            row.iter()
                .find(|(k, _)| k == c)
                .map_or("", |(_, v)| v.as_str())
        })
    });
    csv_table(&columns, lines)
}

/// The dotted path of member `key` inside `prefix` (`""` is the document itself): the CSV
/// column names and the field a body problem names.
pub fn dotted(prefix: &str, key: &str) -> String {
    if prefix.is_empty() {
        key.to_string()
    } else {
        format!("{prefix}.{key}")
    }
}

/// Unit suffixes of the wire's field names, longest first.
const UNIT_SUFFIXES: [&str; 6] = ["deg_h", "ug", "m2", "m", "rad", "s"];

/// The components a vector field is made of (`Xyz`, `Xz`, `NorthEast`, `LatLon`).
const AXES: [&str; 7] = ["x", "y", "z", "north", "east", "lat", "lon"];

/// A vector component's column: its unit moved last, so every column names its own unit
/// (`gyro_drift_deg_h` . `x` → `gyro_drift_x_deg_h`); other members are dotted.
fn member_column(prefix: &str, key: &str, all_axes: bool) -> String {
    let unit = UNIT_SUFFIXES
        .iter()
        .find(|u| prefix.len() > u.len() + 1 && prefix.ends_with(&format!("_{u}")));
    match unit {
        Some(u) if all_axes => {
            format!("{}_{key}_{u}", &prefix[..prefix.len() - u.len() - 1])
        }
        _ => dotted(prefix, key),
    }
}

fn flatten(prefix: &str, v: &Value, out: &mut Vec<(String, String)>) {
    match v {
        Value::Object(m) => {
            let all_axes = !m.is_empty() && m.keys().all(|k| AXES.contains(&k.as_str()));
            for (k, v) in m {
                flatten(&member_column(prefix, k, all_axes), v, out);
            }
        }
        Value::Null => out.push((prefix.to_string(), String::new())),
        Value::String(s) => out.push((prefix.to_string(), s.clone())),
        Value::Array(_) | Value::Bool(_) | Value::Number(_) => {
            out.push((prefix.to_string(), v.to_string()))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn req(limit: Option<i64>, cursor: Option<String>) -> PageQuery {
        PageQuery {
            limit,
            cursor,
            format: None,
        }
    }

    #[test]
    fn format_is_json_or_csv_and_nothing_else() {
        let with = |f: Option<&str>| PageQuery {
            format: f.map(String::from),
            ..req(None, None)
        };
        assert_eq!(with(None).csv_format().ok(), Some(false));
        assert_eq!(with(Some("json")).csv_format().ok(), Some(false));
        assert_eq!(with(Some("csv")).csv_format().ok(), Some(true));
        for bad in ["", "CSV", "xml"] {
            assert!(
                with(Some(bad)).request::<String>("units").is_err(),
                "{bad:?}"
            );
        }
    }

    #[test]
    fn limit_is_bounded() {
        assert!(req(Some(0), None).request::<String>("units").is_err());
        assert!(req(Some(1001), None).request::<String>("units").is_err());
        assert_eq!(
            req(None, None).request::<String>("units").unwrap().limit,
            100
        );
    }

    #[test]
    fn cursor_round_trips_and_is_bound_to_its_route() {
        let r = req(Some(2), None)
            .request::<(String, i64)>("flights")
            .unwrap();
        let p = r
            .page(
                vec![
                    ("a".to_string(), 1),
                    ("b".to_string(), 2),
                    ("c".to_string(), 3),
                ],
                |x| x.clone(),
                |x| x.0,
            )
            .unwrap();
        assert_eq!(p.items, vec!["a", "b"]);
        let c = p.next_cursor.unwrap();
        let back = req(None, Some(c.clone()))
            .request::<(String, i64)>("flights")
            .unwrap();
        assert_eq!(back.after, Some(("b".to_string(), 2)));
        assert!(
            req(None, Some(c))
                .request::<(String, i64)>("audit")
                .is_err()
        );
        assert!(
            req(None, Some("zz".into()))
                .request::<String>("units")
                .is_err()
        );
    }

    #[test]
    fn last_page_has_no_cursor() {
        let r = req(Some(3), None).request::<i64>("audit").unwrap();
        let p = r.page(vec![1, 2, 3], |x| *x, |x| x).unwrap();
        assert!(p.next_cursor.is_none());
    }

    #[test]
    fn next_link_keeps_filters_and_replaces_cursor() {
        let uri: Uri = "/v1/fleet/alerts?kind=over_limit&cursor=ab&limit=5"
            .parse()
            .unwrap();
        assert_eq!(
            next_link(&uri, "cd"),
            "/v1/fleet/alerts?kind=over_limit&limit=5&cursor=cd"
        );
        let uri: Uri = "/v1/units?aircraft=UR%20X".parse().unwrap();
        assert_eq!(next_link(&uri, "01"), "/v1/units?aircraft=UR%20X&cursor=01");
    }

    #[test]
    fn csv_flattens_nested_fields() {
        #[derive(Serialize)]
        struct In {
            reg: String,
            pos: i64,
        }
        #[derive(Serialize)]
        struct U {
            serial: String,
            installation: Option<In>,
            tags: Vec<i64>,
        }
        let csv = csv_of(&[
            U {
                serial: "SN,1".into(),
                installation: None,
                tags: vec![1, 2],
            },
            U {
                serial: "SN2".into(),
                installation: Some(In {
                    reg: "UR-A".into(),
                    pos: 1,
                }),
                tags: vec![],
            },
        ])
        .unwrap();
        assert_eq!(
            csv,
            "serial,tags,installation.reg,installation.pos\n\"SN,1\",\"[1,2]\",,\nSN2,[],UR-A,1\n"
        );
    }

    #[test]
    fn csv_names_every_vector_component_with_its_unit_last() {
        let item = serde_json::json!({
            "estimate": {
                "gyro_drift_deg_h": {"x": 0.01, "y": 0.02, "z": 0.03},
                "accel_bias_ug": {"x": 40.0, "z": -5.0},
                "final_position_error_m": {"north": 100.0, "east": -50.0},
                "duration_s": 3600.0,
                "step": {"gyro_max_deg_h": 0.1},
            }
        });
        let header = csv_of(&[item]).unwrap().lines().next().unwrap().to_string();
        assert_eq!(
            header,
            "estimate.gyro_drift_x_deg_h,estimate.gyro_drift_y_deg_h,estimate.gyro_drift_z_deg_h,\
             estimate.accel_bias_x_ug,estimate.accel_bias_z_ug,\
             estimate.final_position_error_north_m,estimate.final_position_error_east_m,\
             estimate.duration_s,estimate.step.gyro_max_deg_h"
        );
    }
}
