//! Calibration fits: a smooth voltage → distance function through measured pairs.
//!
//! Both fits use the falling branch only (the points from the highest voltage on, by
//! distance), since one voltage has two distances around the near-side peak, and of it the
//! points within the rated range (with a 5 % margin) when at least four are there.
//!
//! - [`FitMethod::SeedSeries`], the seed's method (§4.2.1): several subsets of support points;
//!   through each, the series expansion that interpolates them exactly; every coefficient
//!   averaged over the subsets. The series is in the voltage, for the inverse distance:
//!   `1/d = c0 + c1·V + c2·V² + c3·V³`. (A series for `d` itself converges badly: `d` is
//!   close to hyperbolic in `V`, while `1/d` is close to straight.)
//! - [`FitMethod::InverseLeastSquares`]: `1/(d + k) = m·V + b`, least squares in `(m, b)` for
//!   each `k` of a search, keeping the `k` with the smallest RMS distance error.

use serde::Serialize;

use crate::calibration::Measurement;
use crate::sensor::Transfer;

/// A fit method.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FitMethod {
    /// The seed's averaged series expansion: coefficients `[c0, c1, c2, c3]` of `1/d`.
    SeedSeries,
    /// `1/(d + k) = m·V + b`: coefficients `[m, b, k]`.
    InverseLeastSquares,
}

/// A fitted transfer function and its error on the points it was fitted to.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Fit {
    /// The method.
    pub method: FitMethod,
    /// The coefficients (see [`FitMethod`]).
    pub coefficients: Vec<f64>,
    /// RMS distance error over the points, cm.
    pub rms_cm: f64,
    /// Largest |distance error| over the points, cm.
    pub max_abs_cm: f64,
    /// The number of points fitted (falling branch).
    pub n_points: usize,
    /// The rated range the fit answers, cm.
    #[serde(skip)]
    pub rated_range_cm: (f64, f64),
    /// The highest voltage of the data (the peak); above it the fit answers nothing.
    #[serde(skip)]
    pub peak_volts: f64,
}

/// Why a fit failed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FitError {
    /// Fewer than three points on the falling branch.
    #[error("need at least 3 measurements beyond the near-side peak, got {0}")]
    TooFewPoints(usize),
    /// The equations were singular (repeated voltages).
    #[error("the measurements do not determine a fit (repeated readings?)")]
    Singular,
}

impl Fit {
    /// The distance for a voltage (no range check).
    #[must_use]
    pub fn eval_cm(&self, volts: f64) -> f64 {
        match self.method {
            FitMethod::SeedSeries => {
                let inverse = self.coefficients.iter().rev().fold(0.0, |acc, c| acc * volts + c);
                1.0 / inverse
            }
            FitMethod::InverseLeastSquares => {
                let (m, b, k) = (self.coefficients[0], self.coefficients[1], self.coefficients[2]);
                1.0 / (m * volts + b) - k
            }
        }
    }
}

impl Transfer for Fit {
    fn distance_cm(&self, volts: f64) -> Option<f64> {
        if volts > self.peak_volts || volts <= 0.0 {
            return None;
        }
        let d = self.eval_cm(volts);
        (d.is_finite() && d > 0.0).then_some(d)
    }

    fn rated_range_cm(&self) -> (f64, f64) {
        self.rated_range_cm
    }
}

/// The falling-branch points sorted by distance.
#[must_use]
pub fn falling_branch(points: &[Measurement]) -> Vec<Measurement> {
    let mut sorted: Vec<Measurement> =
        points.iter().copied().filter(|p| p.distance_cm > 0.0).collect();
    sorted.sort_by(|a, b| a.distance_cm.total_cmp(&b.distance_cm));
    let Some(peak) =
        sorted.iter().enumerate().max_by(|a, b| a.1.volts.total_cmp(&b.1.volts)).map(|(i, _)| i)
    else {
        return sorted;
    };
    sorted.split_off(peak)
}

/// The falling-branch points within the rated range (5 % margin), or all of the falling
/// branch if fewer than four are inside: the fit should be best where it will be used.
fn fit_points(points: &[Measurement], rated_range_cm: (f64, f64)) -> Vec<Measurement> {
    let branch = falling_branch(points);
    let (low, high) = (rated_range_cm.0 * 0.95, rated_range_cm.1 * 1.05);
    let inside: Vec<Measurement> =
        branch.iter().copied().filter(|p| (low..=high).contains(&p.distance_cm)).collect();
    if inside.len() >= 4 { inside } else { branch }
}

fn stats(fit: &mut Fit, points: &[Measurement]) {
    let errors: Vec<f64> = points.iter().map(|p| fit.eval_cm(p.volts) - p.distance_cm).collect();
    fit.max_abs_cm = errors.iter().fold(0.0_f64, |a, e| a.max(e.abs()));
    fit.rms_cm = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len().max(1) as f64).sqrt();
    if !fit.max_abs_cm.is_finite() {
        fit.max_abs_cm = f64::INFINITY;
        fit.rms_cm = f64::INFINITY;
    }
}

/// The seed's method (§4.2.1) with a cubic series and up to five subsets.
///
/// # Errors
/// [`FitError`] for too few points or singular subsets.
pub fn fit_seed_series(
    points: &[Measurement],
    rated_range_cm: (f64, f64),
) -> Result<Fit, FitError> {
    let branch = fit_points(points, rated_range_cm);
    let peak_volts = falling_branch(points).first().map_or(f64::INFINITY, |p| p.volts);
    let n = branch.len();
    if n < 3 {
        return Err(FitError::TooFewPoints(n));
    }
    let degree = 3.min(n - 1);
    let subsets = (n - degree).clamp(1, 5);
    let span = n - subsets; // the last index of subset 0
    let mut sum = vec![0.0; degree + 1];
    for s in 0..subsets {
        let indices: Vec<usize> =
            (0..=degree).map(|j| (j * span + degree / 2) / degree + s).collect();
        let mut system: Vec<Vec<f64>> = indices
            .iter()
            .map(|&i| {
                let v = branch[i].volts;
                let mut row: Vec<f64> =
                    (0..=degree).map(|k| v.powi(i32::try_from(k).unwrap_or(0))).collect();
                row.push(1.0 / branch[i].distance_cm);
                row
            })
            .collect();
        let coefficients = gauss(&mut system).ok_or(FitError::Singular)?;
        for (total, c) in sum.iter_mut().zip(coefficients) {
            *total += c;
        }
    }
    let coefficients = sum.iter().map(|c| c / subsets as f64).collect();
    let mut fit = Fit {
        method: FitMethod::SeedSeries,
        coefficients,
        rms_cm: 0.0,
        max_abs_cm: 0.0,
        n_points: n,
        rated_range_cm,
        peak_volts,
    };
    stats(&mut fit, &branch);
    Ok(fit)
}

/// Least squares on `1/(d + k) = m·V + b`, `k` searched on a grid then refined.
///
/// # Errors
/// [`FitError`] for too few points or a degenerate system.
pub fn fit_inverse(points: &[Measurement], rated_range_cm: (f64, f64)) -> Result<Fit, FitError> {
    let branch = fit_points(points, rated_range_cm);
    let peak_volts = falling_branch(points).first().map_or(f64::INFINITY, |p| p.volts);
    let n = branch.len();
    if n < 3 {
        return Err(FitError::TooFewPoints(n));
    }
    let d_min = branch.iter().map(|p| p.distance_cm).fold(f64::INFINITY, f64::min);
    let line_for = |k: f64| -> Option<Fit> {
        let (mut sv, mut sy, mut svv, mut svy) = (0.0, 0.0, 0.0, 0.0);
        for p in &branch {
            let y = 1.0 / (p.distance_cm + k);
            sv += p.volts;
            sy += y;
            svv += p.volts * p.volts;
            svy += p.volts * y;
        }
        let count = n as f64;
        let denominator = count * svv - sv * sv;
        if denominator.abs() < 1e-300 {
            return None;
        }
        let m = (count * svy - sv * sy) / denominator;
        let b = (sy - m * sv) / count;
        let mut fit = Fit {
            method: FitMethod::InverseLeastSquares,
            coefficients: vec![m, b, k],
            rms_cm: 0.0,
            max_abs_cm: 0.0,
            n_points: n,
            rated_range_cm,
            peak_volts,
        };
        stats(&mut fit, &branch);
        Some(fit)
    };
    let low = -0.9 * d_min;
    let high = 0.5 * d_min + 20.0;
    let mut best: Option<Fit> = None;
    let steps = 400;
    for i in 0..=steps {
        let k = low + (high - low) * f64::from(i) / f64::from(steps);
        if let Some(fit) = line_for(k) {
            if best.as_ref().is_none_or(|b| fit.rms_cm < b.rms_cm) {
                best = Some(fit);
            }
        }
    }
    let mut best = best.ok_or(FitError::Singular)?;
    // Refine around the best grid point by golden-section search.
    let step = (high - low) / f64::from(steps);
    let (mut a, mut b) = (best.coefficients[2] - step, best.coefficients[2] + step);
    let ratio = 0.5 * (5.0_f64.sqrt() - 1.0);
    for _ in 0..60 {
        let c = b - ratio * (b - a);
        let d = a + ratio * (b - a);
        let fc = line_for(c).map_or(f64::INFINITY, |f| f.rms_cm);
        let fd = line_for(d).map_or(f64::INFINITY, |f| f.rms_cm);
        if fc < fd { b = d } else { a = c }
    }
    if let Some(fit) = line_for(0.5 * (a + b)) {
        if fit.rms_cm < best.rms_cm {
            best = fit;
        }
    }
    Ok(best)
}

/// Both fits, seed method first.
///
/// # Errors
/// The first [`FitError`].
pub fn fit_all(points: &[Measurement], rated_range_cm: (f64, f64)) -> Result<Vec<Fit>, FitError> {
    Ok(vec![fit_seed_series(points, rated_range_cm)?, fit_inverse(points, rated_range_cm)?])
}

/// Gaussian elimination with partial pivoting on an augmented square system (`p` rows of
/// `p + 1`); `None` if singular.
pub(crate) fn gauss(a: &mut [Vec<f64>]) -> Option<Vec<f64>> {
    let p = a.len();
    for column in 0..p {
        let pivot =
            (column..p).max_by(|&i, &j| a[i][column].abs().total_cmp(&a[j][column].abs()))?;
        if a[pivot][column].abs() < 1e-300 {
            return None;
        }
        a.swap(column, pivot);
        let pivot_row = a[column].clone();
        for row in a.iter_mut().skip(column + 1) {
            let factor = row[column] / pivot_row[column];
            for (target, source) in row[column..].iter_mut().zip(&pivot_row[column..]) {
                *target -= factor * source;
            }
        }
    }
    let mut x = vec![0.0; p];
    for row in (0..p).rev() {
        let sum: f64 = (row + 1..p).map(|k| a[row][k] * x[k]).sum();
        x[row] = (a[row][p] - sum) / a[row][row];
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn synthetic(k: f64) -> Vec<Measurement> {
        // A rising point, the peak, then 1/(d + k) = 0.05·V + 0.002 exactly.
        let mut points = vec![Measurement { distance_cm: 2.0, volts: 1.0 }];
        for d in [10.0, 15.0, 20.0, 30.0, 40.0, 60.0, 80.0] {
            points.push(Measurement { distance_cm: d, volts: (1.0 / (d + k) - 0.002) / 0.05 });
        }
        points
    }

    #[test]
    fn inverse_fit_should_recover_an_exact_curve() {
        let fit = fit_inverse(&synthetic(0.42), (10.0, 80.0)).unwrap();
        assert_eq!(fit.n_points, 7, "the rising point must be dropped");
        assert!((fit.coefficients[2] - 0.42).abs() < 1e-3, "{:?}", fit.coefficients);
        assert!(fit.max_abs_cm < 1e-3);
    }

    #[test]
    fn seed_fit_should_follow_a_sensor_curve() {
        let points: Vec<Measurement> = crate::sensor::SensorModel::Gp2d12
            .reference_points()
            .into_iter()
            .filter(|p| p.0 >= 10.0)
            .map(|(distance_cm, volts)| Measurement { distance_cm, volts })
            .collect();
        let fit = fit_seed_series(&points, (10.0, 80.0)).unwrap();
        assert_eq!(fit.coefficients.len(), 4);
        assert!(fit.rms_cm < 1.5, "seed fit RMS {} cm", fit.rms_cm);
        let inverse = fit_inverse(&points, (10.0, 80.0)).unwrap();
        assert!(inverse.rms_cm < 2.0, "inverse fit RMS {} cm", inverse.rms_cm);
    }

    #[test]
    fn fits_should_refuse_too_few_points() {
        let points = [
            Measurement { distance_cm: 10.0, volts: 2.0 },
            Measurement { distance_cm: 20.0, volts: 1.0 },
        ];
        assert_eq!(fit_inverse(&points, (10.0, 80.0)), Err(FitError::TooFewPoints(2)));
    }
}
