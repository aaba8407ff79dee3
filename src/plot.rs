//! Minimal SVG line charts (markup through `maud`, which escapes every text) for the experiment reports and the dashboard's
//! pages: axes with round ticks, a legend, a title and a text alternative. A chart's element
//! ids are its own (derived from what it shows), so that several charts inlined in one page
//! never share an id.

use maud::{Markup, html};
use std::fmt::Write;

/// An id for one chart's elements: FNV-1a of what it shows, so that it is stable from one
/// rendering to the next and differs between the charts of a page.
fn chart_id(parts: &[&str]) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in parts.iter().flat_map(|p| p.bytes().chain([0])) {
        h = (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3);
    }
    format!("chart-{h:016x}")
}

/// One line of a chart.
#[derive(Clone, Debug, Default)]
pub struct Series {
    pub name: String,
    pub points: Vec<(f64, f64)>,
    pub color: &'static str,
    pub dashed: bool,
    /// ± error bars (same length as `points`), drawn as markers with whiskers, no line.
    pub errors: Option<Vec<f64>>,
}

/// A horizontal reference line (a limit).
#[derive(Clone, Debug)]
pub struct HLine {
    pub y: f64,
    pub label: String,
    pub color: &'static str,
}

/// Colours that stay distinct in print and for common colour-vision deficiencies.
pub const PALETTE: [&str; 6] = [
    "#1f4e9c", "#d1495b", "#2a9d8f", "#e9a03b", "#6a4c93", "#444444",
];

/// Round tick positions covering [lo, hi].
pub fn ticks(lo: f64, hi: f64, target: usize) -> Vec<f64> {
    if hi.is_nan() || lo.is_nan() || hi <= lo {
        return vec![lo];
    }
    let raw = (hi - lo) / target.max(1) as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * mag);
    let mut t = (lo / step).ceil() * step;
    let mut out = Vec::new();
    while t <= hi + step * 1e-9 {
        out.push(if t.abs() < step * 1e-9 { 0.0 } else { t });
        t += step;
    }
    out
}

fn label(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 {
        "0".into()
    } else if !(1e-3..1e5).contains(&a) {
        format!("{v:.1e}")
    } else if a >= 100.0 {
        format!("{v:.0}")
    } else {
        let s = format!("{v:.3}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

/// A line chart as a standalone SVG document.
pub fn line_chart(title: &str, x_label: &str, y_label: &str, series: &[Series]) -> String {
    chart(title, x_label, y_label, series, &[]).into_string()
}

/// The data range a chart shows: every finite point with its error bar, and every reference
/// line, padded by 5 % vertically; a degenerate range is widened so that scales stay finite.
fn data_range(series: &[Series], hlines: &[HLine]) -> (f64, f64, f64, f64) {
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for ser in series {
        for (j, &(x, y)) in ser.points.iter().enumerate() {
            let e = ser
                .errors
                .as_ref()
                .and_then(|e| e.get(j))
                .copied()
                .unwrap_or(0.0);
            if x.is_finite() && y.is_finite() && e.is_finite() {
                x0 = x0.min(x);
                x1 = x1.max(x);
                y0 = y0.min(y - e);
                y1 = y1.max(y + e);
            }
        }
    }
    for l in hlines {
        y0 = y0.min(l.y);
        y1 = y1.max(l.y);
    }
    if x0 == x1 {
        x0 -= 0.5;
        x1 += 0.5;
    }
    if x0 > x1 {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    if y1 - y0 < 1e-300 {
        y0 -= 1.0;
        y1 += 1.0;
    }
    let pad = 0.05 * (y1 - y0);
    (x0, x1, y0 - pad, y1 + pad)
}

/// A pixel coordinate as the chart writes it (one decimal).
fn px(v: f64) -> String {
    format!("{v:.1}")
}

/// The SVG path of a series' finite points.
fn path_of(points: &[(f64, f64)], sx: impl Fn(f64) -> f64, sy: impl Fn(f64) -> f64) -> String {
    let mut d = String::new();
    for (j, &(x, y)) in points
        .iter()
        .filter(|p| p.0.is_finite() && p.1.is_finite())
        .enumerate()
    {
        let _ = write!(
            d,
            "{}{:.1},{:.1}",
            if j == 0 { "M" } else { "L" },
            sx(x),
            sy(y)
        );
    }
    d
}

/// A chart with error bars and horizontal reference lines, as SVG markup (every text
/// escaped by the template).
pub fn chart(
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
    hlines: &[HLine],
) -> Markup {
    chart_over(
        title,
        x_label,
        y_label,
        series,
        hlines,
        data_range(series, hlines),
    )
}

/// The chart's size and margins (pixels): width, height, left, right, top, bottom.
const FRAME: (f64, f64, f64, f64, f64, f64) = (820.0, 380.0, 80.0, 20.0, 40.0, 50.0);

/// A map-like chart: the data range padded by 5 % on both axes and widened on one so that
/// both axes have the same scale, a unit of y being `x_per_y` units of x long (for a ground
/// track in degrees, 1° of latitude is 1/cos(latitude) ° of longitude). The whole track is in
/// view and its shape is not distorted.
pub fn equal_scale_chart(
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
    x_per_y: f64,
) -> Markup {
    chart_over(
        title,
        x_label,
        y_label,
        series,
        &[],
        equal_scale_range(data_range(series, &[]), x_per_y),
    )
}

/// `range` padded by 5 % in x (y is already) and widened about its centre on one axis until
/// a pixel stands for the same length on both.
fn equal_scale_range((x0, x1, y0, y1): (f64, f64, f64, f64), x_per_y: f64) -> (f64, f64, f64, f64) {
    let (w, h, left, right, top, bottom) = FRAME;
    let pad = 0.05 * (x1 - x0);
    let (x0, x1) = (x0 - pad, x1 + pad);
    let x_per_y = if x_per_y.is_finite() && x_per_y > 0.0 {
        x_per_y
    } else {
        1.0
    };
    // Length per pixel, in y units, along each axis.
    let along_x = (x1 - x0) / x_per_y / (w - left - right);
    let along_y = (y1 - y0) / (h - top - bottom);
    if along_x > along_y {
        let half = along_x * (h - top - bottom) / 2.0;
        let mid = (y0 + y1) / 2.0;
        (x0, x1, mid - half, mid + half)
    } else {
        let half = along_y * x_per_y * (w - left - right) / 2.0;
        let mid = (x0 + x1) / 2.0;
        (mid - half, mid + half, y0, y1)
    }
}

fn chart_over(
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
    hlines: &[HLine],
    (x0, x1, y0, y1): (f64, f64, f64, f64),
) -> Markup {
    let (w, h, left, right, top, bottom) = FRAME;
    let sx = |x: f64| left + (x - x0) / (x1 - x0).max(1e-300) * (w - left - right);
    let sy = |y: f64| top + (y1 - y) / (y1 - y0) * (h - top - bottom);
    let names: Vec<&str> = series.iter().map(|s| s.name.as_str()).collect();
    let id = chart_id(&[title, x_label, y_label, &names.join("\n")]);
    let legend_y = |i: usize| top + 14.0 + 16.0 * i as f64;
    html! {
        svg xmlns="http://www.w3.org/2000/svg" viewBox=(format!("0 0 {w} {h}")) width=(w) height=(h)
            role="img" aria-labelledby=(format!("{id}-t {id}-d")) font-family="sans-serif" font-size="12" {
            title id=(format!("{id}-t")) { (title) }
            desc id=(format!("{id}-d")) { (y_label) " against " (x_label) ": " (names.join(", ")) }
            rect width=(w) height=(h) fill="white" {}
            text x=(w / 2.0) y="22" text-anchor="middle" font-size="15" { (title) }
            @for t in ticks(x0, x1, 8) {
                line x1=(px(sx(t))) y1=(top) x2=(px(sx(t))) y2=(px(h - bottom)) stroke="#e5e5e5" {}
                text x=(px(sx(t))) y=(px(h - bottom + 16.0)) text-anchor="middle" { (label(t)) }
            }
            @for t in ticks(y0, y1, 6) {
                line x1=(left) y1=(px(sy(t))) x2=(px(w - right)) y2=(px(sy(t))) stroke="#e5e5e5" {}
                text x=(px(left - 6.0)) y=(px(sy(t) + 4.0)) text-anchor="end" { (label(t)) }
            }
            rect x=(left) y=(top) width=(px(w - left - right)) height=(px(h - top - bottom)) fill="none" stroke="#888" {}
            text x=(px((left + w - right) / 2.0)) y=(px(h - 10.0)) text-anchor="middle" { (x_label) }
            text transform=(format!("translate(16 {:.1}) rotate(-90)", (top + h - bottom) / 2.0)) text-anchor="middle" { (y_label) }
            @for l in hlines {
                line x1=(left) y1=(px(sy(l.y))) x2=(px(w - right)) y2=(px(sy(l.y))) stroke=(l.color)
                    stroke-width="1.5" stroke-dasharray="2 3" { title { (l.label) } }
                text x=(px(w - right - 4.0)) y=(px(sy(l.y) - 4.0)) text-anchor="end" fill=(l.color) { (l.label) }
            }
            @for (i, ser) in series.iter().enumerate() {
                @if let Some(errs) = &ser.errors {
                    @for (&(x, y), e) in ser.points.iter().zip(errs) {
                        line x1=(px(sx(x))) y1=(px(sy(y + e))) x2=(px(sx(x))) y2=(px(sy(y - e))) stroke=(ser.color) stroke-width="1" {}
                        circle cx=(px(sx(x))) cy=(px(sy(y))) r="2.5" fill=(ser.color) {}
                    }
                    circle cx=(px(left + 22.0)) cy=(px(legend_y(i))) r="3" fill=(ser.color) {}
                    text x=(px(left + 40.0)) y=(px(legend_y(i) + 4.0)) { (ser.name) }
                } @else {
                    path d=(path_of(&ser.points, sx, sy)) fill="none" stroke=(ser.color) stroke-width="1.6"
                        stroke-dasharray=[ser.dashed.then_some("6 4")] { title { (ser.name) } }
                    line x1=(px(left + 10.0)) y1=(px(legend_y(i))) x2=(px(left + 34.0)) y2=(px(legend_y(i)))
                        stroke=(ser.color) stroke-width="2" stroke-dasharray=[ser.dashed.then_some("6 4")] {}
                    text x=(px(left + 40.0)) y=(px(legend_y(i) + 4.0)) { (ser.name) }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_equal_scale_range_gives_both_axes_one_scale_and_keeps_every_point() {
        let (w, h, left, right, top, bottom) = FRAME;
        for (range, x_per_y) in [
            ((10.0, 11.0, 50.0, 50.2), 1.5),
            ((10.0, 10.1, 50.0, 52.0), 1.5),
            ((0.0, 1.0, 0.0, 1.0), 1.0),
        ] {
            let (x0, x1, y0, y1) = equal_scale_range(range, x_per_y);
            let along_x = (x1 - x0) / x_per_y / (w - left - right);
            let along_y = (y1 - y0) / (h - top - bottom);
            assert!((along_x / along_y - 1.0).abs() < 1e-12, "{range:?}");
            assert!(x0 < range.0 && x1 > range.1 && y0 <= range.2 && y1 >= range.3);
        }
    }

    #[test]
    fn ticks_are_round_and_cover_the_range() {
        assert_eq!(ticks(0.0, 10.0, 5), vec![0.0, 2.0, 4.0, 6.0, 8.0, 10.0]);
        let t = ticks(-0.013, 0.042, 6);
        assert!(t[0] >= -0.013 && *t.last().unwrap() <= 0.042 && t.len() >= 4);
    }

    #[test]
    fn a_chart_is_an_accessible_svg_with_every_series() {
        let s = line_chart(
            "lat error",
            "time [h]",
            "error [m]",
            &[
                Series {
                    name: "actual".into(),
                    points: vec![(0.0, 0.0), (1.0, 5.0)],
                    color: PALETTE[0],
                    ..Default::default()
                },
                Series {
                    name: "model <F>".into(),
                    points: vec![(0.0, 0.0), (1.0, 4.0)],
                    color: PALETTE[1],
                    dashed: true,
                    ..Default::default()
                },
            ],
        );
        assert!(s.starts_with("<svg") && s.contains("lat error</title>"));
        assert!(s.contains("model &lt;F&gt;") && s.matches("<path").count() == 2);
    }

    /// Two charts inlined in one page share no element id, and each chart's
    /// `aria-labelledby` names ids it defines.
    #[test]
    fn charts_of_one_page_have_ids_of_their_own() {
        let one = |title: &str| {
            line_chart(
                title,
                "t [h]",
                "drift [°/h]",
                &[Series {
                    name: "gyro".into(),
                    points: vec![(0.0, 1.0), (1.0, 2.0)],
                    color: PALETTE[0],
                    ..Default::default()
                }],
            )
        };
        let ids = |svg: &str| -> Vec<String> {
            svg.split(" id=\"")
                .skip(1)
                .filter_map(|rest| rest.split('"').next().map(String::from))
                .collect()
        };
        let (a, b) = (one("gyro X"), one("gyro Y"));
        let (ia, ib) = (ids(&a), ids(&b));
        assert_eq!(ia.len(), 2);
        assert!(ia.iter().all(|i| !ib.contains(i)), "{ia:?} {ib:?}");
        let labelled = a
            .split("aria-labelledby=\"")
            .nth(1)
            .and_then(|r| r.split('"').next())
            .unwrap_or_default();
        assert_eq!(labelled.split(' ').collect::<Vec<_>>(), ia);
        assert_eq!(one("gyro X"), a, "the same chart renders the same ids");
    }
}
