//! The dashboard's shared markup: the page frame (style, site bar, sign-out), the CSRF field of
//! a session's forms, alert badges and the bias-against-limit bar. Every page is a `maud`
//! template, which escapes every spliced value: no hand-called escaping anywhere.

use crate::fleet::alerts::{AlertKind, Severity};
use crate::service::access::roles::Caller;
use crate::service::fleet::views::AlertJson;
use maud::{DOCTYPE, Markup, PreEscaped, html};

const STYLE: &str = "body{font-family:system-ui,sans-serif;margin:1.5rem;color:#222}table{border-collapse:collapse;margin:0.5rem 0 1.5rem}th,td{border-bottom:1px solid #ddd;padding:0.3rem 0.6rem;text-align:left;vertical-align:middle}th{background:#f3f3f3}.badge{display:inline-block;border-radius:0.6rem;padding:0.05rem 0.5rem;margin:0.1rem;font-size:0.85em;color:#fff;background:#b03a2e}.badge.warn{background:#b9770e}.badge.info{background:#566573}.ok{color:#1e8449}nav a{margin-right:1rem}figure{margin:0 0 1.5rem}figcaption{font-size:0.9em;color:#555}.scroll{overflow-x:auto;max-width:100%}figure svg{max-width:100%;height:auto}pre,code{white-space:pre-wrap;overflow-wrap:anywhere}label{display:inline-block;margin:0.15rem 0}@media (max-width:600px){body{margin:0.5rem}}";

/// A whole page. `root` is the relative path back to `/` ("" on the fleet page, "../../" on a
/// unit or flight page); with a signed-in session the bar names the caller and offers sign-out.
pub fn page(title: &str, root: &str, who: Option<&Caller>, body: Markup) -> Markup {
    let session = who.and_then(|c| c.csrf.as_deref().map(|csrf| (c, csrf)));
    html! {
        (DOCTYPE)
        html lang="en" {
            head {
                meta charset="utf-8";
                meta name="viewport" content="width=device-width,initial-scale=1";
                title { (title) " — recal" }
                style { (PreEscaped(STYLE)) }
            }
            body {
                nav aria-label="site" {
                    a href=(if root.is_empty() { "./" } else { root }) { "Fleet" } " "
                    a href={ (root) "docs/" } { "API docs" } " "
                    @if let Some((c, csrf)) = session {
                        form method="post" action={ (root) "ui/sign-out" } style="display:inline" {
                            "Signed in as " (c.name) " (" (c.role.as_str()) ") "
                            input type="hidden" name="csrf" value=(csrf);
                            button type="submit" { "Sign out" }
                        }
                    }
                }
                main {
                    h1 { (title) }
                    (body)
                }
            }
        }
    }
}

/// The hidden CSRF field of a session's forms (none with a bearer key or auth off).
pub fn csrf_field(c: &Caller) -> Markup {
    html! {
        @if let Some(t) = &c.csrf {
            input type="hidden" name="csrf" value=(t);
        }
    }
}

/// A name from the wire (`over_limit`, `gyro_x`) as a reader sees it (`over limit`).
pub fn spoken(name: &str) -> String {
    name.replace('_', " ")
}

/// One alert as a coloured badge: red for an alarm, amber for a warning, grey for a notice,
/// its reason as the tooltip.
pub fn badge(a: &AlertJson) -> Markup {
    let class = match AlertKind::parse(&a.kind).map(AlertKind::severity) {
        Some(Severity::Alarm) => "badge",
        Some(Severity::Warning) => "badge warn",
        Some(Severity::Notice) | None => "badge info",
    };
    html! {
        span class=(class) title=(a.reason) {
            (spoken(&a.kind))
            @if let Some(s) = &a.sensor { ": " (s) }
        }
    }
}

/// A bias-against-limit bar: |b|/limit as a bar in a box (full box 150 %, mark 100 %), with
/// its text alternative and the drift's direction when it is significant (2σ).
pub fn bias_bar(
    sensor: &str,
    value: Option<f64>,
    limit: f64,
    unit: &str,
    drift: Option<(f64, f64)>,
) -> Markup {
    let Some(v) = value else {
        // An empty box with its limit mark: the unit is there, nothing fused yet.
        return html! {
            svg width="110" height="16" role="img"
                aria-label={ (sensor) ": no fused flight yet (limit " (limit) " " (unit) ")" } {
                title { (sensor) ": no fused flight yet" }
                rect x="0" y="3" width="100" height="10" fill="#eee" {}
                line x1="66.7" y1="0" x2="66.7" y2="16" stroke="#222" {}
            }
            " —"
        };
    };
    let frac = (v.abs() / limit).min(1.5);
    let color = if frac >= 1.0 {
        "#b03a2e"
    } else if frac >= 0.7 {
        "#b9770e"
    } else {
        "#1e8449"
    };
    let (arrow, trend) = drift_arrow(v, drift);
    let percent = format!("{:.0}", frac * 100.0);
    let value = format!("{v:.4}");
    html! {
        svg width="110" height="16" role="img"
            aria-label={ (sensor) ": " (value) " " (unit) ", " (percent) " % of the limit " (limit) " " (unit) } {
            title { (sensor) ": " (value) " " (unit) " (" (percent) " % of limit)" }
            rect x="0" y="3" width="100" height="10" fill="#eee" {}
            rect x="0" y="3" width=((frac / 1.5 * 100.0).round()) height="10" fill=(color) {}
            line x1="66.7" y1="0" x2="66.7" y2="16" stroke="#222" {}
        }
        " " (value) " " span title=(trend) aria-label=(trend) { (arrow) }
    }
}

/// The drift's arrow on the bias itself — ↑ rising, ↓ falling, → no significant drift (2σ)
/// — and its words: towards or away from which limit.
pub fn drift_arrow(value: f64, drift: Option<(f64, f64)>) -> (&'static str, &'static str) {
    match drift {
        Some((d, s)) if d.abs() > 2.0 * s => match (d > 0.0, value >= 0.0) {
            (true, true) => ("↑", "rising, towards its + limit"),
            (true, false) => ("↑", "rising, away from its − limit"),
            (false, false) => ("↓", "falling, towards its − limit"),
            (false, true) => ("↓", "falling, away from its + limit"),
        },
        _ => ("→", "no significant drift"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::service::access::roles::Role;

    /// Whatever a stored value holds, it reaches the page as text: a name, a reason and a
    /// sensor carrying markup are escaped by the template, never interpreted.
    #[test]
    fn stored_text_cannot_inject_markup() {
        let hostile = "<script>alert(\"x\")</script>";
        let a = AlertJson {
            unit_serial: "SN-1".into(),
            sensor: Some(hostile.into()),
            kind: "over_limit".into(),
            reason: hostile.into(),
            since: crate::store::Timestamp::parse("2026-01-01T00:00:00Z").unwrap(),
        };
        let caller = Caller {
            name: hostile.into(),
            role: Role::Maintenance,
            unit_serial: None,
            key_id: None,
            csrf: Some(hostile.into()),
        };
        let html = page(hostile, "", Some(&caller), badge(&a)).into_string();
        assert!(!html.contains("<script>"), "{html}");
        // The title twice (head, h1), the caller's name, the CSRF value, the alert's reason
        // and its sensor.
        assert_eq!(html.matches("&lt;script&gt;").count(), 6, "{html}");
    }

    #[test]
    fn the_arrow_follows_the_bias_not_its_magnitude() {
        // A positive bias drifting up goes towards its + limit: ↑ (|b| would say the same,
        // but a negative bias drifting up goes away from its − limit, and is ↑ too).
        assert_eq!(drift_arrow(0.02, Some((0.01, 0.001))).0, "↑");
        assert_eq!(
            drift_arrow(-0.02, Some((0.01, 0.001))),
            ("↑", "rising, away from its − limit")
        );
        assert_eq!(
            drift_arrow(-0.02, Some((-0.01, 0.001))),
            ("↓", "falling, towards its − limit")
        );
        assert_eq!(
            drift_arrow(0.02, Some((-0.01, 0.001))).1,
            "falling, away from its + limit"
        );
        assert_eq!(drift_arrow(0.02, Some((0.001, 0.001))).0, "→", "within 2σ");
        assert_eq!(drift_arrow(0.02, None).0, "→");
    }

    #[test]
    fn an_alarm_badge_is_red_and_a_notice_grey() {
        let a = |kind: &str| AlertJson {
            unit_serial: "SN-1".into(),
            sensor: None,
            kind: kind.into(),
            reason: "r".into(),
            since: crate::store::Timestamp::parse("2026-01-01T00:00:00Z").unwrap(),
        };
        assert!(
            badge(&a("over_limit"))
                .into_string()
                .contains("class=\"badge\"")
        );
        assert!(
            badge(&a("stale_set"))
                .into_string()
                .contains("class=\"badge warn\"")
        );
        assert!(
            badge(&a("silent_unit"))
                .into_string()
                .contains("class=\"badge info\"")
        );
    }
}
