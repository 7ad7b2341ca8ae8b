//! How far a range reading is trusted: the sensor's window and its noise as a function of the
//! range.
//!
//! A triangulating IR sensor measures an angle, so its output falls roughly as `1/d` and a
//! fixed voltage noise `σ_V` becomes a range noise that grows as `d²`: with `V ≈ k/d`,
//! `σ_d ≈ σ_V · d² / k`. For the GP2Y0A02YK0F (`k` ≈ 0.6 V·m from its datasheet curve,
//! `σ_V` ≈ 30 mV) that is about 5 cm at 1 m and 11 cm at 1.5 m, against under 1 cm at 0.4 m.
//! [`RangeModel::sigma_m`] is `σ(r) = sigma_base_m + sigma_per_m2 · r²`; the default is the
//! upper envelope of what the simulated module's scans of the tours show (`docs/mapping.md`,
//! "Range noise").
//!
//! The grid uses it in three ways:
//!
//! - a reading whose σ exceeds [`RangeModel::max_hit_sigma_m`] marks no wall (it only clears
//!   the cells well before it): near the end of its range the sensor reports walls that are
//!   not there, at the range where its curve flattens;
//! - a reading clears the cells along its beam only up to `r − 2σ(r)`, so that a reading that
//!   overshoots does not erase the wall it overshot;
//! - a wall cell's position is the mean of its end points weighted by `1/σ²`, so that near
//!   readings place it.
//!
//! The matcher does not weigh end points by their σ: widening each point's likelihood field by
//! its σ and weighing it by `1/σ²` made the tours' matches worse (the near points of a scan
//! often lie on one wall and fix one direction only; the far ones fix the other).

/// The sensor's window and noise.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RangeModel {
    /// The range limit, metres: readings beyond it are no-return beams, and a no-return beam
    /// clears the cells up to [`RangeModel::clear_no_return_m`].
    pub max_range_m: f64,
    /// How far a no-return beam clears the cells, metres (at most `max_range_m`).
    pub clear_no_return_m: f64,
    /// σ of a reading at range 0, metres.
    pub sigma_base_m: f64,
    /// Growth of σ with the square of the range, per metre (σ in metres at 1 m).
    pub sigma_per_m2: f64,
    /// Readings noisier than this mark no wall, metres.
    pub max_hit_sigma_m: f64,
}

impl Default for RangeModel {
    /// The head's GP2Y0A02YK0F through the module (three samples per angle), window 0–1.5 m.
    fn default() -> Self {
        Self::infrared(1.5)
    }
}

impl RangeModel {
    /// The GP2Y0A02YK0F model (see the module docs) with range limit `max_range_m`.
    #[must_use]
    pub fn infrared(max_range_m: f64) -> Self {
        Self {
            max_range_m,
            clear_no_return_m: max_range_m,
            sigma_base_m: 0.005,
            sigma_per_m2: 0.05,
            max_hit_sigma_m: 0.09,
        }
    }

    /// A laser scanner (the CARMEN logs' SICK LMS: about 1 cm), with range limit
    /// `max_range_m`.
    #[must_use]
    pub fn laser(max_range_m: f64) -> Self {
        Self::constant(max_range_m, 0.01)
    }

    /// A sensor whose noise does not grow with the range, σ `sigma_m`.
    #[must_use]
    pub fn constant(max_range_m: f64, sigma_m: f64) -> Self {
        Self {
            max_range_m,
            clear_no_return_m: max_range_m,
            sigma_base_m: sigma_m,
            sigma_per_m2: 0.0,
            max_hit_sigma_m: f64::INFINITY,
        }
    }

    /// The same model with another range limit (the no-return clearing scaled with it).
    #[must_use]
    pub fn with_max_range(self, max_range_m: f64) -> Self {
        let clear = if self.max_range_m > 0.0 {
            self.clear_no_return_m / self.max_range_m * max_range_m
        } else {
            max_range_m
        };
        Self { max_range_m, clear_no_return_m: clear.min(max_range_m), ..self }
    }

    /// σ of a reading at `range_m`, metres (at least 1 mm).
    #[must_use]
    pub fn sigma_m(&self, range_m: f64) -> f64 {
        (self.sigma_base_m + self.sigma_per_m2 * range_m * range_m).max(0.001)
    }

    /// Whether a reading at `range_m` marks a wall.
    #[must_use]
    pub fn marks_wall(&self, range_m: f64) -> bool {
        self.sigma_m(range_m) <= self.max_hit_sigma_m
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn infrared_noise_should_grow_with_the_square_of_the_range() {
        let model = RangeModel::default();
        assert!(model.sigma_m(0.4) < 0.015);
        assert!((model.sigma_m(1.0) - 0.055).abs() < 1e-12);
        assert!(model.marks_wall(1.2));
        assert!(!model.marks_wall(1.4));
    }

    #[test]
    fn constant_noise_should_mark_every_reading() {
        let model = RangeModel::constant(1.5, 0.01);
        assert_eq!(model.sigma_m(0.2), model.sigma_m(1.5));
        assert!(model.marks_wall(1.5));
        assert_eq!(model.with_max_range(3.0).clear_no_return_m, 3.0);
    }
}
