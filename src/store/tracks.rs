//! The stored form of a flight's ground track: (lat, lon) points as small integer steps.

use super::{StoreError, StoreResult};
use crate::nav::count::to_i64;

/// The version bytes of a stored ground track: 1 = (lat, lon) as little-endian f32 pairs
/// (8 bytes a point, rows written before migration 0008); 2 = the current form below.
const TRACK_F32: u8 = 1;
const TRACK_DELTA: u8 = 2;

/// A ground track point's resolution in form 2 [deg]: 11 m, far below a plotted pixel.
const TRACK_STEP_DEG: f64 = 1e-4;

/// A ground track as stored: version 2, the point count, then per coordinate (lat, lon) the
/// first value, the first difference and the second differences in steps of
/// [`TRACK_STEP_DEG`], as zigzag varints — an evenly decimated track is nearly straight
/// between two points, so its second differences take a byte or two (≈ 2 bytes a point).
pub fn encode_track(points: &[[f64; 2]]) -> Vec<u8> {
    let mut out = Vec::with_capacity(8 + 3 * points.len());
    out.push(TRACK_DELTA);
    put_varint(&mut out, points.len() as u64);
    for axis in 0..2 {
        let steps = points
            .iter()
            .map(|p| to_i64((p[axis] / TRACK_STEP_DEG).round()));
        for d in differences(differences(steps)) {
            put_varint(&mut out, ((d << 1) ^ (d >> 63)) as u64);
        }
    }
    out
}

/// Reads what [`encode_track`] wrote (either form); `Corrupt` names what is wrong.
pub fn decode_track(bytes: &[u8]) -> StoreResult<Vec<[f64; 2]>> {
    let corrupt = |what: String| StoreError::Corrupt(format!("stored ground track: {what}"));
    match bytes.split_first() {
        Some((&TRACK_F32, rest)) if rest.len() % 8 == 0 => Ok(rest
            .chunks_exact(8)
            .map(|c| {
                let f = |b: &[u8]| f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]]));
                [f(&c[0..4]), f(&c[4..8])]
            })
            .collect()),
        Some((&TRACK_F32, rest)) => Err(corrupt(format!(
            "{} bytes after the version, not whole points",
            rest.len()
        ))),
        Some((&TRACK_DELTA, rest)) => {
            let mut at = 0;
            let mut next = |what: &str| {
                take_varint(rest, &mut at)
                    .ok_or_else(|| corrupt(format!("{what} cut at byte {}", at + 1)))
            };
            let n = next("point count")?;
            if n > rest.len() as u64 {
                return Err(corrupt(format!("{n} points in {} bytes", rest.len())));
            }
            let mut axes = [Vec::new(), Vec::new()];
            for (a, axis) in axes.iter_mut().enumerate() {
                let mut diffs = Vec::with_capacity(usize::try_from(n).unwrap_or(0));
                for _ in 0..n {
                    let z = next(if a == 0 { "latitude" } else { "longitude" })?;
                    diffs.push((z >> 1) as i64 ^ -((z & 1) as i64));
                }
                *axis = sums(sums(diffs.into_iter()))
                    .map(|v| v as f64 * TRACK_STEP_DEG)
                    .collect();
            }
            if at != rest.len() {
                return Err(corrupt(format!(
                    "{} bytes after the last point",
                    rest.len() - at
                )));
            }
            Ok(axes[0]
                .iter()
                .zip(&axes[1])
                .map(|(&la, &lo)| [la, lo])
                .collect())
        }
        Some((v, _)) => Err(corrupt(format!("unknown version {v}"))),
        None => Err(corrupt("empty".into())),
    }
}

/// The first value, then each value minus the one before (wrapping: any input round-trips).
fn differences(v: impl Iterator<Item = i64>) -> impl Iterator<Item = i64> {
    v.scan(0i64, |prev, x| {
        let d = x.wrapping_sub(*prev);
        *prev = x;
        Some(d)
    })
}

/// The inverse of [`differences`]: running sums.
fn sums(v: impl Iterator<Item = i64>) -> impl Iterator<Item = i64> {
    v.scan(0i64, |acc, d| {
        *acc = acc.wrapping_add(d);
        Some(*acc)
    })
}

fn put_varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push(v.to_le_bytes()[0] | 0x80);
        v >>= 7;
    }
    out.push(v.to_le_bytes()[0]);
}

fn take_varint(bytes: &[u8], at: &mut usize) -> Option<u64> {
    let mut v = 0u64;
    for shift in (0..64).step_by(7) {
        let b = *bytes.get(*at)?;
        *at += 1;
        v |= u64::from(b & 0x7f) << shift;
        if b & 0x80 == 0 {
            return Some(v);
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A decimated airliner track: 96 points along a curving route across the antimeridian.
    fn route() -> Vec<[f64; 2]> {
        (0..96)
            .map(|k| {
                let t = k as f64 / 95.0;
                let lon = 170.0 + 25.0 * t;
                [
                    35.0 + 12.0 * (std::f64::consts::PI * t).sin(),
                    if lon > 180.0 { lon - 360.0 } else { lon },
                ]
            })
            .collect()
    }

    #[test]
    fn a_track_round_trips_to_its_resolution_in_about_two_bytes_a_point() {
        let points = route();
        let bytes = encode_track(&points);
        let back = decode_track(&bytes).unwrap();
        assert_eq!(back.len(), points.len());
        for (a, b) in points.iter().zip(&back) {
            for i in 0..2 {
                assert!(
                    (a[i] - b[i]).abs() <= TRACK_STEP_DEG / 2.0 + 1e-12,
                    "{a:?} {b:?}"
                );
            }
        }
        // Two jumps at the antimeridian cost a few bytes more than the rest.
        assert!(bytes.len() < 3 * points.len(), "{} bytes", bytes.len());
        assert_eq!(
            decode_track(&encode_track(&[])).unwrap(),
            Vec::<[f64; 2]>::new()
        );
    }

    #[test]
    fn the_old_f32_form_still_reads_and_damage_is_named() {
        let mut old = vec![TRACK_F32];
        for p in [[50.25f32, -3.5], [50.5, -3.25]] {
            old.extend_from_slice(&p[0].to_le_bytes());
            old.extend_from_slice(&p[1].to_le_bytes());
        }
        assert_eq!(
            decode_track(&old).unwrap(),
            vec![[50.25, -3.5], [50.5, -3.25]]
        );
        let bytes = encode_track(&route());
        let cut = decode_track(&bytes[..bytes.len() - 1]).unwrap_err();
        assert!(cut.to_string().contains("longitude cut"), "{cut}");
        let mut long = bytes.clone();
        long.push(0);
        assert!(
            decode_track(&long)
                .unwrap_err()
                .to_string()
                .contains("after the last point")
        );
        assert!(
            decode_track(&[9])
                .unwrap_err()
                .to_string()
                .contains("unknown version 9")
        );
        assert!(decode_track(&[TRACK_DELTA, 0xff, 0xff, 0x7f]).is_err());
    }
}
