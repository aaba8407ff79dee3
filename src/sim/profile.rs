//! Reference flights (method.md §11): a parameterised, seeded flight plan built from smooth
//! channels — horizontal ground speed, turn rate, vertical speed, and pitch and roll offsets
//! (angle of attack and the ground attitude of a parked aircraft).
//!
//! Parked → taxi with turns → take-off roll and rotation → climb → cruise with coordinated
//! turns → descent with a turn → approach, flare, landing → roll-out and taxi → parked. The
//! final taxi turn brings the aircraft to `final_heading_deg`.

use super::channel::Channel;
use super::disturbance::{DisturbanceSpec, Disturbances};
use crate::nav::attitude::wrap_deg;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Gravity used only to turn a bank angle into a turn rate when laying out a profile.
const G_LAYOUT_M_S2: f64 = crate::nav::earth::PAPER_G_M_S2;

/// The named profiles.
pub const PROFILE_NAMES: [&str; 4] = ["heavy-5h", "short-2h", "hop-1h", "parked"];

/// Everything that shapes a reference flight.
#[derive(Clone, Debug, PartialEq)]
pub struct ProfileParams {
    pub name: String,
    pub start_lat_deg: f64,
    pub start_lon_deg: f64,
    pub start_alt_m: f64,
    /// Elevation of the arrival airport.
    pub end_alt_m: f64,
    pub initial_heading_deg: f64,
    /// Heading of the final park (near ±180° exercises the heading wrap).
    pub final_heading_deg: f64,
    pub park_start_s: f64,
    pub park_end_s: f64,
    /// Total length; the cruise takes up what the other phases leave.
    pub duration_s: f64,
    pub cruise_alt_m: f64,
    pub cruise_speed_m_s: f64,
    pub climb_rate_m_s: f64,
    pub descent_rate_m_s: f64,
    pub taxi_speed_m_s: f64,
    pub cruise_turns: usize,
    /// Range of a cruise turn's heading change [deg] (either direction).
    pub cruise_turn_deg: (f64, f64),
    /// Largest bank of a coordinated turn [deg] (method.md §11: ≤ 25°).
    pub max_bank_deg: f64,
    /// Ground attitude of the parked aircraft at departure and arrival [deg].
    pub ground_pitch_start_deg: f64,
    pub ground_roll_start_deg: f64,
    pub ground_pitch_end_deg: f64,
    pub ground_roll_end_deg: f64,
    /// Chooses the route: turn angles, banks and placements.
    pub seed: u64,
    /// A flight that never leaves the stand (for Schuler and alignment tests).
    pub parked_only: bool,
    /// Rocking, jolts and settling in the parks (none by default).
    pub disturbances: DisturbanceSpec,
}

impl ProfileParams {
    /// The default heavy-aircraft program, about 5 h, from 50.345° N 30.895° E.
    pub fn heavy_5h() -> Self {
        Self {
            name: "heavy-5h".into(),
            start_lat_deg: 50.345,
            start_lon_deg: 30.895,
            start_alt_m: 130.0,
            end_alt_m: 110.0,
            initial_heading_deg: 95.0,
            final_heading_deg: 179.5,
            park_start_s: 900.0,
            park_end_s: 1000.0,
            duration_s: 18_000.0,
            cruise_alt_m: 10_500.0,
            cruise_speed_m_s: 240.0,
            climb_rate_m_s: 12.0,
            descent_rate_m_s: 9.0,
            taxi_speed_m_s: 8.0,
            cruise_turns: 6,
            cruise_turn_deg: (20.0, 90.0),
            max_bank_deg: 25.0,
            ground_pitch_start_deg: 0.4,
            ground_roll_start_deg: 0.15,
            ground_pitch_end_deg: -0.2,
            ground_roll_end_deg: -0.25,
            seed: 1,
            parked_only: false,
            disturbances: DisturbanceSpec::default(),
        }
    }

    /// About 2 h, for fleet histories.
    pub fn short_2h() -> Self {
        Self {
            name: "short-2h".into(),
            final_heading_deg: -160.0,
            park_start_s: 600.0,
            park_end_s: 600.0,
            duration_s: 7_200.0,
            cruise_alt_m: 9_000.0,
            cruise_speed_m_s: 220.0,
            cruise_turns: 3,
            ..Self::heavy_5h()
        }
    }

    /// About 1 h, for the fleet demo.
    pub fn hop_1h() -> Self {
        Self {
            name: "hop-1h".into(),
            final_heading_deg: 30.0,
            park_start_s: 600.0,
            park_end_s: 600.0,
            duration_s: 3_600.0,
            cruise_alt_m: 6_000.0,
            cruise_speed_m_s: 180.0,
            cruise_turns: 2,
            ..Self::heavy_5h()
        }
    }

    /// Standing at the stand for `duration_s` (heading and ground attitude as at departure).
    pub fn parked(duration_s: f64) -> Self {
        Self {
            name: "parked".into(),
            duration_s,
            park_start_s: duration_s,
            park_end_s: 0.0,
            parked_only: true,
            ..Self::heavy_5h()
        }
    }

    /// A named profile with route seed `route_seed`, or an error listing the known names.
    pub fn named_with_route(name: &str, route_seed: u64) -> Result<Self, String> {
        let mut p = Self::named(name).ok_or_else(|| {
            format!(
                "unknown profile `{name}`; known: {}",
                PROFILE_NAMES.join(", ")
            )
        })?;
        p.seed = route_seed;
        Ok(p)
    }

    /// A named profile: `heavy-5h`, `short-2h`, `hop-1h`, `parked` (3 h).
    pub fn named(name: &str) -> Option<Self> {
        match name {
            "heavy-5h" => Some(Self::heavy_5h()),
            "short-2h" => Some(Self::short_2h()),
            "hop-1h" => Some(Self::hop_1h()),
            "parked" => Some(Self::parked(3.0 * 3600.0)),
            _ => None,
        }
    }
}

/// The smooth channels of one flight, ready to be evaluated at any time.
#[derive(Clone, Debug)]
pub struct FlightPlan {
    pub params: ProfileParams,
    /// Horizontal ground speed [m/s] (track = heading: no wind, no sideslip).
    pub speed_m_s: Channel,
    /// Rate of heading [rad/s]; heading = initial + its integral.
    pub turn_rate_rad_s: Channel,
    /// Vertical speed [m/s]; altitude = start + its integral.
    pub v_up_m_s: Channel,
    /// Pitch above the flight-path angle [rad] (angle of attack; ground attitude when parked).
    pub pitch_offset_rad: Channel,
    /// Roll added to the coordinated-turn bank [rad] (ground attitude when parked).
    pub roll_offset_rad: Channel,
    /// Where each phase begins [s], for reports and tests.
    pub phases: Vec<(&'static str, f64)>,
    pub end_s: f64,
    /// The parks' disturbances, realised.
    pub disturbances: Disturbances,
}

impl FlightPlan {
    /// Lays out the flight: the cruise is sized so that the whole lasts `duration_s`.
    pub fn build(params: &ProfileParams) -> Self {
        if params.parked_only {
            return Self::layout(params, 0.0);
        }
        let probe = Self::layout(params, 1000.0);
        let cruise_s = 1000.0 + (params.duration_s - probe.end_s);
        Self::layout(
            params,
            cruise_s.max(60.0 * (params.cruise_turns as f64 + 1.0)),
        )
    }

    fn layout(p: &ProfileParams, cruise_s: f64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(p.seed);
        let mut b = Builder {
            speed: Channel::new(0.0),
            turn: Channel::new(0.0),
            v_up: Channel::new(0.0),
            pitch: Channel::new(p.ground_pitch_start_deg.to_radians()),
            roll: Channel::new(p.ground_roll_start_deg.to_radians()),
            heading_deg: p.initial_heading_deg,
            phases: vec![("parked", 0.0)],
        };
        if p.parked_only {
            return b.finish(p, p.duration_s);
        }
        let mut t = p.park_start_s;

        // Taxi out with two turns.
        b.phase("taxi", t);
        b.speed.ramp_to(t, 20.0, p.taxi_speed_m_s);
        t += 30.0;
        let side = if rng.gen_bool(0.5) { 1.0 } else { -1.0 };
        t = b.turn_by(t, side * rng.gen_range(70.0..110.0), 3.0, 4.0) + 40.0;
        t = b.turn_by(t, -side * rng.gen_range(60.0..120.0), 3.0, 4.0) + 30.0;
        b.speed.ramp_to(t, 15.0, 0.0);
        t += 15.0 + 20.0; // lined up, holding

        // Take-off roll, rotation, lift-off.
        b.phase("take-off", t);
        let v_rotate = 80.0;
        b.speed.ramp_to(t, 40.0, v_rotate);
        t += 40.0;
        b.pitch.ramp_to(t, 5.0, 6f64.to_radians());
        b.roll.ramp_to(t, 5.0, 0.0);
        b.speed.ramp_to(t, 60.0, 120.0);
        let lift_off = t + 3.0;

        // Climb: vertical speed sized to reach the cruise altitude exactly.
        b.phase("climb", lift_off);
        let (d_up, d_level) = (10.0, 40.0);
        let climb = p.climb_rate_m_s;
        let hold = (p.cruise_alt_m - p.start_alt_m) / climb - 0.5 * (d_up + d_level);
        b.v_up.ramp_to(lift_off, d_up, climb);
        let top_of_climb = lift_off + d_up + hold;
        b.v_up.ramp_to(top_of_climb, d_level, 0.0);
        let climb_speed_from = lift_off + 70.0;
        b.speed.ramp_to(
            climb_speed_from,
            top_of_climb - climb_speed_from,
            p.cruise_speed_m_s,
        );
        b.pitch.ramp_to(top_of_climb, d_level, 2.5f64.to_radians());
        let climb_turn = b.bank_rate(18.0, 180.0);
        b.turn_by(
            lift_off + 150.0,
            rng.gen_range(-60.0..60.0),
            climb_turn,
            8.0,
        );

        // Cruise with coordinated turns.
        let cruise_from = top_of_climb + d_level;
        b.phase("cruise", cruise_from);
        let slot = cruise_s / (p.cruise_turns as f64 + 1.0);
        for i in 0..p.cruise_turns {
            let bank = rng.gen_range(0.6..1.0) * p.max_bank_deg;
            let angle = rng.gen_range(p.cruise_turn_deg.0..p.cruise_turn_deg.1)
                * if rng.gen_bool(0.5) { 1.0 } else { -1.0 };
            let at = cruise_from + slot * (i as f64 + rng.gen_range(0.6..1.2));
            let rate = b.bank_rate(bank, p.cruise_speed_m_s);
            b.turn_by(at, angle, rate, 8.0);
        }
        let top_of_descent = (cruise_from + cruise_s).max(b.turn.busy_until_s() + 30.0);

        // Descent, approach, flare: vertical speed sized to reach the arrival elevation.
        b.phase("descent", top_of_descent);
        let (d1, d2, d3) = (30.0, 20.0, 8.0);
        let (r1, r2, approach_s) = (p.descent_rate_m_s, 3.5, 100.0);
        let drop = p.cruise_alt_m - p.end_alt_m;
        let hold1 =
            (drop - r1 * d1 / 2.0 - (r1 + r2) / 2.0 * d2 - r2 * approach_s - r2 * d3 / 2.0) / r1;
        assert!(hold1 > 0.0, "descent too short for the profile's altitudes");
        b.v_up.ramp_to(top_of_descent, d1, -r1);
        let approach_from = top_of_descent + d1 + hold1;
        b.v_up.ramp_to(approach_from, d2, -r2);
        let flare_from = approach_from + d2 + approach_s;
        b.v_up.ramp_to(flare_from, d3, 0.0);
        let touchdown = flare_from + d3;
        let span = approach_from - top_of_descent;
        b.speed.ramp_to(top_of_descent, 0.45 * span, 150.0);
        b.speed
            .ramp_to(approach_from - 0.45 * span, 0.45 * span, 75.0);
        b.pitch
            .ramp_to(approach_from - 0.45 * span, 0.45 * span, 4f64.to_radians());
        let descent_turn = b.bank_rate(18.0, 180.0);
        b.turn_by(
            top_of_descent + 0.3 * span,
            rng.gen_range(-90.0..90.0),
            descent_turn,
            8.0,
        );
        b.phase("approach", approach_from);

        // Landing, roll-out, taxi in to the final heading, park.
        b.phase("landing", touchdown);
        b.pitch
            .ramp_to(touchdown, 6.0, p.ground_pitch_end_deg.to_radians());
        b.roll
            .ramp_to(touchdown, 6.0, p.ground_roll_end_deg.to_radians());
        b.speed.ramp_to(touchdown, 40.0, 12.0);
        t = touchdown + 40.0;
        b.speed.ramp_to(t, 10.0, p.taxi_speed_m_s);
        t += 15.0;
        b.phase("taxi", t);
        t = b.turn_by(t, rng.gen_range(-120.0..120.0), 3.0, 4.0) + 30.0;
        let to_final = wrap_deg(p.final_heading_deg - b.heading_deg);
        t = b.turn_by(t, to_final, 3.0, 4.0) + 20.0;
        b.speed.ramp_to(t, 15.0, 0.0);
        t += 15.0;
        b.phase("parked", t);
        b.finish(p, t + p.park_end_s)
    }
}

struct Builder {
    speed: Channel,
    turn: Channel,
    v_up: Channel,
    pitch: Channel,
    roll: Channel,
    heading_deg: f64,
    phases: Vec<(&'static str, f64)>,
}

impl Builder {
    fn phase(&mut self, name: &'static str, t: f64) {
        self.phases.push((name, t));
    }

    /// Turn rate [deg/s] of a coordinated turn with `bank_deg` at `speed_m_s`.
    fn bank_rate(&self, bank_deg: f64, speed_m_s: f64) -> f64 {
        (G_LAYOUT_M_S2 * bank_deg.to_radians().tan() / speed_m_s).to_degrees()
    }

    /// A turn of `angle_deg` at up to `rate_deg_s`, rolling in and out over `ramp_s`, starting
    /// at `t` or as soon as the previous turn has ended; returns when it ends. Small angles are
    /// flown at a lower rate with no hold.
    fn turn_by(&mut self, t: f64, angle_deg: f64, rate_deg_s: f64, ramp_s: f64) -> f64 {
        let t = t.max(self.turn.busy_until_s() + 10.0);
        if angle_deg.abs() < 1e-9 {
            return t;
        }
        // Heading change of a turn = rate · (hold + ramp): each ramp contributes half its length.
        let mut rate = rate_deg_s.abs();
        let mut hold = angle_deg.abs() / rate - ramp_s;
        if hold < 0.0 {
            rate = angle_deg.abs() / ramp_s;
            hold = 0.0;
        }
        let signed = rate.copysign(angle_deg).to_radians();
        self.turn.ramp_to(t, ramp_s, signed);
        if hold > 0.0 {
            self.turn.ramp_to(t + ramp_s + hold, ramp_s, 0.0);
        } else {
            self.turn.ramp_to(t + ramp_s, ramp_s, 0.0);
        }
        self.heading_deg += angle_deg;
        t + 2.0 * ramp_s + hold
    }

    fn finish(self, p: &ProfileParams, end_s: f64) -> FlightPlan {
        let initial_end = self.phases.get(1).map_or(end_s, |ph| ph.1);
        let final_start = if self.phases.len() > 1 {
            self.phases.last().map_or(end_s, |ph| ph.1)
        } else {
            end_s
        };
        FlightPlan {
            disturbances: Disturbances::realise(&p.disturbances, initial_end, final_start, end_s),
            params: p.clone(),
            speed_m_s: self.speed,
            turn_rate_rad_s: self.turn,
            v_up_m_s: self.v_up,
            pitch_offset_rad: self.pitch,
            roll_offset_rad: self.roll,
            phases: self.phases,
            end_s,
        }
    }
}
