//! Columns of a log, matched by name in any order, per sample kind (service.md).

use super::error::{LogError, LogErrorKind};
use crate::nav::samples::SampleKind;

/// Slots of a decoded row: t, gyro x/y/z, accel x/y/z, baro altitude, baro vertical speed.
pub const SLOTS: usize = 9;
pub const SLOT_T: usize = 0;
pub const SLOT_BARO_VS: usize = 8;

const RATE_NAMES: [&str; SLOTS] = [
    "t_s",
    "gyro_x_rad_s",
    "gyro_y_rad_s",
    "gyro_z_rad_s",
    "accel_x_m_s2",
    "accel_y_m_s2",
    "accel_z_m_s2",
    "baro_alt_m",
    "baro_vs_m_s",
];

const INCREMENT_NAMES: [&str; SLOTS] = [
    "t_s",
    "dtheta_x_rad",
    "dtheta_y_rad",
    "dtheta_z_rad",
    "dv_x_m_s",
    "dv_y_m_s",
    "dv_z_m_s",
    "baro_alt_m",
    "baro_vs_m_s",
];

/// The column names of a sample kind in canonical order, with or without `baro_vs_m_s`.
pub fn canonical_names(kind: SampleKind, with_vs: bool) -> &'static [&'static str] {
    let all = match kind {
        SampleKind::Rate => &RATE_NAMES,
        SampleKind::Increment => &INCREMENT_NAMES,
    };
    if with_vs { &all[..] } else { &all[..SLOTS - 1] }
}

/// Which slot each column of the file fills.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ColumnMap {
    pub names: Vec<String>,
    pub slots: Vec<usize>,
    pub has_vs: bool,
}

impl ColumnMap {
    /// Matches a column header row against the names of `kind`.
    pub fn parse(row: &str, kind: SampleKind, line: u64) -> Result<Self, LogError> {
        let err = |msg: String| LogError::at_line(LogErrorKind::Columns, line, msg);
        let own = canonical_names(kind, true);
        let other_kind = match kind {
            SampleKind::Rate => SampleKind::Increment,
            SampleKind::Increment => SampleKind::Rate,
        };
        let other = canonical_names(other_kind, true);
        let mut names = Vec::new();
        let mut slots = Vec::new();
        let mut unknown = Vec::new();
        for raw in row.split(',') {
            let name = raw.trim();
            match own.iter().position(|n| *n == name) {
                Some(slot) => {
                    if slots.contains(&slot) {
                        return Err(err(format!("column `{name}` appears twice")).with_column(name));
                    }
                    slots.push(slot);
                }
                None => unknown.push(name.to_string()),
            }
            names.push(name.to_string());
        }
        if !unknown.is_empty() {
            let hint = if unknown.iter().any(|u| other.contains(&u.as_str())) {
                format!(" (they belong to `sample_kind: {other_kind}`; this log declares `{kind}`)")
            } else {
                String::new()
            };
            let list = unknown
                .iter()
                .map(|u| format!("`{}`", super::error::excerpt(u)))
                .collect::<Vec<_>>()
                .join(", ");
            return Err(err(format!(
                "unknown columns {list}{hint}; expected {}",
                own.join(",")
            ))
            .with_column(unknown[0].clone()));
        }
        let missing: Vec<&str> = (0..SLOTS - 1)
            .filter(|s| !slots.contains(s))
            .map(|s| own[s])
            .collect();
        if !missing.is_empty() {
            return Err(err(format!(
                "missing columns {} for `sample_kind: {kind}`",
                missing
                    .iter()
                    .map(|m| format!("`{m}`"))
                    .collect::<Vec<_>>()
                    .join(", ")
            ))
            .with_column(missing[0]));
        }
        let has_vs = slots.contains(&SLOT_BARO_VS);
        Ok(Self {
            names,
            slots,
            has_vs,
        })
    }

    pub fn len(&self) -> usize {
        self.slots.len()
    }

    pub fn is_empty(&self) -> bool {
        self.slots.is_empty()
    }
}
