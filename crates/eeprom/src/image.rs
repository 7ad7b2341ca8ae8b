//! The network image: one trained network with its header and CRC, the bytes of one A/B copy
//! ([eeprom §4](../../../docs/eeprom.md#4-network-image)).
//!
//! [`NetworkImage::new_checked`] checks everything once (length, magic, version, CRC, the
//! topology through [`emr_mlp::Network::try_new`]); after it no accessor panics.

use core::fmt;

use emr_mlp::{
    Activation, InputEncoding, Layer, Network, Output, OutputEncoding, PiecewiseLinear,
    SliceWeights, TopologyError, WeightWidth,
};
use emr_proto::crc::crc16;

use crate::{read_u16, write_u16};

/// The magic at the start of every network image.
pub const MAGIC: [u8; 4] = *b"EMRN";

/// The format version this crate reads and writes.
pub const FORMAT_VERSION: u8 = 2;

/// Bytes before the first layer descriptor.
pub const HEADER_BYTES: usize = 18;

/// Bytes of one layer descriptor.
pub const LAYER_BYTES: usize = 7;

/// Bytes of the trailing CRC.
pub const CRC_BYTES: usize = 2;

/// Bytes of one compiled piece: start, slope, intercept, `i32` each (§4.5).
pub const PIECE_BYTES: usize = 12;

/// The most compiled pieces an image carries.
pub const MAX_PIECES: usize = 32;

/// Where the parts of a checked image lie ([eeprom §4](../../../docs/eeprom.md#4-network-image)).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ImageLayout {
    /// The whole image's length, CRC included.
    pub len: usize,
    /// Offset of the weights.
    pub weights_start: usize,
    /// Offset of the compiled pieces (= the end of the weights).
    pub pieces_start: usize,
    /// Number of compiled pieces (0 when the image carries none).
    pub pieces: u8,
}

/// Byte positions of the header ([eeprom §4.1](../../../docs/eeprom.md#41-header)).
pub mod field {
    use core::ops::Range;
    /// `"EMRN"`.
    pub const MAGIC: Range<usize> = 0..4;
    /// [`super::FORMAT_VERSION`].
    pub const VERSION: usize = 4;
    /// The sensor model id ([`crate::sensor_model`]).
    pub const SENSOR_MODEL: usize = 5;
    /// The ADC kind ([`crate::adc_kind`]).
    pub const ADC_KIND: usize = 6;
    /// The net kind ([`super::NetKind`]).
    pub const NET_KIND: usize = 7;
    /// The whole image's length in bytes, CRC included (u16 LE).
    pub const LENGTH: Range<usize> = 8..10;
    /// The smallest code the network answers (u16 LE).
    pub const CODE_MIN: Range<usize> = 10..12;
    /// The largest code the network answers (u16 LE).
    pub const CODE_MAX: Range<usize> = 12..14;
    /// Scalar: the input shift; seed: the number of input bits.
    pub const INPUT_PARAMETER: usize = 14;
    /// Millimetres per output unit.
    pub const OUTPUT_UNIT_MM: usize = 15;
    /// The number of layers.
    pub const LAYER_COUNT: usize = 16;
    /// Number of compiled pieces after the weights (§4.5), 0 for none.
    pub const PIECES: usize = 17;
}

/// Byte positions inside one layer descriptor ([eeprom §4.2](../../../docs/eeprom.md#42-layer-descriptors)).
pub mod layer_field {
    /// Inputs per neuron.
    pub const INPUTS: usize = 0;
    /// Neurons.
    pub const OUTPUTS: usize = 1;
    /// [`emr_mlp::Activation::code`].
    pub const ACTIVATION: usize = 2;
    /// [`emr_mlp::Activation::parameter`].
    pub const ACTIVATION_PARAMETER: usize = 3;
    /// Bit 0: weights are `i16`; the other bits are reserved (0).
    pub const FLAGS: usize = 4;
    /// The bias shift.
    pub const BIAS_SHIFT: usize = 5;
    /// The output shift.
    pub const OUTPUT_SHIFT: usize = 6;
}

/// The kind of network, which fixes the encodings.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum NetKind {
    /// The seed design: code bits in, distance bits out, step neurons.
    Seed = 0,
    /// ADC code in, distance out, piecewise-linear neurons.
    Scalar = 1,
}

impl NetKind {
    /// The kind for its byte.
    #[must_use]
    pub const fn from_code(code: u8) -> Option<Self> {
        match code {
            0 => Some(Self::Seed),
            1 => Some(Self::Scalar),
            _ => None,
        }
    }
}

/// Why an image was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImageError {
    /// The buffer is shorter than the header or than the length field says.
    Truncated,
    /// The magic is not `"EMRN"` (an erased EEPROM reads `FF FF FF FF`).
    BadMagic,
    /// A format version this crate does not read.
    UnsupportedVersion(u8),
    /// The length field disagrees with the topology's size.
    LengthMismatch,
    /// The CRC does not match the bytes.
    BadChecksum,
    /// A net kind this version does not know, or one that contradicts the encodings.
    BadNetKind,
    /// A reserved byte or flag bit is not 0.
    Reserved,
    /// A valid image this reader cannot use (no compiled pieces, or another shape).
    Unsupported,
    /// The topology is invalid.
    Topology(TopologyError),
}

impl fmt::Display for ImageError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Truncated => f.write_str("network image truncated"),
            Self::BadMagic => f.write_str("not a network image (bad magic)"),
            Self::UnsupportedVersion(v) => write!(f, "unsupported network image version {v}"),
            Self::LengthMismatch => f.write_str("network image length disagrees with its layers"),
            Self::BadChecksum => f.write_str("network image CRC mismatch"),
            Self::BadNetKind => f.write_str("unknown or inconsistent net kind"),
            Self::Reserved => f.write_str("a reserved field of the network image is not 0"),
            Self::Unsupported => {
                f.write_str("network image without compiled pieces this reader can use")
            }
            Self::Topology(error) => write!(f, "bad topology: {error}"),
        }
    }
}

impl core::error::Error for ImageError {}

impl From<TopologyError> for ImageError {
    fn from(error: TopologyError) -> Self {
        Self::Topology(error)
    }
}

/// Why an image could not be written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EmitError {
    /// The output buffer is shorter than [`ImageHeader::buffer_len`].
    BufferTooSmall,
    /// The weights' length differs from the network's [`Network::weight_bytes`].
    WeightsLength,
    /// The image would not fit a bank copy ([`crate::layout::IMAGE_MAX_BYTES`]).
    TooLarge,
    /// The net kind contradicts the encodings (seed needs bits, scalar a scalar input).
    KindMismatch,
}

impl fmt::Display for EmitError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::BufferTooSmall => "output buffer too small for the network image",
            Self::WeightsLength => "weights length differs from the topology",
            Self::TooLarge => "network image larger than a bank copy",
            Self::KindMismatch => "net kind contradicts the input encoding",
        })
    }
}

impl core::error::Error for EmitError {}

/// The representation of an image header: everything but the weights.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ImageHeader {
    /// The sensor model id ([`crate::sensor_model`]).
    pub sensor_model: u8,
    /// The ADC kind ([`crate::adc_kind`]).
    pub adc_kind: u8,
    /// The net kind.
    pub net_kind: NetKind,
    /// The checked topology, encodings and code window.
    pub network: Network,
}

impl ImageHeader {
    /// The bytes of the whole image [`ImageHeader::emit`] writes with these weights (header,
    /// descriptors, weights, compiled pieces, CRC).
    #[must_use]
    pub fn buffer_len(&self, weights: &[u8]) -> usize {
        self.buffer_len_with(self.compiled(weights).as_ref().map_or(0, PiecewiseLinear::pieces))
    }

    fn buffer_len_with(&self, pieces: u8) -> usize {
        let layers = self.network.layers().len();
        HEADER_BYTES
            .saturating_add(layers.saturating_mul(LAYER_BYTES))
            .saturating_add(usize::from(self.network.weight_bytes()))
            .saturating_add(usize::from(pieces).saturating_mul(PIECE_BYTES))
            .saturating_add(CRC_BYTES)
    }

    /// The compiled pieces [`ImageHeader::emit`] appends: those of a scalar network that
    /// [`PiecewiseLinear::try_compile`] accepts (§4.5).
    #[must_use]
    pub fn compiled(&self, weights: &[u8]) -> Option<PiecewiseLinear<MAX_PIECES>> {
        if self.net_kind != NetKind::Scalar {
            return None;
        }
        PiecewiseLinear::try_compile(&self.network, &SliceWeights::new(weights))
    }

    /// Writes the image ([eeprom §4](../../../docs/eeprom.md#4-network-image)) into `out` and
    /// returns its length.
    ///
    /// # Errors
    /// [`EmitError`] if `weights` does not fit the topology, the image exceeds a bank copy, or
    /// `out` is too short.
    pub fn emit(&self, weights: &[u8], out: &mut [u8]) -> Result<usize, EmitError> {
        if weights.len() != usize::from(self.network.weight_bytes()) {
            return Err(EmitError::WeightsLength);
        }
        let compiled = self.compiled(weights);
        let pieces = compiled.as_ref().map_or(0, PiecewiseLinear::pieces);
        let len = self.buffer_len_with(pieces);
        if len > usize::from(crate::layout::IMAGE_MAX_BYTES) {
            return Err(EmitError::TooLarge);
        }
        let length = u16::try_from(len).map_err(|_| EmitError::TooLarge)?;
        let out = out.get_mut(..len).ok_or(EmitError::BufferTooSmall)?;
        let network = &self.network;
        let (input_parameter, input_ok) = match (network.input(), self.net_kind) {
            (InputEncoding::Scalar { shift }, NetKind::Scalar) => (shift, true),
            (InputEncoding::Bits { count }, NetKind::Seed) => (count, true),
            (InputEncoding::Scalar { shift }, NetKind::Seed) => (shift, false),
            (InputEncoding::Bits { count }, NetKind::Scalar) => (count, false),
        };
        if !input_ok {
            return Err(EmitError::KindMismatch);
        }
        let unit_mm = match network.output() {
            OutputEncoding::Scalar { unit_mm } | OutputEncoding::Bits { unit_mm } => unit_mm,
        };
        out[field::MAGIC].copy_from_slice(&MAGIC);
        out[field::VERSION] = FORMAT_VERSION;
        out[field::SENSOR_MODEL] = self.sensor_model;
        out[field::ADC_KIND] = self.adc_kind;
        out[field::NET_KIND] = self.net_kind as u8;
        write_u16(&mut out[field::LENGTH], length);
        write_u16(&mut out[field::CODE_MIN], *network.window().start());
        write_u16(&mut out[field::CODE_MAX], *network.window().end());
        out[field::INPUT_PARAMETER] = input_parameter;
        out[field::OUTPUT_UNIT_MM] = unit_mm;
        out[field::LAYER_COUNT] = u8::try_from(network.layers().len()).unwrap_or(0);
        out[field::PIECES] = pieces;
        let mut at = HEADER_BYTES;
        for layer in network.layers() {
            let descriptor = &mut out[at..at.saturating_add(LAYER_BYTES)];
            descriptor[layer_field::INPUTS] = layer.inputs();
            descriptor[layer_field::OUTPUTS] = layer.outputs();
            descriptor[layer_field::ACTIVATION] = layer.activation().code();
            descriptor[layer_field::ACTIVATION_PARAMETER] = layer.activation().parameter();
            descriptor[layer_field::FLAGS] = u8::from(layer.width() == WeightWidth::I16);
            descriptor[layer_field::BIAS_SHIFT] = layer.bias_shift();
            descriptor[layer_field::OUTPUT_SHIFT] = layer.output_shift();
            at = at.saturating_add(LAYER_BYTES);
        }
        let weights_end = at.saturating_add(weights.len());
        out[at..weights_end].copy_from_slice(weights);
        let mut end = weights_end;
        if let Some(compiled) = &compiled {
            for k in 0..usize::from(pieces) {
                let (start, slope, intercept) = compiled.piece(k).unwrap_or((0, 0, 0));
                for value in [start, slope, intercept] {
                    out[end..end.saturating_add(4)].copy_from_slice(&value.to_le_bytes());
                    end = end.saturating_add(4);
                }
            }
        }
        let crc = crc16(&out[..end]);
        write_u16(&mut out[end..len], crc);
        Ok(len)
    }
}

/// Decodes one layer descriptor (§4.2); the topology is checked by the caller.
fn decode_layer(d: &[u8]) -> Result<Layer, ImageError> {
    let byte = |at: usize| d.get(at).copied().unwrap_or(0);
    let parameter = byte(layer_field::ACTIVATION_PARAMETER);
    let activation = Activation::try_from_code(byte(layer_field::ACTIVATION), parameter)?;
    // Identity, ReLU and step take no parameter: their parameter byte is reserved (0), and a
    // reader that ignored it would re-emit the image differently.
    if activation.parameter() != parameter {
        return Err(ImageError::Reserved);
    }
    let width = match byte(layer_field::FLAGS) {
        0 => WeightWidth::I8,
        1 => WeightWidth::I16,
        _ => return Err(ImageError::Reserved),
    };
    Ok(Layer::new(
        byte(layer_field::INPUTS),
        byte(layer_field::OUTPUTS),
        activation,
        width,
        byte(layer_field::BIAS_SHIFT),
        byte(layer_field::OUTPUT_SHIFT),
    ))
}

/// The bytes [`CompiledImage::parse`] needs: the header and two layer descriptors.
pub const COMPILED_PREFIX_BYTES: usize = HEADER_BYTES + 2 * LAYER_BYTES;

/// What a module needs to convert with an image's compiled pieces (§4.5), parsed from the
/// image's first [`COMPILED_PREFIX_BYTES`] without building the network: the small-flash path
/// of the firmware. [`ImageHeader::parse_prefix`] is the full check.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CompiledImage {
    /// Sensor model id (§4.4).
    pub sensor_model: u8,
    /// ADC kind (§4.4).
    pub adc_kind: u8,
    /// Where the parts lie.
    pub layout: ImageLayout,
    /// The code window.
    pub code_min: u16,
    /// The code window's end.
    pub code_max: u16,
    /// Left shift of the code.
    pub input_shift: u8,
    /// Millimetres per output unit.
    pub unit_mm: u8,
    /// The output layer (its activation and shifts finish each conversion).
    pub output: Layer,
}

impl CompiledImage {
    /// Parses and checks the prefix of a compiled scalar image: magic, version, a scalar net
    /// of two layers — one input, a ReLU hidden layer without output shift, one output —
    /// with 1 … [`MAX_PIECES`] pieces, and a length that matches.
    ///
    /// # Errors
    /// [`ImageError`]; [`ImageError::Unsupported`] for a valid image without pieces or of
    /// another shape.
    pub fn parse(prefix: &[u8]) -> Result<Self, ImageError> {
        let head = prefix.get(..COMPILED_PREFIX_BYTES).ok_or(ImageError::Truncated)?;
        // The magic as one number: cheaper than comparing subslices on a small MCU.
        if u32::from_le_bytes([head[0], head[1], head[2], head[3]]) != u32::from_le_bytes(MAGIC) {
            return Err(ImageError::BadMagic);
        }
        if head[field::VERSION] != FORMAT_VERSION {
            return Err(ImageError::UnsupportedVersion(head[field::VERSION]));
        }
        let pieces = head[field::PIECES];
        if head[field::NET_KIND] != NetKind::Scalar as u8
            || head[field::LAYER_COUNT] != 2
            || pieces == 0
            || usize::from(pieces) > MAX_PIECES
        {
            return Err(ImageError::Unsupported);
        }
        let hidden = decode_layer(&head[HEADER_BYTES..])?;
        let output = decode_layer(&head[HEADER_BYTES + LAYER_BYTES..])?;
        if hidden.inputs() != 1
            || hidden.outputs() == 0
            || usize::from(hidden.outputs()) > emr_mlp::MAX_WIDTH
            || hidden.activation() != Activation::Relu
            || hidden.output_shift() != 0
            || output.inputs() != hidden.outputs()
            || output.outputs() != 1
            || output.activation() == Activation::Step
        {
            return Err(ImageError::Unsupported);
        }
        let weights =
            hidden.weight_bytes().zip(output.weight_bytes()).ok_or(ImageError::LengthMismatch)?;
        let weights_start = COMPILED_PREFIX_BYTES;
        // Each term is below 2^16 (the weights of at most 32 × 32 i16): no sum can overflow.
        let pieces_start = weights_start
            .saturating_add(usize::from(weights.0))
            .saturating_add(usize::from(weights.1));
        let len = usize::from(read_u16(&head[field::LENGTH]));
        let pieces_bytes = usize::from(pieces).saturating_mul(PIECE_BYTES);
        if pieces_start.saturating_add(pieces_bytes).saturating_add(CRC_BYTES) != len {
            return Err(ImageError::LengthMismatch);
        }
        Ok(Self {
            sensor_model: head[field::SENSOR_MODEL],
            adc_kind: head[field::ADC_KIND],
            layout: ImageLayout { len, weights_start, pieces_start, pieces },
            code_min: read_u16(&head[field::CODE_MIN]),
            code_max: read_u16(&head[field::CODE_MAX]),
            input_shift: head[field::INPUT_PARAMETER],
            unit_mm: head[field::OUTPUT_UNIT_MM],
            output,
        })
    }
}

fn decode_piece(bytes: &[u8]) -> (i32, i32, i32) {
    let word = |at: usize| {
        let mut four = [0_u8; 4];
        if let Some(src) = bytes.get(at..at.saturating_add(4)) {
            four.copy_from_slice(src);
        }
        i32::from_le_bytes(four)
    };
    (word(0), word(4), word(8))
}

/// Decodes the compiled pieces of an image from their bytes (§4.5), for a reader that streams
/// them in from the EEPROM.
#[must_use]
pub fn decode_pieces<const N: usize>(
    network: &Network,
    bytes: &[u8],
) -> Option<PiecewiseLinear<N>> {
    if bytes.len() % PIECE_BYTES != 0 {
        return None;
    }
    PiecewiseLinear::from_pieces(network, bytes.chunks_exact(PIECE_BYTES).map(decode_piece))
}

/// A checked view of a network image in a byte buffer (which may be longer than the image).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NetworkImage<T: AsRef<[u8]>> {
    buffer: T,
    header: ImageHeader,
    layout: ImageLayout,
}

impl<T: AsRef<[u8]>> NetworkImage<T> {
    /// Checks `buffer` ([eeprom §4](../../../docs/eeprom.md#4-network-image)).
    ///
    /// # Errors
    /// The first [`ImageError`] found, in this order: truncation, magic, version, length,
    /// CRC, then the fields.
    pub fn new_checked(buffer: T) -> Result<Self, ImageError> {
        let bytes = buffer.as_ref();
        let head = bytes.get(..HEADER_BYTES).ok_or(ImageError::Truncated)?;
        if head[field::MAGIC] != MAGIC {
            return Err(ImageError::BadMagic);
        }
        if head[field::VERSION] != FORMAT_VERSION {
            return Err(ImageError::UnsupportedVersion(head[field::VERSION]));
        }
        let len = usize::from(read_u16(&head[field::LENGTH]));
        let layer_count = usize::from(head[field::LAYER_COUNT]);
        let weights_start = layer_count
            .checked_mul(LAYER_BYTES)
            .and_then(|d| d.checked_add(HEADER_BYTES))
            .ok_or(ImageError::LengthMismatch)?;
        if len < weights_start.saturating_add(CRC_BYTES) {
            return Err(ImageError::LengthMismatch);
        }
        let image = bytes.get(..len).ok_or(ImageError::Truncated)?;
        let crc_at = len.saturating_sub(CRC_BYTES);
        if crc16(&image[..crc_at]) != read_u16(&image[crc_at..]) {
            return Err(ImageError::BadChecksum);
        }
        let (header, layout) = ImageHeader::parse_prefix(image)?;
        Ok(Self { buffer, header, layout })
    }

    /// The header fields and the checked network.
    #[must_use]
    pub const fn header(&self) -> &ImageHeader {
        &self.header
    }

    /// The network.
    #[must_use]
    pub const fn network(&self) -> &Network {
        &self.header.network
    }

    /// The image's length in bytes (CRC included).
    #[must_use]
    pub const fn len(&self) -> usize {
        self.layout.len
    }

    /// Where its parts lie.
    #[must_use]
    pub const fn layout(&self) -> &ImageLayout {
        &self.layout
    }

    /// The compiled pieces the image carries (§4.5), rebuilt for conversion, if it carries them
    /// and they fit `N`.
    #[must_use]
    pub fn compiled<const N: usize>(&self) -> Option<PiecewiseLinear<N>> {
        let bytes = self.buffer.as_ref();
        let start = self.layout.pieces_start;
        let end = start.saturating_add(usize::from(self.layout.pieces).saturating_mul(PIECE_BYTES));
        let pieces = bytes.get(start..end)?;
        PiecewiseLinear::from_pieces(
            &self.header.network,
            pieces.chunks_exact(PIECE_BYTES).map(decode_piece),
        )
    }

    /// Always false: a checked image has at least a header and a CRC.
    #[must_use]
    pub const fn is_empty(&self) -> bool {
        false
    }

    /// The image's bytes (the buffer may go on past them).
    #[must_use]
    pub fn as_bytes(&self) -> &[u8] {
        self.buffer.as_ref().get(..self.layout.len).unwrap_or(&[])
    }

    /// The weight bytes ([eeprom §4.3](../../../docs/eeprom.md#43-weights)).
    #[must_use]
    pub fn weight_bytes(&self) -> &[u8] {
        self.buffer.as_ref().get(self.layout.weights_start..self.layout.pieces_start).unwrap_or(&[])
    }

    /// The weights as a [`emr_mlp::WeightSource`].
    #[must_use]
    pub fn weights(&self) -> SliceWeights<'_> {
        SliceWeights::new(self.weight_bytes())
    }

    /// Converts one code with this image's network and weights.
    #[must_use]
    pub fn forward(&self, code: u16) -> Output {
        self.header.network.forward(&self.weights(), code)
    }

    /// The stored CRC (which [`NetworkImage::new_checked`] verified).
    #[must_use]
    pub fn crc(&self) -> u16 {
        let bytes = self.as_bytes();
        read_u16(bytes.get(self.layout.len.saturating_sub(CRC_BYTES)..).unwrap_or(&[]))
    }
}

impl ImageHeader {
    /// Parses the header and the layer descriptors from the first bytes of an image — at most
    /// [`HEADER_BYTES`] + 4 · [`LAYER_BYTES`] are needed — and checks everything but the CRC:
    /// magic, version, length against the topology, reserved bytes, net kind, descriptors and
    /// topology ([eeprom §4.1](../../../docs/eeprom.md#41-header)). Returns the header and
    /// where the image's parts lie.
    ///
    /// This lets a small-RAM reader check an image in pieces: parse the prefix here, then
    /// stream the rest through the CRC.
    ///
    /// # Errors
    /// [`ImageError`], never [`ImageError::BadChecksum`].
    pub fn parse_prefix(prefix: &[u8]) -> Result<(Self, ImageLayout), ImageError> {
        let head = prefix.get(..HEADER_BYTES).ok_or(ImageError::Truncated)?;
        if head[field::MAGIC] != MAGIC {
            return Err(ImageError::BadMagic);
        }
        if head[field::VERSION] != FORMAT_VERSION {
            return Err(ImageError::UnsupportedVersion(head[field::VERSION]));
        }
        let len = usize::from(read_u16(&head[field::LENGTH]));
        let layer_count = usize::from(head[field::LAYER_COUNT]);
        let weights_start = layer_count
            .checked_mul(LAYER_BYTES)
            .and_then(|d| d.checked_add(HEADER_BYTES))
            .ok_or(ImageError::LengthMismatch)?;
        if len < weights_start.saturating_add(CRC_BYTES) {
            return Err(ImageError::LengthMismatch);
        }
        let image = prefix.get(..weights_start).ok_or(ImageError::Truncated)?;
        let pieces = head[field::PIECES];
        if usize::from(pieces) > MAX_PIECES {
            return Err(ImageError::Reserved);
        }
        let net_kind = NetKind::from_code(head[field::NET_KIND]).ok_or(ImageError::BadNetKind)?;
        let parameter = head[field::INPUT_PARAMETER];
        let unit_mm = head[field::OUTPUT_UNIT_MM];
        let (input, output) = match net_kind {
            NetKind::Scalar => {
                (InputEncoding::Scalar { shift: parameter }, OutputEncoding::Scalar { unit_mm })
            }
            NetKind::Seed => {
                (InputEncoding::Bits { count: parameter }, OutputEncoding::Bits { unit_mm })
            }
        };
        let mut layers =
            [Layer::new(1, 1, Activation::Identity, WeightWidth::I8, 0, 0); emr_mlp::MAX_LAYERS];
        if layer_count > emr_mlp::MAX_LAYERS {
            return Err(ImageError::Topology(TopologyError::LayerCount));
        }
        for (index, slot) in layers.iter_mut().take(layer_count).enumerate() {
            let at = index.saturating_mul(LAYER_BYTES).saturating_add(HEADER_BYTES);
            let d = &image[at..at.saturating_add(LAYER_BYTES)];
            *slot = decode_layer(d)?;
        }
        let window = read_u16(&head[field::CODE_MIN])..=read_u16(&head[field::CODE_MAX]);
        let network = Network::try_new(input, output, window, &layers[..layer_count])?;
        let pieces_start = weights_start.saturating_add(usize::from(network.weight_bytes()));
        let pieces_bytes = usize::from(pieces).saturating_mul(PIECE_BYTES);
        if pieces_start.saturating_add(pieces_bytes).saturating_add(CRC_BYTES) != len {
            return Err(ImageError::LengthMismatch);
        }
        if pieces > 0 && net_kind != NetKind::Scalar {
            return Err(ImageError::Reserved);
        }
        let header = ImageHeader {
            sensor_model: head[field::SENSOR_MODEL],
            adc_kind: head[field::ADC_KIND],
            net_kind,
            network,
        };
        Ok((header, ImageLayout { len, weights_start, pieces_start, pieces }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scalar_header() -> ImageHeader {
        let layers = [
            Layer::new(1, 2, Activation::Relu, WeightWidth::I8, 4, 3),
            Layer::new(2, 1, Activation::Identity, WeightWidth::I8, 0, 2),
        ];
        let network = Network::try_new(
            InputEncoding::Scalar { shift: 5 },
            OutputEncoding::Scalar { unit_mm: 1 },
            90..=517,
            &layers,
        )
        .unwrap();
        ImageHeader {
            sensor_model: crate::sensor_model::GP2Y0A02YK0F,
            adc_kind: crate::adc_kind::AVR_10BIT_5V,
            net_kind: NetKind::Scalar,
            network,
        }
    }

    const WEIGHTS: [u8; 10] = [0x01, 0x00, 0x02, 0xFF, 0xFF, 0xFE, 0x10, 0x00, 0x03, 0x04];

    /// The image of [`scalar_header`] with [`WEIGHTS`], without its CRC.
    const IMAGE: [u8; 42] = [
        b'E',
        b'M',
        b'R',
        b'N',
        FORMAT_VERSION,
        4,
        0,
        1,
        44,
        0,
        90,
        0,
        0x05,
        0x02,
        5,
        1,
        2,
        0, //
        1,
        2,
        1,
        0,
        0,
        4,
        3, //
        2,
        1,
        0,
        0,
        0,
        0,
        2, //
        0x01,
        0x00,
        0x02,
        0xFF,
        0xFF,
        0xFE,
        0x10,
        0x00,
        0x03,
        0x04,
    ];

    #[test]
    fn image_should_construct() {
        let header = scalar_header();
        assert_eq!(header.buffer_len(&WEIGHTS), 44);
        let mut out = [0_u8; 64];
        assert_eq!(header.emit(&WEIGHTS, &mut out), Ok(44));
        assert_eq!(&out[..42], &IMAGE);
        assert_eq!(&out[42..44], &crc16(&IMAGE).to_le_bytes());
    }

    #[test]
    fn image_should_deconstruct() {
        let mut bytes = [0xAA_u8; 64];
        bytes[..42].copy_from_slice(&IMAGE);
        bytes[42..44].copy_from_slice(&crc16(&IMAGE).to_le_bytes());
        let image = NetworkImage::new_checked(&bytes[..]).unwrap();
        assert_eq!(image.header(), &scalar_header());
        assert_eq!(image.weight_bytes(), &WEIGHTS);
        assert_eq!(image.len(), 44);
        assert_eq!(image.forward(10), Output::OutOfRange);
    }

    #[test]
    fn compilable_image_should_carry_its_pieces() {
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
        let header =
            ImageHeader { sensor_model: 3, adc_kind: 0, net_kind: NetKind::Scalar, network };
        let weights = [156_u8, 255, 1, 212, 254, 2, 0, 0, 1, 2];
        let compiled = header.compiled(&weights).unwrap();
        let mut out = [0_u8; 128];
        let len = header.emit(&weights, &mut out).unwrap();
        assert_eq!(len, header.buffer_len(&weights));
        assert_eq!(out[field::PIECES], compiled.pieces());
        let image = NetworkImage::new_checked(&out[..len]).unwrap();
        assert_eq!(image.layout().pieces, compiled.pieces());
        let rebuilt = image.compiled::<MAX_PIECES>().unwrap();
        assert_eq!(rebuilt, compiled);
        for code in 0..=1023 {
            assert_eq!(rebuilt.forward(code), image.forward(code));
        }
        // The prefix alone (header and descriptors) yields the same layout.
        let (_, layout) =
            ImageHeader::parse_prefix(&out[..HEADER_BYTES + 2 * LAYER_BYTES]).unwrap();
        assert_eq!(&layout, image.layout());
    }

    #[test]
    fn image_should_refuse_a_flipped_bit() {
        let header = scalar_header();
        let weights = [0_u8; 10];
        let mut out = [0_u8; 44];
        header.emit(&weights, &mut out).unwrap();
        out[30] ^= 0x10;
        assert_eq!(NetworkImage::new_checked(&out[..]), Err(ImageError::BadChecksum));
    }

    #[test]
    fn image_should_refuse_a_parameter_for_an_activation_without_one() {
        // The output layer is identity (code 0), whose parameter byte (image byte 28) is
        // reserved.
        let mut bytes = [0_u8; 44];
        bytes[..42].copy_from_slice(&IMAGE);
        bytes[28] = 45;
        let crc = crc16(&bytes[..42]);
        bytes[42..44].copy_from_slice(&crc.to_le_bytes());
        assert_eq!(NetworkImage::new_checked(&bytes[..]), Err(ImageError::Reserved));
        assert_eq!(ImageHeader::parse_prefix(&bytes[..]), Err(ImageError::Reserved));
        // The same for ReLU (the hidden layer, byte 21) and for the compiled-image prefix.
        bytes[28] = 0;
        bytes[21] = 1;
        let crc = crc16(&bytes[..42]);
        bytes[42..44].copy_from_slice(&crc.to_le_bytes());
        assert_eq!(NetworkImage::new_checked(&bytes[..]), Err(ImageError::Reserved));
        let mut compiled = bytes;
        compiled[field::PIECES] = 1;
        assert_eq!(CompiledImage::parse(&compiled[..]), Err(ImageError::Reserved));
        // A parameter the activation takes is kept.
        let mut clamped = [0_u8; 44];
        clamped[..42].copy_from_slice(&IMAGE);
        clamped[27] = 2;
        clamped[28] = 9;
        let crc = crc16(&clamped[..42]);
        clamped[42..44].copy_from_slice(&crc.to_le_bytes());
        let image = NetworkImage::new_checked(&clamped[..]).unwrap();
        assert_eq!(image.network().layers()[1].activation(), Activation::ClampedRelu { bits: 9 });
        let mut out = [0_u8; 64];
        let len = image.header().emit(image.weight_bytes(), &mut out).unwrap();
        assert_eq!(&out[..len], image.as_bytes());
    }

    #[test]
    fn image_should_refuse_erased_memory() {
        assert_eq!(NetworkImage::new_checked(&[0xFF_u8; 64][..]), Err(ImageError::BadMagic));
        assert_eq!(NetworkImage::new_checked(&[0_u8; 3][..]), Err(ImageError::Truncated));
    }
}
