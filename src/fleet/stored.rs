//! The stored form of the fleet domain's values (issue 11): a unit's [`UnitState`] and a
//! flight's filter [`Input`] as compact, versioned little-endian bytes — never the API's JSON
//! shape, so that changing the API never makes a stored row unreadable, and small enough for
//! 10 M flights (an input is 170 bytes, a state 571, stored on checkpoints only).
//!
//! Symmetric matrices keep their upper triangle only. Decoding checks the version, the length
//! and that every number is finite, and says which.

use super::filter::{Input, Matrix5, Matrix10, UnitState, Vector5, Vector10};
use super::ledger::Smoothed;

/// The first byte of every stored value; bump it when the layout changes (and keep a reader
/// for the old one).
pub const STATE_VERSION: u8 = 1;
pub const INPUT_VERSION: u8 = 1;
pub const SMOOTHED_VERSION: u8 = 1;

/// Why stored bytes could not be read.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum StoredError {
    #[error("stored {what}: unknown version {found} (this build reads {reads})")]
    Version {
        what: &'static str,
        found: u8,
        reads: u8,
    },
    #[error("stored {what}: {found} bytes, expected {expected}")]
    Length {
        what: &'static str,
        found: usize,
        expected: usize,
    },
    #[error("stored {what}: value {index} is not finite")]
    NotFinite { what: &'static str, index: usize },
    #[error("stored {what}: unknown input kind {kind}")]
    Kind { what: &'static str, kind: u8 },
}

const STATE_LEN: usize = 1 + 8 * (10 + 55) + 1 + 8 + 1 + 8 + 8 * 4;
const INPUT_LEN: usize = 1 + 1 + 8 + 8 * (5 + 15);
const SMOOTHED_LEN: usize = 1 + 8 * 10;

struct Writer(Vec<u8>);

impl Writer {
    fn f64(&mut self, v: f64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn u64(&mut self, v: u64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn u8(&mut self, v: u8) {
        self.0.push(v);
    }
    fn upper<const N: usize>(&mut self, m: &nalgebra::SMatrix<f64, N, N>) {
        for i in 0..N {
            for j in i..N {
                self.f64(m[(i, j)]);
            }
        }
    }
}

struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
    floats: usize,
    what: &'static str,
}

impl Reader<'_> {
    fn take<const N: usize>(&mut self) -> [u8; N] {
        // Lengths are checked before reading: this cannot run past the end.
        let mut out = [0u8; N];
        out.copy_from_slice(&self.bytes[self.at..self.at + N]);
        self.at += N;
        out
    }
    fn f64(&mut self) -> Result<f64, StoredError> {
        let v = f64::from_le_bytes(self.take::<8>());
        self.floats += 1;
        if v.is_finite() {
            Ok(v)
        } else {
            Err(StoredError::NotFinite {
                what: self.what,
                index: self.floats - 1,
            })
        }
    }
    fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.take::<8>())
    }
    fn u8(&mut self) -> u8 {
        self.take::<1>()[0]
    }
    fn upper<const N: usize>(&mut self) -> Result<nalgebra::SMatrix<f64, N, N>, StoredError> {
        let mut m = nalgebra::SMatrix::<f64, N, N>::zeros();
        for i in 0..N {
            for j in i..N {
                let v = self.f64()?;
                m[(i, j)] = v;
                m[(j, i)] = v;
            }
        }
        Ok(m)
    }
}

fn reader<'a>(
    bytes: &'a [u8],
    what: &'static str,
    version: u8,
    len: usize,
) -> Result<Reader<'a>, StoredError> {
    match bytes.first() {
        Some(&v) if v != version => {
            return Err(StoredError::Version {
                what,
                found: v,
                reads: version,
            });
        }
        _ if bytes.len() != len => {
            return Err(StoredError::Length {
                what,
                found: bytes.len(),
                expected: len,
            });
        }
        _ => {}
    }
    Ok(Reader {
        bytes,
        at: 1,
        floats: 0,
        what,
    })
}

/// A unit's state as stored.
pub fn encode_state(s: &UnitState) -> Vec<u8> {
    let mut w = Writer(Vec::with_capacity(STATE_LEN));
    w.u8(STATE_VERSION);
    for v in s.x.iter() {
        w.f64(*v);
    }
    w.upper(&s.p);
    w.u8(u8::from(s.hours.is_some()));
    w.f64(s.hours.unwrap_or(0.0));
    w.u8(u8::from(s.last_suspect));
    w.f64(s.nis_sum);
    w.u64(s.nis_count);
    w.u64(s.fused);
    w.u64(s.suspects);
    w.u64(s.resets);
    w.0
}

/// Reads what [`encode_state`] wrote.
pub fn decode_state(bytes: &[u8]) -> Result<UnitState, StoredError> {
    let mut r = reader(bytes, "unit state", STATE_VERSION, STATE_LEN)?;
    let mut x = Vector10::zeros();
    for v in x.iter_mut() {
        *v = r.f64()?;
    }
    let p: Matrix10 = r.upper()?;
    let has_hours = r.u8() != 0;
    let hours = r.f64()?;
    Ok(UnitState {
        x,
        p,
        hours: has_hours.then_some(hours),
        last_suspect: r.u8() != 0,
        nis_sum: r.f64()?,
        nis_count: r.u64(),
        fused: r.u64(),
        suspects: r.u64(),
        resets: r.u64(),
    })
}

/// A flight's or a reset's filter input as stored.
pub fn encode_input(input: &Input) -> Vec<u8> {
    let mut w = Writer(Vec::with_capacity(INPUT_LEN));
    w.u8(INPUT_VERSION);
    match input {
        Input::Flight { hours, z, cov } => {
            w.u8(0);
            w.f64(*hours);
            for v in z.iter() {
                w.f64(*v);
            }
            w.upper(cov);
        }
        Input::Reset { hours } => {
            w.u8(1);
            w.f64(*hours);
            for _ in 0..20 {
                w.f64(0.0);
            }
        }
    }
    w.0
}

/// Reads what [`encode_input`] wrote.
pub fn decode_input(bytes: &[u8]) -> Result<Input, StoredError> {
    let mut r = reader(bytes, "filter input", INPUT_VERSION, INPUT_LEN)?;
    let kind = r.u8();
    let hours = r.f64()?;
    match kind {
        0 => {
            let mut z = Vector5::zeros();
            for v in z.iter_mut() {
                *v = r.f64()?;
            }
            let cov: Matrix5 = r.upper()?;
            Ok(Input::Flight { hours, z, cov })
        }
        1 => Ok(Input::Reset { hours }),
        kind => Err(StoredError::Kind {
            what: "filter input",
            kind,
        }),
    }
}

/// A ledger entry's filtered or smoothed biases and σ as stored.
pub fn encode_biases(s: &Smoothed) -> Vec<u8> {
    let mut w = Writer(Vec::with_capacity(SMOOTHED_LEN));
    w.u8(SMOOTHED_VERSION);
    for v in s.value.iter().chain(s.sigma.iter()) {
        w.f64(*v);
    }
    w.0
}

/// Reads what [`encode_biases`] wrote.
pub fn decode_biases(bytes: &[u8]) -> Result<Smoothed, StoredError> {
    let mut r = reader(bytes, "biases and σ", SMOOTHED_VERSION, SMOOTHED_LEN)?;
    let mut out = [0.0; 10];
    for v in out.iter_mut() {
        *v = r.f64()?;
    }
    Ok(Smoothed {
        value: Vector5::from_fn(|i, _| out[i]),
        sigma: Vector5::from_fn(|i, _| out[5 + i]),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fleet::filter::FilterModel;

    fn model() -> FilterModel {
        FilterModel::for_class(1.5e-8, 2e-4, 1.5e-7, 1e-3)
    }

    fn flight(hours: f64, k: f64) -> Input {
        let mut cov = Matrix5::from_diagonal(&Vector5::from([1e-16, 2e-16, 1e-16, 1e-8, 1e-8]));
        cov[(0, 3)] = 3e-13 * k.sin();
        cov[(3, 0)] = cov[(0, 3)];
        Input::Flight {
            hours,
            z: Vector5::from([1e-7 * k, -2e-7, 3e-8, 1e-4, -5e-5 * k.cos()]),
            cov,
        }
    }

    #[test]
    fn a_state_round_trips_bit_for_bit_and_keeps_advancing_the_same() {
        let m = model();
        let mut s = UnitState::new(&m);
        assert_eq!(decode_state(&encode_state(&s)).unwrap(), s);
        for k in 0..30 {
            let input = if k == 12 {
                Input::Reset {
                    hours: 3.0 * k as f64 + 0.5,
                }
            } else {
                flight(3.0 * k as f64, k as f64)
            };
            s = s.advance(&m, &input).0;
            let bytes = encode_state(&s);
            assert_eq!(bytes.len(), STATE_LEN);
            let back = decode_state(&bytes).unwrap();
            assert_eq!(back, s, "after input {k}");
            // Advancing the decoded state is advancing the state.
            let next = flight(3.0 * k as f64 + 1.0, 0.5);
            assert_eq!(back.advance(&m, &next).0, s.advance(&m, &next).0);
        }
    }

    #[test]
    fn inputs_round_trip() {
        for input in [flight(12.5, 2.0), Input::Reset { hours: 40.0 }] {
            let bytes = encode_input(&input);
            assert_eq!(bytes.len(), INPUT_LEN);
            assert_eq!(decode_input(&bytes).unwrap(), input);
        }
    }

    #[test]
    fn damaged_bytes_are_refused_with_what_is_wrong() {
        let s = UnitState::new(&model());
        let mut bytes = encode_state(&s);
        assert!(matches!(
            decode_state(&bytes[..bytes.len() - 1]),
            Err(StoredError::Length { .. })
        ));
        bytes[0] = 9;
        assert_eq!(
            decode_state(&bytes).unwrap_err().to_string(),
            "stored unit state: unknown version 9 (this build reads 1)"
        );
        let mut bytes = encode_input(&flight(1.0, 1.0));
        bytes[10..18].copy_from_slice(&f64::NAN.to_le_bytes());
        assert_eq!(
            decode_input(&bytes),
            Err(StoredError::NotFinite {
                what: "filter input",
                index: 1
            })
        );
        let mut bytes = encode_input(&flight(1.0, 1.0));
        bytes[1] = 7;
        assert!(matches!(
            decode_input(&bytes),
            Err(StoredError::Kind { kind: 7, .. })
        ));
        assert!(matches!(
            decode_state(&[]),
            Err(StoredError::Length { found: 0, .. })
        ));
    }
}
