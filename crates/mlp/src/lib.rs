//! Fixed-point multilayer-perceptron inference for the sensor conversion.
//!
//! The module turns a Sharp ranger's ADC code into a distance with a small network whose
//! weights the host trained and stored in the I²C EEPROM
//! ([eeprom §4](../../../docs/eeprom.md#4-network-image)). This crate is the forward pass only,
//! shared bit for bit by the firmware and by the host's after-quantisation accuracy check.
//!
//! Data flow of one conversion ([`Network::forward`]):
//!
//! 1. **Gate**: a code outside the image's code window is [`Output::OutOfRange`] without
//!    running the network (the scalar nets are trained on the window only).
//! 2. **Input encoding** ([`InputEncoding`]): either the code itself shifted left
//!    ([`InputEncoding::Scalar`]), or one neuron per code bit ([`InputEncoding::Bits`], the
//!    seed design of 2005).
//! 3. **Layers** ([`Layer`]): `acc = (bias << bias_shift) + Σ w·x` in `i32` (products
//!    `i16 × i8` or `i16 × i16`, sums saturating), then a half-up rounding shift right by
//!    `output_shift`, saturation to `i16`, and a piecewise-linear [`Activation`] (or a step).
//! 4. **Output decoding** ([`OutputEncoding`]): the last layer's single value in output units,
//!    or its bits packed into a number where 0 means "out of range".
//!
//! Weights are read one byte at a time through [`WeightSource`], so they can sit in RAM,
//! flash or a cache of the EEPROM. Nothing here uses floats, allocates or panics.
//!
//! For the module's hot path, [`PiecewiseLinear`] compiles a scalar `1 → H → 1` ReLU network
//! once into its linear pieces (checking exactly that nothing can overflow); its `forward`
//! returns the same [`Output`] as [`Network::forward`] for every code, in a binary search and
//! one multiplication (≤ 801 AVR cycles in simavr for every trained model, against ≈ 3,100 for
//! [`Network::forward_with`] with six hidden neurons).
//!
//! ```
//! use emr_mlp::{Activation, InputEncoding, Layer, Network, Output, OutputEncoding, SliceWeights,
//!     WeightWidth};
//! // distance_mm = relu(2·code − 100): one neuron, i8 weight 2, i16 bias −100.
//! let layers = [Layer::new(1, 1, Activation::Relu, WeightWidth::I8, 0, 0)];
//! let network = Network::try_new(
//!     InputEncoding::Scalar { shift: 0 },
//!     OutputEncoding::Scalar { unit_mm: 1 },
//!     0..=1023,
//!     &layers,
//! )?;
//! let bytes = [0x9C, 0xFF, 2]; // bias −100 (i16 little-endian), then the weight
//! assert_eq!(network.weight_bytes(), 3);
//! let weights = SliceWeights::new(&bytes);
//! assert_eq!(network.forward(&weights, 300), Output::InRange { distance_mm: 500 });
//! assert_eq!(network.forward(&weights, 20), Output::InRange { distance_mm: 0 });
//! # Ok::<(), emr_mlp::TopologyError>(())
//! ```
#![cfg_attr(not(test), no_std)]
#![deny(unsafe_code)]
#![deny(missing_docs, rustdoc::broken_intra_doc_links)]
// Reason: the firmware is built in release mode, where `+` and `*` wrap, and the host tests in
// debug mode, where they panic; every operation here names its overflow policy instead
// (STYLE §5), so that both compute the same bits.
#![deny(clippy::arithmetic_side_effects)]
// Reason: a cast that drops or reinterprets bits silently changes a weight or a distance;
// narrowing goes through `try_from` or a saturating helper.
#![deny(clippy::cast_possible_truncation, clippy::cast_possible_wrap, clippy::cast_sign_loss)]

use core::fmt;
use core::ops::RangeInclusive;

mod piecewise;
#[cfg(any(test, feature = "testing"))]
pub mod testing;

pub use piecewise::PiecewiseLinear;

/// The most layers (hidden and output) a network may have.
pub const MAX_LAYERS: usize = 4;

/// The most neurons a layer may have, and the most inputs (the scratch buffers' length).
pub const MAX_WIDTH: usize = 32;

/// The largest left shift of the ADC code for [`InputEncoding::Scalar`].
pub const MAX_INPUT_SHIFT: u8 = 15;

/// The largest bias shift of a layer (`i16 << 15` still fits an `i32`).
pub const MAX_BIAS_SHIFT: u8 = 15;

/// The largest output shift of a layer.
pub const MAX_OUTPUT_SHIFT: u8 = 30;

/// Where a network's weights come from: one signed byte per index.
///
/// The weights of a network are a byte string laid out as described in
/// [eeprom §4.3](../../../docs/eeprom.md#43-weights); an `i16` is two consecutive indices,
/// least significant byte first.
///
/// # Contract
/// - `weight(index)` MUST return the same value for the same index as long as the source is
///   borrowed by a forward pass (the network is not reloaded under it).
/// - `weight(index)` MUST NOT panic, for any index. For an index beyond the stored weights it
///   MUST return 0. [`Network::forward`] never asks beyond [`Network::weight_bytes`].
/// - It SHOULD be cheap (a RAM or flash read): a forward pass reads every weight once.
///
/// # Implementing it
/// The host and the tests use [`SliceWeights`]. Firmware that keeps weights in flash wraps a
/// program-memory read in the same way:
///
/// ```
/// use emr_mlp::WeightSource;
/// /// Weights copied into a RAM buffer after the EEPROM image was checked.
/// struct RamWeights<'a> { bytes: &'a [u8] }
/// impl WeightSource for RamWeights<'_> {
///     fn weight(&self, index: u16) -> i8 {
///         self.bytes.get(usize::from(index)).map_or(0, |&b| i8::from_le_bytes([b]))
///     }
/// }
/// let weights = RamWeights { bytes: &[0xFF, 0x05] };
/// assert_eq!(weights.weight(0), -1);
/// assert_eq!(weights.weight(9), 0);
/// ```
pub trait WeightSource {
    /// The weight byte at `index`, as a two's-complement `i8`.
    fn weight(&self, index: u16) -> i8;
}

/// A [`WeightSource`] over a byte slice (the host's and the tests' reference implementation).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SliceWeights<'a> {
    bytes: &'a [u8],
}

impl<'a> SliceWeights<'a> {
    /// Wraps `bytes`; indices past its end read as 0.
    #[must_use]
    pub const fn new(bytes: &'a [u8]) -> Self {
        Self { bytes }
    }

    /// The wrapped bytes.
    #[must_use]
    pub const fn as_bytes(&self) -> &'a [u8] {
        self.bytes
    }
}

impl WeightSource for SliceWeights<'_> {
    fn weight(&self, index: u16) -> i8 {
        self.bytes.get(usize::from(index)).map_or(0, |&byte| i8::from_le_bytes([byte]))
    }
}

impl<T: WeightSource + ?Sized> WeightSource for &T {
    fn weight(&self, index: u16) -> i8 {
        (**self).weight(index)
    }
}

/// A neuron's activation, applied to the rounded and saturated `i16` pre-activation `y`.
///
/// All of them are piecewise linear (or a step), so the fixed-point result is exact integer
/// arithmetic with nothing left to round.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Activation {
    /// `y`.
    Identity,
    /// `max(y, 0)`.
    Relu,
    /// `clamp(y, 0, 2^bits − 1)`: a ReLU that also saturates, with two corners per neuron.
    ClampedRelu {
        /// The width of the output range in bits, 1 ..= 15.
        bits: u8,
    },
    /// `clamp(y, −2^bits, 2^bits − 1)`: the hard tanh at the scale `2^bits`.
    HardTanh {
        /// The scale in bits, 1 ..= 14.
        bits: u8,
    },
    /// `1` if `y ≥ 0`, else `0`: the seed design's threshold at 0.5 of a logistic neuron.
    Step,
}

impl Activation {
    /// The activation's code in a layer descriptor ([eeprom §4.2](../../../docs/eeprom.md#42-layer-descriptors)).
    #[must_use]
    pub const fn code(self) -> u8 {
        match self {
            Self::Identity => 0,
            Self::Relu => 1,
            Self::ClampedRelu { .. } => 2,
            Self::HardTanh { .. } => 3,
            Self::Step => 4,
        }
    }

    /// The activation's parameter byte (the `bits`, or 0).
    #[must_use]
    pub const fn parameter(self) -> u8 {
        match self {
            Self::ClampedRelu { bits } | Self::HardTanh { bits } => bits,
            Self::Identity | Self::Relu | Self::Step => 0,
        }
    }

    /// The activation for a descriptor's code and parameter.
    ///
    /// # Errors
    /// [`TopologyError::UnknownActivation`] for a code this version does not know, and
    /// [`TopologyError::BadActivationParameter`] for a `bits` out of range.
    pub const fn try_from_code(code: u8, parameter: u8) -> Result<Self, TopologyError> {
        match code {
            0 => Ok(Self::Identity),
            1 => Ok(Self::Relu),
            2 if parameter >= 1 && parameter <= 15 => Ok(Self::ClampedRelu { bits: parameter }),
            3 if parameter >= 1 && parameter <= 14 => Ok(Self::HardTanh { bits: parameter }),
            2 | 3 => Err(TopologyError::BadActivationParameter),
            4 => Ok(Self::Step),
            _ => Err(TopologyError::UnknownActivation),
        }
    }

    /// Applies the activation to a pre-activation.
    #[must_use]
    pub fn apply(self, y: i16) -> i16 {
        match self {
            Self::Identity => y,
            Self::Relu => y.max(0),
            Self::ClampedRelu { bits } => y.clamp(0, low_mask(bits)),
            Self::HardTanh { bits } => {
                let high = low_mask(bits);
                y.clamp(high.wrapping_neg().wrapping_sub(1), high)
            }
            Self::Step => i16::from(y >= 0),
        }
    }

    /// Whether every output of this activation is 0 or 1 (the next layer needs no multiply).
    #[must_use]
    pub const fn is_binary(self) -> bool {
        matches!(self, Self::Step)
    }
}

/// `2^bits − 1` for `bits` in 1 ..= 15.
fn low_mask(bits: u8) -> i16 {
    let ones = 1_i16.checked_shl(u32::from(bits)).map_or(i16::MAX, |v| v.wrapping_sub(1));
    if bits >= 15 { i16::MAX } else { ones }
}

/// The width of each weight of a layer (biases are always `i16`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WeightWidth {
    /// One byte per weight: `i16 × i8 → i32` products.
    I8,
    /// Two bytes per weight, little-endian: `i16 × i16 → i32` products.
    I16,
}

impl WeightWidth {
    /// The bytes per weight.
    #[must_use]
    pub const fn bytes(self) -> u16 {
        match self {
            Self::I8 => 1,
            Self::I16 => 2,
        }
    }
}

/// How the ADC code becomes the first layer's inputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InputEncoding {
    /// One input, `code << shift` (the shift spreads a 10-bit code over the `i16` range).
    Scalar {
        /// The left shift, 0 ..= [`MAX_INPUT_SHIFT`].
        shift: u8,
    },
    /// `count` inputs, input `i` = bit `i` of the code (least significant first), as in the
    /// seed design (one input neuron per ADC bit).
    Bits {
        /// The number of code bits, 1 ..= 16.
        count: u8,
    },
}

impl InputEncoding {
    /// The number of inputs of the first layer.
    #[must_use]
    pub const fn width(self) -> u8 {
        match self {
            Self::Scalar { .. } => 1,
            Self::Bits { count } => count,
        }
    }
}

/// How the last layer becomes a distance.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OutputEncoding {
    /// One output neuron; its value (negative reads as 0) times `unit_mm` is the distance.
    Scalar {
        /// Millimetres per output unit, ≥ 1.
        unit_mm: u8,
    },
    /// One output neuron per distance bit (least significant first), each 0 or 1; the packed
    /// value times `unit_mm` is the distance, and the value 0 is "out of range" (the seed
    /// design's class 0).
    Bits {
        /// Millimetres per output unit, ≥ 1 (10 for centimetres).
        unit_mm: u8,
    },
}

/// One layer: `outputs` neurons fully connected to `inputs` inputs.
///
/// Its weights are `outputs` neuron records, each an `i16` bias then `inputs` weights
/// ([eeprom §4.3](../../../docs/eeprom.md#43-weights)).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Layer {
    inputs: u8,
    outputs: u8,
    activation: Activation,
    width: WeightWidth,
    bias_shift: u8,
    output_shift: u8,
}

impl Layer {
    /// A layer description; [`Network::try_new`] checks it.
    #[must_use]
    pub const fn new(
        inputs: u8,
        outputs: u8,
        activation: Activation,
        width: WeightWidth,
        bias_shift: u8,
        output_shift: u8,
    ) -> Self {
        Self { inputs, outputs, activation, width, bias_shift, output_shift }
    }

    /// The number of inputs.
    #[must_use]
    pub const fn inputs(&self) -> u8 {
        self.inputs
    }

    /// The number of neurons.
    #[must_use]
    pub const fn outputs(&self) -> u8 {
        self.outputs
    }

    /// The activation of every neuron.
    #[must_use]
    pub const fn activation(&self) -> Activation {
        self.activation
    }

    /// The width of the weights.
    #[must_use]
    pub const fn width(&self) -> WeightWidth {
        self.width
    }

    /// The left shift of the `i16` bias into the accumulator's scale.
    #[must_use]
    pub const fn bias_shift(&self) -> u8 {
        self.bias_shift
    }

    /// The rounding right shift from the accumulator to the output's scale.
    #[must_use]
    pub const fn output_shift(&self) -> u8 {
        self.output_shift
    }

    /// The bytes of one neuron record, or `None` if it overflows `u16`.
    #[must_use]
    pub const fn record_bytes(&self) -> Option<u16> {
        let weights = (self.inputs as u16).checked_mul(self.width.bytes());
        match weights {
            Some(w) => w.checked_add(2),
            None => None,
        }
    }

    /// The bytes of all the layer's weights, or `None` if it overflows `u16`.
    #[must_use]
    pub const fn weight_bytes(&self) -> Option<u16> {
        match self.record_bytes() {
            Some(record) => record.checked_mul(self.outputs as u16),
            None => None,
        }
    }
}

/// Why a network description was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TopologyError {
    /// No layers, or more than [`MAX_LAYERS`].
    LayerCount,
    /// A layer with no neurons, or with more inputs or neurons than [`MAX_WIDTH`].
    LayerWidth,
    /// A layer's inputs differ from the previous layer's neurons (or the input width).
    LayerMismatch,
    /// A bias, output or input shift beyond its maximum, or a scalar input shift that lets the
    /// window's largest code overflow `i16`.
    ShiftRange,
    /// An activation code this version does not know.
    UnknownActivation,
    /// A clamp width out of range.
    BadActivationParameter,
    /// The last layer does not fit the output encoding (scalar: one neuron, not a step;
    /// bits: at most 16 step neurons), or `unit_mm` is 0.
    OutputMismatch,
    /// The input encoding has no inputs or more than 16 bits.
    InputWidth,
    /// The code window is empty.
    EmptyWindow,
    /// The weights do not fit 65,535 bytes.
    TooManyWeights,
}

impl fmt::Display for TopologyError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let text = match self {
            Self::LayerCount => "the network has no layers or too many",
            Self::LayerWidth => "a layer is empty or too wide",
            Self::LayerMismatch => "a layer's inputs do not match the previous layer",
            Self::ShiftRange => "a shift is out of range",
            Self::UnknownActivation => "unknown activation code",
            Self::BadActivationParameter => "activation parameter out of range",
            Self::OutputMismatch => "the last layer does not match the output encoding",
            Self::InputWidth => "the input encoding's width is out of range",
            Self::EmptyWindow => "the code window is empty",
            Self::TooManyWeights => "the weights exceed 65535 bytes",
        };
        f.write_str(text)
    }
}

impl core::error::Error for TopologyError {}

/// The result of one conversion.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Output {
    /// A distance.
    InRange {
        /// The distance in millimetres.
        distance_mm: u16,
    },
    /// The code is outside the window, or a bits network answered class 0.
    OutOfRange,
}

impl Output {
    /// The distance in millimetres, if in range.
    #[must_use]
    pub const fn distance_mm(self) -> Option<u16> {
        match self {
            Self::InRange { distance_mm } => Some(distance_mm),
            Self::OutOfRange => None,
        }
    }
}

/// The values of the last layer after one pass (for diagnostics and for the host's trainer).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Activations {
    values: [i16; MAX_WIDTH],
    len: u8,
}

impl Activations {
    /// The values, one per neuron of the last layer.
    #[must_use]
    pub fn as_slice(&self) -> &[i16] {
        self.values.get(..usize::from(self.len)).unwrap_or(&[])
    }
}

/// A checked network description: the topology, the encodings, the code window and where each
/// layer's weights start. After [`Network::try_new`] no method panics or overflows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Network {
    input: InputEncoding,
    output: OutputEncoding,
    code_min: u16,
    code_max: u16,
    layers: [Layer; MAX_LAYERS],
    offsets: [u16; MAX_LAYERS],
    stages: [Stage; MAX_LAYERS],
    layer_count: u8,
    weight_bytes: u16,
}

impl Network {
    /// Checks a network description.
    ///
    /// `window` is the range of ADC codes the network answers; every other code is
    /// [`Output::OutOfRange`].
    ///
    /// # Errors
    /// A [`TopologyError`] naming the first rule the description breaks.
    pub fn try_new(
        input: InputEncoding,
        output: OutputEncoding,
        window: RangeInclusive<u16>,
        layers: &[Layer],
    ) -> Result<Self, TopologyError> {
        let (code_min, code_max) = (*window.start(), *window.end());
        if code_min > code_max {
            return Err(TopologyError::EmptyWindow);
        }
        if layers.is_empty() || layers.len() > MAX_LAYERS {
            return Err(TopologyError::LayerCount);
        }
        match input {
            InputEncoding::Scalar { shift } => {
                let largest = u32::from(code_max).checked_shl(u32::from(shift)).unwrap_or(u32::MAX);
                if shift > MAX_INPUT_SHIFT || largest > u32::from(i16::MAX.unsigned_abs()) {
                    return Err(TopologyError::ShiftRange);
                }
            }
            InputEncoding::Bits { count } => {
                if count == 0 || count > 16 || usize::from(count) > MAX_WIDTH {
                    return Err(TopologyError::InputWidth);
                }
            }
        }
        let mut checked =
            [Layer::new(1, 1, Activation::Identity, WeightWidth::I8, 0, 0); MAX_LAYERS];
        let mut offsets = [0_u16; MAX_LAYERS];
        let mut stages = [Stage::IDENTITY; MAX_LAYERS];
        let mut previous = input.width();
        let mut offset: u16 = 0;
        for (index, layer) in layers.iter().enumerate() {
            if layer.outputs == 0 || usize::from(layer.outputs) > MAX_WIDTH {
                return Err(TopologyError::LayerWidth);
            }
            if layer.inputs != previous {
                return Err(TopologyError::LayerMismatch);
            }
            if layer.bias_shift > MAX_BIAS_SHIFT || layer.output_shift > MAX_OUTPUT_SHIFT {
                return Err(TopologyError::ShiftRange);
            }
            // Re-check the parameter of activations built directly (not through a code).
            Activation::try_from_code(layer.activation.code(), layer.activation.parameter())?;
            let bytes = layer.weight_bytes().ok_or(TopologyError::TooManyWeights)?;
            checked[index] = *layer;
            offsets[index] = offset;
            stages[index] = Stage::of(layer);
            offset = offset.checked_add(bytes).ok_or(TopologyError::TooManyWeights)?;
            previous = layer.outputs;
        }
        let last = layers.last().ok_or(TopologyError::LayerCount)?;
        match output {
            OutputEncoding::Scalar { unit_mm } => {
                if last.outputs != 1 || last.activation.is_binary() || unit_mm == 0 {
                    return Err(TopologyError::OutputMismatch);
                }
            }
            OutputEncoding::Bits { unit_mm } => {
                if last.outputs > 16 || !last.activation.is_binary() || unit_mm == 0 {
                    return Err(TopologyError::OutputMismatch);
                }
            }
        }
        let layer_count = u8::try_from(layers.len()).map_err(|_| TopologyError::LayerCount)?;
        Ok(Self {
            input,
            output,
            code_min,
            code_max,
            layers: checked,
            offsets,
            stages,
            layer_count,
            weight_bytes: offset,
        })
    }

    /// The input encoding.
    #[must_use]
    pub const fn input(&self) -> InputEncoding {
        self.input
    }

    /// The output encoding.
    #[must_use]
    pub const fn output(&self) -> OutputEncoding {
        self.output
    }

    /// The codes the network answers.
    #[must_use]
    pub const fn window(&self) -> RangeInclusive<u16> {
        self.code_min..=self.code_max
    }

    /// The layers, first to last.
    #[must_use]
    pub fn layers(&self) -> &[Layer] {
        self.layers.get(..usize::from(self.layer_count)).unwrap_or(&[])
    }

    /// The index of the first weight byte of layer `index`, if it exists.
    #[must_use]
    pub fn layer_offset(&self, index: usize) -> Option<u16> {
        if index < usize::from(self.layer_count) { self.offsets.get(index).copied() } else { None }
    }

    /// The number of weight bytes the network reads (biases included).
    #[must_use]
    pub const fn weight_bytes(&self) -> u16 {
        self.weight_bytes
    }

    /// Converts one ADC code to a distance (steps 1–4 of the [crate] documentation).
    ///
    /// This zeroes a fresh [`Scratch`] (128 bytes) per call; [`Network::forward_with`] reuses
    /// one, which is what the firmware's hot path calls.
    ///
    /// # Rounding
    /// Each layer rounds half up (towards +∞) in its output shift; accumulators saturate at the
    /// `i32` limits and pre-activations at the `i16` limits, and a scalar distance saturates at
    /// `u16::MAX` mm. A trained network stays far from every limit; the policy makes the result
    /// defined, and the same on every target, for any weights.
    pub fn forward(&self, weights: &impl WeightSource, code: u16) -> Output {
        self.forward_with(weights, code, &mut Scratch::new())
    }

    /// [`Network::forward`] with caller-owned scratch buffers (no per-call initialisation).
    ///
    /// The result does not depend on what `scratch` held before.
    ///
    /// # Rounding
    /// As [`Network::forward`].
    pub fn forward_with(
        &self,
        weights: &impl WeightSource,
        code: u16,
        scratch: &mut Scratch,
    ) -> Output {
        if code < self.code_min || code > self.code_max {
            return Output::OutOfRange;
        }
        if let (OutputEncoding::Scalar { unit_mm }, Some(value)) =
            (self.output, self.run_scalar(weights, code))
        {
            let value = u16::try_from(value.max(0)).unwrap_or(0);
            return Output::InRange { distance_mm: value.saturating_mul(u16::from(unit_mm)) };
        }
        let values = self.run(weights, code, scratch);
        match self.output {
            OutputEncoding::Scalar { unit_mm } => {
                let value = values.first().copied().unwrap_or(0).max(0);
                let value = u16::try_from(value).unwrap_or(0);
                Output::InRange { distance_mm: value.saturating_mul(u16::from(unit_mm)) }
            }
            OutputEncoding::Bits { unit_mm } => {
                let mut packed: u16 = 0;
                let mut bit: u16 = 1;
                for &value in values {
                    if value != 0 {
                        packed |= bit;
                    }
                    bit = bit.wrapping_shl(1);
                }
                if packed == 0 {
                    Output::OutOfRange
                } else {
                    Output::InRange { distance_mm: packed.saturating_mul(u16::from(unit_mm)) }
                }
            }
        }
    }

    /// Runs the layers on one code (no window gate) and returns the last layer's values.
    ///
    /// # Rounding
    /// As [`Network::forward`].
    pub fn evaluate(&self, weights: &impl WeightSource, code: u16) -> Activations {
        let mut scratch = Scratch::new();
        let values = self.run(weights, code, &mut scratch);
        let mut copy = [0_i16; MAX_WIDTH];
        copy.iter_mut().zip(values).for_each(|(slot, &v)| *slot = v);
        Activations { values: copy, len: u8::try_from(values.len()).unwrap_or(0) }
    }

    /// The layers, ping-ponging between the two scratch buffers; returns the last layer's
    /// values (a slice of one buffer).
    /// The scalar networks' shape, `1 → H → 1`, computed neuron by neuron without buffers:
    /// each hidden value goes straight into the output's accumulator. The arithmetic, and
    /// the order of the additions, are those of [`Network::run`] (the property tests compare
    /// both with the same oracle). `None` for any other shape.
    fn run_scalar(&self, weights: &impl WeightSource, code: u16) -> Option<i16> {
        let InputEncoding::Scalar { shift } = self.input else { return None };
        let [hidden, last] = self.layers() else { return None };
        if hidden.inputs != 1 || last.outputs != 1 {
            return None;
        }
        let (hidden_stage, last_stage) = (&self.stages[0], &self.stages[1]);
        let shifted = u32::from(code).checked_shl(u32::from(shift)).unwrap_or(u32::MAX);
        let x = i16::try_from(shifted).unwrap_or(i16::MAX);
        let mut index = self.offsets[0];
        let mut out_index = self.offsets[1];
        let mut out = shift_left(i32::from(read_i16(weights, out_index)), last.bias_shift);
        out_index = out_index.wrapping_add(2);
        for _ in 0..hidden.outputs {
            let mut acc = shift_left(i32::from(read_i16(weights, index)), hidden.bias_shift);
            index = index.wrapping_add(2);
            if x != 0 {
                acc = match hidden.width {
                    WeightWidth::I8 => {
                        acc.wrapping_add(product(x, i16::from(weights.weight(index))))
                    }
                    WeightWidth::I16 => acc.saturating_add(product(x, read_i16(weights, index))),
                };
            }
            index = index.wrapping_add(hidden.width.bytes());
            let h = hidden_stage.finish(acc, hidden.output_shift);
            if h != 0 {
                out = match last.width {
                    WeightWidth::I8 => {
                        out.wrapping_add(product(h, i16::from(weights.weight(out_index))))
                    }
                    WeightWidth::I16 => {
                        out.saturating_add(product(h, read_i16(weights, out_index)))
                    }
                };
            }
            out_index = out_index.wrapping_add(last.width.bytes());
        }
        Some(last_stage.finish(out, last.output_shift))
    }

    fn run<'s>(
        &self,
        weights: &impl WeightSource,
        code: u16,
        scratch: &'s mut Scratch,
    ) -> &'s [i16] {
        let Scratch { first, second } = scratch;
        let (mut current, mut next) = (first, second);
        let mut width = usize::from(self.input.width());
        match self.input {
            InputEncoding::Scalar { shift } => {
                let shifted = u32::from(code).checked_shl(u32::from(shift)).unwrap_or(u32::MAX);
                current[0] = i16::try_from(shifted).unwrap_or(i16::MAX);
            }
            InputEncoding::Bits { count } => {
                let mut rest = code;
                for slot in current.iter_mut().take(usize::from(count)) {
                    *slot = i16::from(rest & 1 != 0);
                    rest = rest.wrapping_shr(1);
                }
            }
        }
        for ((layer, &offset), stage) in
            self.layers().iter().zip(self.offsets.iter()).zip(self.stages.iter())
        {
            let inputs = current.get(..width).unwrap_or(&[]);
            let mut index = offset;
            for slot in next.iter_mut().take(usize::from(layer.outputs)) {
                let bias = read_i16(weights, index);
                index = index.wrapping_add(2);
                let mut acc = shift_left(i32::from(bias), layer.bias_shift);
                match layer.width {
                    WeightWidth::I8 => {
                        // |bias << 15| ≤ 2^30 and 32 terms |x·w| ≤ 2^15·2^7 sum to < 2^28:
                        // the sum cannot leave the i32 range, so no saturation is needed.
                        for &x in inputs {
                            if x != 0 {
                                acc =
                                    acc.wrapping_add(product(x, i16::from(weights.weight(index))));
                            }
                            index = index.wrapping_add(1);
                        }
                    }
                    WeightWidth::I16 => {
                        for &x in inputs {
                            if x != 0 {
                                acc = acc.saturating_add(product(x, read_i16(weights, index)));
                            }
                            index = index.wrapping_add(2);
                        }
                    }
                }
                *slot = stage.finish(acc, layer.output_shift);
            }
            width = usize::from(layer.outputs);
            core::mem::swap(&mut current, &mut next);
        }
        current.get(..width).unwrap_or(&[])
    }
}

/// A layer's output stage, precomputed by [`Network::try_new`]: the rounding constant and
/// the clamp bounds that saturation to `i16` and the activation amount to together.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Stage {
    /// `2^(output_shift − 1)`, or 0 for no shift.
    half: i32,
    /// The activation's lower bound (saturation included).
    low: i32,
    /// The activation's upper bound (saturation included).
    high: i32,
    /// A step neuron: `1` if the rounded pre-activation is ≥ 0.
    step: bool,
}

impl Stage {
    pub(crate) const IDENTITY: Self =
        Self { half: 0, low: i16::MIN as i32, high: i16::MAX as i32, step: false };
    /// Every byte zero: the stage of a network without pieces, never applied.
    pub(crate) const ZERO: Self = Self { half: 0, low: 0, high: 0, step: false };

    pub(crate) fn of(layer: &Layer) -> Self {
        let half = if layer.output_shift == 0 {
            0
        } else {
            shift_left(1, layer.output_shift.wrapping_sub(1))
        };
        let (low, high) = match layer.activation {
            Activation::Identity | Activation::Step => (i16::MIN, i16::MAX),
            Activation::Relu => (0, i16::MAX),
            Activation::ClampedRelu { bits } => (0, low_mask(bits)),
            Activation::HardTanh { bits } => {
                let high = low_mask(bits);
                (high.wrapping_neg().wrapping_sub(1), high)
            }
        };
        Self {
            half,
            low: i32::from(low),
            high: i32::from(high),
            step: layer.activation == Activation::Step,
        }
    }

    /// Rounds, saturates and activates: the same as
    /// `activation.apply(saturate_i16(shift_round(acc, shift)))`, in one clamp.
    fn finish(&self, acc: i32, shift: u8) -> i16 {
        let rounded =
            if shift == 0 { acc } else { shift_right(acc.saturating_add(self.half), shift) };
        if self.step {
            return i16::from(rounded >= 0);
        }
        let clamped = if rounded < self.low {
            self.low
        } else if rounded > self.high {
            self.high
        } else {
            rounded
        };
        // `clamped` lies in the i16 range: its two low bytes are its value.
        let [low, high, _, _] = clamped.to_le_bytes();
        i16::from_le_bytes([low, high])
    }
}

/// `x · w` in `i32` (|x·w| ≤ 2^30, so it never wraps). A 0/1 input (the seed design's bits
/// and steps) or a ±1 weight costs an addition, not a multiplication: the AVR has no 32-bit
/// multiplier (seed §6.6.3: "binary inputs make a layer a sum of selected weights").
fn product(x: i16, w: i16) -> i32 {
    match (x, w) {
        (1, _) => i32::from(w),
        (_, 1) => i32::from(x),
        (_, -1) => i32::from(x).wrapping_neg(),
        _ => i32::from(x).wrapping_mul(i32::from(w)),
    }
}

/// The two activation buffers of a forward pass (2 × [`MAX_WIDTH`] `i16`, 128 bytes).
///
/// The firmware keeps one (in a static or on the stack of its conversion loop) and passes it
/// to [`Network::forward_with`], so a conversion does not spend cycles zeroing buffers.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Scratch {
    first: [i16; MAX_WIDTH],
    second: [i16; MAX_WIDTH],
}

impl Scratch {
    /// Zeroed buffers.
    #[must_use]
    pub const fn new() -> Self {
        Self { first: [0; MAX_WIDTH], second: [0; MAX_WIDTH] }
    }
}

impl Default for Scratch {
    fn default() -> Self {
        Self::new()
    }
}

/// Reads an `i16` from two consecutive weight bytes, least significant first.
fn read_i16(weights: &impl WeightSource, index: u16) -> i16 {
    let low = weights.weight(index).to_le_bytes()[0];
    let high = weights.weight(index.wrapping_add(1)).to_le_bytes()[0];
    i16::from_le_bytes([low, high])
}

/// `acc / 2^shift`, rounding half up (add `2^(shift−1)`, then shift arithmetically);
/// the addition saturates at `i32::MAX`.
#[must_use]
pub fn shift_round(acc: i32, shift: u8) -> i32 {
    if shift == 0 {
        return acc;
    }
    let half = shift_left(1, shift.wrapping_sub(1));
    shift_right(acc.saturating_add(half), shift)
}

/// `value >> shift` (arithmetic, `shift` taken modulo 32), in byte steps first: the AVR has
/// only one-bit shifts, and a variable 32-bit shift is a loop of four-instruction steps, while
/// a shift by 8 or 16 is a register move.
#[must_use]
pub fn shift_right(value: i32, shift: u8) -> i32 {
    if shift == 0 {
        return value;
    }
    let mut value = value;
    let mut shift = shift & 31;
    if shift >= 16 {
        value = value.wrapping_shr(16);
        shift = shift.wrapping_sub(16);
    }
    if shift >= 8 {
        value = value.wrapping_shr(8);
        shift = shift.wrapping_sub(8);
    }
    while shift > 0 {
        value = value.wrapping_shr(1);
        shift = shift.wrapping_sub(1);
    }
    value
}

/// `value << shift` (wrapping, `shift` taken modulo 32), in byte steps first (see
/// [`shift_right`]).
#[must_use]
pub fn shift_left(value: i32, shift: u8) -> i32 {
    if shift == 0 {
        return value;
    }
    let mut value = value;
    let mut shift = shift & 31;
    if shift >= 16 {
        value = value.wrapping_shl(16);
        shift = shift.wrapping_sub(16);
    }
    if shift >= 8 {
        value = value.wrapping_shl(8);
        shift = shift.wrapping_sub(8);
    }
    while shift > 0 {
        value = value.wrapping_shl(1);
        shift = shift.wrapping_sub(1);
    }
    value
}

/// Saturates an `i32` to the `i16` range.
#[must_use]
pub fn saturate_i16(value: i32) -> i16 {
    i16::try_from(value).unwrap_or(if value < 0 { i16::MIN } else { i16::MAX })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scalar_network(layers: &[Layer]) -> Network {
        Network::try_new(
            InputEncoding::Scalar { shift: 0 },
            OutputEncoding::Scalar { unit_mm: 1 },
            0..=1023,
            layers,
        )
        .unwrap()
    }

    #[test]
    fn shift_round_should_round_half_up() {
        assert_eq!(shift_round(5, 1), 3);
        assert_eq!(shift_round(-5, 1), -2);
        assert_eq!(shift_round(-6, 2), -1);
        assert_eq!(shift_round(7, 0), 7);
        assert_eq!(shift_round(i32::MAX, 4), i32::MAX >> 4);
    }

    #[test]
    fn activations_should_clamp_at_their_corners() {
        assert_eq!(Activation::Relu.apply(-3), 0);
        assert_eq!(Activation::ClampedRelu { bits: 8 }.apply(300), 255);
        assert_eq!(Activation::ClampedRelu { bits: 15 }.apply(i16::MAX), i16::MAX);
        assert_eq!(Activation::HardTanh { bits: 4 }.apply(-100), -17 + 1);
        assert_eq!(Activation::HardTanh { bits: 4 }.apply(100), 15);
        assert_eq!(Activation::Step.apply(0), 1);
        assert_eq!(Activation::Step.apply(-1), 0);
    }

    #[test]
    fn forward_should_compute_a_hidden_layer() {
        // h = relu(code − 10) (shift 1 on weight 2), out = 3·h − 4.
        let layers = [
            Layer::new(1, 1, Activation::Relu, WeightWidth::I8, 0, 1),
            Layer::new(1, 1, Activation::Identity, WeightWidth::I16, 2, 0),
        ];
        let network = scalar_network(&layers);
        let bytes = [0xEC, 0xFF, 2, 0xFF, 0xFF, 3, 0];
        assert_eq!(network.weight_bytes(), 7);
        let weights = SliceWeights::new(&bytes);
        assert_eq!(network.forward(&weights, 30), Output::InRange { distance_mm: 56 });
        assert_eq!(network.forward(&weights, 5), Output::InRange { distance_mm: 0 });
    }

    #[test]
    fn forward_should_decode_bits_and_class_zero() {
        // Two input bits, two step outputs copying them: code 2 → value 2 → 20 mm.
        let layers = [Layer::new(2, 2, Activation::Step, WeightWidth::I8, 0, 0)];
        let network = Network::try_new(
            InputEncoding::Bits { count: 2 },
            OutputEncoding::Bits { unit_mm: 10 },
            0..=3,
            &layers,
        )
        .unwrap();
        let bytes = [0xFF, 0xFF, 1, 0, 0xFF, 0xFF, 0, 1];
        let weights = SliceWeights::new(&bytes);
        assert_eq!(network.forward(&weights, 2), Output::InRange { distance_mm: 20 });
        assert_eq!(network.forward(&weights, 0), Output::OutOfRange);
        assert_eq!(network.forward(&weights, 4), Output::OutOfRange);
    }

    #[test]
    fn try_new_should_refuse_bad_topologies() {
        let relu = Layer::new(1, 4, Activation::Relu, WeightWidth::I8, 0, 0);
        let out = Layer::new(4, 1, Activation::Identity, WeightWidth::I8, 0, 0);
        let scalar = InputEncoding::Scalar { shift: 5 };
        let mm = OutputEncoding::Scalar { unit_mm: 1 };
        assert_eq!(Network::try_new(scalar, mm, 0..=1023, &[]), Err(TopologyError::LayerCount));
        assert_eq!(
            Network::try_new(scalar, mm, 0..=1023, &[relu, relu]),
            Err(TopologyError::LayerMismatch)
        );
        assert_eq!(
            Network::try_new(InputEncoding::Scalar { shift: 6 }, mm, 0..=1023, &[relu, out]),
            Err(TopologyError::ShiftRange)
        );
        assert_eq!(
            Network::try_new(scalar, mm, 0..=1023, &[relu]),
            Err(TopologyError::OutputMismatch)
        );
        let wide = Layer::new(1, 33, Activation::Relu, WeightWidth::I8, 0, 0);
        assert_eq!(
            Network::try_new(scalar, mm, 0..=1023, &[wide, out]),
            Err(TopologyError::LayerWidth)
        );
        assert!(Network::try_new(scalar, mm, 0..=1023, &[relu, out]).is_ok());
    }

    #[test]
    fn slice_weights_should_read_zero_past_the_end() {
        let weights = SliceWeights::new(&[0x80]);
        assert_eq!(weights.weight(0), -128);
        assert_eq!(weights.weight(1), 0);
        assert_eq!(weights.weight(u16::MAX), 0);
    }
}
