//! The dashboard in a real browser: headless Chromium (Debian `chromium`) loads the fleet page
//! of a seeded service, the rendered DOM must carry the inline SVG bias bars and an alert, and
//! a screenshot is saved to `target/browser/fleet.png`; a calibration certificate renders
//! (`target/browser/certificate.png`); every page is shot at 1400 and 400 px and, on the
//! phone, must not scroll sideways. Under CI a missing browser fails.

use super::support::*;
use recal::log::LogFormat;
use std::process::Command;

fn chromium() -> Option<String> {
    ["chromium", "chromium-browser", "google-chrome"]
        .into_iter()
        .find(|b| {
            Command::new(b)
                .arg("--version")
                .output()
                .is_ok_and(|o| o.status.success())
        })
        .map(String::from)
}

fn headless(
    browser: &str,
    profile: &std::path::Path,
    extra: &[&str],
    url: &str,
) -> std::process::Output {
    Command::new(browser)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-background-networking",
            "--disable-component-update",
            "--no-first-run",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .args(extra)
        .arg(url)
        .output()
        .unwrap()
}

/// Page `html` in a frame `width` px wide (headless Chromium's windows are at least 500 px
/// wide, a phone is 400): the page's own markup and inline CSS as the frame's document, with
/// one measuring script appended that writes the frame's document scroll width and inner
/// width into the outer title. The served pages' CSP allows no script; a file has no CSP.
fn framed(html: &str, width: u32) -> String {
    let probe = "<script>parent.document.title='W '+document.documentElement.scrollWidth+' '+window.innerWidth;</script>";
    let inner = html
        .replace("</body>", &format!("{probe}</body>"))
        .replace('&', "&amp;")
        .replace('"', "&quot;");
    format!(
        "<!DOCTYPE html><html><head><title>-</title><style>body{{margin:0}}iframe{{border:0}}</style></head><body><iframe width=\"{width}\" height=\"1200\" srcdoc=\"{inner}\"></iframe></body></html>"
    )
}

/// How wide page `html` lays out `width` px wide, as the browser measures it: `(document
/// scroll width, frame inner width)`; and a screenshot of it to `png`.
fn layout_width(
    browser: &str,
    profile: &std::path::Path,
    html: &str,
    width: u32,
    png: &std::path::Path,
) -> (i64, i64) {
    std::fs::create_dir_all(profile).unwrap();
    let file = profile.join(format!("framed-{width}.html"));
    std::fs::write(&file, framed(html, width)).unwrap();
    let url = format!("file://{}", file.display());
    let window = format!("--window-size={},1200", width.max(500));
    let out = headless(
        browser,
        &profile.join(format!("layout-{width}")),
        &["--dump-dom", &window],
        &url,
    );
    let dom = String::from_utf8_lossy(&out.stdout).to_string();
    let title = dom
        .split("<title>W ")
        .nth(1)
        .and_then(|t| t.split("</title>").next())
        .unwrap_or_else(|| panic!("no measure in {dom:.400}"));
    let mut n = title.split(' ').map(|v| v.parse::<i64>().unwrap());
    let shot = format!("--screenshot={}", png.display());
    let out = headless(
        browser,
        &profile.join(format!("shot-{width}")),
        &[&shot, &window],
        &url,
    );
    assert!(out.status.success(), "screenshot {}", png.display());
    (n.next().unwrap(), n.next().unwrap())
}

/// Every dashboard page at 1400 px and on a phone (400 px): a screenshot of each, and at
/// 400 px the page does not scroll sideways — wide tables scroll in their own box, plots
/// scale.
async fn fits_a_phone(
    app: &TestApp,
    browser: &str,
    profile: &std::path::Path,
    pages: &[(&str, String)],
) {
    let shots = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("target/browser");
    std::fs::create_dir_all(&shots).unwrap();
    // The probe can fail: 900 px of content in the phone's frame is measured as such.
    let (b, p, png) = (
        browser.to_string(),
        profile.join("too-wide"),
        shots.join("too-wide-400.png"),
    );
    let (scroll, _) = tokio::task::spawn_blocking(move || {
        layout_width(
            &b,
            &p,
            "<html><body><div style=\"width:900px\">wide</div></body></html>",
            400,
            &png,
        )
    })
    .await
    .unwrap();
    assert!(scroll >= 900, "the probe sees a too-wide page: {scroll}");
    for (name, path) in pages {
        let html = reqwest::get(app.url(path))
            .await
            .unwrap()
            .text()
            .await
            .unwrap();
        for width in [1400, 400] {
            let png = shots.join(format!("{name}-{width}.png"));
            let (b, p, h) = (browser.to_string(), profile.join(name), html.clone());
            let (scroll, inner) =
                tokio::task::spawn_blocking(move || layout_width(&b, &p, &h, width, &png))
                    .await
                    .unwrap();
            assert_eq!(
                inner,
                i64::from(width),
                "{name}: the frame is {width} px wide"
            );
            if width == 400 {
                assert!(
                    scroll <= inner,
                    "{name} at 400 px scrolls sideways: {scroll} px of content"
                );
            }
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_fleet_page_renders_plots_and_alerts_in_a_real_browser() {
    let Some(browser) = chromium() else {
        assert!(
            std::env::var_os("CI").is_none(),
            "CI needs chromium (apt-get install chromium); scripts/test installs it"
        );
        eprintln!("chromium not installed: skipping the browser test outside CI");
        return;
    };
    // As `recal demo` serves it: auth off, so that the browser needs no sign-in (sign-in,
    // the session cookie and CSRF are tested over HTTP in `access.rs`).
    let app = spawn_app_with(|c| c.auth = recal::service::config::AuthMode::Off).await;
    app.unit_on_aircraft("SN-8008", "UR-PSH").await;
    // Logs of early November: the unit is silent by now, which the page must show.
    let mut flight_id = String::new();
    for day in [1, 2] {
        let log = flight_log(
            "SN-8008",
            &format!("2026-11-0{day}T06:00:00Z"),
            "table1:1",
            None,
            LogFormat::Binary,
        );
        let r = app.upload("SN-8008", zstd(&log), "application/zstd").await;
        let f = app
            .wait_done(r.headers()["location"].to_str().unwrap())
            .await;
        flight_id = f["id"].as_str().unwrap().to_string();
    }
    let url = app.url("/");
    let profile = tempfile::tempdir().unwrap();
    let (b, p, u) = (browser.clone(), profile.path().to_path_buf(), url.clone());
    let dom =
        tokio::task::spawn_blocking(move || headless(&b, &p.join("dom"), &["--dump-dom"], &u))
            .await
            .unwrap();
    assert!(
        dom.status.success(),
        "{}",
        String::from_utf8_lossy(&dom.stderr)
    );
    let dom = String::from_utf8_lossy(&dom.stdout).to_string();
    assert!(dom.contains("<title>Fleet — recal</title>"), "{dom:.500}");
    assert!(
        dom.matches("<svg").count() >= 5,
        "bias-against-limit bars are inline SVG"
    );
    assert!(
        dom.contains("role=\"img\"") && dom.contains("aria-label=\"gyro_x: "),
        "plots have text alternatives"
    );
    assert!(
        dom.contains("class=\"badge info\"") && dom.contains("silent unit"),
        "an alert is shown"
    );
    assert!(dom.contains("href=\"ui/units/SN-8008\""), "relative links");
    let shot = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("target/browser");
    std::fs::create_dir_all(&shot).unwrap();
    let png = shot.join("fleet.png");
    let arg = format!("--screenshot={}", png.display());
    let (b, p) = (browser, profile.path().to_path_buf());
    let out = tokio::task::spawn_blocking(move || {
        headless(&b, &p.join("shot"), &[&arg, "--window-size=1400,900"], &url)
    })
    .await
    .unwrap();
    assert!(out.status.success());
    assert!(
        std::fs::metadata(&png).unwrap().len() > 10_000,
        "a screenshot with content"
    );
    // The unit page: one plot per sensor.
    let unit_url = app.url("/ui/units/SN-8008");
    let p = profile.path().join("unit");
    let b = chromium().unwrap();
    let dom = tokio::task::spawn_blocking(move || headless(&b, &p, &["--dump-dom"], &unit_url))
        .await
        .unwrap();
    let dom = String::from_utf8_lossy(&dom.stdout).to_string();
    assert_eq!(dom.matches("<figure>").count(), 5, "one plot per sensor");

    // A published set and a flight flown with it: the unit page shows the adjustment, and
    // its calibration certificate renders with as found, as left (k = 2) and the verification.
    let v = app
        .propose("SN-8008", [0.001, 0.0, 0.0], [2.0, 0.0, 1.0])
        .await;
    let r = app.publish("SN-8008", v, "WO-CERT-1").await;
    assert_eq!(r.status(), 200, "within the approval bound");
    let after = time::OffsetDateTime::now_utc() + time::Duration::minutes(1);
    let log = flight_log_of(&Flight {
        compensation_version: Some(v as u64),
        ..Flight::new(
            "SN-8008",
            &after
                .format(&time::format_description::well_known::Rfc3339)
                .unwrap(),
            recal::sim::sensors::BiasSet::named("table1:1").unwrap(),
        )
    });
    let r = app.upload("SN-8008", zstd(&log), "application/zstd").await;
    let verifying = app
        .wait_done(r.headers()["location"].to_str().unwrap())
        .await;
    let unit_html = reqwest::get(app.url("/ui/units/SN-8008"))
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert!(unit_html.contains("As found (fused)"), "{unit_html:.600}");
    let link = format!("SN-8008/compensation/{v}/certificate");
    assert!(
        unit_html.contains(&format!("href=\"{link}\"")),
        "linked as Certificate"
    );
    let cert_url = app.url(&format!("/ui/units/{link}"));
    let (b, p, u) = (
        chromium().unwrap(),
        profile.path().join("cert"),
        cert_url.clone(),
    );
    let dom = tokio::task::spawn_blocking(move || headless(&b, &p, &["--dump-dom"], &u))
        .await
        .unwrap();
    let dom = String::from_utf8_lossy(&dom.stdout).to_string();
    for needle in [
        &format!("Calibration certificate — SN-8008 version {v}"),
        "UR-PSH",
        "WO-CERT-1",
        "k = 2",
        "fingerprint",
        "recal verify-compensation",
        verifying["id"].as_str().unwrap(),
    ] {
        assert!(
            dom.contains(needle),
            "certificate lacks {needle}: {dom:.3000}"
        );
    }
    let png = shot.join("certificate.png");
    let arg = format!("--screenshot={}", png.display());
    let (b, p) = (chromium().unwrap(), profile.path().join("cert-shot"));
    let out = tokio::task::spawn_blocking(move || {
        headless(&b, &p, &[&arg, "--window-size=1400,1200"], &cert_url)
    })
    .await
    .unwrap();
    assert!(out.status.success());
    // Every page at 1400 px and 400 px.
    let flight_path = format!("/ui/flights/{}", verifying["id"].as_str().unwrap());
    fits_a_phone(
        &app,
        &chromium().unwrap(),
        &profile.path().join("phone"),
        &[
            ("fleet", "/".to_string()),
            ("unit", "/ui/units/SN-8008".to_string()),
            ("flight", flight_path),
            ("certificate", format!("/ui/units/{link}")),
        ],
    )
    .await;
    // A version never published has no certificate.
    let proposal = app.propose("SN-8008", [0.0; 3], [0.0; 3]).await;
    let r = reqwest::get(app.url(&format!(
        "/ui/units/SN-8008/compensation/{proposal}/certificate"
    )))
    .await
    .unwrap();
    assert_eq!(r.status(), 404);

    // No page needs a raw log (issue 11): with the log store emptied, every page and the
    // trend still answer, and the flight page still draws the ground track the worker stored.
    app.empty_log_store().await;
    let flight_page = reqwest::get(app.url(&format!("/ui/flights/{flight_id}")))
        .await
        .unwrap();
    assert_eq!(flight_page.status(), 200);
    let html = flight_page.text().await.unwrap();
    assert!(html.contains("Ground track"), "{html:.800}");
    for path in [
        "/",
        "/ui/units/SN-8008",
        "/v1/units/SN-8008/trend",
        "/v1/fleet/alerts",
    ] {
        let r = reqwest::get(app.url(path)).await.unwrap();
        assert_eq!(r.status(), 200, "{path}");
    }
    app.stop().await;
}
