//! The TWI (I²C) as bus master, for the EEPROM and the PCF8591 converters, implementing
//! [`embedded_hal::i2c::I2c`].
//!
//! 100 kHz: the PCF8591's limit (the 24C256 would take 400 kHz). Every wait on the hardware is
//! bounded: a slave that holds the bus or never answers ends in [`TwiError::Timeout`] after
//! about 2 ms, the bus is released with a STOP and the TWI is re-initialised, so the module never
//! hangs on its bus.
#![allow(unsafe_code)] // Reason: TWI register writes (`bits` is unsafe in the PAC).

use embedded_hal::i2c::{self, ErrorKind, NoAcknowledgeSource, Operation, SevenBitAddress};

use crate::chip::{self, pac};

/// SCL = f_cpu / (16 + 2·TWBR·prescaler); prescaler 1.
///
/// | SCL | TWBR |
/// |---|---|
/// | 100 kHz | 72 |
pub const SCL_HZ: u32 = 100_000;
const TWBR: u8 = {
    let twbr = (chip::CPU_HZ / SCL_HZ - 16) / 2;
    assert!(twbr <= 255);
    twbr as u8
};

// TWCR bits.
const TWINT: u8 = 1 << 7;
const TWEA: u8 = 1 << 6;
const TWSTA: u8 = 1 << 5;
const TWSTO: u8 = 1 << 4;
const TWEN: u8 = 1 << 2;

// TWSR status codes (prescaler bits masked), master modes.
const START: u8 = 0x08;
const REPEATED_START: u8 = 0x10;
const MT_SLA_ACK: u8 = 0x18;
const MT_SLA_NACK: u8 = 0x20;
const MT_DATA_ACK: u8 = 0x28;
const MT_DATA_NACK: u8 = 0x30;
const ARBITRATION_LOST: u8 = 0x38;
const MR_SLA_ACK: u8 = 0x40;
const MR_SLA_NACK: u8 = 0x48;
const MR_DATA_ACK: u8 = 0x50;
const MR_DATA_NACK: u8 = 0x58;

/// Polls of TWINT before giving up: one poll takes about 8 cycles (0.5 µs), one byte at
/// 100 kHz about 90 µs, so 4096 polls (≈ 2 ms) cover a byte with a large margin.
const WAIT_POLLS: u16 = 4096;

/// What went wrong on the bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TwiError {
    /// The slave did not acknowledge its address.
    AddressNack,
    /// The slave did not acknowledge a data byte.
    DataNack,
    /// Another master won the bus.
    ArbitrationLost,
    /// The hardware did not finish in time (bus held, no clock).
    Timeout,
    /// A status code the sequence did not expect.
    Unexpected,
}

impl i2c::Error for TwiError {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::AddressNack => ErrorKind::NoAcknowledge(NoAcknowledgeSource::Address),
            Self::DataNack => ErrorKind::NoAcknowledge(NoAcknowledgeSource::Data),
            Self::ArbitrationLost => ErrorKind::ArbitrationLoss,
            Self::Timeout | Self::Unexpected => ErrorKind::Other,
        }
    }
}

/// The TWI master.
pub struct Twi {
    _private: (),
}

fn regs() -> &'static pac::twi::RegisterBlock {
    // SAFETY: the TWI registers are owned by this driver alone.
    unsafe { &*pac::TWI::ptr() }
}

impl Twi {
    /// Enables the TWI at [`SCL_HZ`].
    pub fn new() -> Self {
        let twi = regs();
        unsafe {
            twi.twsr.write(|w| w.bits(0));
            twi.twbr.write(|w| w.bits(TWBR));
            twi.twcr.write(|w| w.bits(TWEN));
        }
        Self { _private: () }
    }

    fn control(&self, bits: u8) {
        unsafe { regs().twcr.write(|w| w.bits(bits | TWEN)) };
    }

    fn wait(&self) -> Result<u8, TwiError> {
        let twi = regs();
        let mut polls = WAIT_POLLS;
        while twi.twcr.read().bits() & TWINT == 0 {
            polls = polls.checked_sub(1).ok_or(TwiError::Timeout)?;
        }
        Ok(twi.twsr.read().bits() & 0xF8)
    }

    /// One step of a transfer: clocks the TWI with `bits`, waits, and reads the status. The
    /// codes `ok` and `also_ok` continue the transfer; `nack` and `also_nack` end it with
    /// `nack_error`; arbitration lost and every other code end it too. (One routine for every
    /// step keeps the driver small.)
    #[inline(never)]
    fn step(
        &self,
        bits: u8,
        (ok, also_ok): (u8, u8),
        (nack, also_nack): (u8, u8),
        nack_error: TwiError,
    ) -> Result<(), TwiError> {
        self.control(bits);
        let status = self.wait()?;
        if status == ok || status == also_ok {
            Ok(())
        } else if status == nack || status == also_nack {
            Err(nack_error)
        } else if status == ARBITRATION_LOST {
            Err(TwiError::ArbitrationLost)
        } else {
            Err(TwiError::Unexpected)
        }
    }

    fn start(&self, address_byte: u8, repeated: bool) -> Result<(), TwiError> {
        let restart = if repeated { REPEATED_START } else { START };
        // No status of a START means "not acknowledged" (0xFF never occurs: the prescaler
        // bits are masked).
        self.step(TWINT | TWSTA, (START, restart), (0xFF, 0xFF), TwiError::Unexpected)?;
        regs().twdr.write(|w| w.bits(address_byte));
        self.step(
            TWINT,
            (MT_SLA_ACK, MR_SLA_ACK),
            (MT_SLA_NACK, MR_SLA_NACK),
            TwiError::AddressNack,
        )
    }

    fn write_byte(&self, byte: u8) -> Result<(), TwiError> {
        regs().twdr.write(|w| w.bits(byte));
        self.step(
            TWINT,
            (MT_DATA_ACK, MT_DATA_ACK),
            (MT_DATA_NACK, MT_DATA_NACK),
            TwiError::DataNack,
        )
    }

    fn read_byte(&self, ack: bool) -> Result<u8, TwiError> {
        let bits = if ack { TWINT | TWEA } else { TWINT };
        self.step(bits, (MR_DATA_ACK, MR_DATA_NACK), (0xFF, 0xFF), TwiError::Unexpected)?;
        Ok(regs().twdr.read().bits())
    }

    fn stop(&self) {
        self.control(TWINT | TWSTO);
        // TWSTO clears itself once the STOP is on the bus; bounded like every wait.
        let twi = regs();
        let mut polls = WAIT_POLLS;
        while twi.twcr.read().bits() & TWSTO != 0 && polls > 0 {
            polls -= 1;
        }
    }

    /// Releases the bus after a failure and starts the TWI afresh.
    fn recover(&self) {
        self.stop();
        unsafe {
            regs().twcr.write(|w| w.bits(0));
            regs().twcr.write(|w| w.bits(TWEN));
        }
    }

    fn run(
        &self,
        address: SevenBitAddress,
        operations: &mut [Operation<'_>],
    ) -> Result<(), TwiError> {
        let count = operations.len();
        let mut previous_read: Option<bool> = None;
        for index in 0..count {
            let is_read = matches!(operations[index], Operation::Read(_));
            // embedded-hal: consecutive operations of one kind share a START; a change of
            // direction is a repeated START.
            if previous_read != Some(is_read) {
                self.start(address << 1 | u8::from(is_read), previous_read.is_some())?;
            }
            let next_is_read = matches!(operations.get(index + 1), Some(Operation::Read(_)));
            match &mut operations[index] {
                Operation::Write(bytes) => {
                    for &byte in bytes.iter() {
                        self.write_byte(byte)?;
                    }
                }
                Operation::Read(buffer) => {
                    let len = buffer.len();
                    for (position, slot) in buffer.iter_mut().enumerate() {
                        // NACK the last byte before a STOP or a repeated START.
                        let last = position + 1 == len && !next_is_read;
                        *slot = self.read_byte(!last)?;
                    }
                }
            }
            previous_read = Some(is_read);
        }
        self.stop();
        Ok(())
    }
}

impl i2c::ErrorType for Twi {
    type Error = TwiError;
}

impl i2c::I2c for Twi {
    fn transaction(
        &mut self,
        address: SevenBitAddress,
        operations: &mut [Operation<'_>],
    ) -> Result<(), TwiError> {
        let result = self.run(address, operations);
        if result.is_err() {
            self.recover();
        }
        result
    }
}
