//! The forward pass equals an independent `i128` oracle bit for bit, for random topologies,
//! weights and codes, and never panics.

// Reason: in the test helpers too, a failed unwrap is a failed test, with its location.
#![allow(clippy::unwrap_used)]

use emr_mlp::{
    Activation, InputEncoding, Layer, Network, Output, OutputEncoding, SliceWeights, WeightWidth,
};
use proptest::prelude::*;

/// The oracle: the contract of `Network::forward` written out with `i128` and no shared code.
fn oracle(
    input: InputEncoding,
    output: OutputEncoding,
    window: (u16, u16),
    layers: &[Layer],
    bytes: &[u8],
    code: u16,
) -> Output {
    if code < window.0 || code > window.1 {
        return Output::OutOfRange;
    }
    let byte = |i: usize| -> i128 { i128::from(bytes.get(i).map_or(0, |&b| b as i8)) };
    let word = |i: usize| -> i128 {
        let low = bytes.get(i).copied().unwrap_or(0);
        let high = bytes.get(i + 1).copied().unwrap_or(0);
        i128::from(i16::from_le_bytes([low, high]))
    };
    let mut values: Vec<i128> = match input {
        InputEncoding::Scalar { shift } => vec![(i128::from(code) << shift).min(32767)],
        InputEncoding::Bits { count } => (0..count).map(|i| i128::from((code >> i) & 1)).collect(),
    };
    let mut at = 0_usize;
    for layer in layers {
        let mut next = Vec::new();
        for _ in 0..layer.outputs() {
            let mut acc = word(at) << layer.bias_shift();
            at += 2;
            for &x in &values {
                let w = match layer.width() {
                    WeightWidth::I8 => byte(at),
                    WeightWidth::I16 => word(at),
                };
                at += if layer.width() == WeightWidth::I8 { 1 } else { 2 };
                acc = (acc + x * w).clamp(i128::from(i32::MIN), i128::from(i32::MAX));
            }
            let s = layer.output_shift();
            let rounded =
                if s == 0 { acc } else { ((acc + (1 << (s - 1))).min(i128::from(i32::MAX))) >> s };
            let y = rounded.clamp(-32768, 32767);
            let activated = match layer.activation() {
                Activation::Identity => y,
                Activation::Relu => y.max(0),
                Activation::ClampedRelu { bits } => y.clamp(0, (1 << bits) - 1),
                Activation::HardTanh { bits } => y.clamp(-(1 << bits), (1 << bits) - 1),
                Activation::Step => i128::from(y >= 0),
            };
            next.push(activated);
        }
        values = next;
    }
    match output {
        OutputEncoding::Scalar { unit_mm } => {
            let mm = (values[0].max(0) * i128::from(unit_mm)).min(65535);
            Output::InRange { distance_mm: u16::try_from(mm).unwrap() }
        }
        OutputEncoding::Bits { unit_mm } => {
            let packed: i128 =
                values.iter().enumerate().map(|(k, &v)| if v != 0 { 1 << k } else { 0 }).sum();
            if packed == 0 {
                Output::OutOfRange
            } else {
                Output::InRange {
                    distance_mm: u16::try_from((packed * i128::from(unit_mm)).min(65535)).unwrap(),
                }
            }
        }
    }
}

fn activation() -> impl Strategy<Value = Activation> {
    prop_oneof![
        Just(Activation::Identity),
        Just(Activation::Relu),
        (1_u8..=15).prop_map(|bits| Activation::ClampedRelu { bits }),
        (1_u8..=14).prop_map(|bits| Activation::HardTanh { bits }),
        Just(Activation::Step),
    ]
}

/// A random valid network: encodings, window, 1–3 layers, and weight bytes (sometimes short).
fn network()
-> impl Strategy<Value = (InputEncoding, OutputEncoding, (u16, u16), Vec<Layer>, Vec<u8>)> {
    let scalar = any::<bool>();
    (
        scalar,
        0_u16..1024,
        0_u16..1024,
        prop::collection::vec((1_u8..6, activation(), any::<bool>(), 0_u8..=15, 0_u8..=30), 1..=3),
        1_u8..=10,
    )
        .prop_flat_map(|(scalar, a, b, specs, unit)| {
            let (low, high) = (a.min(b), a.max(b));
            let input = if scalar {
                InputEncoding::Scalar { shift: 5 }
            } else {
                InputEncoding::Bits { count: 10 }
            };
            let mut layers = Vec::new();
            let mut previous = input.width();
            let count = specs.len();
            for (index, (outputs, activation, wide, bias_shift, output_shift)) in
                specs.into_iter().enumerate()
            {
                let last = index + 1 == count;
                let (outputs, activation) = match (last, scalar) {
                    (true, true) => (
                        1,
                        if activation == Activation::Step {
                            Activation::Identity
                        } else {
                            activation
                        },
                    ),
                    (true, false) => (outputs, Activation::Step),
                    (false, _) => (outputs, activation),
                };
                let width = if wide { WeightWidth::I16 } else { WeightWidth::I8 };
                layers.push(Layer::new(
                    previous,
                    outputs,
                    activation,
                    width,
                    bias_shift,
                    output_shift,
                ));
                previous = outputs;
            }
            let output = if scalar {
                OutputEncoding::Scalar { unit_mm: unit }
            } else {
                OutputEncoding::Bits { unit_mm: unit }
            };
            let bytes: usize = layers.iter().map(|l| usize::from(l.weight_bytes().unwrap())).sum();
            (
                Just(input),
                Just(output),
                Just((low, high)),
                Just(layers),
                prop::collection::vec(any::<u8>(), bytes.saturating_sub(3)..=bytes),
            )
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    #[test]
    fn forward_must_equal_the_i128_oracle((input, output, window, layers, bytes) in network(), code in 0_u16..1100) {
        let network = Network::try_new(input, output, window.0..=window.1, &layers).unwrap();
        let weights = SliceWeights::new(&bytes);
        prop_assert_eq!(network.forward(&weights, code), oracle(input, output, window, &layers, &bytes, code));
    }

    #[test]
    fn forward_must_not_read_past_the_weights((input, output, window, layers, bytes) in network(), code in 0_u16..1024) {
        struct Counting<'a> { bytes: &'a [u8], largest: std::cell::Cell<u16> }
        impl emr_mlp::WeightSource for Counting<'_> {
            fn weight(&self, index: u16) -> i8 {
                self.largest.set(self.largest.get().max(index));
                self.bytes.get(usize::from(index)).map_or(0, |&b| b as i8)
            }
        }
        let network = Network::try_new(input, output, window.0..=window.1, &layers).unwrap();
        let source = Counting { bytes: &bytes, largest: std::cell::Cell::new(0) };
        let _ = network.evaluate(&source, code);
        prop_assert!(source.largest.get() < network.weight_bytes());
    }
}

/// A random `1 → H → 1` scalar network with a ReLU hidden layer (what the trainer builds, and
/// more): random shifts and widths, weights anywhere in their range.
fn scalar_relu_network() -> impl Strategy<Value = (Network, Vec<u8>)> {
    (
        1_u8..=12,
        any::<bool>(),
        any::<bool>(),
        0_u8..=3,
        0_u8..=15,
        0_u8..=20,
        0_u8..=5,
        0_u16..1024,
        0_u16..1024,
    )
        .prop_flat_map(
            |(hidden, wide_in, wide_out, bias_in, bias_out, out_shift, in_shift, a, b)| {
                let in_shift = in_shift.min(5);
                let layers = vec![
                    Layer::new(
                        1,
                        hidden,
                        Activation::Relu,
                        if wide_in { WeightWidth::I16 } else { WeightWidth::I8 },
                        bias_in,
                        0,
                    ),
                    Layer::new(
                        hidden,
                        1,
                        Activation::Identity,
                        if wide_out { WeightWidth::I16 } else { WeightWidth::I8 },
                        bias_out,
                        out_shift,
                    ),
                ];
                let network = Network::try_new(
                    InputEncoding::Scalar { shift: in_shift },
                    OutputEncoding::Scalar { unit_mm: 1 },
                    a.min(b)..=a.max(b),
                    &layers,
                )
                .unwrap();
                let bytes = usize::from(network.weight_bytes());
                (Just(network), prop::collection::vec(any::<u8>(), bytes..=bytes))
            },
        )
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 500, ..ProptestConfig::default() })]

    #[test]
    fn piecewise_must_equal_the_network_on_every_code((network, bytes) in scalar_relu_network()) {
        let weights = SliceWeights::new(&bytes);
        if let Some(pieces) = emr_mlp::PiecewiseLinear::<33>::try_compile(&network, &weights) {
            for code in 0..1030_u16 {
                prop_assert_eq!(pieces.forward(code), network.forward(&weights, code), "code {}", code);
            }
        }
    }
}

#[test]
fn piecewise_should_compile_small_weights() {
    // Small weights cannot saturate: compilation must succeed, and agree.
    let layers = [
        Layer::new(1, 3, Activation::Relu, WeightWidth::I8, 0, 0),
        Layer::new(3, 1, Activation::Identity, WeightWidth::I16, 2, 4),
    ];
    let network = Network::try_new(
        InputEncoding::Scalar { shift: 2 },
        OutputEncoding::Scalar { unit_mm: 1 },
        80..=500,
        &layers,
    )
    .unwrap();
    let bytes = [
        0x00, 0xFF, 1, // bias −256, w 1
        0x00, 0xFA, 1, // bias −1536, w 1
        0x20, 0x00, 0xFF, // bias 32, w −1
        0x10, 0x00, 0x20, 0x00, 0xF0, 0xFF, 0x05, 0x00, // out bias 16, v 32, −16, 5
    ];
    let weights = SliceWeights::new(&bytes);
    let pieces = emr_mlp::PiecewiseLinear::<4>::try_compile(&network, &weights).unwrap();
    assert_eq!(pieces.pieces(), 2, "the first and third corners lie outside the window");
    for code in 0..1024 {
        assert_eq!(pieces.forward(code), network.forward(&weights, code), "code {code}");
    }
    assert!(emr_mlp::PiecewiseLinear::<1>::try_compile(&network, &weights).is_none());
}
