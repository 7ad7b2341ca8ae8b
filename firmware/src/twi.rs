//! The TWI (I²C): master of the module's own bus parts (the EEPROM, the PCF8591 converters),
//! implementing [`embedded_hal::i2c::I2c`], and at the same time slave of the robot at the
//! module's address, answering requests as protocol §5 says.
//!
//! 100 kHz: the PCF8591's limit (the 24C256 would take 400 kHz).
//!
//! # Slave (interrupt driven)
//!
//! The TWI listens for its address whenever the module is not master; the TWI interrupt runs
//! [`Slave::event`] for every bus event addressed to it:
//!
//! - a master write (`START, address+W, frame, STOP`) is a raw request frame; at the STOP (or a
//!   repeated START) it waits for the main loop ([`take_request`]). While a request waits or
//!   runs, a new write is not acknowledged (its first data byte is NACKed): the master reads
//!   "not ready" and writes again later. A write discards the previous response.
//! - a master read gets the length of the response and its bytes (protocol §5.2), `0x00` ("not
//!   ready yet") while there is none, `0xFF` past the end. The response stays readable until
//!   the next write.
//!
//! # Master (polled, with bounded waits)
//!
//! A transfer starts only while the slave side is idle, with the TWI interrupt off; every wait
//! on the hardware is bounded: a part that holds the bus or never answers ends in
//! [`TwiError::Timeout`] after about 2 ms, the bus is released and the TWI listens again, so the
//! module never hangs on its bus. Another master on the bus (multi-master, the robot's): if it
//! wins the arbitration the transfer stops, and when it addresses the module the slave side
//! takes over at once; the transfer is tried again once the slave side is idle, at most
//! [`ATTEMPTS`] times, each start waiting at most about 50 ms for the bus.
#![allow(unsafe_code)] // Reason: TWI register writes (`bits` is unsafe in the PAC), the pending request, the response sent from the module's buffer.

use embedded_hal::i2c::{self, ErrorKind, NoAcknowledgeSource, Operation, SevenBitAddress};
use emr_proto::MAX_FRAME_LEN;
use emr_proto::frame::{I2C_FILL, I2C_NOT_READY};

use crate::chip::{self, pac};
use crate::shared::Shared;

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

/// The module's 7-bit slave address until the module sets another (protocol §3.11 option 1).
pub const DEFAULT_ADDRESS: u8 = 0x2A;

/// Whether `address` may be the module's: not one of the reserved `0000xxx` and `1111xxx`
/// (seed Table 8, the I²C specification's general call, START byte, CBUS, high-speed and 10-bit
/// codes).
pub const fn is_valid_address(address: u8) -> bool {
    address >= 0x08 && address <= 0x77
}
const _: () = assert!(is_valid_address(DEFAULT_ADDRESS));

// TWCR bits.
const TWINT: u8 = 1 << 7;
const TWEA: u8 = 1 << 6;
const TWSTA: u8 = 1 << 5;
const TWSTO: u8 = 1 << 4;
const TWEN: u8 = 1 << 2;
const TWIE: u8 = 1 << 0;
/// Slave listening: the own address acknowledged, the interrupt on (TWINT written 1 clears it).
const LISTEN: u8 = TWINT | TWEA | TWEN | TWIE;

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
// Slave modes: own address + W (0x68: after losing an arbitration as master), data received
// (0x88, not acknowledged: in the catch-all), STOP or repeated START; own address + R (0xB0: after losing an arbitration), data sent and
// acknowledged, not acknowledged, last byte acknowledged; bus error.
const SR_ADDRESS: u8 = 0x60;
const SR_ADDRESS_LOST: u8 = 0x68;
const SR_DATA: u8 = 0x80;
const SR_STOP: u8 = 0xA0;
const ST_ADDRESS: u8 = 0xA8;
const ST_ADDRESS_LOST: u8 = 0xB0;
const ST_DATA_ACK: u8 = 0xB8;
const BUS_ERROR: u8 = 0x00;

/// Polls of TWINT before giving up: one poll takes about 8 cycles (0.5 µs), one byte at
/// 100 kHz about 90 µs, so 4096 polls (≈ 2 ms) cover a byte with a large margin.
const WAIT_POLLS: u16 = 4096;
/// Tries of a transfer that another master interrupted.
pub const ATTEMPTS: u8 = 8;

/// What went wrong on the bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TwiError {
    /// The slave did not acknowledge its address.
    AddressNack,
    /// The slave did not acknowledge a data byte.
    DataNack,
    /// Another master won the bus [`ATTEMPTS`] times.
    ArbitrationLost,
    /// The hardware did not finish in time (bus held, no clock), or the bus stayed busy.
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

/// The slave side's state, shared by the TWI interrupt and the main loop.
struct Slave {
    /// Addressed: between the own address and the STOP or the NACK that ends the transfer.
    busy: bool,
    /// A write is being received into `request`.
    receiving: bool,
    /// `request` holds a request for the main loop (writes are refused meanwhile).
    pending: bool,
    /// Bytes received; `MAX_FRAME_LEN + 1` once the write ran past the frame limit.
    request_len: u8,
    /// The request frame, one byte more than the longest (so that a longer write is seen).
    request: [u8; MAX_FRAME_LEN + 1],
    /// The response's length (protocol §5.2, the first byte a read sends; 0: not ready).
    response_len: u8,
    /// Its bytes: the module's reply buffer for this transport, not a copy (70 B of SRAM). The
    /// main loop writes that buffer only for a pending request, and the write of that request
    /// has set `response_len` to 0 before it, so the interrupt never reads it meanwhile.
    response: *const u8,
    /// The next byte a read sends: 0 the length, `k` byte `k − 1` of `response`.
    sent: u8,
    /// The length the read in progress sends (`response_len` at its address).
    reading: u8,
    /// A read has taken the whole response.
    delivered: bool,
}

// SAFETY: `response` points into the module's static reply buffer (or nowhere), which outlives
// every handler; `Slave` is only reached through `SLAVE`, with the interrupts off.
unsafe impl Send for Slave {}

/// [`Slave`], reached with the interrupts off, or (its request) by the main loop while `pending`
/// keeps the interrupt away from it.
static SLAVE: Shared<Slave> = Shared::new(Slave {
    busy: false,
    receiving: false,
    pending: false,
    request_len: 0,
    request: [0; MAX_FRAME_LEN + 1],
    response_len: I2C_NOT_READY,
    response: core::ptr::null(),
    sent: 0,
    reading: 0,
    delivered: false,
});

/// Runs `f` on the slave's state with the interrupts off.
fn with_slave<R>(f: impl FnOnce(&mut Slave) -> R) -> R {
    SLAVE.with(f)
}

fn regs() -> &'static pac::twi::RegisterBlock {
    // SAFETY: the TWI registers are owned by this driver alone.
    unsafe { &*pac::TWI::ptr() }
}

fn control(bits: u8) {
    unsafe { regs().twcr.write(|w| w.bits(bits)) };
}

impl Slave {
    /// One bus event addressed to the slave (or, during a master transfer, the arbitration
    /// lost): updates the state and returns the TWCR value that continues (TWINT set).
    fn event(&mut self, status: u8) -> u8 {
        let twi = regs();
        match status {
            SR_ADDRESS | SR_ADDRESS_LOST => {
                self.busy = true;
                if self.pending {
                    // The last request is still waiting or running: NACK this write's data.
                    return TWINT | TWEN | TWIE;
                }
                // A new write discards the response (protocol §5.1).
                self.receiving = true;
                self.request_len = 0;
                self.response_len = I2C_NOT_READY;
            }
            SR_DATA => {
                let at = self.request_len;
                if self.receiving
                    && let Some(slot) = self.request.get_mut(usize::from(at))
                {
                    *slot = twi.twdr.read().bits();
                    self.request_len = at.wrapping_add(1);
                }
            }
            SR_STOP => {
                self.busy = false;
                if core::mem::take(&mut self.receiving) && self.request_len != 0 {
                    self.pending = true;
                }
            }
            ST_ADDRESS | ST_ADDRESS_LOST | ST_DATA_ACK => {
                if status != ST_DATA_ACK {
                    // The read sends the response as it is now: one put in place meanwhile
                    // waits for the next read.
                    self.busy = true;
                    self.sent = 0;
                    self.reading = self.response_len;
                }
                let len = self.reading;
                let at = self.sent;
                let byte = match at {
                    0 => len,
                    // SAFETY: `at − 1 < len`, the length of the reply `answer` was given, whose
                    // bytes stay in place while the length is not 0 (see `response`).
                    _ if at <= len => unsafe { self.response.add(usize::from(at - 1)).read() },
                    _ => I2C_FILL,
                };
                self.sent = at.saturating_add(1);
                self.delivered |= len != I2C_NOT_READY && self.sent > len;
                twi.twdr.write(|w| w.bits(byte));
            }
            BUS_ERROR => {
                self.busy = false;
                self.receiving = false;
                return LISTEN | TWSTO;
            }
            // The end of a read (the master's NACK, or the last byte sent), a refused write's
            // data, or an arbitration lost while master without being addressed: the slave is
            // not addressed (any more), and the bus is released.
            _ => self.busy = false,
        }
        LISTEN
    }
}

/// Called by the TWI interrupt.
pub fn on_interrupt() {
    let status = regs().twsr.read().bits() & 0xF8;
    let bits = with_slave(|slave| slave.event(status));
    control(bits);
}

/// The request a master wrote, if one waits for an answer: its raw bytes (COBS-free, at most
/// `MAX_FRAME_LEN + 1` of them: a longer write shows as one byte too many). They stay as they
/// are until [`answer`]: the interrupt refuses writes meanwhile.
pub fn pending_request() -> Option<&'static [u8]> {
    let len = with_slave(|slave| slave.pending.then_some(slave.request_len))?;
    // SAFETY: while `pending` is set the interrupt handler does not write `request` (it refuses
    // writes), and only `answer` clears `pending`.
    let request = unsafe { &(*SLAVE.as_ptr()).request };
    request.get(..usize::from(len))
}

/// Puts the raw response to the pending request in place for the next read (`None`: the
/// request cannot be answered; reads stay "not ready"), and accepts writes again. The reads
/// send `response` where it is, not a copy.
///
/// # Safety
/// `response` must stay in place and unchanged until the next request is pending: the module's
/// reply buffer for I²C is (`Module::handle_frame` writes it only for a pending request).
pub unsafe fn answer(response: Option<&[u8]>) {
    with_slave(|slave| {
        if let Some(response) = response
            && let Ok(len) = u8::try_from(response.len())
            && usize::from(len) <= MAX_FRAME_LEN
        {
            slave.response = response.as_ptr();
            slave.response_len = len;
            slave.delivered = false;
        }
        slave.pending = false;
    });
}

/// Whether a read has taken the whole response since it was put in place.
pub fn response_delivered() -> bool {
    with_slave(|slave| slave.delivered)
}

/// The TWI master (and, through the interrupt, the slave).
pub struct Twi {
    _private: (),
}

impl Twi {
    /// Enables the TWI at [`SCL_HZ`], listening as slave at [`DEFAULT_ADDRESS`].
    pub fn new() -> Self {
        let twi = regs();
        unsafe {
            twi.twsr.write(|w| w.bits(0));
            twi.twbr.write(|w| w.bits(TWBR));
            twi.twar.write(|w| w.bits(DEFAULT_ADDRESS << 1));
        }
        control(LISTEN);
        Self { _private: () }
    }

    fn wait(&self) -> Result<u8, TwiError> {
        let twi = regs();
        let mut polls = WAIT_POLLS;
        while twi.twcr.read().bits() & TWINT == 0 {
            polls = polls.checked_sub(1).ok_or(TwiError::Timeout)?;
        }
        Ok(twi.twsr.read().bits() & 0xF8)
    }

    /// One step of a transfer: clocks the TWI with `bits` (TWEA for a byte to acknowledge,
    /// TWSTA for a repeated START) and checks the status ([`Twi::check`]). (One routine for
    /// every step keeps the driver small.)
    #[inline(never)]
    fn step(
        &self,
        bits: u8,
        ok: (u8, u8),
        nack: (u8, u8),
        nack_error: TwiError,
    ) -> Result<(), TwiError> {
        control(bits | TWINT | TWEN);
        self.check(ok, nack, nack_error)
    }

    /// Waits for the step under way and reads its status: the codes `ok` and `also_ok`
    /// continue the transfer; `nack` and `also_nack` end it with `nack_error`. Any other code
    /// ends it too: a lost arbitration hands the TWI to the slave side (which the winner may
    /// have addressed) and is [`TwiError::ArbitrationLost`].
    #[inline(never)]
    fn check(
        &self,
        (ok, also_ok): (u8, u8),
        (nack, also_nack): (u8, u8),
        nack_error: TwiError,
    ) -> Result<(), TwiError> {
        let status = self.wait()?;
        if status == ok || status == also_ok {
            Ok(())
        } else if status == nack || status == also_nack {
            Err(nack_error)
        } else if status == ARBITRATION_LOST || status >= SR_ADDRESS {
            control(with_slave(|slave| slave.event(status)));
            Err(TwiError::ArbitrationLost)
        } else {
            Err(TwiError::Unexpected)
        }
    }

    /// A START (or a repeated START), then the address byte. A fresh START is written with the
    /// interrupts off and only while the slave side is not addressed and has no event pending
    /// (waiting for that at most about 50 ms); the TWI interrupt stays off from then on until
    /// the STOP, and the polling sees whatever happens on the bus.
    fn start(&self, address_byte: u8, repeated: bool) -> Result<(), TwiError> {
        // TWEA throughout: if another master wins while this address goes out and addresses
        // the module, the TWI acknowledges it.
        if repeated {
            control(TWINT | TWSTA | TWEA | TWEN);
        } else {
            let mut polls = u16::MAX;
            while !with_slave(|slave| {
                let free = !slave.busy && regs().twcr.read().bits() & TWINT == 0;
                if free {
                    control(TWINT | TWSTA | TWEA | TWEN);
                }
                free
            }) {
                polls = polls.checked_sub(1).ok_or(TwiError::Timeout)?;
            }
        }
        // No status of a START means "not acknowledged" (0xFF never occurs: the prescaler
        // bits are masked).
        self.check((START, REPEATED_START), (0xFF, 0xFF), TwiError::Unexpected)?;
        regs().twdr.write(|w| w.bits(address_byte));
        self.step(TWEA, (MT_SLA_ACK, MR_SLA_ACK), (MT_SLA_NACK, MR_SLA_NACK), TwiError::AddressNack)
    }

    fn write_byte(&self, byte: u8) -> Result<(), TwiError> {
        regs().twdr.write(|w| w.bits(byte));
        self.step(
            TWEA,
            (MT_DATA_ACK, MT_DATA_ACK),
            (MT_DATA_NACK, MT_DATA_NACK),
            TwiError::DataNack,
        )
    }

    fn read_byte(&self, ack: bool) -> Result<u8, TwiError> {
        let bits = if ack { TWEA } else { 0 };
        self.step(bits, (MR_DATA_ACK, MR_DATA_NACK), (0xFF, 0xFF), TwiError::Unexpected)?;
        Ok(regs().twdr.read().bits())
    }

    /// Sends a STOP and listens as slave again.
    fn stop(&self) {
        control(LISTEN | TWSTO);
        // TWSTO clears itself once the STOP is on the bus; bounded like every wait.
        let twi = regs();
        let mut polls = WAIT_POLLS;
        while twi.twcr.read().bits() & TWSTO != 0 && polls > 0 {
            polls -= 1;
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
        let mut attempts = ATTEMPTS;
        loop {
            let result = self.run(address, operations);
            match result {
                Err(TwiError::ArbitrationLost) if attempts > 1 => attempts -= 1,
                Err(TwiError::ArbitrationLost) => return result,
                Err(_) => {
                    // Releases the bus after a failure; the TWI listens again.
                    self.stop();
                    return result;
                }
                Ok(()) => return result,
            }
        }
    }
}
