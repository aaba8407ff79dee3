//! The synthetic fleet's template: one estimate of a simulated 1-h hop, with the core's own
//! covariance, that `bench-scale` and the stored-ledger tests copy into every flight.

use crate::nav::estimator::{BiasSet, CalibrationOptions, calibrate};
use crate::nav::sensor_class::NAVIGATION;
use crate::sim::profile::ProfileParams;
use crate::sim::sensors::SensorErrors;
use crate::sim::{SimConfig, simulate};
use crate::wire::{EstimateJson, NoiseJson};
use anyhow::Result;

/// One estimate of a simulated 1-h hop with navigation-grade noise, and its ground track:
/// the template of the synthetic fleet (and of the stored-ledger tests).
pub fn template_estimate() -> Result<(EstimateJson, Vec<[f64; 2]>)> {
    let cfg = SimConfig {
        profile: ProfileParams::hop_1h(),
        sensors: SensorErrors {
            bias: crate::sim::sensors::BiasSet::named("table2:10").unwrap_or_default(),
            arw_deg_sqrt_h: NAVIGATION.arw_deg_sqrt_h,
            vrw_ug_sqrt_hz: NAVIGATION.vrw_ug_sqrt_hz,
            ..Default::default()
        },
        ..SimConfig::default()
    };
    let f = simulate(&cfg);
    let opts = CalibrationOptions {
        noise: Some(NAVIGATION.noise_densities()),
        ..Default::default()
    };
    let e = calibrate(&f.estimator_view(cfg.earth), &opts)?;
    let header = crate::log::LogHeader::new(
        "SN-BENCH",
        time::macros::datetime!(2026-01-01 06:00:00 UTC),
        f.samples.rate_hz,
        f.start_lat_deg,
        f.start_lon_deg,
    );
    let noise = NoiseJson {
        arw_deg_sqrt_h: NAVIGATION.arw_deg_sqrt_h,
        vrw_ug_sqrt_hz: NAVIGATION.vrw_ug_sqrt_hz,
    };
    let track = e.ground_track_deg.clone();
    Ok((
        EstimateJson::new(&header, &e, &BiasSet::default(), Some(noise)),
        track,
    ))
}
