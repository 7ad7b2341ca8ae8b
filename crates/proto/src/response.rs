//! Responses and events, module to host ([protocol §4](../../../docs/protocol.md#4-responses)).
//!
//! Which payload a successful response carries follows from its opcode alone, so a response can
//! be decoded without knowing the request.

use crate::request::{GridKind, RampProfile, SENSOR_COUNT, ScanConfig, ScanMode, opcode};
use crate::wire::{BufferTooSmall, Reader, Writer, head_mut, put_i32, put_u16, put_u32, wire_enum};
use crate::{ErrorCode, ErrorReply, ScanEnd};

wire_enum! {
    /// The microcontroller a firmware was built for
    /// ([protocol §4.3](../../../docs/protocol.md#43-status-s)); the name is avr-gcc's and
    /// simavr's (`host` for the simulation).
    open Mcu {
        /// ATmega328P (Arduino Uno/Nano class), the default build.
        Atmega328p = 1 => "atmega328p",
        /// ATmega16, a pin-compatible successor of the seed's ATmega8535.
        Atmega16 = 2 => "atmega16",
        /// ATmega32, likewise with 32 KiB flash.
        Atmega32 = 3 => "atmega32",
        /// ATmega1284P, likewise with 128 KiB flash and 16 KiB SRAM.
        Atmega1284p = 4 => "atmega1284p",
        /// The module's logic compiled for the host, running against the simulated board.
        HostSimulation = 0x80 => "host",
    }
}

wire_enum! {
    /// What the module is doing.
    open ModuleState {
        /// Start-up (seed §6.6.2) has not finished.
        Starting = 0 => "starting",
        /// Waiting for a command.
        Ready = 1 => "ready",
        /// A scan runs.
        Scanning = 2 => "scanning",
        /// A motor moves on its own (a `t` or `g` move).
        Moving = 3 => "moving",
        /// A fault stopped a part of the module; see `f`.
        Fault = 4 => "fault",
    }
}

/// Defines a transparent bit-set newtype over `u8` with named flags.
macro_rules! flags {
    ($(#[$meta:meta])* $name:ident { $($(#[$fmeta:meta])* $flag:ident = $bit:expr,)* }) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
        pub struct $name(pub u8);

        impl $name {
            $($(#[$fmeta])* pub const $flag: Self = Self(1 << $bit);)*

            /// Whether every flag of `other` is set.
            #[must_use]
            pub const fn contains(self, other: Self) -> bool {
                self.0 & other.0 == other.0
            }

            /// The flags of both.
            #[must_use]
            pub const fn union(self, other: Self) -> Self {
                Self(self.0 | other.0)
            }

            /// `self` with the flags of `other` set or cleared.
            #[must_use]
            pub const fn with(self, other: Self, on: bool) -> Self {
                if on { Self(self.0 | other.0) } else { Self(self.0 & !other.0) }
            }
        }

        impl core::ops::BitOr for $name {
            type Output = Self;

            fn bitor(self, other: Self) -> Self {
                self.union(other)
            }
        }
    };
}

flags! {
    /// Why the MCU last started (the AVR's MCUSR bits).
    ResetCause {
        /// Power-on reset.
        POWER_ON = 0,
        /// The external reset pin.
        EXTERNAL = 1,
        /// Brown-out.
        BROWN_OUT = 2,
        /// The watchdog expired (a hang, or a `z` request).
        WATCHDOG = 3,
    }
}

flags! {
    /// Module-wide conditions in [`Status`].
    StatusFlags {
        /// The EEPROM answered at start-up.
        EEPROM_PRESENT = 0,
        /// EEPROM writes are unlocked.
        EEPROM_UNLOCKED = 1,
        /// The start-up variables were loaded from the EEPROM (else defaults are in use).
        OPTIONS_LOADED = 2,
        /// A fault is latched; `f` says which.
        FAULT_LATCHED = 3,
        /// A finished scan's ranges and map are available.
        SCAN_AVAILABLE = 4,
        /// The EEPROM's write-protect is on (writes fail).
        EEPROM_WRITE_PROTECTED = 5,
    }
}

wire_enum! {
    /// The state of one input's network-image slot (a nibble of the status,
    /// [protocol §4.3](../../../docs/protocol.md#43-status-s)).
    open SlotState {
        /// No image assigned.
        Empty = 0 => "empty",
        /// Copy A is valid and in use.
        ValidA = 1 => "copy A valid",
        /// Copy B is valid and in use.
        ValidB = 2 => "copy B valid",
        /// The image failed its CRC.
        BadCrc = 3 => "CRC error",
        /// The image is for another sensor model or ADC than the slot.
        WrongModel = 4 => "wrong model",
        /// The image's format or topology is not supported.
        Unsupported = 5 => "unsupported",
        /// The EEPROM could not be read.
        Unreadable = 6 => "unreadable",
    }
}

impl SlotState {
    /// The 4-bit wire value.
    #[must_use]
    pub const fn to_nibble(self) -> u8 {
        self.to_byte() & 0x0F
    }

    /// The state for a 4-bit wire value.
    #[must_use]
    pub const fn from_nibble(nibble: u8) -> Self {
        Self::from_byte(nibble & 0x0F)
    }

    /// Whether a valid image is in use.
    #[must_use]
    pub const fn is_valid(self) -> bool {
        matches!(self, Self::ValidA | Self::ValidB)
    }
}

/// The slot states of the 32 inputs, packed one nibble each as on the wire (input 1 in the low
/// nibble of byte 0): 16 bytes instead of 32 enums.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct SlotStates(pub [u8; SENSOR_COUNT as usize / 2]);

impl SlotStates {
    /// Every slot empty.
    pub const EMPTY: Self = Self([0; SENSOR_COUNT as usize / 2]);

    /// The state of the input at zero-based `index` ([`SlotState::Empty`] past the end).
    #[must_use]
    pub fn get(&self, index: usize) -> SlotState {
        let byte = self.0.get(index / 2).copied().unwrap_or(0);
        SlotState::from_nibble(if index % 2 == 0 { byte } else { byte >> 4 })
    }

    /// Sets the state of the input at zero-based `index` (ignored past the end).
    pub fn set(&mut self, index: usize, state: SlotState) {
        if let Some(byte) = self.0.get_mut(index / 2) {
            let nibble = state.to_nibble();
            *byte =
                if index % 2 == 0 { (*byte & 0xF0) | nibble } else { (*byte & 0x0F) | nibble << 4 };
        }
    }

    /// The states of inputs 1 … 32 in order.
    pub fn iter(&self) -> impl Iterator<Item = SlotState> + '_ {
        (0..usize::from(SENSOR_COUNT)).map(|index| self.get(index))
    }
}

/// The `s` response and the payload of the readiness event ([protocol §4.3](../../../docs/protocol.md#43-status-s)).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Status {
    /// [`crate::PROTOCOL_VERSION`] of the module.
    pub protocol_version: u8,
    /// Firmware version: major, minor, patch.
    pub firmware_version: [u8; 3],
    /// The MCU the firmware runs on.
    pub mcu: Mcu,
    /// What the module does.
    pub state: ModuleState,
    /// Why it last started.
    pub reset_cause: ResetCause,
    /// Module-wide conditions.
    pub flags: StatusFlags,
    /// Milliseconds since start-up (wraps after 49 days).
    pub uptime_ms: u32,
    /// The last error code the module sent (0 for none).
    pub last_error: u8,
    /// The network-image slot of each input.
    pub slots: SlotStates,
    /// The last finished scan: samples taken (0: none yet).
    pub scan_points: u16,
    /// The last finished scan: milliseconds from the head reaching its first angle to the last
    /// sample (the acquisition, without turning to the start and back).
    pub scan_ms: u32,
    /// How the last scan ended: complete, or what ended it without data.
    pub scan_end: ScanEnd,
    /// The sample the last scan was taking when it ended without data (its point count when
    /// the map could not be stored; 0 after a complete scan).
    pub scan_end_sample: u16,
}

impl Status {
    /// Wire length.
    pub const LEN: usize = 13 + SENSOR_COUNT as usize / 2 + 9;

    fn parse(reader: &mut Reader<'_>) -> Result<Self, ErrorReply> {
        use status_field as f;
        let bytes = reader.take::<{ Self::LEN }>()?;
        let word = |at: usize| u16::from_le_bytes([bytes[at], bytes[at + 1]]);
        let long = |at: usize| {
            u32::from_le_bytes([bytes[at], bytes[at + 1], bytes[at + 2], bytes[at + 3]])
        };
        let mut slots = [0u8; SENSOR_COUNT as usize / 2];
        slots.copy_from_slice(&bytes[f::SLOTS]);
        Ok(Self {
            protocol_version: bytes[f::PROTOCOL_VERSION],
            firmware_version: [bytes[1], bytes[2], bytes[3]],
            mcu: Mcu::from_byte(bytes[f::MCU]),
            state: ModuleState::from_byte(bytes[f::STATE]),
            reset_cause: ResetCause(bytes[f::RESET_CAUSE]),
            flags: StatusFlags(bytes[f::FLAGS]),
            uptime_ms: long(f::UPTIME_MS.start),
            last_error: bytes[f::LAST_ERROR],
            slots: SlotStates(slots),
            scan_points: word(f::SCAN_POINTS.start),
            scan_ms: long(f::SCAN_MS.start),
            scan_end: ScanEnd::from_byte(bytes[f::SCAN_END]),
            scan_end_sample: word(f::SCAN_END_SAMPLE.start),
        })
    }

    /// Writes the payload ([protocol §4.3](../../../docs/protocol.md#43-status-s)) at the
    /// positions of [`status_field`]; returns its length, [`Status::LEN`].
    ///
    /// # Errors
    /// [`BufferTooSmall`] when `buffer` is shorter.
    pub fn emit(&self, buffer: &mut [u8]) -> Result<usize, BufferTooSmall> {
        use status_field as f;
        let out = head_mut::<{ Self::LEN }>(buffer)?;
        out[f::PROTOCOL_VERSION] = self.protocol_version;
        out[f::FIRMWARE_VERSION].copy_from_slice(&self.firmware_version);
        out[f::MCU] = self.mcu.to_byte();
        out[f::STATE] = self.state.to_byte();
        out[f::RESET_CAUSE] = self.reset_cause.0;
        out[f::FLAGS] = self.flags.0;
        put_u32(out, f::UPTIME_MS.start, self.uptime_ms);
        out[f::LAST_ERROR] = self.last_error;
        out[f::SLOTS].copy_from_slice(&self.slots.0);
        put_u16(out, f::SCAN_POINTS.start, self.scan_points);
        put_u32(out, f::SCAN_MS.start, self.scan_ms);
        out[f::SCAN_END] = self.scan_end.to_byte();
        put_u16(out, f::SCAN_END_SAMPLE.start, self.scan_end_sample);
        Ok(Self::LEN)
    }
}

/// Byte positions of the status payload ([protocol §4.3](../../../docs/protocol.md#43-status-s)):
/// the one layout the status's parse, [`Status::emit`] and the module's in-place writer share.
pub mod status_field {
    use core::ops::Range;
    /// [`crate::PROTOCOL_VERSION`].
    pub const PROTOCOL_VERSION: usize = 0;
    /// Major, minor, patch.
    pub const FIRMWARE_VERSION: Range<usize> = 1..4;
    /// [`super::Mcu`].
    pub const MCU: usize = 4;
    /// [`super::ModuleState`].
    pub const STATE: usize = 5;
    /// [`super::ResetCause`].
    pub const RESET_CAUSE: usize = 6;
    /// [`super::StatusFlags`].
    pub const FLAGS: usize = 7;
    /// `uptime_ms: u32`.
    pub const UPTIME_MS: Range<usize> = 8..12;
    /// The last error code sent.
    pub const LAST_ERROR: usize = 12;
    /// [`super::SlotStates`], a nibble per input.
    pub const SLOTS: Range<usize> = 13..29;
    /// `scan_points: u16`.
    pub const SCAN_POINTS: Range<usize> = 29..31;
    /// `scan_ms: u32`.
    pub const SCAN_MS: Range<usize> = 31..35;
    /// [`crate::ScanEnd`].
    pub const SCAN_END: usize = 35;
    /// `scan_end_sample: u16`.
    pub const SCAN_END_SAMPLE: Range<usize> = 36..38;
    /// The length.
    pub const LEN: usize = 38;
}

const _: () = assert!(status_field::LEN == Status::LEN);

flags! {
    /// Latched fault conditions in [`FaultReport`].
    FaultFlags {
        /// Stepper 1 reported over-temperature or overload and was switched off.
        MOTOR_1 = 0,
        /// Stepper 2 likewise.
        MOTOR_2 = 1,
        /// A sensor's output is stuck or its cable broken; see `faulty_sensors`.
        SENSOR = 2,
        /// The I²C bus timed out or was held.
        I2C_BUS = 3,
        /// The EEPROM did not answer or refused a write.
        EEPROM = 4,
        /// A scan was aborted by a fault.
        SCAN_ABORTED = 5,
    }
}

/// The `f` response: counters since start-up and latched faults
/// ([protocol §4.4](../../../docs/protocol.md#44-faults-f)).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct FaultReport {
    /// Latched faults (cleared by `f` itself).
    pub flags: FaultFlags,
    /// Inputs found faulty, bit n-1 = input n.
    pub faulty_sensors: u32,
    /// Valid frames received.
    pub frames_ok: u16,
    /// Frames refused for their CRC.
    pub crc_errors: u16,
    /// Frames refused as malformed or too short.
    pub malformed: u16,
    /// Frames longer than the receive buffer.
    pub too_long: u16,
    /// Bytes lost because the receive ring buffer was full.
    pub rx_overruns: u16,
    /// The last error code sent, and its detail byte.
    pub last_error: [u8; 2],
    /// How the last scan ended, as in [`Status::scan_end`] (not cleared by `f`).
    pub scan_end: ScanEnd,
    /// The sample it ended at, as in [`Status::scan_end_sample`].
    pub scan_end_sample: u16,
}

impl FaultReport {
    /// Wire length.
    pub const LEN: usize = 20;

    /// Nothing latched, every counter zero, the last scan complete: a module's report at
    /// start-up (the [`Default`], usable in a `const`).
    pub const CLEAR: Self = Self {
        flags: FaultFlags(0),
        faulty_sensors: 0,
        frames_ok: 0,
        crc_errors: 0,
        malformed: 0,
        too_long: 0,
        rx_overruns: 0,
        last_error: [0; 2],
        scan_end: ScanEnd::Complete,
        scan_end_sample: 0,
    };

    fn parse(reader: &mut Reader<'_>) -> Result<Self, ErrorReply> {
        Ok(Self {
            flags: FaultFlags(reader.u8()?),
            faulty_sensors: reader.u32()?,
            frames_ok: reader.u16()?,
            crc_errors: reader.u16()?,
            malformed: reader.u16()?,
            too_long: reader.u16()?,
            rx_overruns: reader.u16()?,
            last_error: reader.take()?,
            scan_end: ScanEnd::from_byte(reader.u8()?),
            scan_end_sample: reader.u16()?,
        })
    }

    /// Writes the payload ([protocol §4.4](../../../docs/protocol.md#44-faults-f)); returns
    /// its length, [`FaultReport::LEN`].
    ///
    /// # Errors
    /// [`BufferTooSmall`] when `buffer` is shorter.
    pub fn emit(&self, buffer: &mut [u8]) -> Result<usize, BufferTooSmall> {
        let out = head_mut::<{ Self::LEN }>(buffer)?;
        out[0] = self.flags.0;
        put_u32(out, 1, self.faulty_sensors);
        put_u16(out, 5, self.frames_ok);
        put_u16(out, 7, self.crc_errors);
        put_u16(out, 9, self.malformed);
        put_u16(out, 11, self.too_long);
        put_u16(out, 13, self.rx_overruns);
        (out[15], out[16]) = (self.last_error[0], self.last_error[1]);
        out[17] = self.scan_end.to_byte();
        put_u16(out, 18, self.scan_end_sample);
        Ok(Self::LEN)
    }
}

flags! {
    /// Motor conditions in [`MotorStatus`].
    MotorFlags {
        /// The driver is enabled (the motor is powered).
        ENABLED = 0,
        /// Half-step mode (else full-step).
        HALF_STEP = 1,
        /// The set direction is right (clockwise).
        RIGHT = 2,
        /// A move is in progress.
        MOVING = 3,
        /// Holding at reduced current.
        REDUCED_CURRENT = 4,
        /// The driver signals its home state (L297 HOME output).
        HOME = 5,
        /// Over-temperature or overload switched the motor off.
        FAULT = 6,
    }
}

/// The answer to every motor request ([protocol §4.6](../../../docs/protocol.md#46-motor-status)).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct MotorStatus {
    /// Conditions.
    pub flags: MotorFlags,
    /// The ramp shape in use.
    pub profile: RampProfile,
    /// Position in motor steps from the zero position.
    pub position_steps: i32,
    /// The position the motor is heading for (equal to `position_steps` when idle).
    pub target_steps: i32,
    /// The current step interval in timer ticks (0 when standing).
    pub interval_ticks: u16,
}

impl MotorStatus {
    /// Wire length.
    pub const LEN: usize = 12;

    fn parse(reader: &mut Reader<'_>) -> Result<Self, ErrorReply> {
        let flags = MotorFlags(reader.u8()?);
        let at = reader.index();
        let profile = RampProfile::from_byte(reader.u8()?).ok_or(ErrorReply::bad_argument(at))?;
        Ok(Self {
            flags,
            profile,
            position_steps: reader.i32()?,
            target_steps: reader.i32()?,
            interval_ticks: reader.u16()?,
        })
    }

    /// Writes the payload ([protocol §4.6](../../../docs/protocol.md#46-motor-status));
    /// returns its length, [`MotorStatus::LEN`].
    ///
    /// # Errors
    /// [`BufferTooSmall`] when `buffer` is shorter.
    pub fn emit(&self, buffer: &mut [u8]) -> Result<usize, BufferTooSmall> {
        let out = head_mut::<{ Self::LEN }>(buffer)?;
        out[0] = self.flags.0;
        out[1] = self.profile as u8;
        put_i32(out, 2, self.position_steps);
        put_i32(out, 6, self.target_steps);
        put_u16(out, 10, self.interval_ticks);
        Ok(Self::LEN)
    }
}

flags! {
    /// Per-reading conditions.
    Quality {
        /// No valid distance: outside the rated range or on the near (ambiguous) branch.
        OUT_OF_RANGE = 0,
        /// The samples disagreed by more than the noise allows (spikes were rejected).
        NOISY = 1,
        /// The input has no valid network image; no distance could be computed.
        NO_IMAGE = 2,
        /// The sensor was still warming up; the reading was delayed until valid.
        WARMED_UP = 3,
        /// The input is marked faulty.
        FAULTY = 4,
    }
}

/// A distance reading.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Distance {
    /// The distance in millimetres (0 when there is none, see `quality`).
    pub distance_mm: u16,
    /// The raw ADC value it was computed from.
    pub raw: u16,
    /// Conditions.
    pub quality: Quality,
}

impl Distance {
    /// Wire length.
    pub const LEN: usize = 5;

    /// Writes the payload of `b` ([protocol §4.2](../../../docs/protocol.md#4-responses));
    /// returns its length, [`Distance::LEN`].
    ///
    /// # Errors
    /// [`BufferTooSmall`] when `buffer` is shorter.
    pub fn emit(&self, buffer: &mut [u8]) -> Result<usize, BufferTooSmall> {
        let out = head_mut::<{ Self::LEN }>(buffer)?;
        put_u16(out, 0, self.distance_mm);
        put_u16(out, 2, self.raw);
        out[4] = self.quality.0;
        Ok(Self::LEN)
    }
}

/// One sample of a scan: angle, range and quality.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct RangeSample {
    /// Head angle of the sample, 0.01° units.
    pub angle_cdeg: i16,
    /// Range in millimetres (0 = no return).
    pub range_mm: u16,
    /// Conditions.
    pub quality: Quality,
}

impl RangeSample {
    /// Wire length.
    pub const LEN: usize = 5;

    /// Decodes one sample from its 5 bytes.
    #[must_use]
    pub const fn from_bytes(bytes: [u8; 5]) -> Self {
        Self {
            angle_cdeg: i16::from_le_bytes([bytes[0], bytes[1]]),
            range_mm: u16::from_le_bytes([bytes[2], bytes[3]]),
            quality: Quality(bytes[4]),
        }
    }

    /// The 5 wire bytes.
    #[must_use]
    pub const fn to_bytes(&self) -> [u8; 5] {
        let a = self.angle_cdeg.to_le_bytes();
        let r = self.range_mm.to_le_bytes();
        [a[0], a[1], r[0], r[1], self.quality.0]
    }

    /// The range from the turntable's axis, as the module's local map takes it (option 7,
    /// [protocol §3.11](../../../docs/protocol.md#311-options-o)): the range plus the sensor
    /// face's offset `offset_mm` from the axis, or 0 (no return) for a sample out of range or
    /// without a return.
    #[must_use]
    pub const fn axis_range_mm(&self, offset_mm: u16) -> u16 {
        if self.quality.contains(Quality::OUT_OF_RANGE) || self.range_mm == 0 {
            0
        } else {
            self.range_mm.saturating_add(offset_mm)
        }
    }
}

/// A chunk of the last scan's samples ([protocol §4.7](../../../docs/protocol.md#47-ranges-r)).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct RangesChunk<'a> {
    /// Samples in the whole scan.
    pub total: u16,
    /// Index of the first sample in this chunk.
    pub first: u16,
    samples: &'a [u8],
}

impl<'a> RangesChunk<'a> {
    /// The most samples in one chunk.
    pub const MAX_SAMPLES: usize = 12;

    /// A chunk over packed samples (5 bytes each).
    ///
    /// # Errors
    /// [`ErrorCode::BadArgument`] when `samples` is not a whole number of samples or holds more
    /// than [`RangesChunk::MAX_SAMPLES`].
    pub fn new(total: u16, first: u16, samples: &'a [u8]) -> Result<Self, ErrorReply> {
        if samples.len() % RangeSample::LEN != 0
            || samples.len() > Self::MAX_SAMPLES * RangeSample::LEN
        {
            return Err(ErrorReply::bad_argument(4));
        }
        Ok(Self { total, first, samples })
    }

    /// The samples.
    pub fn samples(&self) -> impl Iterator<Item = RangeSample> + 'a {
        self.samples.chunks_exact(RangeSample::LEN).map(|c| {
            let mut bytes = [0u8; 5];
            bytes.copy_from_slice(c);
            RangeSample::from_bytes(bytes)
        })
    }

    /// The number of samples in this chunk.
    #[must_use]
    pub const fn len(&self) -> usize {
        self.samples.len() / RangeSample::LEN
    }

    /// Whether the chunk holds no sample (the index was past the end).
    #[must_use]
    pub const fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }
}

/// A chunk of the last local map ([protocol §4.8](../../../docs/protocol.md#48-grid-g)).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct GridChunk<'a> {
    /// Cell format.
    pub kind: GridKind,
    /// Cells per row.
    pub width: u16,
    /// Rows.
    pub height: u16,
    /// Cell edge, millimetres.
    pub cell_mm: u16,
    /// Bytes in the whole packed grid.
    pub total_bytes: u16,
    /// Byte offset of this chunk.
    pub offset: u16,
    /// The bytes.
    pub data: &'a [u8],
}

impl GridChunk<'_> {
    /// The most data bytes in one chunk.
    pub const MAX_DATA: usize = 48;
    const HEADER_LEN: usize = 11;
}

/// The `e` response: the scan was accepted ([protocol §4.5](../../../docs/protocol.md#45-scan-e)).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ScanStarted {
    /// Measurements the scan will take.
    pub points: u16,
    /// The module's estimate of its duration, milliseconds.
    pub estimate_ms: u32,
    /// The seed's formula `t = Δφ·(0.06/Δε + 0.0425)` for the same parameters, milliseconds.
    pub seed_formula_ms: u32,
}

impl ScanStarted {
    /// Wire length.
    pub const LEN: usize = 10;

    /// Writes the payload ([protocol §4.5](../../../docs/protocol.md#45-scan-e)); returns its
    /// length, [`ScanStarted::LEN`].
    ///
    /// # Errors
    /// [`BufferTooSmall`] when `buffer` is shorter.
    pub fn emit(&self, buffer: &mut [u8]) -> Result<usize, BufferTooSmall> {
        let out = head_mut::<{ Self::LEN }>(buffer)?;
        put_u16(out, 0, self.points);
        put_u32(out, 2, self.estimate_ms);
        put_u32(out, 6, self.seed_formula_ms);
        Ok(Self::LEN)
    }
}

flags! {
    /// Powered parts in [`PowerStatus`].
    PowerFlags {
        /// Stepper 1's driver is enabled.
        MOTOR_1 = 0,
        /// Stepper 2's driver is enabled.
        MOTOR_2 = 1,
        /// Drive mode (round-robin polling of the fixed sensors) is on.
        DRIVE_MODE = 2,
        /// A scan holds the head sensor powered.
        SCAN = 3,
    }
}

/// The `p` response: what is powered and for how long it has been
/// ([protocol §4.9](../../../docs/protocol.md#49-power-p)).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct PowerStatus {
    /// The powered sensor input (0 = none).
    pub sensor: u8,
    /// Powered parts.
    pub flags: PowerFlags,
    /// Accumulated milliseconds with a sensor powered.
    pub sensor_on_ms: u32,
    /// Accumulated milliseconds with stepper 1 enabled.
    pub motor_1_on_ms: u32,
    /// Accumulated milliseconds with stepper 2 enabled.
    pub motor_2_on_ms: u32,
    /// Accumulated milliseconds the MCU was awake (not in idle sleep).
    pub mcu_awake_ms: u32,
}

impl PowerStatus {
    /// Wire length.
    pub const LEN: usize = 18;

    /// Writes the payload ([protocol §4.9](../../../docs/protocol.md#49-power-p)); returns its
    /// length, [`PowerStatus::LEN`].
    ///
    /// # Errors
    /// [`BufferTooSmall`] when `buffer` is shorter.
    pub fn emit(&self, buffer: &mut [u8]) -> Result<usize, BufferTooSmall> {
        let out = head_mut::<{ Self::LEN }>(buffer)?;
        out[0] = self.sensor;
        out[1] = self.flags.0;
        put_u32(out, 2, self.sensor_on_ms);
        put_u32(out, 6, self.motor_1_on_ms);
        put_u32(out, 10, self.motor_2_on_ms);
        put_u32(out, 14, self.mcu_awake_ms);
        Ok(Self::LEN)
    }
}

/// 32 little-endian `u16` values, one per input (input 1 first), borrowed from the bytes that
/// carry them: the payload of `y` and `d`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct InputValues<'a>(&'a [u8]);

impl<'a> InputValues<'a> {
    /// Wire length.
    pub const LEN: usize = 2 * SENSOR_COUNT as usize;

    /// The values in `bytes` (exactly [`InputValues::LEN`] of them).
    ///
    /// # Errors
    /// [`ErrorCode::BadArgument`] (detail: the length) for another length.
    pub fn new(bytes: &'a [u8]) -> Result<Self, ErrorReply> {
        if bytes.len() == Self::LEN {
            Ok(Self(bytes))
        } else {
            Err(ErrorReply::bad_argument(u8::try_from(bytes.len()).unwrap_or(u8::MAX)))
        }
    }

    /// The values in exactly [`InputValues::LEN`] bytes.
    #[must_use]
    pub const fn from_array(bytes: &'a [u8; 2 * SENSOR_COUNT as usize]) -> Self {
        Self(bytes)
    }

    /// The value of the input at zero-based `index` (0 past the end).
    #[must_use]
    pub fn get(&self, index: usize) -> u16 {
        match self.0.get(index * 2..index * 2 + 2) {
            Some(&[low, high]) => u16::from_le_bytes([low, high]),
            _ => 0,
        }
    }

    /// The values of inputs 1 … 32 in order.
    pub fn iter(&self) -> impl Iterator<Item = u16> + 'a {
        self.0.chunks_exact(2).map(|pair| u16::from_le_bytes([pair[0], pair[1]]))
    }

    /// The wire bytes.
    #[must_use]
    pub const fn as_bytes(&self) -> &'a [u8] {
        self.0
    }
}

/// A successful response's payload ([protocol §4](../../../docs/protocol.md#4-responses)).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Response<'a> {
    /// `a`: the raw reading.
    Adc {
        /// ADC code (10-bit for inputs 1–8, 8-bit for the PCF8591 inputs).
        raw: u16,
    },
    /// `b`: a distance.
    Distance(Distance),
    /// `y`: raw readings of inputs 1–32 (`0xFFFF` = no converter for that input).
    AllAdc(InputValues<'a>),
    /// `d`: distances of inputs 1–32 in millimetres (0 = none).
    AllDistances(InputValues<'a>),
    /// `e`: the scan was accepted.
    ScanStarted(ScanStarted),
    /// `m`/`n`: the motor's state after the command.
    Motor(MotorStatus),
    /// `s`: status.
    Status(Status),
    /// `f`: fault report.
    Faults(FaultReport),
    /// `c`: the scan configuration in force.
    ScanConfig(ScanConfig),
    /// `r`: samples.
    Ranges(RangesChunk<'a>),
    /// `g`: map bytes.
    Grid(GridChunk<'a>),
    /// `x`: EEPROM bytes.
    EepromData(&'a [u8]),
    /// `u`, `w`, `l`, `z`: done, no payload.
    Done,
    /// `p`: power report.
    Power(PowerStatus),
    /// `o`: an option's value after the command.
    OptionValue {
        /// The key.
        key: u8,
        /// Its value.
        value: u16,
    },
}

impl<'a> Response<'a> {
    /// Parses the payload of a successful response to opcode `op`.
    ///
    /// # Errors
    /// [`ErrorCode::UnknownOpcode`] for an opcode without a response; [`ErrorCode::BadArgument`]
    /// (detail: byte index) when the payload does not fit the opcode.
    pub fn parse(op: u8, payload: &'a [u8]) -> Result<Self, ErrorReply> {
        let mut reader = Reader::new(payload);
        let response = match op {
            opcode::ADC => Self::Adc { raw: reader.u16()? },
            opcode::DISTANCE => Self::Distance(Distance {
                distance_mm: reader.u16()?,
                raw: reader.u16()?,
                quality: Quality(reader.u8()?),
            }),
            opcode::ALL_ADC => Self::AllAdc(InputValues::new(reader.rest())?),
            opcode::ALL_DISTANCES => Self::AllDistances(InputValues::new(reader.rest())?),
            opcode::SCAN => Self::ScanStarted(ScanStarted {
                points: reader.u16()?,
                estimate_ms: reader.u32()?,
                seed_formula_ms: reader.u32()?,
            }),
            opcode::MOTOR_1 | opcode::MOTOR_2 => Self::Motor(MotorStatus::parse(&mut reader)?),
            opcode::STATUS | opcode::READY => Self::Status(Status::parse(&mut reader)?),
            opcode::FAULTS => Self::Faults(FaultReport::parse(&mut reader)?),
            opcode::SCAN_CONFIG => Self::ScanConfig(scan_config(&mut reader)?),
            opcode::RANGES => {
                let total = reader.u16()?;
                let first = reader.u16()?;
                Self::Ranges(RangesChunk::new(total, first, reader.rest())?)
            }
            opcode::GRID => {
                let at = reader.index();
                let kind = GridKind::from_byte(reader.u8()?).ok_or(ErrorReply::bad_argument(at))?;
                let width = reader.u16()?;
                let height = reader.u16()?;
                let cell_mm = reader.u16()?;
                let total_bytes = reader.u16()?;
                let offset = reader.u16()?;
                let data = reader.rest();
                if data.len() > GridChunk::MAX_DATA {
                    return Err(ErrorReply::bad_argument(
                        u8::try_from(GridChunk::HEADER_LEN).unwrap_or(0),
                    ));
                }
                Self::Grid(GridChunk { kind, width, height, cell_mm, total_bytes, offset, data })
            }
            opcode::EEPROM_READ => Self::EepromData(reader.rest()),
            opcode::UNLOCK | opcode::EEPROM_WRITE | opcode::COMMIT_IMAGE | opcode::RESET => {
                Self::Done
            }
            opcode::POWER => Self::Power(PowerStatus {
                sensor: reader.u8()?,
                flags: PowerFlags(reader.u8()?),
                sensor_on_ms: reader.u32()?,
                motor_1_on_ms: reader.u32()?,
                motor_2_on_ms: reader.u32()?,
                mcu_awake_ms: reader.u32()?,
            }),
            opcode::OPTION => Self::OptionValue { key: reader.u8()?, value: reader.u16()? },
            other => return Err(ErrorReply::new(ErrorCode::UnknownOpcode, other)),
        };
        reader.finish()?;
        Ok(response)
    }

    /// Writes the payload; returns the number of bytes written.
    ///
    /// # Errors
    /// [`BufferTooSmall`] when `buffer` cannot hold it.
    pub fn emit(&self, buffer: &mut [u8]) -> Result<usize, BufferTooSmall> {
        match *self {
            Self::Adc { raw } => {
                let out = head_mut::<2>(buffer)?;
                put_u16(out, 0, raw);
                return Ok(2);
            }
            Self::Distance(d) => return d.emit(buffer),
            Self::ScanStarted(s) => return s.emit(buffer),
            Self::Motor(m) => return m.emit(buffer),
            Self::Status(s) => return s.emit(buffer),
            Self::Faults(f) => return f.emit(buffer),
            Self::ScanConfig(c) => return c.emit(buffer),
            Self::Power(p) => return p.emit(buffer),
            _ => {}
        }
        let mut writer = Writer::new(buffer);
        match *self {
            Self::AllAdc(values) | Self::AllDistances(values) => writer.bytes(values.as_bytes())?,
            Self::Ranges(chunk) => {
                writer.u16(chunk.total)?;
                writer.u16(chunk.first)?;
                writer.bytes(chunk.samples)?;
            }
            Self::Grid(g) => {
                writer.u8(g.kind as u8)?;
                writer.u16(g.width)?;
                writer.u16(g.height)?;
                writer.u16(g.cell_mm)?;
                writer.u16(g.total_bytes)?;
                writer.u16(g.offset)?;
                writer.bytes(g.data)?;
            }
            Self::EepromData(data) => writer.bytes(data)?,
            Self::OptionValue { key, value } => {
                writer.u8(key)?;
                writer.u16(value)?;
            }
            Self::Done
            | Self::Adc { .. }
            | Self::Distance(_)
            | Self::ScanStarted(_)
            | Self::Motor(_)
            | Self::Status(_)
            | Self::Faults(_)
            | Self::ScanConfig(_)
            | Self::Power(_) => {}
        }
        Ok(writer.len())
    }
}

fn scan_config(reader: &mut Reader<'_>) -> Result<ScanConfig, ErrorReply> {
    // The response echoes a configuration the module accepted: decode it without re-validating
    // ranges (a newer module may allow more), only the enumerations.
    let range_cdeg = reader.u16()?;
    let step_cdeg = reader.u16()?;
    let start_cdeg = reader.i16()?;
    let cell_mm = reader.u16()?;
    let samples = reader.u8()?;
    let at = reader.index();
    let mode = match reader.u8()? {
        0 => ScanMode::StepAndMeasure,
        1 => ScanMode::Continuous,
        _ => return Err(ErrorReply::bad_argument(at)),
    };
    let at = reader.index();
    let grid = GridKind::from_byte(reader.u8()?).ok_or(ErrorReply::bad_argument(at))?;
    Ok(ScanConfig { range_cdeg, step_cdeg, start_cdeg, cell_mm, samples, mode, grid })
}
