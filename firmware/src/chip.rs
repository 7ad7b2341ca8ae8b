//! The registers that differ between the supported MCUs, behind one set of functions.
//!
//! | | ATmega328P | ATmega16 / ATmega32 |
//! |---|---|---|
//! | USART | `UDR0`, `UCSR0A/B/C`, `UBRR0` | `UDR`, `UCSRA/B/C` (C shares its address with `UBRRH`: write with `URSEL`) |
//! | tick timer | Timer0 `TCCR0A/B`, `OCR0A`, `TIMSK0`, vector `TIMER0_COMPA` | Timer0 `TCCR0`, `OCR0`, `TIMSK`, vector `TIMER0_COMP` |
//! | watchdog | `WDTCSR` (timed sequence with `WDCE`) | `WDTCR` (timed sequence with `WDTOE` to disable) |
//! | reset cause | `MCUSR` | `MCUCSR` |
//!
//! The bit positions used here (RXC, UDRE, DOR, U2X, RXCIE, RXEN, TXEN, UCSZ, WDE, WDCE/WDTOE,
//! PORF … WDRF) are the same on all three.
//!
//! Every register write goes through `unsafe { w.bits(..) }`: the PAC marks whole-register writes
//! unsafe because a reserved bit could be set; the values here are the datasheets'.
#![allow(unsafe_code)] // Reason: the only place that writes MCU registers.

use emr_proto::Mcu;

#[cfg(feature = "atmega16")]
pub use avr_device::atmega16 as pac;
#[cfg(feature = "atmega32")]
pub use avr_device::atmega32a as pac;
#[cfg(feature = "atmega328p")]
pub use avr_device::atmega328p as pac;

#[cfg(not(any(feature = "atmega328p", feature = "atmega16", feature = "atmega32")))]
compile_error!("select one MCU feature: atmega328p (default), atmega16 or atmega32");
#[cfg(any(
    all(feature = "atmega328p", feature = "atmega16"),
    all(feature = "atmega328p", feature = "atmega32"),
    all(feature = "atmega16", feature = "atmega32")
))]
compile_error!(
    "select exactly one MCU feature: atmega328p, atmega16 or atmega32 (use --no-default-features)"
);

/// The MCU reported in the status.
#[cfg(feature = "atmega328p")]
pub const MCU: Mcu = Mcu::Atmega328p;
/// The MCU reported in the status.
#[cfg(feature = "atmega16")]
pub const MCU: Mcu = Mcu::Atmega16;
/// The MCU reported in the status.
#[cfg(feature = "atmega32")]
pub const MCU: Mcu = Mcu::Atmega32;

/// The CPU clock.
pub const CPU_HZ: u32 = 16_000_000;

/// A peripheral's register block, straight from its address: `Peripherals::steal` would also
/// set the PAC's "taken" flag, a store at every use.
///
/// SAFETY (of every use): each function below touches only its own registers, and the ones
/// shared with an interrupt are only written before interrupts are enabled or inside a critical
/// section by their single owner.
macro_rules! reg {
    ($peripheral:ident) => {{
        #[allow(unused_unsafe)] // Reason: also expanded inside the `unsafe` blocks of `bits`.
        let block = unsafe { &*pac::$peripheral::ptr() };
        block
    }};
}

// Bit positions shared by all three MCUs.
const RXC: u8 = 1 << 7;
const UDRE: u8 = 1 << 5;
const FE: u8 = 1 << 4;
const DOR: u8 = 1 << 3;
const U2X: u8 = 1 << 1;
const RXCIE: u8 = 1 << 7;
const RXEN: u8 = 1 << 4;
const TXEN: u8 = 1 << 3;
const UCSZ_8BIT: u8 = 0b11 << 1;

/// UART settings, derived from the baud rate (protocol §1): U2X on, UBRR = f/(8·baud) − 1
/// rounded to nearest.
///
/// | baud | UBRR | actual | error |
/// |---|---|---|---|
/// | 115200 | 16 | 117647 | +2.1 % |
pub const BAUD: u32 = 115_200;
const UBRR: u16 = {
    let ubrr = (CPU_HZ + 4 * BAUD) / (8 * BAUD) - 1;
    assert!(ubrr < 4096);
    ubrr as u16
};
const _: () = {
    let actual = CPU_HZ / (8 * (UBRR as u32 + 1));
    let error_permille =
        if actual > BAUD { (actual - BAUD) * 1000 / BAUD } else { (BAUD - actual) * 1000 / BAUD };
    assert!(error_permille <= 25, "UART baud error above 2.5 %");
};

/// Sets the UART to 8N1 at [`BAUD`] with the receive interrupt on.
pub fn uart_init() {
    let [high, low] = UBRR.to_be_bytes();
    #[cfg(feature = "atmega328p")]
    unsafe {
        reg!(USART0).ubrr0.write(|w| w.bits(UBRR));
        reg!(USART0).ucsr0a.write(|w| w.bits(U2X));
        reg!(USART0).ucsr0c.write(|w| w.bits(UCSZ_8BIT));
        reg!(USART0).ucsr0b.write(|w| w.bits(RXCIE | RXEN | TXEN));
        let _ = (high, low);
    }
    #[cfg(any(feature = "atmega16", feature = "atmega32"))]
    unsafe {
        const URSEL: u8 = 1 << 7;
        reg!(USART).ubrrh().write(|w| w.bits(high & 0x0F));
        reg!(USART).ubrrl.write(|w| w.bits(low));
        reg!(USART).ucsra.write(|w| w.bits(U2X));
        reg!(USART).ucsrc().write(|w| w.bits(URSEL | UCSZ_8BIT));
        reg!(USART).ucsrb.write(|w| w.bits(RXCIE | RXEN | TXEN));
    }
}

/// Waits until the transmit buffer is free, then sends `byte`.
#[inline(never)]
pub fn uart_write(byte: u8) {
    #[cfg(feature = "atmega328p")]
    {
        while reg!(USART0).ucsr0a.read().bits() & UDRE == 0 {}
        reg!(USART0).udr0.write(|w| w.bits(byte));
    }
    #[cfg(any(feature = "atmega16", feature = "atmega32"))]
    {
        while reg!(USART).ucsra.read().bits() & UDRE == 0 {}
        reg!(USART).udr.write(|w| w.bits(byte));
    }
}

/// In the receive interrupt: the received byte, and whether a byte was lost before it (data
/// overrun) or it arrived damaged (framing error).
pub fn uart_take_received() -> Option<(u8, bool)> {
    #[cfg(feature = "atmega328p")]
    let (status, data) = {
        let status = reg!(USART0).ucsr0a.read().bits();
        (status, reg!(USART0).udr0.read().bits())
    };
    #[cfg(any(feature = "atmega16", feature = "atmega32"))]
    let (status, data) = {
        let status = reg!(USART).ucsra.read().bits();
        (status, reg!(USART).udr.read().bits())
    };
    // The status must be read before the data register; RXC tells whether the data was valid.
    if status & RXC == 0 && status & DOR == 0 {
        return None;
    }
    Some((data, status & (DOR | FE) != 0))
}

/// Timer0 in CTC mode at 1 kHz: 16 MHz / 64 / 250.
///
/// | prescaler | compare | tick |
/// |---|---|---|
/// | 64 | 249 | 1 ms |
pub const TICK_PRESCALER: u32 = 64;
const TICK_COMPARE: u8 = {
    let compare = CPU_HZ / TICK_PRESCALER / 1000 - 1;
    assert!(compare <= 255);
    compare as u8
};

/// Starts the 1 ms tick interrupt.
pub fn tick_timer_init() {
    #[cfg(feature = "atmega328p")]
    unsafe {
        reg!(TC0).tccr0a.write(|w| w.bits(1 << 1)); // WGM01: CTC
        reg!(TC0).ocr0a.write(|w| w.bits(TICK_COMPARE));
        reg!(TC0).tccr0b.write(|w| w.bits(0b011)); // CS0 = clk/64
        reg!(TC0).timsk0.write(|w| w.bits(1 << 1)); // OCIE0A
    }
    #[cfg(any(feature = "atmega16", feature = "atmega32"))]
    unsafe {
        reg!(TC0).ocr0.write(|w| w.bits(TICK_COMPARE));
        reg!(TC0).tccr0.write(|w| w.bits((1 << 3) | 0b011)); // WGM01: CTC, CS0 = clk/64
        reg!(TC0).timsk.modify(|r, w| w.bits(r.bits() | (1 << 1))); // OCIE0
    }
}

/// The reset flags (PORF, EXTRF, BORF, WDRF in bits 0–3, as `emr_proto::ResetCause`), cleared.
///
/// Must run first thing: after a watchdog reset the watchdog stays on until WDRF is cleared.
pub fn take_reset_cause() -> u8 {
    #[cfg(feature = "atmega328p")]
    let flags = {
        let flags = reg!(CPU).mcusr.read().bits();
        unsafe { reg!(CPU).mcusr.write(|w| w.bits(0)) };
        flags
    };
    #[cfg(any(feature = "atmega16", feature = "atmega32"))]
    let flags = {
        let flags = reg!(CPU).mcucsr.read().bits();
        unsafe { reg!(CPU).mcucsr.write(|w| w.bits(0)) };
        flags
    };
    flags & 0x0F
}

/// Watchdog prescaler codes (WDP3..0): 0b0000 ≈ 16 ms, 0b0110 ≈ 1 s on both chips (the
/// ATmega16/32 have no WDP3, and their ≈ 1 s code is 0b110 as well).
pub const WATCHDOG_16MS: u8 = 0b000;
/// See [`WATCHDOG_16MS`].
pub const WATCHDOG_1S: u8 = 0b110;

/// Turns the watchdog on in reset mode with prescaler code `prescaler`.
pub fn watchdog_enable(prescaler: u8) {
    const WDE: u8 = 1 << 3;
    const WDCE: u8 = 1 << 4; // WDTOE on the ATmega16/32
    avr_device::interrupt::free(|_| {
        avr_device::asm::wdr();
        #[cfg(feature = "atmega328p")]
        unsafe {
            // Timed sequence: WDCE|WDE, then the new value within four cycles.
            reg!(WDT).wdtcsr.write(|w| w.bits(WDCE | WDE));
            reg!(WDT).wdtcsr.write(|w| w.bits(WDE | (prescaler & 0b111)));
        }
        #[cfg(any(feature = "atmega16", feature = "atmega32"))]
        unsafe {
            reg!(WDT).wdtcr.write(|w| w.bits(WDCE | WDE));
            reg!(WDT).wdtcr.write(|w| w.bits(WDE | (prescaler & 0b111)));
        }
        // Restart the count with the new period (simavr, like the hardware, times the period
        // from the last `wdr`).
        avr_device::asm::wdr();
    });
}

/// The ADC channel of sensor input `input` (1 … 8), if this MCU has one for it.
///
/// | input | ATmega328P | ATmega16/32 |
/// |---|---|---|
/// | 1–4 | ADC0–ADC3 (PC0–PC3) | ADC0–ADC3 (PA0–PA3) |
/// | 5–6 | ADC6, ADC7 (TQFP/QFN packages) | ADC4, ADC5 |
/// | 7–8 | — (PC4/PC5 are the TWI) | ADC6, ADC7 |
pub const fn adc_channel(input: u8) -> Option<u8> {
    #[cfg(feature = "atmega328p")]
    let channel = match input {
        1..=4 => Some(input - 1),
        5 | 6 => Some(input + 1),
        _ => None,
    };
    #[cfg(any(feature = "atmega16", feature = "atmega32"))]
    let channel = match input {
        1..=8 => Some(input - 1),
        _ => None,
    };
    channel
}

// ADMUX: REFS0 = AVcc reference (the 5 V the sensors run on), right-adjusted result.
const ADMUX_AVCC: u8 = 1 << 6;
// ADCSRA: ADEN, ADSC, prescaler 128 (125 kHz ADC clock at 16 MHz, inside the 50–200 kHz band
// for full resolution); a conversion takes 13 ADC clocks = 104 µs.
const ADEN: u8 = 1 << 7;
const ADSC: u8 = 1 << 6;
const ADPS_128: u8 = 0b111;

/// Enables the ADC.
pub fn adc_init() {
    unsafe {
        reg!(ADC).admux.write(|w| w.bits(ADMUX_AVCC));
        #[cfg(feature = "atmega328p")]
        reg!(ADC).adcsra.write(|w| w.bits(ADEN | ADPS_128));
        #[cfg(any(feature = "atmega16", feature = "atmega32"))]
        reg!(ADC).adcsra.write(|w| w.bits(ADEN | ADPS_128));
    }
}

/// One 10-bit conversion of `channel` (blocks ≈ 110 µs; bounded).
pub fn adc_read(channel: u8) -> u16 {
    unsafe {
        reg!(ADC).admux.write(|w| w.bits(ADMUX_AVCC | (channel & 0x07)));
        reg!(ADC).adcsra.modify(|r, w| w.bits(r.bits() | ADSC));
    }
    // 13 ADC clocks of 128 CPU clocks; poll with a bound (≈ 4× the conversion).
    let mut polls: u16 = 2000;
    while reg!(ADC).adcsra.read().bits() & ADSC != 0 && polls > 0 {
        polls -= 1;
    }
    reg!(ADC).adc.read().bits()
}

/// The 74HCT4514's address lines A0–A3: PD4–PD7 on the ATmega328P, PC2–PC5 on the ATmega16/32.
/// Address 0 powers no sensor.
pub fn power_init() {
    #[cfg(feature = "atmega328p")]
    unsafe {
        reg!(PORTD).ddrd.modify(|r, w| w.bits(r.bits() | 0b1111_0000));
        reg!(PORTD).portd.modify(|r, w| w.bits(r.bits() & !0b1111_0000));
    }
    #[cfg(any(feature = "atmega16", feature = "atmega32"))]
    unsafe {
        // PC2–PC5 are the JTAG pins: switch JTAG off (JTD in MCUCSR, written twice within four
        // cycles) so that they are plain I/O.
        const JTD: u8 = 1 << 7;
        avr_device::interrupt::free(|_| {
            let flags = reg!(CPU).mcucsr.read().bits();
            reg!(CPU).mcucsr.write(|w| w.bits(flags | JTD));
            reg!(CPU).mcucsr.write(|w| w.bits(flags | JTD));
        });
        reg!(PORTC).ddrc.modify(|r, w| w.bits(r.bits() | 0b0011_1100));
        reg!(PORTC).portc.modify(|r, w| w.bits(r.bits() & !0b0011_1100));
    }
}

/// Puts `address` (0 … 15) on the decoder.
pub fn power_select(address: u8) {
    let address = address & 0x0F;
    #[cfg(feature = "atmega328p")]
    // PORTD also holds the DIR lines, which the step interrupt writes: read-modify-write it
    // with the interrupts off.
    avr_device::interrupt::free(|_| unsafe {
        reg!(PORTD).portd.modify(|r, w| w.bits((r.bits() & !0b1111_0000) | address << 4));
    });
    #[cfg(any(feature = "atmega16", feature = "atmega32"))]
    unsafe {
        reg!(PORTC).portc.modify(|r, w| w.bits((r.bits() & !0b0011_1100) | address << 2));
    }
}

/// Turns the interrupts off and returns the previous state for [`interrupts_restore`].
#[inline(always)]
pub fn interrupts_off() -> avr_device::interrupt::IrqFlag {
    avr_device::interrupt::disable_save()
}

/// Puts the interrupt state saved by [`interrupts_off`] back.
#[inline(always)]
pub fn interrupts_restore(saved: avr_device::interrupt::IrqFlag) {
    // SAFETY: restores the state of the matching `interrupts_off`; the critical section it
    // protected has ended.
    unsafe { avr_device::interrupt::restore(saved) };
}

// ---------------------------------------------------------------------------------------------
// The steppers' driver lines and Timer1 (docs/hardware.md):
//
// | signal | ATmega328P | ATmega16/32 |
// |---|---|---|
// | STEP 1 / 2 | PB1 (OC1A) / PB2 (OC1B) | PD5 (OC1A) / PD4 (OC1B) |
// | DIR 1 / 2 | PD2 / PD3 | PD2 / PD3 |
// | ENABLE 1 / 2 | PB4 / PB5 | PD6 / PD7 |
// | HALF 1 / 2 | PB0 / PB3 | PB0 / PB1 |
// | RESET 1 / 2 (active low) | — | PB2 / PB3 |
// | reduced current 1 / 2 | — | PB4 / PB5 |
// | fault 1 / 2 (input, active low) | — | PB6 / PB7 |
// | HOME 1 / 2 (input, high at home) | — | PC6 / PC7 |
//
// Timer1 runs free at clk/64 (250 kHz, 4 µs per tick). During a move each STEP line is the
// timer's compare output, set by the hardware at the exact compare tick; the compare interrupt
// then plans the next step, moves the compare register on by its interval and ends the pulse by
// forcing a "clear" compare. Step edges therefore fall exactly on the planned ticks, whatever
// the interrupt latency. After the last step the channel is disconnected from the pin.

/// Timer1 prescaler: 16 MHz / 64 = 250 kHz.
pub const STEP_TIMER_HZ: u32 = CPU_HZ / 64;
const _: () = assert!(STEP_TIMER_HZ == emr_module::motion::TIMER_HZ);

// TCCR1A compare-output modes (COM1x1:0) per channel: 00 disconnected (the pin shows its PORT
// bit), 10 clear on match, 11 set on match. A channel is connected in "set" mode only while a
// step is scheduled; an idle channel is disconnected, so the compare match that comes every
// 65,536 ticks (262 ms) as the counter runs on makes no edge.
const fn com_shift(index: usize) -> u8 {
    if index == 0 { 6 } else { 4 }
}
const COM_SET: u8 = 0b11;
const COM_CLEAR: u8 = 0b10;

/// Sets up Timer1 and the driver lines: STEP low and disconnected from the timer, drivers
/// disabled, RESET released.
pub fn stepper_init() {
    #[cfg(feature = "atmega328p")]
    unsafe {
        // Outputs: PB0 HALF1, PB1 STEP1, PB2 STEP2, PB3 HALF2, PB4 EN1, PB5 EN2; PD2/PD3 DIR.
        reg!(PORTB).portb.modify(|r, w| w.bits(r.bits() & !0b0011_1111));
        reg!(PORTB).ddrb.modify(|r, w| w.bits(r.bits() | 0b0011_1111));
        reg!(PORTD).portd.modify(|r, w| w.bits(r.bits() & !0b0000_1100));
        reg!(PORTD).ddrd.modify(|r, w| w.bits(r.bits() | 0b0000_1100));
        reg!(TC1).tccr1a.write(|w| w.bits(0));
        reg!(TC1).tccr1b.write(|w| w.bits(0b011)); // clk/64, normal mode
    }
    #[cfg(any(feature = "atmega16", feature = "atmega32"))]
    unsafe {
        // PD2/PD3 DIR, PD4/PD5 STEP, PD6/PD7 EN; PB0–PB5 HALF, RESET, current; PB6/PB7 fault in
        // with pull-ups; PC6/PC7 HOME in with pull-ups.
        reg!(PORTD).portd.modify(|r, w| w.bits(r.bits() & !0b1111_1100));
        reg!(PORTD).ddrd.modify(|r, w| w.bits(r.bits() | 0b1111_1100));
        reg!(PORTB).portb.modify(|r, w| w.bits((r.bits() & !0b0011_0011) | 0b1100_1100));
        reg!(PORTB).ddrb.modify(|r, w| w.bits((r.bits() & !0b1100_0000) | 0b0011_1111));
        reg!(PORTC).portc.modify(|r, w| w.bits(r.bits() | 0b1100_0000));
        reg!(PORTC).ddrc.modify(|r, w| w.bits(r.bits() & !0b1100_0000));
        reg!(TC1).tccr1a.write(|w| w.bits(0));
        reg!(TC1).tccr1b.write(|w| w.bits(0b011));
    }
}

/// Sets motor `index`'s DIR line (high = clockwise); nothing in phase drive.
pub fn stepper_direction(index: usize, clockwise: bool) {
    if phase_winding(index).is_some() {
        return;
    }
    let bit = if index == 0 { 1 << 2 } else { 1 << 3 };
    unsafe {
        reg!(PORTD)
            .portd
            .modify(|r, w| w.bits(if clockwise { r.bits() | bit } else { r.bits() & !bit }));
    }
}

/// Schedules motor `index`'s next STEP edge `interval` ticks after its last one (`from_now`:
/// after the timer's present count instead, connecting the channel's compare output in "set"
/// mode: the line is low, as every pulse and every idle channel ends), and enables its compare
/// interrupt.
pub fn stepper_schedule(index: usize, interval: u16, from_now: bool) {
    let tc = reg!(TC1);
    unsafe {
        if index == 0 {
            let base = if from_now { tc.tcnt1.read().bits() } else { tc.ocr1a.read().bits() };
            tc.ocr1a.write(|w| w.bits(base.wrapping_add(interval)));
        } else {
            let base = if from_now { tc.tcnt1.read().bits() } else { tc.ocr1b.read().bits() };
            tc.ocr1b.write(|w| w.bits(base.wrapping_add(interval)));
        }
        if from_now && phase_winding(index).is_none() {
            let shift = com_shift(index);
            tc.tccr1a.modify(|r, w| w.bits((r.bits() & !(0b11 << shift)) | COM_SET << shift));
        }
        #[cfg(feature = "atmega328p")]
        {
            let bit = if index == 0 { 1 << 1 } else { 1 << 2 };
            if from_now {
                tc.tifr1.write(|w| w.bits(bit));
            }
            tc.timsk1.modify(|r, w| w.bits(r.bits() | bit));
        }
        #[cfg(any(feature = "atmega16", feature = "atmega32"))]
        {
            let bit = if index == 0 { 1 << 4 } else { 1 << 3 };
            if from_now {
                tc.tifr.write(|w| w.bits(bit));
            }
            tc.timsk.modify(|r, w| w.bits(r.bits() | bit));
        }
    }
}

/// Stops motor `index`'s compare interrupt.
pub fn stepper_halt(index: usize) {
    unsafe {
        #[cfg(feature = "atmega328p")]
        reg!(TC1)
            .timsk1
            .modify(|r, w| w.bits(r.bits() & !(if index == 0 { 1 << 1 } else { 1 << 2 })));
        #[cfg(any(feature = "atmega16", feature = "atmega32"))]
        reg!(TC1)
            .timsk
            .modify(|r, w| w.bits(r.bits() & !(if index == 0 { 1 << 4 } else { 1 << 3 })));
    }
}

/// Ends the STEP pulse the compare match raised: a forced compare in "clear" mode, then the
/// channel back in "set" mode when another step is scheduled (`armed`), else disconnected.
pub fn stepper_end_pulse(index: usize, armed: bool) {
    let tc = reg!(TC1);
    let shift = com_shift(index);
    unsafe {
        let a = tc.tccr1a.read().bits() & !(0b11 << shift);
        let after = if armed { a | COM_SET << shift } else { a };
        #[cfg(feature = "atmega328p")]
        {
            tc.tccr1a.write(|w| w.bits(a | COM_CLEAR << shift));
            tc.tccr1c.write(|w| w.bits(if index == 0 { 1 << 7 } else { 1 << 6 }));
            tc.tccr1a.write(|w| w.bits(after));
        }
        #[cfg(any(feature = "atmega16", feature = "atmega32"))]
        {
            // FOC1A/FOC1B are bits 3 and 2 of TCCR1A on these MCUs.
            let foc = if index == 0 { 1 << 3 } else { 1 << 2 };
            tc.tccr1a.write(|w| w.bits(a | COM_CLEAR << shift | foc));
            tc.tccr1a.write(|w| w.bits(after));
        }
    }
}

/// Sets motor `index`'s STEP line to `high` through its PORT bit: only while the channel is
/// disconnected from the timer (no move scheduled), for a single step.
pub fn stepper_step_line(index: usize, high: bool) {
    #[cfg(feature = "atmega328p")]
    let port = &reg!(PORTB).portb;
    #[cfg(feature = "atmega328p")]
    let bit: u8 = if index == 0 { 1 << 1 } else { 1 << 2 };
    #[cfg(any(feature = "atmega16", feature = "atmega32"))]
    let port = &reg!(PORTD).portd;
    #[cfg(any(feature = "atmega16", feature = "atmega32"))]
    let bit: u8 = if index == 0 { 1 << 5 } else { 1 << 4 };
    unsafe { port.modify(|r, w| w.bits(if high { r.bits() | bit } else { r.bits() & !bit })) };
}

/// The translator's static inputs (a motor in phase drive has none: its pins are phases).
pub fn stepper_driver(index: usize, enabled: bool, half_step: bool, reduced_current: bool) {
    if phase_winding(index).is_some() {
        return;
    }
    let put = |bits: u8, mask: u8, on: bool| if on { bits | mask } else { bits & !mask };
    #[cfg(feature = "atmega328p")]
    unsafe {
        let _ = reduced_current; // not wired on the ATmega328P
        let (enable, half) = if index == 0 { (1 << 4, 1 << 0) } else { (1 << 5, 1 << 3) };
        reg!(PORTB)
            .portb
            .modify(|r, w| w.bits(put(put(r.bits(), enable, enabled), half, half_step)));
    }
    #[cfg(any(feature = "atmega16", feature = "atmega32"))]
    unsafe {
        let enable = if index == 0 { 1 << 6 } else { 1 << 7 };
        // PORTD also holds the DIR lines, which the step interrupt writes.
        avr_device::interrupt::free(|_| {
            reg!(PORTD).portd.modify(|r, w| w.bits(put(r.bits(), enable, enabled)))
        });
        let (half, current) = if index == 0 { (1 << 0, 1 << 4) } else { (1 << 1, 1 << 5) };
        reg!(PORTB)
            .portb
            .modify(|r, w| w.bits(put(put(r.bits(), half, half_step), current, reduced_current)));
    }
}

/// How a motor in phase drive is wound (which of the seed's sequences drive it).
#[cfg_attr(not(feature = "phase-drive"), allow(dead_code))] // Reason: only that build has one.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Winding {
    /// Two windings, each driven both ways (an H bridge such as the L298 per winding):
    /// Tables 14 and 15, by the step mode.
    Bipolar,
    /// Four coils to a common supply (a ULN2003 or four transistors): Table 16. The seed has
    /// no half-step sequence for it: in half-step mode the motor moves every second step.
    Unipolar,
}

/// The motors driven through four phase outputs instead of a translator: none, or with the
/// `phase-drive` feature motor 1 bipolar and motor 2 unipolar (a compile-time choice until the
/// module selects a motor's drive at run time).
#[cfg(not(feature = "phase-drive"))]
const PHASE_WINDINGS: [Option<Winding>; 2] = [None, None];
/// See above.
#[cfg(feature = "phase-drive")]
const PHASE_WINDINGS: [Option<Winding>; 2] = [Some(Winding::Bipolar), Some(Winding::Unipolar)];

/// Motor `index`'s winding if it is in phase drive.
#[inline(always)]
pub fn phase_winding(index: usize) -> Option<Winding> {
    PHASE_WINDINGS[index & 1]
}

/// Puts `pattern` (bit 3 = 1a, 2 = 1b, 1 = 2a, 0 = 2b, `emr_ramp::phase_pattern`) on motor
/// `index`'s phase outputs: its translator pins STEP (1a), DIR (1b), HALF (2a) and ENABLE (2b).
/// Call with the interrupts off (the step interrupt writes the same ports).
///
/// | phase | ATmega328P motor 1 / 2 | ATmega16/32 motor 1 / 2 |
/// |---|---|---|
/// | 1a | PB1 / PB2 | PD5 / PD4 |
/// | 1b | PD2 / PD3 | PD2 / PD3 |
/// | 2a | PB0 / PB3 | PB0 / PB1 |
/// | 2b | PB4 / PB5 | PD6 / PD7 |
pub fn phase_output(index: usize, pattern: u8) {
    let at = |bit: u8, to: u8| if pattern & (1 << bit) != 0 { 1u8 << to } else { 0 };
    #[cfg(feature = "atmega328p")]
    unsafe {
        let (b, d, b_mask, d_mask) = if index == 0 {
            (at(3, 1) | at(1, 0) | at(0, 4), at(2, 2), 0b0001_0011, 0b0000_0100)
        } else {
            (at(3, 2) | at(1, 3) | at(0, 5), at(2, 3), 0b0010_1100, 0b0000_1000)
        };
        reg!(PORTB).portb.modify(|r, w| w.bits((r.bits() & !b_mask) | b));
        reg!(PORTD).portd.modify(|r, w| w.bits((r.bits() & !d_mask) | d));
    }
    #[cfg(any(feature = "atmega16", feature = "atmega32"))]
    unsafe {
        let (b, d, b_mask, d_mask) = if index == 0 {
            (at(1, 0), at(3, 5) | at(2, 2) | at(0, 6), 0b0000_0001, 0b0110_0100)
        } else {
            (at(1, 1), at(3, 4) | at(2, 3) | at(0, 7), 0b0000_0010, 0b1000_1000)
        };
        reg!(PORTB).portb.modify(|r, w| w.bits((r.bits() & !b_mask) | b));
        reg!(PORTD).portd.modify(|r, w| w.bits((r.bits() & !d_mask) | d));
    }
}

/// Pulses the driver's RESET line (≥ 1 µs low) where it is wired (a motor in phase drive has no
/// translator to reset).
pub fn stepper_reset(index: usize) {
    #[cfg(any(feature = "atmega16", feature = "atmega32"))]
    if phase_winding(index).is_none() {
        let bit = if index == 0 { 1 << 2 } else { 1 << 3 };
        unsafe {
            reg!(PORTB).portb.modify(|r, w| w.bits(r.bits() & !bit));
            avr_device::asm::delay_cycles(32);
            reg!(PORTB).portb.modify(|r, w| w.bits(r.bits() | bit));
        }
    }
    #[cfg(feature = "atmega328p")]
    let _ = index; // not wired: the firmware steps the translator home instead
}

/// The driver's HOME output where wired (high at the home state); none in phase drive.
pub fn stepper_home(index: usize) -> Option<bool> {
    #[cfg(any(feature = "atmega16", feature = "atmega32"))]
    {
        let bit = if index == 0 { 1 << 6 } else { 1 << 7 };
        phase_winding(index).is_none().then(|| reg!(PORTC).pinc.read().bits() & bit != 0)
    }
    #[cfg(feature = "atmega328p")]
    {
        let _ = index;
        None
    }
}

/// The driver's fault input (active low) where wired.
pub fn stepper_fault(index: usize) -> bool {
    #[cfg(any(feature = "atmega16", feature = "atmega32"))]
    {
        let bit = if index == 0 { 1 << 6 } else { 1 << 7 };
        reg!(PORTB).pinb.read().bits() & bit == 0
    }
    #[cfg(feature = "atmega328p")]
    {
        let _ = index;
        false
    }
}

/// Idle sleep until the next interrupt (SE and SM = idle in SMCR on the ATmega328P, in MCUCR on
/// the ATmega16/32); the CPU stops, the timers, the UART and the TWI run on.
pub fn idle() {
    #[cfg(feature = "atmega328p")]
    unsafe {
        reg!(CPU).smcr.write(|w| w.bits(1)); // SE, SM = 000 (idle)
        avr_device::asm::sleep();
        reg!(CPU).smcr.write(|w| w.bits(0));
    }
    #[cfg(any(feature = "atmega16", feature = "atmega32"))]
    unsafe {
        const SE: u8 = 1 << 6;
        const SM_MASK: u8 = 0b1011_0000;
        reg!(CPU).mcucr.modify(|r, w| w.bits((r.bits() & !SM_MASK) | SE));
        avr_device::asm::sleep();
        reg!(CPU).mcucr.modify(|r, w| w.bits(r.bits() & !SE));
    }
}
