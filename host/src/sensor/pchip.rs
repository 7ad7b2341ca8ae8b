//! Monotone piecewise-cubic Hermite interpolation (PCHIP), after F. N. Fritsch and R. E.
//! Carlson, "Monotone Piecewise Cubic Interpolation", SIAM J. Numer. Anal. 17 (1980): the
//! derivative at each inner point is the weighted harmonic mean of the neighbouring secant
//! slopes (zero where they differ in sign), so the interpolant never overshoots the data and
//! is monotone wherever the data are.

/// A PCHIP interpolant through points with strictly increasing `x`.
#[derive(Debug, Clone, PartialEq)]
pub struct Pchip {
    x: Vec<f64>,
    y: Vec<f64>,
    slope: Vec<f64>,
}

impl Pchip {
    /// The interpolant through `points` (at least two, `x` strictly increasing), or `None`.
    #[must_use]
    pub fn new(points: &[(f64, f64)]) -> Option<Self> {
        if points.len() < 2 || points.windows(2).any(|w| w[1].0 <= w[0].0) {
            return None;
        }
        let x: Vec<f64> = points.iter().map(|p| p.0).collect();
        let y: Vec<f64> = points.iter().map(|p| p.1).collect();
        let n = x.len();
        let h: Vec<f64> = x.windows(2).map(|w| w[1] - w[0]).collect();
        let delta: Vec<f64> = (0..n - 1).map(|i| (y[i + 1] - y[i]) / h[i]).collect();
        let mut slope = vec![0.0; n];
        if n == 2 {
            slope[0] = delta[0];
            slope[1] = delta[0];
        } else {
            for i in 1..n - 1 {
                if delta[i - 1] * delta[i] <= 0.0 {
                    slope[i] = 0.0;
                } else {
                    // Fritsch–Butland weights (the form used by common PCHIP implementations).
                    let w1 = 2.0 * h[i] + h[i - 1];
                    let w2 = h[i] + 2.0 * h[i - 1];
                    slope[i] = (w1 + w2) / (w1 / delta[i - 1] + w2 / delta[i]);
                }
            }
            slope[0] = end_slope(h[0], h[1], delta[0], delta[1]);
            slope[n - 1] = end_slope(h[n - 2], h[n - 3], delta[n - 2], delta[n - 3]);
        }
        Some(Self { x, y, slope })
    }

    /// The straight line through two points (`a.0 < b.0` is the caller's promise).
    #[must_use]
    pub fn line(a: (f64, f64), b: (f64, f64)) -> Self {
        let slope = (b.1 - a.1) / (b.0 - a.0);
        Self { x: vec![a.0, b.0], y: vec![a.1, b.1], slope: vec![slope, slope] }
    }

    /// The interpolated value at `t`; outside the points, the end segments' cubics continue
    /// (callers clamp to the data's domain).
    #[must_use]
    pub fn eval(&self, t: f64) -> f64 {
        let n = self.x.len();
        let i = match self.x.partition_point(|&v| v <= t) {
            0 => 0,
            k if k >= n => n - 2,
            k => k - 1,
        };
        let h = self.x[i + 1] - self.x[i];
        let s = (t - self.x[i]) / h;
        let (h00, h10, h01, h11) = (
            (1.0 + 2.0 * s) * (1.0 - s) * (1.0 - s),
            s * (1.0 - s) * (1.0 - s),
            s * s * (3.0 - 2.0 * s),
            s * s * (s - 1.0),
        );
        h00 * self.y[i]
            + h10 * h * self.slope[i]
            + h01 * self.y[i + 1]
            + h11 * h * self.slope[i + 1]
    }

    /// The smallest and largest `x`.
    #[must_use]
    pub fn domain(&self) -> (f64, f64) {
        (self.x[0], self.x[self.x.len() - 1])
    }
}

/// The three-point end slope of Fritsch–Carlson, limited so the end segment stays monotone.
fn end_slope(h0: f64, h1: f64, d0: f64, d1: f64) -> f64 {
    let slope = ((2.0 * h0 + h1) * d0 - h0 * d1) / (h0 + h1);
    if slope * d0 <= 0.0 {
        0.0
    } else if d0 * d1 <= 0.0 && slope.abs() > 3.0 * d0.abs() {
        3.0 * d0
    } else {
        slope
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pchip_should_pass_through_its_points() {
        let points = [(0.0, 1.0), (1.0, 3.0), (2.0, 4.0), (4.0, 4.5)];
        let curve = Pchip::new(&points).unwrap();
        for &(x, y) in &points {
            assert!((curve.eval(x) - y).abs() < 1e-12);
        }
    }

    #[test]
    fn pchip_should_stay_monotone_between_monotone_points() {
        let points = [(0.0, 0.0), (1.0, 0.1), (2.0, 5.0), (3.0, 5.1), (4.0, 9.0)];
        let curve = Pchip::new(&points).unwrap();
        let mut previous = f64::NEG_INFINITY;
        for step in 0..=400 {
            let value = curve.eval(f64::from(step) / 100.0);
            assert!(value >= previous - 1e-12, "not monotone at step {step}");
            previous = value;
        }
    }

    #[test]
    fn pchip_should_refuse_unsorted_points() {
        assert!(Pchip::new(&[(1.0, 0.0), (1.0, 2.0)]).is_none());
        assert!(Pchip::new(&[(1.0, 0.0)]).is_none());
    }
}
