//! Stepper ramps for a timer interrupt: no division, no floats, no 64-bit per step.
//!
//! # Data flow
//!
//! 1. **Setup** ([`Planner::try_new`], may divide, runs once per parameter set, `const fn`):
//!    the [`Params`] (a [`Profile`] from seed §6.6.4, the start-stop rate `n_s`, the target rate
//!    `n_0` and the timer frequency) are validated and turned into a small table of support
//!    points `(k_i, c_i)` of the acceleration phase: the interval `c` in timer ticks against the
//!    ramp index `k` (steps since `n_s`). The points lie on step 1 and then geometrically
//!    spaced steps, densely where the curve bends; each one's interval is the rate at the
//!    middle of its step, found by bisection on the profile's closed form in 32-bit
//!    arithmetic; each segment stores its per-step drop as a quotient and a remainder. The
//!    seed builds its S-curve the same way, piecewise linearly between support points.
//! 2. **Per step** ([`Planner::next_interval`], cheap, for the timer compare interrupt): the
//!    planner walks the table one ramp index up (accelerate), down (decelerate: the same table
//!    backwards, so braking mirrors acceleration) or not at all (cruise), with a
//!    Bresenham-style accumulator that needs only additions and comparisons, and returns the
//!    interval before the next [`Step`] and its [`Direction`]; `None` when it stands at its
//!    target.
//! 3. **Commands** between steps: [`Planner::move_to`], [`Planner::move_by`],
//!    [`Planner::stop`], [`Planner::try_set_speed`], [`Planner::try_set_running_speed`]. A new
//!    target behind the motor, or too close to stop at, is reached by braking to `n_s`,
//!    reversing there and accelerating again.
//!
//! The invariants (exact step count, rate within `n_s ..= n_0`, start, stop and reversal at
//! exactly the start-stop interval, monotone ramps) are listed in [`planner`] and checked by
//! the property tests in `tests/`.
//!
//! A motor without a translator takes its four phase outputs from the seed's drive sequences
//! ([`phase_pattern`], [`PhaseSequence`]: Tables 14–16), one row per step.
//!
//! # Firmware use
//!
//! In the timer's compare interrupt: output the step fetched last time (its direction first),
//! then call [`Planner::next_interval`] and add its interval to the compare register; on
//! `None`, stop the timer. The planner's cost then only has to stay below the shortest
//! interval. Commands change the plan the interrupt walks, so run them in a critical section;
//! compute [`Planner::try_speed_limit`] (the slow part of a speed change) before entering it.
//!
//! # Numbers
//!
//! - **RAM**: a [`Planner`] with the default 12 support points is 117 bytes on AVR (120 on a
//!   64-bit host): `6·POINTS + 45`. Two of them fit the ATmega328P's 2 KB easily.
//! - **Per step** ([`Planner::next_interval`]): 8- and 16-bit adds, subtracts and compares only;
//!   no multiplication, division, 32/64-bit arithmetic or float. On an ATmega328P at 16 MHz
//!   (simavr, `opt-level = "s"`, LTO; Timer1 at clk/1 read around a call that is not inlined,
//!   so the call is included): cruising 46 cycles, accelerating 122 on average, decelerating
//!   110–121; a step that crosses a support point 170–180; a step that ends a part of the plan
//!   and starts the next 106–171; 180 at worst, for all three profiles. Averaged over the
//!   bench's moves: 61–87 cycles. So the planner keeps up with steps 180 cycles (11.3 µs, 2.8
//!   ticks at 250 kHz) apart, about 89 000 steps/s.
//! - **Setup** ([`Planner::try_new`]; 16- and 32-bit arithmetic, no `u64`, sixteen
//!   evaluations of the profile per support point): on the same AVR 0.18 M cycles (11 ms)
//!   linear, 0.27 M (17 ms) S-curve, 0.38 M (24 ms) exponential (2.5–4.8 µs on a desktop
//!   host), in about 3.4 KB of flash (of which the 32-bit multiply-divide of the ramp length
//!   is 0.4 KB). Being a `const fn`,
//!   it also runs in the compiler: firmware with constant parameters can keep a ready table
//!   (`static PLANNER: … = match Planner::try_new(…) { Ok(p) => p, Err(_) => panic!() };`)
//!   and link none of the setup. Commands replan in 347–473 cycles (measured for
//!   [`Planner::move_to`] from standstill, [`Planner::move_by`] and [`Planner::stop`] while
//!   moving; [`Planner::set_speed_limit`] runs the same replan); [`Planner::try_speed_limit`] (a
//!   32-bit division and a table scan, 2.2 k cycles with the replan) only reads the planner,
//!   so firmware can run it outside the critical section it shares with the step interrupt.
//!   Planning and the per-step walk take about 2.1 KB of flash together.
//! - **Accuracy**: between support points the interval is a straight line in the step index.
//!   Against the ideal time between steps `k` and `k + 1`, the default table stays within
//!   4.3 % for `n_0/n_s <= 10` and within 9.2 % up to `n_0/n_s = 80`; 32 points keep every
//!   tested case within 2.3 % (see `tests/accuracy.rs`).
//!
//! # Example
//!
//! ```
//! use emr_ramp::{Direction, Params, Planner, Profile};
//!
//! let params = Params {
//!     profile: Profile::Linear { accel_steps_per_s2: 4000 },
//!     start_stop_rate_steps_per_s: 200,
//!     target_rate_steps_per_s: 2000,
//!     timer_hz: 250_000, // 16 MHz / 64: 4 µs ticks
//! };
//! let mut planner: Planner = Planner::try_new(params)?;
//! assert_eq!(planner.start_stop_interval_ticks(), 1250); // 250 kHz / 200 steps/s
//! assert_eq!(planner.cruise_interval_ticks(), 125); // 250 kHz / 2000 steps/s
//!
//! planner.move_to(3200); // half a head revolution of the seed's 1:64 drive
//! let mut steps = 0;
//! let mut ticks = 0u32;
//! while let Some(step) = planner.next_interval() {
//!     assert_eq!(step.direction, Direction::Forward);
//!     assert!((125..=1250).contains(&step.interval_ticks));
//!     steps += 1;
//!     ticks += u32::from(step.interval_ticks);
//! }
//! assert_eq!(steps, 3200);
//! assert!(planner.is_idle());
//! // Slower than cruising all the way (3200 · 125 ticks), faster than the start-stop rate.
//! assert!(ticks > 3200 * 125 && ticks < 3200 * 1250);
//! # Ok::<(), emr_ramp::PlanError>(())
//! ```
#![cfg_attr(not(test), no_std)]
#![deny(unsafe_code)]
#![deny(missing_docs, rustdoc::broken_intra_doc_links)]
// Reason (STYLE §5): a debug host build panics on `+`/`*` overflow where the release firmware
// wraps, so every operation that can overflow, truncate or change sign must name its policy
// (`checked_*`, `wrapping_*`, `saturating_*`, `try_from`).
#![deny(
    clippy::arithmetic_side_effects,
    clippy::cast_possible_truncation,
    clippy::cast_possible_wrap,
    clippy::cast_sign_loss
)]

mod error;
mod fixed;
mod params;
mod phase;
pub mod planner;
mod table;

pub use error::PlanError;
pub use params::{MAX_RATE_STEPS_PER_S, Params, Profile};
pub use phase::{PhaseSequence, phase_pattern};
pub use planner::{Direction, Planner, SpeedLimit, Step, SupportPoint};

/// The interval of `rate_steps_per_s` in ticks of a `timer_hz` timer, rounded up: what the
/// planner's table holds for its start-stop and cruise rates (so that a caller can check a
/// table against its rates with the planner's own division, one out-of-line copy on an AVR).
/// `timer_hz` is at least 1 (as [`Params`] requires); a rate of 0 gives 0.
///
/// ```
/// assert_eq!(emr_ramp::interval_ticks(250_000, 2500), 100);
/// assert_eq!(emr_ramp::interval_ticks(250_000, 2499), 101);
/// assert_eq!(emr_ramp::interval_ticks(250_000, 0), 0);
/// ```
#[inline]
#[must_use]
pub const fn interval_ticks(timer_hz: u32, rate_steps_per_s: u32) -> u32 {
    fixed::div_ceil(timer_hz, rate_steps_per_s)
}

const _: () = assert!(core::mem::size_of::<Planner>() <= 120);
