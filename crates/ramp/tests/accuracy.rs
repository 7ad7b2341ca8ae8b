//! How closely the table-walked ramps follow the ideal curves (`f64` oracles).
#![allow(clippy::unwrap_used, clippy::panic, clippy::expect_used)] // Reason: test code.

use emr_ramp::{Params, Planner, Profile};

/// The ideal time (s) at which the ramp has made `x` steps, by bisection on the closed-form
/// distance `x(t)`.
fn ideal_time(params: &Params, x: f64) -> f64 {
    let start = f64::from(params.start_stop_rate_steps_per_s);
    let target = f64::from(params.target_rate_steps_per_s);
    let delta = target - start;
    // (duration of the ramp, distance at fraction u of it)
    let (duration, distance): (f64, Box<dyn Fn(f64) -> f64>) = match params.profile {
        Profile::Linear { accel_steps_per_s2 } => {
            let a = f64::from(accel_steps_per_s2);
            let duration = delta / a;
            (
                duration,
                Box::new(move |u: f64| {
                    let n = start + delta * u;
                    (n * n - start * start) / (2.0 * a)
                }),
            )
        }
        Profile::SCurve { accel_steps_per_s2 } => {
            let a = f64::from(accel_steps_per_s2);
            let duration = 1.5 * delta / a;
            (
                duration,
                Box::new(move |u: f64| {
                    duration * (start * u + delta * (u.powi(3) - u.powi(4) / 2.0))
                }),
            )
        }
        Profile::Exponential { tau_ms } => {
            let tau = f64::from(tau_ms) / 1000.0;
            (
                5.0 * tau,
                Box::new(move |u: f64| {
                    let v = 5.0 * u;
                    tau * (target * v - delta * (1.0 - (-v).exp()))
                }),
            )
        }
    };
    let (mut low, mut high) = (0.0f64, 1.0f64);
    for _ in 0..80 {
        let middle = (low + high) / 2.0;
        if distance(middle) < x { low = middle } else { high = middle }
    }
    duration * high
}

/// The largest relative deviation of the walked interval from the ideal time between steps
/// `k` and `k + 1`, over the ramp (the first step is `c_s` by definition and left out).
fn worst_error<const P: usize>(params: Params) -> Option<(f64, u16)> {
    let planner = Planner::<P>::try_new(params).ok()?;
    let timer = f64::from(params.timer_hz);
    let mut worst = 0.0f64;
    for index in 1..planner.ramp_steps() {
        let k = f64::from(index);
        let ideal = timer * (ideal_time(&params, k + 1.0) - ideal_time(&params, k));
        let got = f64::from(planner.interval_at(index));
        // One tick of quantisation is allowed on top.
        let error = ((got - ideal).abs() - 1.0).max(0.0) / ideal;
        worst = worst.max(error);
    }
    Some((worst, planner.ramp_steps()))
}

fn cases() -> Vec<Params> {
    let mut cases = Vec::new();
    for (start, target) in [(50u32, 1000u32), (200, 2000), (100, 5000), (400, 3000), (10, 800)] {
        for profile in [
            Profile::Linear { accel_steps_per_s2: 4000 },
            Profile::Linear { accel_steps_per_s2: 20_000 },
            Profile::SCurve { accel_steps_per_s2: 4000 },
            Profile::SCurve { accel_steps_per_s2: 20_000 },
            Profile::Exponential { tau_ms: 100 },
            Profile::Exponential { tau_ms: 400 },
        ] {
            cases.push(Params {
                profile,
                start_stop_rate_steps_per_s: start,
                target_rate_steps_per_s: target,
                timer_hz: 250_000,
            });
        }
    }
    cases
}

#[test]
fn default_table_must_track_the_ideal_curves() {
    for params in cases() {
        let (error, steps) = worst_error::<12>(params).unwrap();
        let (fine, _) = worst_error::<32>(params).unwrap();
        println!(
            "{:?} n_s={} n_0={} J={steps}: 12 points {:.2} %, 32 points {:.2} %",
            params.profile,
            params.start_stop_rate_steps_per_s,
            params.target_rate_steps_per_s,
            error * 100.0,
            fine * 100.0
        );
        // Measured: at most 4.3 % for n_0/n_s <= 10 and 9.2 % up to 80 with 12 points, and
        // 2.3 % with 32 points.
        let ratio = params.target_rate_steps_per_s / params.start_stop_rate_steps_per_s;
        let bound = if ratio <= 10 { 0.06 } else { 0.10 };
        assert!(error < bound, "{params:?}: {error}");
        assert!(fine < 0.025, "{params:?}: {fine}");
    }
}
