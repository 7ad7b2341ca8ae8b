//! Ramp parameters (seed §6.6.4).

/// The largest target rate a planner accepts; it keeps the setup's intermediate values within
/// 32 bits.
///
/// # Units
///
/// Steps per second.
pub const MAX_RATE_STEPS_PER_S: u32 = 1 << 20;

/// The shape of the acceleration phase; deceleration is always its mirror image.
///
/// The seed (§6.6.4) gives three ramps; `n_s` is the start-stop rate and `n_0` the target rate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Profile {
    /// Constant acceleration, `n = n_s + a·t` (seed §6.6.4 a), for the constant-torque range.
    Linear {
        /// The acceleration `a`, in steps per second squared.
        accel_steps_per_s2: u32,
    },
    /// The rate approaches `n_0` like a capacitor charge curve,
    /// `n = n_0 − (n_0 − n_s)·e^{−t/τ}` (seed §6.6.4 b): strong acceleration at low speed where
    /// the motor has torque, gentle near `n_0`. The ramp is cut at `t = 5τ` (99.3 % of the
    /// way), where the last support point joins the cruise rate without a jump.
    ///
    /// The seed prints its acceleration formula as `(n_0 − n_s)·e^{−(t_br − t)/τ} + n_s`, a
    /// curve that is steepest at its end; its text (acceleration falling with the torque at
    /// high speed, an RC charge curve) describes the curve used here.
    Exponential {
        /// The time constant τ, in milliseconds.
        tau_ms: u16,
    },
    /// The cubic parabola (seed §6.6.4 c), `n = n_s + (n_0 − n_s)·(3u² − 2u³)` with
    /// `u = t / T`: zero acceleration at both ends, so the rate has no kink where the ramp meets
    /// the start-stop rate or the cruise rate. `T = 1.5·(n_0 − n_s) / a_peak`.
    SCurve {
        /// The peak acceleration `a_peak` (reached half-way), in steps per second squared.
        accel_steps_per_s2: u32,
    },
}

/// Everything a [`Planner`](crate::Planner) needs at setup.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Params {
    /// The ramp shape and its steepness.
    pub profile: Profile,
    /// The start-stop rate `n_s`: the motor starts, stops and reverses at this rate without
    /// losing steps. Steps per second, at least `ceil(timer_hz / 65535)` (4 at 250 kHz).
    pub start_stop_rate_steps_per_s: u32,
    /// The target (cruise) rate `n_0`, at least `n_s`, at most `timer_hz` and
    /// [`MAX_RATE_STEPS_PER_S`]. Steps per second.
    pub target_rate_steps_per_s: u32,
    /// The frequency of the timer that counts the intervals, in Hz (the firmware's is 250 kHz:
    /// 16 MHz / 64, 4 µs per tick).
    pub timer_hz: u32,
}
