//! The one error type of this crate.

use core::fmt;

/// Why a rasteriser or a grid could not be built.
///
/// Every variant is a noun naming what was wrong; bad parameters never panic. Once built,
/// nothing in this crate fails: every reading is either rasterised or ignored as documented.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum GridError {
    /// The cell edge `l_r` is zero.
    ZeroCellSize,
    /// The maximum range `l_mmax` is zero.
    ZeroRange,
    /// The maximum range is above [`MAX_RANGE_MM`](crate::MAX_RANGE_MM).
    RangeTooLong,
    /// The grid would have more than [`MAX_WIDTH_CELLS`](crate::MAX_WIDTH_CELLS) cells per side
    /// (`⌈2·l_mmax / l_r⌉`): the cell is too small for the range.
    GridTooWide,
    /// The buffer (the memory budget) holds fewer bytes than the packed grid needs.
    BufferTooSmall {
        /// The bytes the grid needs.
        needed_bytes: u16,
    },
}

impl fmt::Display for GridError {
    fn fmt(&self, formatter: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::ZeroCellSize => formatter.write_str("the cell size is zero"),
            Self::ZeroRange => formatter.write_str("the maximum range is zero"),
            Self::RangeTooLong => {
                write!(formatter, "the maximum range is above {} mm", crate::MAX_RANGE_MM)
            }
            Self::GridTooWide => write!(
                formatter,
                "the grid would be wider than {} cells: the cell is too small",
                crate::MAX_WIDTH_CELLS
            ),
            Self::BufferTooSmall { needed_bytes } => {
                write!(formatter, "the grid needs {needed_bytes} bytes, more than the buffer holds")
            }
        }
    }
}

impl core::error::Error for GridError {}

#[cfg(test)]
mod tests {
    use super::GridError;

    #[test]
    fn display_should_name_the_problem() {
        assert_eq!(GridError::ZeroCellSize.to_string(), "the cell size is zero");
        assert_eq!(
            GridError::BufferTooSmall { needed_bytes: 512 }.to_string(),
            "the grid needs 512 bytes, more than the buffer holds"
        );
    }
}
