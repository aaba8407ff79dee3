//! The `recal` binary end to end: simulate to every format, navigate back, refuse bad input.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    clippy::cast_possible_truncation,
    reason = "a test reports by failing; the crate's lints are for its own code"
)]

use std::process::Command;

fn recal(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_recal"))
        .args(args)
        .output()
        .expect("run recal")
}

fn stdout(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// The number after `label` on the line that contains it.
fn figure(text: &str, label: &str) -> f64 {
    let line = text
        .lines()
        .find(|l| l.contains(label))
        .unwrap_or_else(|| panic!("no `{label}` in {text}"));
    line.split_whitespace()
        .filter_map(|w| w.parse::<f64>().ok())
        .next()
        .unwrap_or_else(|| panic!("no number in `{line}`"))
}

#[test]
fn a_simulated_binary_zstd_increment_log_navigates_back_onto_its_truth() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("f.rlog.zst");
    let truth = dir.path().join("t.csv");
    let traj = dir.path().join("traj.csv.gz");
    let o = recal(&[
        "simulate",
        "--profile",
        "hop-1h",
        "--sample-kind",
        "increment",
        "--earth",
        "sphere",
        "-o",
        log.to_str().unwrap(),
        "--truth",
        truth.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = recal(&[
        "navigate",
        log.to_str().unwrap(),
        "--truth",
        truth.to_str().unwrap(),
        "--out",
        traj.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = stdout(&o);
    assert!(figure(&text, "position ") < 0.05, "{text}");
    assert!(figure(&text, "attitude ") < 1e-9, "{text}");
    let written = recal::log::truth::read_truth(flate2::read::GzDecoder::new(
        std::fs::File::open(&traj).unwrap(),
    ))
    .unwrap();
    let expected = recal::log::truth::read_truth(std::fs::File::open(&truth).unwrap()).unwrap();
    assert_eq!(written.rows.len(), expected.rows.len());
    assert!((expected.rows.last().unwrap().t_s - 3600.0).abs() < 1.0);
}

#[test]
fn without_a_truth_file_navigate_aligns_over_the_initial_rest_window() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("f.csv");
    let o = recal(&[
        "simulate",
        "--profile",
        "hop-1h",
        "-o",
        log.to_str().unwrap(),
    ]);
    assert!(o.status.success());
    let o = recal(&["navigate", log.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stderr).contains("aligned over the initial rest window"));
    assert!(stdout(&o).contains("final state"));
}

#[test]
fn bad_arguments_and_bad_logs_exit_non_zero_with_a_reason() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.csv");
    let o = recal(&["simulate", "--profile", "nope", "-o", out.to_str().unwrap()]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("unknown profile `nope`"));
    std::fs::write(&out, "# recal-log: 1\n# unit_serial: A\nt_s\n").unwrap();
    let o = recal(&["navigate", out.to_str().unwrap()]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("line 3") && err.contains("started_at"),
        "{err}"
    );
}

#[test]
fn calibrate_json_is_one_document_with_the_named_fields_and_matches_the_library() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("f.rlog.zst");
    let o = recal(&[
        "simulate",
        "--profile",
        "hop-1h",
        "--route-seed",
        "4",
        "--sensors",
        "table2:10",
        "-o",
        log.to_str().unwrap(),
    ]);
    assert!(o.status.success());
    let o = recal(&[
        "calibrate",
        log.to_str().unwrap(),
        "--sensor-class",
        "navigation",
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value =
        serde_json::from_slice(&o.stdout).expect("exactly one JSON document");
    for path in [
        "/gyro_drift_deg_h/x",
        "/gyro_drift_deg_h/y",
        "/gyro_drift_deg_h/z",
        "/accel_bias_ug/x",
        "/accel_bias_ug/z",
        "/final_position_error_m/north",
        "/final_position_error_m/east",
        "/corrected_final_position_deg/lat",
        "/corrected_final_position_deg/lon",
        "/condition_number",
        "/iterations",
        "/sigma/gyro_drift_deg_h/x",
        "/sigma/accel_bias_ug/z",
        "/sigma/final_position_error_m/north",
        "/rest_windows_s/initial/1",
        "/rest_windows_s/final/0",
    ] {
        assert!(
            v.pointer(path).is_some_and(|x| x.is_number()),
            "{path} missing in {v}"
        );
    }
    assert!((v["gyro_drift_deg_h"]["x"].as_f64().unwrap() + 0.05).abs() < 1e-5);
    assert!((v["accel_bias_ug"]["x"].as_f64().unwrap() - 400.0).abs() < 0.01);
    let parsed = recal::log::read_log_file(&log).unwrap();
    let e = recal::calibrate(&parsed, &Default::default()).unwrap();
    assert_eq!(v["gyro_drift_rad_s"]["y"].as_f64().unwrap(), e.epsilon[1]);
    // The SVD may round differently between the binary and this test's build: 1e-12 relative.
    assert!((v["condition_number"].as_f64().unwrap() / e.condition_number - 1.0).abs() < 1e-12);
    // Without noise levels there is no sigma.
    let o = recal(&[
        "calibrate",
        log.to_str().unwrap(),
        "--json",
        "--variant",
        "paper",
    ]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(v.get("sigma").is_none());
    assert_eq!(v["variant"], "paper");
    assert_eq!(v["iterations"], 1);
}

/// The one `error:` line of a refused command; fails when there is not exactly one.
fn the_error_line(o: &std::process::Output) -> String {
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    let lines: Vec<&str> = err.lines().filter(|l| l.starts_with("error:")).collect();
    assert_eq!(lines.len(), 1, "{err}");
    lines[0].to_string()
}

#[test]
fn each_cause_of_a_refusal_is_said_once() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("missing.csv");
    let line = the_error_line(&recal(&["calibrate", missing.to_str().unwrap()]));
    assert_eq!(
        line.matches("No such file or directory").count(),
        1,
        "{line}"
    );
    assert!(
        line.contains("cannot open") && line.contains("missing.csv"),
        "{line}"
    );
    let bad_first = dir.path().join("bad-first.csv");
    std::fs::write(&bad_first, "t_s,gyro_x_rad_s\n0,0\n").unwrap();
    let line = the_error_line(&recal(&["calibrate", bad_first.to_str().unwrap()]));
    assert!(line.contains("line 1"), "{line}");
    assert_eq!(line.matches("line 1").count(), 1, "{line}");
    let unknown_column = dir.path().join("unknown-column.csv");
    std::fs::write(
        &unknown_column,
        "# recal-log: 1\n# unit_serial: A\n# started_at: 2026-12-01T06:00:00Z\n\
         # sample_rate_hz: 100\n# initial_lat_deg: 50\n# initial_lon_deg: 30\n\
         t_s,gyro_x_rad_s,gyro_y_rad_s,gyro_z_rad_s,accel_x_m_s2,accel_y_m_s2,accel_z_m_s2,baro_alt_m,wind_m_s\n",
    )
    .unwrap();
    let line = the_error_line(&recal(&["calibrate", unknown_column.to_str().unwrap()]));
    assert_eq!(line.matches("wind_m_s").count(), 1, "{line}");
}

#[test]
fn calibrate_refuses_a_log_without_a_final_rest_window_with_a_reason_and_non_zero_exit() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("f.csv.gz");
    let o = recal(&[
        "simulate",
        "--profile",
        "hop-1h",
        "--park-end-s",
        "47",
        "-o",
        log.to_str().unwrap(),
    ]);
    assert!(o.status.success());
    let o = recal(&["calibrate", log.to_str().unwrap(), "--json"]);
    assert!(!o.status.success());
    assert!(o.stdout.is_empty());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("no final rest window"), "{err}");
}

#[test]
fn a_database_url_the_build_cannot_serve_is_refused_without_echoing_it() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    for (flag, url, says) in [
        (
            "--database-url",
            "mysql://ops:s3cret@db/recal",
            "scheme `mysql`",
        ),
        // A PostgreSQL URL is served; one whose server is not there fails at the opening,
        // saying so, and no more echoes its password.
        (
            "--database",
            "postgres://ops:s3cret@127.0.0.1:1/recal",
            "opening the database",
        ),
    ] {
        let o = recal(&["keys", "list", "--data", data.to_str().unwrap(), flag, url]);
        assert!(!o.status.success(), "{flag} {url}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(says) && !err.contains("s3cret"), "{err}");
    }
    // The old flag name is the same flag: a sqlite URL works under either.
    let db = dir.path().join("other.db");
    for flag in ["--database", "--database-url"] {
        let url = format!("sqlite://{}", db.display());
        let o = recal(&["keys", "list", "--data", data.to_str().unwrap(), flag, &url]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    assert!(db.exists() && !data.join("recal.db").exists());
}

#[test]
fn a_logs_location_the_service_cannot_use_is_refused_with_what_is_wrong() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let data = data.to_str().unwrap();
    for (logs, says) in [
        ("gs://bucket/x", "not file:// or s3://"),
        ("s3://No_Such", "bucket name"),
        ("s3://recal-logs/a/../b", "`..`"),
    ] {
        let o = recal(&["serve", "--data", data, "--logs", logs]);
        assert!(!o.status.success(), "{logs}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            err.contains("--logs") && err.contains(says),
            "{logs}: {err}"
        );
    }
    // A log larger than a bucket can copy in one request is refused at start, by name.
    let o = recal(&[
        "serve",
        "--bind",
        "127.0.0.1:0",
        "--data",
        data,
        "--logs",
        "s3://recal-logs/fleet",
        "--max-upload-mb",
        "6000",
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("--max-upload-mb 6000") && err.contains("5120 MiB"),
        "{err}"
    );
    // A bucket that does not answer fails the start, naming the store, not the first upload.
    let closed = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let endpoint = format!("http://{}", closed.local_addr().unwrap());
    drop(closed);
    let o = Command::new(env!("CARGO_BIN_EXE_recal"))
        .args(["serve", "--bind", "127.0.0.1:0", "--data", data])
        .args([
            "--logs",
            "s3://recal-logs/fleet",
            "--s3-endpoint",
            &endpoint,
        ])
        .env("AWS_ALLOW_HTTP", "true")
        .env("AWS_ACCESS_KEY_ID", "test")
        .env("AWS_SECRET_ACCESS_KEY", "test")
        .env("AWS_REGION", "us-east-1")
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("opening the log store s3://recal-logs/fleet"),
        "{err}"
    );
}
