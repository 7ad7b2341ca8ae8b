//! Poses as 2-D rigid transforms, and the seed's local-to-global transform (§5.2).
//!
//! # Frames
//!
//! The world frame follows REP 103: x east, y north, yaw counter-clockwise from east. The
//! robot's body frame also follows it: x forward, y left. A pose is an [`Isometry2`] from the
//! body frame to the world frame: `pose * p_body = p_world`.
//!
//! The seed (§5.2) writes local maps with x to the robot's right and y forward, and rotates
//! them by the compass heading α, measured clockwise from north:
//!
//! ```text
//! [x_g]   [ cos α   sin α   Δx ] [x_l]
//! [y_g] = [−sin α   cos α   Δy ] [y_l]
//! [ 1 ]   [   0       0      1 ] [ 1 ]
//! ```
//!
//! That is the same transform as the REP 103 pose with yaw `π/2 − α` and translation
//! `(Δx, Δy)`, applied to the body point `(y_l, −x_l)` ([`seed_local_to_body`]). A compass
//! gives magnetic north: subtract the declination first if the map is to be aligned with
//! true north (or let the map's north be magnetic north, as the seed does).

use nalgebra::{Isometry2, Matrix3, Point2, Vector2};

/// A 2-D rigid transform (rotation and translation), metres and radians.
pub type Pose = Isometry2<f64>;

/// The pose at `(x_m, y_m)` with yaw `yaw_rad` (REP 103).
#[must_use]
pub fn pose(x_m: f64, y_m: f64, yaw_rad: f64) -> Pose {
    Isometry2::new(Vector2::new(x_m, y_m), yaw_rad)
}

/// `[x, y, yaw]` of a pose, yaw in −π..π.
#[must_use]
pub fn to_xy_yaw(pose: &Pose) -> [f64; 3] {
    [pose.translation.x, pose.translation.y, pose.rotation.angle()]
}

/// Yaw (REP 103, counter-clockwise from east) of a compass heading (clockwise from north),
/// wrapped to −π..π.
#[must_use]
pub fn yaw_from_compass_heading(heading_rad: f64) -> f64 {
    wrap_angle(std::f64::consts::FRAC_PI_2 - heading_rad)
}

/// Compass heading (clockwise from north, 0..2π) of a yaw.
#[must_use]
pub fn compass_heading_from_yaw(yaw_rad: f64) -> f64 {
    (std::f64::consts::FRAC_PI_2 - yaw_rad).rem_euclid(std::f64::consts::TAU)
}

/// An angle wrapped to −π..π.
#[must_use]
pub fn wrap_angle(angle_rad: f64) -> f64 {
    let wrapped = (angle_rad + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU);
    wrapped - std::f64::consts::PI
}

/// The seed's homogeneous local-to-global matrix (§5.2) for compass heading `heading_rad`
/// and odometry offset `(dx_m, dy_m)`. It acts on the seed's local coordinates (x right,
/// y forward).
#[must_use]
pub fn seed_local_to_global(heading_rad: f64, dx_m: f64, dy_m: f64) -> Matrix3<f64> {
    let (sin, cos) = heading_rad.sin_cos();
    Matrix3::new(cos, sin, dx_m, -sin, cos, dy_m, 0.0, 0.0, 1.0)
}

/// The pose equivalent to [`seed_local_to_global`]: yaw from the compass heading,
/// translation from odometry.
#[must_use]
pub fn pose_from_compass(heading_rad: f64, dx_m: f64, dy_m: f64) -> Pose {
    pose(dx_m, dy_m, yaw_from_compass_heading(heading_rad))
}

/// A point of the seed's local map (x right, y forward) in the REP 103 body frame (x
/// forward, y left).
#[must_use]
pub fn seed_local_to_body(local: Point2<f64>) -> Point2<f64> {
    Point2::new(local.y, -local.x)
}

/// The relative motion from `from` to `to`, in `from`'s body frame: `from⁻¹ · to`.
#[must_use]
pub fn between(from: &Pose, to: &Pose) -> Pose {
    from.inv_mul(to)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seed_matrix_should_equal_the_rep103_pose() {
        for &(heading, dx, dy) in &[(0.0, 0.0, 0.0), (0.7, 1.0, -2.0), (4.0, -0.5, 0.3)] {
            let matrix = seed_local_to_global(heading, dx, dy);
            let pose = pose_from_compass(heading, dx, dy);
            let local = Point2::new(0.3, 1.1);
            let by_matrix = matrix * local.to_homogeneous();
            let by_pose = pose * seed_local_to_body(local);
            assert!((by_matrix.x - by_pose.x).abs() < 1e-12);
            assert!((by_matrix.y - by_pose.y).abs() < 1e-12);
        }
    }

    #[test]
    fn compass_east_should_be_yaw_zero() {
        assert!(yaw_from_compass_heading(std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        let north = yaw_from_compass_heading(0.0);
        assert!((north - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        let back = compass_heading_from_yaw(yaw_from_compass_heading(1.0));
        assert!((back - 1.0).abs() < 1e-12);
    }
}
