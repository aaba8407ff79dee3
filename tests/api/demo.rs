//! `recal demo` as an operator runs it: the real binary seeds its fleet over HTTP, following
//! every list's cursors, and ends with each unit's latest fused proposal published or
//! waiting for approval.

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
async fn the_demo_seeds_its_fleet_and_publishes_each_units_latest_fused_proposal() {
    let dir = tempfile::tempdir().unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_recal"))
        .args(["demo", "--bind", "127.0.0.1:0", "--flights-per-unit", "2"])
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
    for u in &serials {
        let history = all_items(
            &client,
            &base,
            &format!("/v1/units/{u}/compensation/history"),
            1,
        )
        .await;
        let latest = history
            .iter()
            .find(|c| c["source"] == "fused")
            .unwrap_or_else(|| panic!("{u}: no fused proposal in {history:?}"));
        let published = latest["status"] == "published";
        let pending = latest["status"] == "proposed" && latest["approval"].is_object();
        assert!(published || pending, "{u}: latest fused version {latest}");
    }
    // The alert list pages like every list.
    let alerts = all_items(&client, &base, "/v1/fleet/alerts", 2).await;
    for a in &alerts {
        assert!(serials.contains(&a["unit_serial"].as_str().unwrap()), "{a}");
    }
    let stop = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(stop.success());
    let status = child.wait().unwrap();
    assert!(status.success(), "the demo ended with {status}");
}
