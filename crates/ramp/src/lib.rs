//! Stepper ramps for a timer interrupt: no division, no floats, no 64-bit per step.
//!
//! # Data flow
//!
//! 1. **Setup** ([`Planner::try_new`], may divide, runs once per parameter set): the
//!    [`Params`] (a [`Profile`] from seed §6.6.4, the start-stop rate `n_s`, the target rate
//!    `n_0` and the timer frequency) are validated and turned into a small table of support
//!    points `(k_i, c_i)` of the acceleration phase: the interval `c` in timer ticks against the
//!    ramp index `k` (steps since `n_s`). The points are placed adaptively, densely where the
//!    curve bends, and each segment stores its per-step drop as a quotient and a remainder.
//!    The seed builds its S-curve the same way, piecewise linearly between support points.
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
//! # Numbers
//!
//! - **RAM**: a [`Planner`] with the default 13 support points is 115 bytes on AVR (120 on a
//!   64-bit host, padding): `6·POINTS + 37`. Two of them fit the ATmega328P's 2 KB easily.
//! - **Per step** ([`Planner::next_interval`]): 8- and 16-bit adds, subtracts and compares only;
//!   no multiplication, division, 32/64-bit arithmetic or float. On an ATmega328P at 16 MHz
//!   (simavr, `opt-level = "s"`, LTO, measured with Timer1 around a non-inlined call, call
//!   included): cruising 54 cycles, accelerating 158 and decelerating 164 typically; the step
//!   that also crosses a support point and starts the next part of the plan (e.g. the top of
//!   the ramp) takes up to 290; at the target, 25. Averaged over a 6400-step move with a
//!   reversal, a speed change and short moves: 74–90 cycles. So at 16 MHz the planner keeps up
//!   with steps 290 cycles (18 µs, 4.5 ticks at 250 kHz) apart, about 55 000 steps/s.
//! - **Setup** ([`Planner::try_new`]; `u64` arithmetic, about 3 profile evaluations per
//!   support point): on the same AVR 0.57 M cycles (36 ms) linear, 0.92 M (57 ms) S-curve,
//!   1.25 M (78 ms) exponential. Commands ([`Planner::move_to`] and friends) are a few 32-bit
//!   operations; [`Planner::try_set_speed`] adds one `u64` division and a table scan.
//! - **Accuracy**: between support points the interval is a straight line in the step index.
//!   Against the ideal time between steps `k` and `k + 1`, the default table stays within
//!   about 5 % for `n_0/n_s <= 10` and within 17 % for `n_0/n_s = 50`; on the convex parts of a
//!   curve the chord lies above it, so the motion there is gentler, not harsher. 32 points keep
//!   every tested case within 3.5 % (see `tests/accuracy.rs`).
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
pub mod planner;
mod table;

pub use error::PlanError;
pub use params::{MAX_RATE_STEPS_PER_S, Params, Profile};
pub use planner::{Direction, Planner, Step, SupportPoint};

const _: () = assert!(core::mem::size_of::<Planner>() <= 120);
