//! The conformance check of [`SineTable`] implementations (feature `testing`).
//!
//! Run it on every implementation: a firmware's program-memory table (for example in the
//! simulator tests) and any other. [`BuiltinSineTable`](crate::BuiltinSineTable) passes it
//! in this crate's tests.

use crate::trig::{QUARTER_SINE_LEN, QUARTER_SINE_Q15, SineTable};

/// Checks that `table` returns every entry of [`QUARTER_SINE_Q15`], twice (the contract's
/// "on every call"). Returns the first index whose entry differs.
///
/// # Errors
///
/// The index of the first wrong entry.
pub fn check_sine_table<T: SineTable + ?Sized>(table: &T) -> Result<(), usize> {
    for _ in 0..2 {
        for index in 0..QUARTER_SINE_LEN {
            if QUARTER_SINE_Q15.get(index) != Some(&table.quarter_sine_q15(index)) {
                return Err(index);
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::BuiltinSineTable;

    struct Shifted;

    impl SineTable for Shifted {
        fn quarter_sine_q15(&self, index: usize) -> u16 {
            QUARTER_SINE_Q15.get(index.saturating_add(1)).copied().unwrap_or(0)
        }
    }

    #[test]
    fn check_sine_table_should_accept_the_builtin_and_reject_a_wrong_table() {
        assert_eq!(check_sine_table(&BuiltinSineTable), Ok(()));
        assert_eq!(check_sine_table(&Shifted), Err(0));
    }
}
