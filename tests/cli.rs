//! The `recal` binary end to end: simulate to every format, navigate back, refuse bad input.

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
