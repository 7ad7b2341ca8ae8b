//! Exact gear-train and step/angle maths for the sensor head, without floats.
//!
//! # Data flow
//!
//! The sensor head is turned by a stepper motor through a spur-gear reduction (seed §3.2,
//! §3.3). This crate turns the mechanical description into exact numbers, in three layers:
//!
//! 1. [`Motor`]: pole pairs `p`, phases `m` and the [`StepMode`] give the motor's steps per
//!    revolution `S = 2p·m` (full step) or `S = 4p·m` (half step), its step angle `360°/S` and
//!    its speed `n = f_s / S` (seed §3.3.3).
//! 2. [`GearTrain`]: any number of [`Stage`]s, each a driving and a driven teeth count, give the
//!    ratio `Π n_k / n_{k+1}` of head turns per motor turn (seed §3.2.2), reduced by the greatest
//!    common divisor after every stage.
//! 3. [`Drive`]: motor and train together give the head angle per motor step as an exact,
//!    reduced [`Ratio`] of millidegrees, and convert head angles (`angle_mdeg`, `i32`
//!    millidegrees) to motor steps and back with a named rounding (`*_floor`, `*_round`).
//!    [`StepAccumulator`] carries the sub-step remainder between relative moves, so that no
//!    sequence of moves ever drifts from the absolute conversion.
//!
//! Every quantity is an integer or a [`Ratio`] of integers, so the firmware (AVR, no FPU) and
//! the host compute the same bits. Bad input (zero teeth, zero poles or phases, an overflowing
//! product) is a [`GearError`], never a panic.
//!
//! # Example
//!
//! The seed's example train (§3.2.2): gears 10/40 and 5/80 behind a 3.6° motor turn the head by
//! 0.05625° per motor step, a reduction of 1:64, so 6400 steps turn the head once.
//!
//! ```
//! use emr_gear::{Drive, GearTrain, Motor, Ratio, Stage, StepAccumulator, StepMode};
//!
//! // 25 pole pairs, 2 phases, full step: 2·25·2 = 100 steps per revolution, 3.6° per step.
//! let motor = Motor::try_new(25, 2, StepMode::Full)?;
//! let train = GearTrain::try_new(&[Stage::new(10, 40), Stage::new(5, 80)])?;
//! let drive = Drive::try_new(motor, train)?;
//!
//! assert_eq!(train.reduction(), Ratio::try_new(64, 1)?);
//! // 0.05625° = 56.25 mdeg = 225/4 mdeg, exactly.
//! assert_eq!(drive.head_mdeg_per_step(), Ratio::try_new(225, 4)?);
//! assert_eq!(drive.head_steps_per_rev(), Ratio::try_new(6400, 1)?);
//! assert_eq!(drive.try_steps_from_mdeg_round(90_000)?, 1600);
//!
//! // Relative moves of 0.1° each never drift: the remainder is carried.
//! let mut head = StepAccumulator::new(drive);
//! let mut steps = 0;
//! for _ in 0..3600 {
//!     steps += head.try_move_by_mdeg(100)?;
//! }
//! assert_eq!(steps, 6400);
//! # Ok::<(), emr_gear::GearError>(())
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

/// Unwraps a `Result` inside a `const fn`, where `?` is not available.
macro_rules! tri {
    ($expr:expr) => {
        match $expr {
            Ok(value) => value,
            Err(error) => return Err(error),
        }
    };
}

mod drive;
mod error;
mod motor;
mod ratio;
mod train;

pub use drive::{Drive, MDEG_PER_REV, StepAccumulator};
pub use error::GearError;
pub use motor::{Motor, StepMode};
pub use ratio::{Ratio, gcd};
pub use train::{GearTrain, Stage};
