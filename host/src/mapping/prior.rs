//! What the odometry and the compass say about a scan's pose before it is matched: a predicted
//! pose with a covariance.
//!
//! # Odometry
//!
//! An increment between two stops is a turn `θ₁`, a straight move `d` and a turn `θ₂` (Thrun,
//! Burgard & Fox 2005, *Probabilistic Robotics*, §5.4), each with zero-mean Gaussian noise:
//! `σ_d = a_d·d`, `σ_θᵢ = a_θθ·|θᵢ| + a_θd·d`. To first order the end pose's error is, in
//! the frame that points along the move:
//!
//! ```text
//! along  = δd                 var σ_d²
//! across = d·δθ₁              var d²·σ_θ₁²
//! yaw    = δθ₁ + δθ₂          var σ_θ₁² + σ_θ₂²,   cov(across, yaw) = d·σ_θ₁²
//! ```
//!
//! [`PriorModel::covariance`] rotates this into the world frame and adds a floor
//! (the previous pose's own uncertainty, and the part of the odometry's error the model does
//! not describe).
//!
//! # Fusion
//!
//! Estimates combine in information form: `Ω = Σ Ωᵢ`, `μ = Ω⁻¹ Σ Ωᵢ μᵢ`, with the headings
//! unwrapped around the first estimate. A compass is a measurement of the heading alone.

use nalgebra::{Matrix3, Vector3};

use super::Compass;
use super::pose::{Pose, pose, to_xy_yaw, wrap_angle, yaw_from_compass_heading};

/// The covariance of a pose estimate: `(x, y, yaw)` in the world frame, metres and radians.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseCovariance(pub Matrix3<f64>);

impl PoseCovariance {
    /// Independent errors: `sigma_xy_m` on both axes, `sigma_yaw_rad` on the heading.
    #[must_use]
    pub fn isotropic(sigma_xy_m: f64, sigma_yaw_rad: f64) -> Self {
        Self(Matrix3::from_diagonal(&Vector3::new(
            sigma_xy_m * sigma_xy_m,
            sigma_xy_m * sigma_xy_m,
            sigma_yaw_rad * sigma_yaw_rad,
        )))
    }

    /// The larger of the two position σ, metres.
    #[must_use]
    pub fn sigma_xy_m(&self) -> f64 {
        self.0[(0, 0)].max(self.0[(1, 1)]).max(0.0).sqrt()
    }

    /// The heading σ, radians.
    #[must_use]
    pub fn sigma_yaw_rad(&self) -> f64 {
        self.0[(2, 2)].max(0.0).sqrt()
    }

    /// The information matrix (the inverse), if the covariance is positive definite.
    #[must_use]
    pub fn information(&self) -> Option<Matrix3<f64>> {
        let valid = self.0.iter().all(|v| v.is_finite())
            && self.0[(0, 0)] > 0.0
            && self.0[(1, 1)] > 0.0
            && self.0[(2, 2)] > 0.0;
        if !valid {
            return None;
        }
        self.0.cholesky().map(|c| c.inverse())
    }
}

/// A predicted pose and its uncertainty.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prediction {
    /// The pose.
    pub pose: Pose,
    /// Its covariance.
    pub covariance: PoseCovariance,
}

impl Prediction {
    /// The inverse-covariance weighted mean of two estimates. If either covariance is not
    /// positive definite, `self` is returned unchanged.
    #[must_use]
    pub fn fuse(&self, other: &Prediction) -> Prediction {
        let (Some(a), Some(b)) = (self.covariance.information(), other.covariance.information())
        else {
            return *self;
        };
        let mean_a = Vector3::from(to_xy_yaw(&self.pose));
        let mut mean_b = Vector3::from(to_xy_yaw(&other.pose));
        mean_b[2] = mean_a[2] + wrap_angle(mean_b[2] - mean_a[2]);
        let information = a + b;
        let Some(covariance) = information.cholesky().map(|c| c.inverse()) else {
            return *self;
        };
        let mean = covariance * (a * mean_a + b * mean_b);
        Prediction {
            pose: pose(mean[0], mean[1], wrap_angle(mean[2])),
            covariance: PoseCovariance(covariance),
        }
    }

    /// The estimate after a compass reading (a measurement of the heading alone). Without a
    /// usable reading, `self`.
    #[must_use]
    pub fn with_compass(&self, compass: Option<Compass>) -> Prediction {
        let Some(c) = compass.filter(|c| c.sigma_rad > 0.0 && c.heading_rad.is_finite()) else {
            return *self;
        };
        let Some(a) = self.covariance.information() else {
            return *self;
        };
        let mean_a = Vector3::from(to_xy_yaw(&self.pose));
        let yaw = mean_a[2] + wrap_angle(yaw_from_compass_heading(c.heading_rad) - mean_a[2]);
        let weight = 1.0 / (c.sigma_rad * c.sigma_rad);
        let mut information = a;
        information[(2, 2)] += weight;
        let Some(covariance) = information.cholesky().map(|c| c.inverse()) else {
            return *self;
        };
        let mean = covariance * (a * mean_a + Vector3::new(0.0, 0.0, weight * yaw));
        Prediction {
            pose: pose(mean[0], mean[1], wrap_angle(mean[2])),
            covariance: PoseCovariance(covariance),
        }
    }
}

/// Uncertainty of an odometry increment (see the module docs): the noise of the turn, move,
/// turn model and a floor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PriorModel {
    /// σ of the position added to every prediction, metres.
    pub xy_base_m: f64,
    /// σ of the heading added to every prediction, radians.
    pub yaw_base_rad: f64,
    /// σ of the distance, per metre driven (`a_d`).
    pub sigma_m_per_m: f64,
    /// σ of each turn, per radian turned (`a_θθ`).
    pub sigma_rad_per_rad: f64,
    /// σ of each turn, per metre driven (`a_θd`).
    pub sigma_rad_per_m: f64,
}

impl Default for PriorModel {
    /// A wheeled robot's odometry without a known noise model: 10 % of the distance, 10 % of
    /// each turn and 0.05 rad per metre, over a floor of 3 cm and 0.03 rad.
    fn default() -> Self {
        Self {
            xy_base_m: 0.03,
            yaw_base_rad: 0.03,
            sigma_m_per_m: 0.1,
            sigma_rad_per_rad: 0.1,
            sigma_rad_per_m: 0.05,
        }
    }
}

impl PriorModel {
    /// The prior for an odometry with the noise of a tour, over a floor of 1 cm and 0.01 rad.
    #[must_use]
    pub fn from_noise(noise: &super::tour::OdometryNoise) -> Self {
        Self {
            xy_base_m: 0.01,
            yaw_base_rad: 0.01,
            sigma_m_per_m: noise.sigma_m_per_m,
            sigma_rad_per_rad: noise.sigma_rad_per_rad,
            sigma_rad_per_m: noise.sigma_rad_per_m,
        }
    }

    /// The covariance, world frame, of the pose reached from a pose with heading
    /// `start_yaw_rad` by the odometry increment `increment` (body frame of the start).
    #[must_use]
    pub fn covariance(&self, start_yaw_rad: f64, increment: &Pose) -> PoseCovariance {
        let (dx, dy) = (increment.translation.x, increment.translation.y);
        let distance = dx.hypot(dy);
        let first = if distance > 1e-9 { dy.atan2(dx) } else { 0.0 };
        let second = wrap_angle(increment.rotation.angle() - first);
        let turn =
            |angle: f64| self.sigma_rad_per_rad * angle.abs() + self.sigma_rad_per_m * distance;
        let (s1, s2) = (turn(first), turn(second));
        let along = self.sigma_m_per_m * distance;
        // In the frame of the move: along, across, yaw.
        let local = Matrix3::new(
            along * along,
            0.0,
            0.0,
            0.0,
            distance * distance * s1 * s1,
            distance * s1 * s1,
            0.0,
            distance * s1 * s1,
            s1 * s1 + s2 * s2,
        );
        let (sin, cos) = (start_yaw_rad + first).sin_cos();
        let rotation = Matrix3::new(cos, -sin, 0.0, sin, cos, 0.0, 0.0, 0.0, 1.0);
        let floor = PoseCovariance::isotropic(self.xy_base_m, self.yaw_base_rad).0;
        PoseCovariance(rotation * local * rotation.transpose() + floor)
    }

    /// The prediction from a pose by an odometry increment.
    #[must_use]
    pub fn predict(&self, from: &Pose, increment: &Pose) -> Prediction {
        Prediction {
            pose: from * increment,
            covariance: self.covariance(from.rotation.angle(), increment),
        }
    }

    /// The prediction of the pose *before* an odometry increment from the pose after it.
    #[must_use]
    pub fn predict_back(&self, to: &Pose, increment: &Pose) -> Prediction {
        let start = to * increment.inverse();
        Prediction { pose: start, covariance: self.covariance(start.rotation.angle(), increment) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mapping::pose::compass_heading_from_yaw;

    #[test]
    fn straight_move_should_be_uncertain_along_and_across_as_the_model_says() {
        let model = PriorModel {
            xy_base_m: 0.0,
            yaw_base_rad: 1e-6,
            sigma_m_per_m: 0.1,
            sigma_rad_per_rad: 0.0,
            sigma_rad_per_m: 0.1,
        };
        // 1 m north (the start faces north, no turn).
        let c = model.covariance(std::f64::consts::FRAC_PI_2, &pose(1.0, 0.0, 0.0)).0;
        assert!((c[(1, 1)] - 0.01).abs() < 1e-9, "along = north: {c}");
        assert!((c[(0, 0)] - 0.01).abs() < 1e-9, "across = east: {c}");
        assert!((c[(2, 2)] - 0.02).abs() < 1e-9);
        // A heading error to the left moves the end to the west: negative correlation of x
        // and yaw.
        assert!(c[(0, 2)] < 0.0 && c[(1, 2)].abs() < 1e-9, "{c}");
    }

    #[test]
    fn fusion_should_weigh_by_information() {
        let a = Prediction {
            pose: pose(0.0, 0.0, 0.0),
            covariance: PoseCovariance::isotropic(0.1, 0.1),
        };
        let b = Prediction {
            pose: pose(0.3, 0.0, 0.2),
            covariance: PoseCovariance::isotropic(0.2, 0.1),
        };
        let f = a.fuse(&b);
        assert!((f.pose.translation.x - 0.06).abs() < 1e-9);
        assert!((f.pose.rotation.angle() - 0.1).abs() < 1e-9);
        assert!(f.covariance.sigma_xy_m() < 0.1);
    }

    #[test]
    fn compass_should_pull_the_heading_across_the_wrap() {
        let a = Prediction {
            pose: pose(0.0, 0.0, 3.1),
            covariance: PoseCovariance::isotropic(0.1, 0.1),
        };
        let compass = Compass { heading_rad: compass_heading_from_yaw(-3.1), sigma_rad: 0.1 };
        let f = a.with_compass(Some(compass));
        assert!(f.pose.rotation.angle().abs() > 3.1, "{}", f.pose.rotation.angle());
        assert!((f.covariance.sigma_yaw_rad() - 0.1 / 2f64.sqrt()).abs() < 1e-9);
    }
}
