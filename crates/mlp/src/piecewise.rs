//! A scalar ReLU network compiled into its linear pieces, for the module's hot path.
//!
//! A `1 → H → 1` network whose hidden layer is ReLU with no output shift computes, for the
//! integer input `x`, `acc(x) = C + Σ_j v_j · max(0, w_j·x + B_j)`: between two consecutive
//! points where a hidden neuron switches on or off, the same neurons are active, so
//! `acc(x) = A_k·x + B_k` on each piece `k`. [`PiecewiseLinear::try_compile`] finds the pieces
//! and their `A_k`, `B_k` once (at start-up, from the weights), checking with exact integer
//! arithmetic that no addition of [`Network::forward`] would have saturated and that
//! `A_k·x + B_k` stays in `i32` over the code window. Then [`PiecewiseLinear::forward`] costs a
//! binary search, one multiplication and the output stage, and returns exactly what
//! [`Network::forward`] returns for every code (the property tests check it).
//!
//! ```
//! use emr_mlp::{Activation, InputEncoding, Layer, Network, OutputEncoding, PiecewiseLinear,
//!     SliceWeights, WeightWidth};
//! // out = relu(x − 100) + 2·relu(x − 300), x = code.
//! let layers = [
//!     Layer::new(1, 2, Activation::Relu, WeightWidth::I8, 0, 0),
//!     Layer::new(2, 1, Activation::Identity, WeightWidth::I8, 0, 0),
//! ];
//! let network = Network::try_new(InputEncoding::Scalar { shift: 0 },
//!     OutputEncoding::Scalar { unit_mm: 1 }, 0..=1023, &layers)?;
//! let bytes = [0x9C, 0xFF, 1, 0xD4, 0xFE, 1, 0, 0, 1, 2];
//! let weights = SliceWeights::new(&bytes);
//! let pieces = PiecewiseLinear::<4>::try_compile(&network, &weights).unwrap();
//! for code in 0..1024 {
//!     assert_eq!(pieces.forward(code), network.forward(&weights, code));
//! }
//! # Ok::<(), emr_mlp::TopologyError>(())
//! ```

use crate::{
    Activation, InputEncoding, Network, Output, OutputEncoding, Stage, WeightSource, WeightWidth,
    read_i16, shift_left,
};

/// A compiled scalar network with at most `N` pieces (a network with `H` hidden neurons has at
/// most `H + 1`). Each piece takes 10 bytes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PiecewiseLinear<const N: usize> {
    /// The first input `x` of each piece (piece 0 starts at the window's first input).
    starts: [i32; N],
    slopes: [i32; N],
    intercepts: [i32; N],
    pieces: u8,
    input_shift: u8,
    code_min: u16,
    code_max: u16,
    unit_mm: u8,
    output_shift: u8,
    stage: Stage,
}

impl<const N: usize> PiecewiseLinear<N> {
    /// A compiled network with no pieces: every code is out of range. A `static` can start
    /// with it and be filled in place ([`PiecewiseLinear::reset`], [`PiecewiseLinear::push_piece`]).
    /// Every byte is zero, so such a `static` costs no program memory on an AVR.
    pub const EMPTY: Self = Self {
        starts: [0; N],
        slopes: [0; N],
        intercepts: [0; N],
        pieces: 0,
        input_shift: 0,
        code_min: 0,
        code_max: 0,
        unit_mm: 0,
        output_shift: 0,
        stage: Stage::ZERO,
    };

    /// Compiles `network` with `weights`, or `None` if the network is not a `1 → H → 1`
    /// scalar network with a ReLU hidden layer without output shift, has more than `N` pieces,
    /// or could saturate or overflow anywhere in its window (then use
    /// [`Network::forward`]).
    #[must_use]
    pub fn try_compile(network: &Network, weights: &impl WeightSource) -> Option<Self> {
        if N == 0 {
            return None;
        }
        let InputEncoding::Scalar { shift: input_shift } = network.input else { return None };
        let OutputEncoding::Scalar { unit_mm } = network.output else { return None };
        let [hidden, last] = network.layers() else { return None };
        if hidden.inputs != 1
            || last.outputs != 1
            || hidden.activation != Activation::Relu
            || hidden.output_shift != 0
        {
            return None;
        }
        let x_min = i32::from(network.code_min).checked_shl(u32::from(input_shift))?;
        let x_max = i32::from(network.code_max).checked_shl(u32::from(input_shift))?;
        let mut slopes_in = [0_i32; crate::MAX_WIDTH];
        let mut offsets_in = [0_i32; crate::MAX_WIDTH];
        let mut out_weights = [0_i32; crate::MAX_WIDTH];
        let count = usize::from(hidden.outputs);
        let mut index = network.offsets[0];
        let mut out_index = network.offsets[1].checked_add(2)?;
        let constant =
            shift_left(i32::from(read_i16(weights, network.offsets[1])), last.bias_shift);
        // |bias| · 2^15 ≤ 2^30: the shifted bias never wraps.
        let mut bound = constant.checked_abs()?;
        for j in 0..count {
            let bias = shift_left(i32::from(read_i16(weights, index)), hidden.bias_shift);
            index = index.wrapping_add(2);
            let w = match hidden.width {
                WeightWidth::I8 => i32::from(weights.weight(index)),
                WeightWidth::I16 => i32::from(read_i16(weights, index)),
            };
            index = index.wrapping_add(hidden.width.bytes());
            let v = match last.width {
                WeightWidth::I8 => i32::from(weights.weight(out_index)),
                WeightWidth::I16 => i32::from(read_i16(weights, out_index)),
            };
            out_index = out_index.wrapping_add(last.width.bytes());
            // The hidden pre-activation must stay inside i16 (no saturation) over the window;
            // it is linear in x, so the ends suffice.
            let at_min = w.checked_mul(x_min)?.checked_add(bias)?;
            let at_max = w.checked_mul(x_max)?.checked_add(bias)?;
            let largest = at_min.max(at_max);
            if at_min.min(at_max) < i32::from(i16::MIN) || largest > i32::from(i16::MAX) {
                return None;
            }
            // No partial sum of the output accumulator may reach the i32 limits.
            bound = bound.checked_add(v.checked_abs()?.checked_mul(largest.max(0))?)?;
            slopes_in[j] = w;
            offsets_in[j] = bias;
            out_weights[j] = v;
        }
        // The inputs where a neuron switches: for w > 0 it is on from ceil((1 − B)/w) =
        // the smallest x with w·x + B > 0; for w < 0 it is on below the smallest x with
        // w·x + B ≤ 0. Both are the first x of a new piece.
        let mut starts = [x_min; N];
        let mut pieces: usize = 1;
        for j in 0..count {
            let (w, b) = (slopes_in[j], offsets_in[j]);
            let start = if w > 0 {
                // smallest x with w·x > −b
                floor_div(b.checked_neg()?, w)?.checked_add(1)?
            } else if w < 0 {
                // smallest x with w·x + b ≤ 0, i.e. |w|·x ≥ b
                ceil_div(b, w.checked_neg()?)?
            } else {
                continue;
            };
            if start > x_min && start <= x_max && !starts[..pieces].contains(&start) {
                if pieces >= N {
                    return None;
                }
                starts[pieces] = start;
                pieces = pieces.wrapping_add(1);
            }
        }
        starts[..pieces].sort_unstable();
        let mut slopes = [0_i32; N];
        let mut intercepts = [0_i32; N];
        for k in 0..pieces {
            let (first, end) = (
                starts[k],
                if k.wrapping_add(1) < pieces {
                    starts[k.wrapping_add(1)].checked_sub(1)?
                } else {
                    x_max
                },
            );
            let (mut slope, mut intercept) = (0_i32, constant);
            for j in 0..count {
                let (w, b, v) = (slopes_in[j], offsets_in[j], out_weights[j]);
                if w.checked_mul(first)?.checked_add(b)? > 0 || (w == 0 && b > 0) {
                    slope = slope.checked_add(v.checked_mul(w)?)?;
                    intercept = intercept.checked_add(v.checked_mul(b)?)?;
                }
            }
            for x in [first, end] {
                slope.checked_mul(x)?.checked_add(intercept)?;
            }
            slopes[k] = slope;
            intercepts[k] = intercept;
        }
        // `bound` fitted i32 (checked above), so no addition in `Network::forward` saturates
        // and the pieces reproduce it exactly.
        Some(Self {
            starts,
            slopes,
            intercepts,
            pieces: u8::try_from(pieces).ok()?,
            input_shift,
            code_min: network.code_min,
            code_max: network.code_max,
            unit_mm,
            output_shift: last.output_shift,
            stage: network.stages[1],
        })
    }

    /// The number of pieces.
    #[must_use]
    pub const fn pieces(&self) -> u8 {
        self.pieces
    }

    /// Piece `k`'s first input `x`, slope and intercept (`acc = slope · x + intercept`).
    #[must_use]
    pub fn piece(&self, k: usize) -> Option<(i32, i32, i32)> {
        if k >= usize::from(self.pieces) {
            return None;
        }
        Some((*self.starts.get(k)?, *self.slopes.get(k)?, *self.intercepts.get(k)?))
    }

    /// An empty compiled network for `network` (no pieces yet: [`PiecewiseLinear::forward`]
    /// answers out of range), to be filled in place with [`PiecewiseLinear::push_piece`] — the
    /// way a small MCU loads the pieces without a second copy on its stack.
    ///
    /// Returns `None` unless `network` is a `1 → H → 1` scalar ReLU network.
    #[must_use]
    pub fn empty(network: &Network) -> Option<Self> {
        let mut this = Self {
            starts: [0; N],
            slopes: [0; N],
            intercepts: [0; N],
            pieces: 0,
            input_shift: 0,
            code_min: 0,
            code_max: 0,
            unit_mm: 0,
            output_shift: 0,
            stage: network.stages[1],
        };
        this.reset(network).then_some(this)
    }

    /// Empties `self` for `network` in place; false (and `self` unchanged) unless `network` is
    /// a `1 → H → 1` scalar ReLU network.
    pub fn reset(&mut self, network: &Network) -> bool {
        let InputEncoding::Scalar { shift: input_shift } = network.input else { return false };
        let OutputEncoding::Scalar { unit_mm } = network.output else { return false };
        let [hidden, last] = network.layers() else { return false };
        if hidden.inputs != 1
            || last.outputs != 1
            || hidden.activation != Activation::Relu
            || hidden.output_shift != 0
        {
            return false;
        }
        if i32::from(network.code_max).checked_shl(u32::from(input_shift)).is_none() {
            return false;
        }
        self.pieces = 0;
        self.input_shift = input_shift;
        self.code_min = network.code_min;
        self.code_max = network.code_max;
        self.unit_mm = unit_mm;
        self.output_shift = last.output_shift;
        self.stage = network.stages[1];
        true
    }

    /// Empties `self` in place for a scalar network given by its parts (as a network image's
    /// header and output-layer descriptor carry them), without building the [`Network`]: the
    /// small-flash path. False, `self` unchanged, when the input shift moves the window out of
    /// `i32` or the output layer is a step layer.
    pub fn reset_scalar(
        &mut self,
        code_min: u16,
        code_max: u16,
        input_shift: u8,
        unit_mm: u8,
        output: &crate::Layer,
    ) -> bool {
        if i32::from(code_max).checked_shl(u32::from(input_shift)).is_none()
            || input_shift > crate::MAX_INPUT_SHIFT
            || output.activation == Activation::Step
            || output.output_shift > crate::MAX_OUTPUT_SHIFT
            || code_min > code_max
        {
            return false;
        }
        self.pieces = 0;
        self.input_shift = input_shift;
        self.code_min = code_min;
        self.code_max = code_max;
        self.unit_mm = unit_mm;
        self.output_shift = output.output_shift;
        self.stage = Stage::of(output);
        true
    }

    /// Appends a piece. False, and nothing appended, when `N` pieces are there already, the
    /// first piece does not start at the window's first input, a start does not increase
    /// strictly or leaves the window, or `slope · x + intercept` leaves `i32` at the piece's
    /// start or at the previous piece's end. [`PiecewiseLinear::finish`] checks the last end.
    pub fn push_piece(&mut self, start: i32, slope: i32, intercept: i32) -> bool {
        let count = usize::from(self.pieces);
        let x_min = i32::from(self.code_min).wrapping_shl(u32::from(self.input_shift));
        let x_max = i32::from(self.code_max).wrapping_shl(u32::from(self.input_shift));
        let valid_start = match count.checked_sub(1).and_then(|last| self.starts.get(last)) {
            None => start == x_min,
            Some(&before) => start > before && start <= x_max,
        };
        if !valid_start || count >= N || affine_i32(slope, start, intercept).is_none() {
            return false;
        }
        if let Some(last) = count.checked_sub(1) {
            // The previous piece ends just before this one starts.
            let end = start.wrapping_sub(1);
            if affine_i32(self.slopes[last], end, self.intercepts[last]).is_none() {
                return false;
            }
        }
        self.starts[count] = start;
        self.slopes[count] = slope;
        self.intercepts[count] = intercept;
        self.pieces = self.pieces.wrapping_add(1);
        true
    }

    /// Whether the pieces pushed so far make a complete compiled network: at least one, and the
    /// last one stays inside `i32` up to the window's end.
    #[must_use]
    pub fn finish(&self) -> bool {
        let x_max = i32::from(self.code_max).wrapping_shl(u32::from(self.input_shift));
        match usize::from(self.pieces).checked_sub(1) {
            None => false,
            Some(last) => affine_i32(self.slopes[last], x_max, self.intercepts[last]).is_some(),
        }
    }

    /// Rebuilds a compiled network from its pieces (as [`PiecewiseLinear::piece`] lists them),
    /// without the weights: the form a network image carries so that a small MCU need not
    /// compile ([eeprom §4.5](../../../docs/eeprom.md#45-compiled-pieces)).
    ///
    /// Returns `None` unless `network` is a `1 → H → 1` scalar ReLU network, there are 1 … `N`
    /// pieces, the first starts at the window's first input, the starts increase strictly and
    /// stay inside the window, and no piece's `slope · x + intercept` leaves `i32` at its ends.
    #[must_use]
    pub fn from_pieces(
        network: &Network,
        pieces: impl Iterator<Item = (i32, i32, i32)>,
    ) -> Option<Self> {
        let mut this = Self::empty(network)?;
        for (start, slope, intercept) in pieces {
            if !this.push_piece(start, slope, intercept) {
                return None;
            }
        }
        this.finish().then_some(this)
    }

    /// Converts one code: equal to [`Network::forward`] of the compiled network.
    ///
    /// # Rounding
    /// As [`Network::forward`].
    #[must_use]
    pub fn forward(&self, code: u16) -> Output {
        if self.pieces == 0 || code < self.code_min || code > self.code_max {
            return Output::OutOfRange;
        }
        let x = i32::from(code).wrapping_shl(u32::from(self.input_shift));
        // The last piece that starts at or before x (the first starts at the window's start):
        // a walk down from the top, at most MAX_PIECES compares.
        let mut piece = usize::from(self.pieces).saturating_sub(1);
        while piece > 0 && self.starts.get(piece).is_some_and(|&start| start > x) {
            piece = piece.wrapping_sub(1);
        }
        let slope = self.slopes.get(piece).copied().unwrap_or(0);
        let intercept = self.intercepts.get(piece).copied().unwrap_or(0);
        // Checked by `try_compile` over the whole window: neither wraps.
        let acc = slope.wrapping_mul(x).wrapping_add(intercept);
        let value = self.stage.finish(acc, self.output_shift).max(0);
        let value = u16::try_from(value).unwrap_or(0);
        Output::InRange { distance_mm: value.saturating_mul(u16::from(self.unit_mm)) }
    }
}

/// `slope · x + intercept`, `None` when the product or the sum leaves `i32`: what
/// `slope.checked_mul(x)?.checked_add(intercept)` gives.
///
/// # Overflow
/// The product's magnitude is bounded by one 32-bit division before it is formed (at most
/// 2^31 for a negative product, 2^31 − 1 else), so that an AVR needs neither its
/// half-kilobyte checked 32-bit multiplication nor a wide product.
#[inline(never)]
fn affine_i32(slope: i32, x: i32, intercept: i32) -> Option<i32> {
    let (a, b) = (slope.unsigned_abs(), x.unsigned_abs());
    let negative = (slope < 0) != (x < 0);
    let limit = if negative { 1u32 << 31 } else { (1u32 << 31).wrapping_sub(1) };
    if limit.checked_div(a).is_some_and(|largest| b > largest) {
        return None;
    }
    // |a·b| <= limit < 2^32: the product does not wrap, and its negation fits i32.
    let magnitude = a.wrapping_mul(b);
    let product = if negative {
        i32::from_ne_bytes(magnitude.to_ne_bytes()).wrapping_neg()
    } else {
        i32::from_ne_bytes(magnitude.to_ne_bytes())
    };
    product.checked_add(intercept)
}

/// `floor(a / b)` for `b > 0`.
fn floor_div(a: i32, b: i32) -> Option<i32> {
    let quotient = a.checked_div(b)?;
    let remainder = a.checked_rem(b)?;
    if remainder < 0 { quotient.checked_sub(1) } else { Some(quotient) }
}

/// `ceil(a / b)` for `b > 0`.
fn ceil_div(a: i32, b: i32) -> Option<i32> {
    let quotient = a.checked_div(b)?;
    let remainder = a.checked_rem(b)?;
    if remainder > 0 { quotient.checked_add(1) } else { Some(quotient) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pieces_should_rebuild_the_compiled_network() {
        use crate::{Layer, SliceWeights};
        let layers = [
            Layer::new(1, 2, Activation::Relu, WeightWidth::I8, 0, 0),
            Layer::new(2, 1, Activation::Identity, WeightWidth::I8, 0, 0),
        ];
        let network = Network::try_new(
            InputEncoding::Scalar { shift: 0 },
            OutputEncoding::Scalar { unit_mm: 1 },
            0..=1023,
            &layers,
        )
        .unwrap();
        // bias, weight for each hidden neuron; then the output bias and two weights.
        let weights = [156_u8, 255, 1, 212, 254, 2, 0, 0, 1, 2];
        let weights = SliceWeights::new(&weights);
        let compiled = PiecewiseLinear::<8>::try_compile(&network, &weights).unwrap();
        let pieces = (0..usize::from(compiled.pieces())).map(|k| compiled.piece(k).unwrap());
        let rebuilt = PiecewiseLinear::<8>::from_pieces(&network, pieces).unwrap();
        assert_eq!(rebuilt, compiled);
        // Out of order or not starting at the window's start: refused.
        assert!(PiecewiseLinear::<8>::from_pieces(&network, [(5, 0, 0)].into_iter()).is_none());
        assert!(
            PiecewiseLinear::<8>::from_pieces(&network, [(0, 0, 0), (0, 1, 0)].into_iter())
                .is_none()
        );
        assert!(
            PiecewiseLinear::<1>::from_pieces(&network, [(0, 0, 0), (9, 1, 0)].into_iter())
                .is_none()
        );
    }

    #[test]
    fn affine_i32_should_equal_the_checked_operations() {
        let values = [
            0,
            1,
            -1,
            2,
            -2,
            0xFFFF,
            0x1_0000,
            -0x1_0000,
            46_340,
            46_341,
            -46_341,
            0x7FFF,
            0x8000,
            i32::MAX,
            i32::MIN,
            i32::MIN + 1,
            1 << 30,
            -(1 << 30),
            123_456_789,
        ];
        for &slope in &values {
            for &x in &values {
                for intercept in [0, 1, -1, i32::MAX, i32::MIN] {
                    let expected = slope.checked_mul(x).and_then(|p| p.checked_add(intercept));
                    assert_eq!(
                        affine_i32(slope, x, intercept),
                        expected,
                        "{slope}·{x}+{intercept}"
                    );
                }
            }
        }
    }

    #[test]
    fn floor_and_ceil_division_should_round_towards_their_sides() {
        assert_eq!(floor_div(-7, 2), Some(-4));
        assert_eq!(floor_div(7, 2), Some(3));
        assert_eq!(ceil_div(7, 2), Some(4));
        assert_eq!(ceil_div(-7, 2), Some(-3));
        assert_eq!(ceil_div(6, 2), Some(3));
    }
}
