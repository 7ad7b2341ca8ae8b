//! Drive sequences for a stepper wired to four phase outputs, without a translator (seed
//! Tables 14–16): the pattern of the outputs 1a, 1b, 2a, 2b at each step.
//!
//! A pattern is a `u8` whose four low bits are the outputs in the seed's column order: bit 3 is
//! 1a, bit 2 is 1b, bit 1 is 2a, bit 0 is 2b. So `0b0101` is the seed's "0101": 1b and 2b on.
//!
//! | step | bipolar full (Table 14) | bipolar half (Table 15) | unipolar full (Table 16) |
//! |---|---|---|---|
//! | 0 | 0101 | 0101 | 1001 |
//! | 1 | 1001 | 0001 | 0101 |
//! | 2 | 1010 | 1001 | 0110 |
//! | 3 | 0110 | 1000 | 1010 |
//! | 4 | | 1010 | |
//! | 5 | | 0010 | |
//! | 6 | | 0110 | |
//! | 7 | | 0100 | |
//!
//! Stepping forward walks a table downwards and wraps from its last row to its first; stepping
//! backward walks it upwards. A full-step sequence has four steps per electrical period, the
//! half-step one eight: full step `k` of the bipolar table is half step `2k` of the half-step
//! table, and the half steps between are the two neighbours' common coil.
//!
//! ```
//! use emr_ramp::{PhaseSequence, phase_pattern};
//! assert_eq!(phase_pattern(PhaseSequence::BipolarFull, 1), 0b1001);
//! assert_eq!(phase_pattern(PhaseSequence::BipolarHalf, 2), 0b1001);
//! // Indices wrap: the step after the last is the first.
//! assert_eq!(phase_pattern(PhaseSequence::UnipolarFull, 4), 0b1001);
//! ```

/// One of the seed's drive sequences.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PhaseSequence {
    /// Bipolar motor, full steps, two phases on (Table 14).
    BipolarFull,
    /// Bipolar motor, half steps, one and two phases on in turn (Table 15).
    BipolarHalf,
    /// Unipolar motor, full steps, two coils on (Table 16).
    UnipolarFull,
}

/// Table 14, bits 1a 1b 2a 2b.
const BIPOLAR_FULL: [u8; 4] = [0b0101, 0b1001, 0b1010, 0b0110];
/// Table 15.
const BIPOLAR_HALF: [u8; 8] = [0b0101, 0b0001, 0b1001, 0b1000, 0b1010, 0b0010, 0b0110, 0b0100];
/// Table 16.
const UNIPOLAR_FULL: [u8; 4] = [0b1001, 0b0101, 0b0110, 0b1010];

impl PhaseSequence {
    /// Steps in one electrical period: 4 for the full-step sequences, 8 for the half-step one.
    #[must_use]
    pub const fn steps(self) -> u8 {
        match self {
            Self::BipolarFull | Self::UnipolarFull => 4,
            Self::BipolarHalf => 8,
        }
    }

    /// The step of this sequence at the driver phase `phase_half_steps` (half-steps since the
    /// home state, mod 8, as the module's axes count them; the home state is every table's
    /// first row): the phase itself in the half-step sequence, half of it (rounded down) in a
    /// full-step one.
    #[must_use]
    pub const fn step_of_phase(self, phase_half_steps: u8) -> u8 {
        match self {
            Self::BipolarFull | Self::UnipolarFull => (phase_half_steps >> 1) & 3,
            Self::BipolarHalf => phase_half_steps & 7,
        }
    }
}

/// The outputs' pattern at step `step_index` of `sequence` (taken modulo its
/// [`PhaseSequence::steps`]): bit 3 is 1a, bit 2 1b, bit 1 2a, bit 0 2b.
#[must_use]
pub const fn phase_pattern(sequence: PhaseSequence, step_index: u8) -> u8 {
    match sequence {
        PhaseSequence::BipolarFull => BIPOLAR_FULL[(step_index & 3) as usize],
        PhaseSequence::BipolarHalf => BIPOLAR_HALF[(step_index & 7) as usize],
        PhaseSequence::UnipolarFull => UNIPOLAR_FULL[(step_index & 3) as usize],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The seed's tables as printed: columns 1a, 1b, 2a, 2b.
    const TABLE_14: [&str; 4] = ["0101", "1001", "1010", "0110"];
    const TABLE_15: [&str; 8] = ["0101", "0001", "1001", "1000", "1010", "0010", "0110", "0100"];
    const TABLE_16: [&str; 4] = ["1001", "0101", "0110", "1010"];

    fn bits(row: &str) -> u8 {
        u8::from_str_radix(row, 2).unwrap()
    }

    #[test]
    fn patterns_should_be_the_seed_tables() {
        for (sequence, table) in [
            (PhaseSequence::BipolarFull, &TABLE_14[..]),
            (PhaseSequence::BipolarHalf, &TABLE_15[..]),
            (PhaseSequence::UnipolarFull, &TABLE_16[..]),
        ] {
            assert_eq!(usize::from(sequence.steps()), table.len());
            for (index, row) in table.iter().enumerate() {
                let index = u8::try_from(index).unwrap();
                assert_eq!(phase_pattern(sequence, index), bits(row), "{sequence:?} {index}");
                // And once round the period: the sequence repeats.
                assert_eq!(
                    phase_pattern(sequence, index + sequence.steps()),
                    bits(row),
                    "{sequence:?} {index} + period"
                );
            }
        }
    }

    #[test]
    fn every_pattern_should_drive_one_direction_of_each_coil_at_most() {
        // Bipolar: 1a and 1b are the two ends of winding 1 (never both high), as 2a and 2b.
        for index in 0..8 {
            for sequence in [PhaseSequence::BipolarFull, PhaseSequence::BipolarHalf] {
                let pattern = phase_pattern(sequence, index);
                assert_ne!(pattern & 0b1100, 0b1100, "{sequence:?} {index}");
                assert_ne!(pattern & 0b0011, 0b0011, "{sequence:?} {index}");
            }
            // Full steps: two phases on; half steps alternate two and one.
            assert_eq!(phase_pattern(PhaseSequence::BipolarFull, index).count_ones(), 2);
            assert_eq!(phase_pattern(PhaseSequence::UnipolarFull, index).count_ones(), 2);
            let ones = phase_pattern(PhaseSequence::BipolarHalf, index).count_ones();
            assert_eq!(ones, if index % 2 == 0 { 2 } else { 1 });
        }
    }

    #[test]
    fn half_steps_should_lie_between_full_steps() {
        for k in 0..4u8 {
            let full = phase_pattern(PhaseSequence::BipolarFull, k);
            let next = phase_pattern(PhaseSequence::BipolarFull, k + 1);
            assert_eq!(phase_pattern(PhaseSequence::BipolarHalf, 2 * k), full);
            assert_eq!(phase_pattern(PhaseSequence::BipolarHalf, 2 * k + 1), full & next);
        }
    }

    #[test]
    fn steps_of_phases_should_follow_the_step_mode() {
        // A full-step axis advances its phase by 2 per step, a half-step one by 1.
        for step in 0..16u8 {
            let phase = (2 * step) % 8;
            assert_eq!(PhaseSequence::BipolarFull.step_of_phase(phase), step % 4);
            assert_eq!(PhaseSequence::UnipolarFull.step_of_phase(phase), step % 4);
            assert_eq!(PhaseSequence::BipolarHalf.step_of_phase(step % 8), step % 8);
        }
        // The home state (phase 0) is the first row of every table.
        assert_eq!(PhaseSequence::BipolarFull.step_of_phase(0), 0);
    }
}
