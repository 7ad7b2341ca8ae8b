//! Tours: the poses where a simulated robot stops and scans, with noisy odometry and compass.
//!
//! A [`Tour`] lists stops (true poses in a room). [`run_tour`] drives a *scanner* through
//! them: at each stop it calls the scanner with the true pose and records what it returns,
//! together with the odometry pose the robot would believe (true increments with noise, see
//! [`OdometryNoise`]) and a noisy compass heading. The scanner is any closure
//! `FnMut(Pose) -> Vec<(angle_rad, Option<range_m>)>`, angles in the body frame; the plain
//! ray caster [`ray_cast_scanner`] is one, a simulated scanner module is another.
//!
//! The tour file format is TOML (see `docs/mapping.md`, "Tours"); errors name the line.

use serde::Deserialize;
use toml::Spanned;

use super::pose::{Pose, between, compass_heading_from_yaw, pose, wrap_angle};
use super::rng::SplitMix64;
use super::{Beam, Compass};
use crate::room::{Room, line_column};

/// Odometry noise of a tour: each increment between stops is split into a turn, a straight
/// move and a turn (Thrun, Burgard & Fox 2005, *Probabilistic Robotics*, §5.4), and each
/// part gets zero-mean Gaussian noise.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OdometryNoise {
    /// σ of the distance, per metre driven.
    pub sigma_m_per_m: f64,
    /// σ of each turn, per radian turned.
    pub sigma_rad_per_rad: f64,
    /// σ of each turn, per metre driven (the drift of a straight drive).
    pub sigma_rad_per_m: f64,
}

impl Default for OdometryNoise {
    fn default() -> Self {
        Self { sigma_m_per_m: 0.05, sigma_rad_per_rad: 0.05, sigma_rad_per_m: 0.05 }
    }
}

/// A tour: stops and noise.
#[derive(Debug, Clone, PartialEq)]
pub struct Tour {
    /// True poses of the stops, world frame.
    pub stops: Vec<Pose>,
    /// Odometry noise.
    pub odometry: OdometryNoise,
    /// σ of the compass heading, radians; `None` for a robot without compass.
    pub compass_sigma_rad: Option<f64>,
    /// Seed of the noise.
    pub seed: u64,
}

/// What the robot recorded at one stop.
#[derive(Debug, Clone, PartialEq)]
pub struct TourStop {
    /// The true pose (for scoring only).
    pub truth: Pose,
    /// The pose from odometry: the first stop's true pose, then noisy increments.
    pub odometry: Pose,
    /// The compass reading, if the tour has a compass.
    pub compass: Option<Compass>,
    /// The scan.
    pub beams: Vec<Beam>,
}

/// An error in a tour or a tour file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("line {line}, column {column}: {message}")]
pub struct TourError {
    /// Line, 1-based (0 when there is no position).
    pub line: usize,
    /// Column, 1-based.
    pub column: usize,
    /// What is wrong.
    pub message: String,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTour {
    seed: Option<u64>,
    odometry: Option<Spanned<RawNoise>>,
    compass: Option<Spanned<RawCompass>>,
    #[serde(default)]
    stop: Vec<Spanned<RawStop>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawNoise {
    sigma_m_per_m: Option<Spanned<f64>>,
    sigma_rad_per_rad: Option<Spanned<f64>>,
    sigma_rad_per_m: Option<Spanned<f64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCompass {
    sigma_deg: Spanned<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawStop {
    x: Spanned<f64>,
    y: Spanned<f64>,
    yaw_deg: Spanned<f64>,
}

impl Tour {
    /// Parses a tour file.
    ///
    /// # Errors
    ///
    /// [`TourError`] with the line and column of the offending key or value: TOML syntax,
    /// unknown keys, negative or non-finite noise, non-finite poses, fewer than one stop.
    pub fn from_toml_str(text: &str) -> Result<Self, TourError> {
        let error = |offset: usize, message: String| {
            let (line, column) = line_column(text, offset);
            TourError { line, column, message }
        };
        let raw: RawTour = toml::from_str(text)
            .map_err(|e| error(e.span().map_or(0, |s| s.start), e.message().to_string()))?;
        let sigma = |value: &Option<Spanned<f64>>, default: f64, name: &str| match value {
            None => Ok(default),
            Some(v) if v.get_ref().is_finite() && *v.get_ref() >= 0.0 => Ok(*v.get_ref()),
            Some(v) => Err(error(v.span().start, format!("{name} must be a number ≥ 0"))),
        };
        let defaults = OdometryNoise::default();
        let odometry = match &raw.odometry {
            None => defaults,
            Some(noise) => {
                let n = noise.get_ref();
                OdometryNoise {
                    sigma_m_per_m: sigma(
                        &n.sigma_m_per_m,
                        defaults.sigma_m_per_m,
                        "sigma_m_per_m",
                    )?,
                    sigma_rad_per_rad: sigma(
                        &n.sigma_rad_per_rad,
                        defaults.sigma_rad_per_rad,
                        "sigma_rad_per_rad",
                    )?,
                    sigma_rad_per_m: sigma(
                        &n.sigma_rad_per_m,
                        defaults.sigma_rad_per_m,
                        "sigma_rad_per_m",
                    )?,
                }
            }
        };
        let compass_sigma_rad = match &raw.compass {
            None => None,
            Some(c) => {
                Some(sigma(&Some(c.get_ref().sigma_deg.clone()), 0.0, "sigma_deg")?.to_radians())
            }
        };
        let mut stops = Vec::new();
        for stop in &raw.stop {
            let s = stop.get_ref();
            for value in [&s.x, &s.y, &s.yaw_deg] {
                if !value.get_ref().is_finite() || value.get_ref().abs() > 1e6 {
                    return Err(error(value.span().start, "not a finite coordinate".into()));
                }
            }
            stops.push(pose(*s.x.get_ref(), *s.y.get_ref(), s.yaw_deg.get_ref().to_radians()));
        }
        if stops.is_empty() {
            return Err(error(0, "a tour needs at least one [[stop]]".into()));
        }
        Ok(Self { stops, odometry, compass_sigma_rad, seed: raw.seed.unwrap_or(1) })
    }

    /// Reads a tour file.
    ///
    /// # Errors
    ///
    /// As [`Tour::from_toml_str`], or line 0 if the file cannot be read.
    pub fn from_file(path: &std::path::Path) -> Result<Self, TourError> {
        let text = std::fs::read_to_string(path).map_err(|e| TourError {
            line: 0,
            column: 0,
            message: format!("{}: {e}", path.display()),
        })?;
        Self::from_toml_str(&text)
    }
}

/// Drives `scanner` through the tour's stops in `room`.
///
/// The odometry starts at the first stop's true pose (the map's frame is the room's); each
/// later stop adds the true increment with noise. The compass reads the true heading plus
/// Gaussian noise.
///
/// # Errors
///
/// [`TourError`] (line 0) naming the first stop that is not free space in the room.
pub fn run_tour<S>(room: &Room, tour: &Tour, mut scanner: S) -> Result<Vec<TourStop>, TourError>
where
    S: FnMut(Pose) -> Vec<(f64, Option<f64>)>,
{
    for (index, stop) in tour.stops.iter().enumerate() {
        let at = stop.translation.vector;
        if !room.is_free(nalgebra::Point2::from(at)) {
            return Err(TourError {
                line: 0,
                column: 0,
                message: format!(
                    "stop {} at ({:.3}, {:.3}) is not free space in the room",
                    index + 1,
                    at.x,
                    at.y
                ),
            });
        }
    }
    let mut rng = SplitMix64::new(tour.seed);
    let mut result = Vec::with_capacity(tour.stops.len());
    let mut odometry = tour.stops.first().copied().unwrap_or_else(Pose::identity);
    for (index, truth) in tour.stops.iter().enumerate() {
        if index > 0 {
            let increment = between(&tour.stops[index - 1], truth);
            odometry *= noisy_increment(&increment, &tour.odometry, &mut rng);
        }
        let compass = tour.compass_sigma_rad.map(|sigma| {
            let noisy_yaw = truth.rotation.angle() + sigma * rng.normal();
            Compass { heading_rad: compass_heading_from_yaw(noisy_yaw), sigma_rad: sigma }
        });
        let beams = scanner(*truth)
            .into_iter()
            .map(|(angle_rad, range_m)| Beam { angle_rad, range_m })
            .collect();
        result.push(TourStop { truth: *truth, odometry, compass, beams });
    }
    Ok(result)
}

/// An increment with the rotation–translation–rotation noise of [`OdometryNoise`].
fn noisy_increment(increment: &Pose, noise: &OdometryNoise, rng: &mut SplitMix64) -> Pose {
    let (dx, dy) = (increment.translation.x, increment.translation.y);
    let distance = dx.hypot(dy);
    let first_turn = if distance > 1e-9 { dy.atan2(dx) } else { 0.0 };
    let second_turn = wrap_angle(increment.rotation.angle() - first_turn);
    let turn_sigma =
        |turn: f64| noise.sigma_rad_per_rad * turn.abs() + noise.sigma_rad_per_m * distance;
    let noisy_first = first_turn + turn_sigma(first_turn) * rng.normal();
    let noisy_distance = distance + noise.sigma_m_per_m * distance * rng.normal();
    let noisy_second = second_turn + turn_sigma(second_turn) * rng.normal();
    pose(
        noisy_distance * noisy_first.cos(),
        noisy_distance * noisy_first.sin(),
        noisy_first + noisy_second,
    )
}

/// The window and noise of [`ray_cast_scanner`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RayScan {
    /// Field of view, radians (π for 180°, 2π for 360°), centred on the robot's forward axis.
    pub fov_rad: f64,
    /// Angle between beams, radians (1.8° gives 100 samples per 180°).
    pub step_rad: f64,
    /// Shortest range reported, metres; nearer surfaces give no reading.
    pub min_range_m: f64,
    /// Longest range reported, metres.
    pub max_range_m: f64,
    /// σ of the Gaussian range noise, metres.
    pub noise_sigma_m: f64,
    /// Seed of the noise.
    pub seed: u64,
}

impl Default for RayScan {
    fn default() -> Self {
        Self {
            fov_rad: std::f64::consts::PI,
            step_rad: 1.8f64.to_radians(),
            min_range_m: 0.2,
            max_range_m: 1.5,
            noise_sigma_m: 0.01,
            seed: 7,
        }
    }
}

/// A scanner that ray-casts the room: beams from `−fov/2` (for a full circle, from −π) in
/// `step_rad` steps; a hit outside `min_range_m..=max_range_m` after noise is no reading.
pub fn ray_cast_scanner(
    room: &Room,
    spec: RayScan,
) -> impl FnMut(Pose) -> Vec<(f64, Option<f64>)> + '_ {
    let mut rng = SplitMix64::new(spec.seed);
    let full_circle = spec.fov_rad >= std::f64::consts::TAU - 1e-9;
    let count = if spec.step_rad > 0.0 && spec.fov_rad.is_finite() {
        let n = (spec.fov_rad / spec.step_rad).round() as usize;
        if full_circle { n } else { n + 1 }
    } else {
        0
    };
    move |at: Pose| {
        let origin = nalgebra::Point2::from(at.translation.vector);
        (0..count.min(100_000))
            .map(|i| {
                let angle = -spec.fov_rad / 2.0 + i as f64 * spec.step_rad;
                let hit = room.cast(origin, at.rotation.angle() + angle, spec.max_range_m + 0.1);
                let range = hit
                    .map(|h| h.range_m + spec.noise_sigma_m * rng.normal())
                    .filter(|r| (spec.min_range_m..=spec.max_range_m).contains(r));
                (angle, range)
            })
            .collect()
    }
}
