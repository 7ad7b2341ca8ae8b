//! Conformance suite for [`WeightSource`] implementations (STYLE §8): every implementation,
//! the host's and the firmware's, runs it against the bytes it was loaded with.

use crate::WeightSource;

/// Checks the [`WeightSource`] contract for a source loaded with `expected`: every index reads
/// its byte as an `i8`, twice in a row, and the indices just past the end and the last
/// possible index read 0.
///
/// # Panics
/// On the first broken rule, naming it (this is a test helper).
pub fn check_weight_source(source: &impl WeightSource, expected: &[u8]) {
    for (index, &byte) in expected.iter().enumerate() {
        let index = u16::try_from(index).unwrap_or(u16::MAX);
        let value = i8::from_le_bytes([byte]);
        assert_eq!(source.weight(index), value, "weight {index} must read its byte");
        assert_eq!(source.weight(index), value, "weight {index} must read the same twice");
    }
    let end = u16::try_from(expected.len()).unwrap_or(u16::MAX);
    if usize::from(end) == expected.len() {
        assert_eq!(source.weight(end), 0, "the index past the end must read 0");
    }
    if expected.len() < usize::from(u16::MAX) {
        assert_eq!(source.weight(u16::MAX), 0, "index 65535 must read 0");
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::SliceWeights;

    #[test]
    fn slice_weights_should_pass_the_conformance_suite() {
        let bytes = [0, 1, 0x7F, 0x80, 0xFF];
        check_weight_source(&SliceWeights::new(&bytes), &bytes);
    }
}
