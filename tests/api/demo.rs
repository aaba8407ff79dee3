//! `recal demo` as an operator runs it: the real binary seeds its fleet over HTTP, following
//! every list's cursors, and ends with what a maintenance engineer's day needs to be shown:
//! every unit with a published set and its certificate, one overdue, one due soon, one
//! waiting for a second person, superseded proposals and a rejected flight — as the worklist
//! and its CSV export show them.

use serde_json::Value;
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Every item of a list, in pages of `limit`.
async fn all_items(client: &reqwest::Client, base: &str, path: &str, limit: usize) -> Vec<Value> {
    let mut out = Vec::new();
    let mut cursor: Option<String> = None;
    loop {
        let sep = if path.contains('?') { '&' } else { '?' };
        let url = match &cursor {
            None => format!("{base}{path}{sep}limit={limit}"),
            Some(c) => format!("{base}{path}{sep}limit={limit}&cursor={c}"),
        };
        let page: Value = client.get(&url).send().await.unwrap().json().await.unwrap();
        out.extend(page["items"].as_array().unwrap().iter().cloned());
        match page["next_cursor"].as_str() {
            Some(c) => cursor = Some(c.to_string()),
            None => return out,
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_demo_seeds_a_fleet_showing_every_state_of_the_worklist() {
    let dir = tempfile::tempdir().unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_recal"))
        .args(["demo", "--bind", "127.0.0.1:0", "--flights-per-unit", "3"])
        .arg("--data")
        .arg(dir.path())
        .env_remove("RECAL_BIND")
        .env_remove("RECAL_DATA")
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    let stdout = child.stdout.take().unwrap();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines() {
            if tx.send(line.unwrap_or_default()).is_err() {
                break;
            }
        }
    });
    let started = Instant::now();
    let mut base = None;
    loop {
        let line = rx
            .recv_timeout(Duration::from_secs(600).saturating_sub(started.elapsed()))
            .expect("the demo stopped or took more than 10 minutes to seed");
        if let Some(url) = line.strip_prefix("dashboard: ") {
            base = Some(url.trim_end_matches('/').to_string());
        }
        if line == "serving until Ctrl-C" {
            break;
        }
    }
    let base = base.expect("the demo names its dashboard");
    let client = reqwest::Client::new();
    // Pages of 5 cross page boundaries in a 12-unit fleet.
    let units = all_items(&client, &base, "/v1/units", 5).await;
    let serials: Vec<&str> = units
        .iter()
        .map(|u| u["serial"].as_str().unwrap())
        .collect();
    let expected: Vec<String> = (1..=12).map(|i| format!("SN-D{i:02}")).collect();
    assert_eq!(serials, expected);
    assert_eq!(units[0]["installation"]["aircraft_registration"], "UR-DMA");
    assert_eq!(units[0]["installation"]["position"], 1);
    let aircraft = all_items(&client, &base, "/v1/aircraft", 3).await;
    let regs: Vec<&str> = aircraft
        .iter()
        .map(|a| a["registration"].as_str().unwrap())
        .collect();
    assert_eq!(regs, ["UR-DMA", "UR-DMB", "UR-DMC", "UR-DMD"]);
    let mut superseded = 0;
    for u in &serials {
        let history = all_items(
            &client,
            &base,
            &format!("/v1/units/{u}/compensation/history"),
            1,
        )
        .await;
        superseded += history
            .iter()
            .filter(|c| c["status"] == "superseded")
            .count();
        let published = history
            .iter()
            .find(|c| c["status"] == "published")
            .unwrap_or_else(|| panic!("{u}: nothing published in {history:?}"));
        assert_eq!(published["source"], "fused", "{u}");
        let v = published["version"].as_i64().unwrap();
        let cert = client
            .get(format!("{base}/ui/units/{u}/compensation/{v}/certificate"))
            .send()
            .await
            .unwrap();
        assert_eq!(cert.status(), 200, "{u} version {v}");
        assert!(
            cert.text()
                .await
                .unwrap()
                .contains("Calibration certificate")
        );
    }
    assert!(
        superseded > 0,
        "the fleet filter's older proposals are superseded"
    );
    // The worklist as CSV, in due order: exactly the rows the page shows.
    let csv = client
        .get(format!("{base}/?sort=due&format=csv"))
        .send()
        .await
        .unwrap();
    assert!(
        csv.headers()["content-type"]
            .to_str()
            .unwrap()
            .starts_with("text/csv")
    );
    let text = csv.text().await.unwrap();
    let mut rows = csv::Reader::from_reader(text.as_bytes());
    let head = rows.headers().unwrap().clone();
    let col = |name: &str| head.iter().position(|h| h == name).unwrap();
    let rows: Vec<csv::StringRecord> = rows.records().map(Result::unwrap).collect();
    assert_eq!(rows.len(), 12, "{text}");
    let of = |serial: &str| {
        rows.iter()
            .find(|r| &r[col("unit_serial")] == serial)
            .unwrap_or_else(|| panic!("{serial} in {text}"))
    };
    assert_eq!(&of("SN-D01")[col("due_state")], "overdue", "{text}");
    assert_eq!(&of("SN-D02")[col("due_state")], "due_soon", "{text}");
    assert_eq!(&of("SN-D05")[col("due_state")], "current", "{text}");
    assert_eq!(&of("SN-D04")[col("pending_approvals")], "1", "{text}");
    assert!(&of("SN-D03")[col("flights_rejected")] != "0", "{text}");
    assert_eq!(&rows[0][col("unit_serial")], "SN-D01", "most overdue first");
    assert_eq!(&rows[1][col("unit_serial")], "SN-D02");
    // Any column sorts, either way: the column in force links to its reverse.
    let text_of = |path: &str| {
        let url = format!("{base}{path}");
        let client = &client;
        async move { client.get(url).send().await.unwrap().text().await.unwrap() }
    };
    let reversed = text_of("/?sort=-serial&format=csv").await;
    let first = reversed.lines().nth(1).unwrap_or_default();
    assert!(first.contains(",SN-D12,"), "{reversed}");
    let by_flagged = text_of("/?sort=flagged_flights").await;
    assert!(
        by_flagged.contains("aria-sort=\"descending\"")
            && by_flagged.contains("href=\"./?sort=-flagged_flights&amp;\""),
        "{by_flagged}"
    );
    // A search by serial prefix, case-insensitive, as the page's plain form sends it.
    let page = client
        .get(format!(
            "{base}/?q=sn-d1&aircraft=&part_number=&sensor_class=&kind=&sort=serial"
        ))
        .send()
        .await
        .unwrap();
    assert_eq!(page.status(), 200);
    let page = page.text().await.unwrap();
    assert!(
        page.contains("href=\"ui/units/SN-D10\"") && !page.contains("href=\"ui/units/SN-D01\"")
    );
    // The alert list pages like every list, and names the due states.
    let alerts = all_items(&client, &base, "/v1/fleet/alerts", 2).await;
    for a in &alerts {
        assert!(serials.contains(&a["unit_serial"].as_str().unwrap()), "{a}");
    }
    let has = |serial: &str, kind: &str| {
        alerts
            .iter()
            .any(|a| a["unit_serial"] == serial && a["kind"] == kind)
    };
    assert!(has("SN-D01", "calibration_overdue") && has("SN-D02", "calibration_due_soon"));
    let stop = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(stop.success());
    let status = child.wait().unwrap();
    assert!(status.success(), "the demo ended with {status}");
}
