//! The JSON report of a training run (`emr train --report`).

use serde::Serialize;

use crate::trainer::{CodeResult, TrainOutcome};

/// The report: what was trained, how well, and the result per code.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// The sensor model, or `custom` for a calibration file without a model.
    pub model: String,
    /// The ADC kind.
    pub adc: String,
    /// `seed` or `scalar`.
    pub net: String,
    /// The layer widths, input to output.
    pub topology: Vec<u8>,
    /// The rated range, cm.
    pub rated_range_cm: (f64, f64),
    /// The code window of the image.
    pub code_window: (u16, u16),
    /// Codes whose ideal distance is in the rated range.
    pub codes_in_range: usize,
    /// In-range codes answered with the ideal distance rounded to whole cm.
    pub exact_codes: usize,
    /// In-range codes answered "out of range".
    pub missed_codes: usize,
    /// Out-of-range codes answered with a distance.
    pub false_distance_codes: usize,
    /// Largest |error| over the in-range codes, cm (after quantisation).
    pub max_abs_cm: f64,
    /// RMS error over the in-range codes, cm (after quantisation).
    pub rms_cm: f64,
    /// Bytes of weights and biases.
    pub weights_bytes: usize,
    /// Bytes of the whole image.
    pub image_bytes: usize,
    /// Wall-clock training time, s.
    pub train_seconds: f64,
    /// The initialisation seed.
    pub seed: u64,
    /// One entry per code.
    pub per_code: Vec<CodeResult>,
}

impl Report {
    /// The report of `outcome`.
    #[must_use]
    pub fn new(outcome: &TrainOutcome, model: &str, rated_range_cm: (f64, f64), seed: u64) -> Self {
        let network = &outcome.network.header.network;
        let mut topology = vec![network.layers().first().map_or(0, emr_mlp::Layer::inputs)];
        topology.extend(network.layers().iter().map(emr_mlp::Layer::outputs));
        let adc = crate::adc::AdcKind::from_id(outcome.network.header.adc_kind)
            .map_or("unknown", |a| a.name());
        let net = match outcome.network.kind() {
            emr_eeprom::NetKind::Seed => "seed",
            emr_eeprom::NetKind::Scalar => "scalar",
        };
        let evaluation = &outcome.evaluation;
        Self {
            model: model.to_owned(),
            adc: adc.to_owned(),
            net: net.to_owned(),
            topology,
            rated_range_cm,
            code_window: (*network.window().start(), *network.window().end()),
            codes_in_range: evaluation.codes_in_range,
            exact_codes: evaluation.exact_codes,
            missed_codes: evaluation.missed_codes,
            false_distance_codes: evaluation.false_distance_codes,
            max_abs_cm: evaluation.max_abs_cm,
            rms_cm: evaluation.rms_cm,
            weights_bytes: outcome.network.weights.len(),
            image_bytes: outcome.network.header.buffer_len(&outcome.network.weights),
            train_seconds: outcome.train_seconds,
            seed,
            per_code: evaluation.per_code.clone(),
        }
    }
}
