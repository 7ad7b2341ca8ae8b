//! What the module says of itself: its identity, and the status (protocol §4.3) written in
//! place.

use emr_proto::{
    MAX_PAYLOAD, Mcu, ModuleState, MotorId, PROTOCOL_VERSION, Status, StatusFlags, status_field,
};

use crate::board::Board;
use crate::module::State;

/// What the firmware says of itself in the status.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Identity {
    /// The MCU it was built for.
    pub mcu: Mcu,
    /// Its version: major, minor, patch.
    pub firmware_version: [u8; 3],
}

impl Identity {
    /// No identity yet (MCU byte 0, version 0.0.0): [`Module::new`](crate::Module::new) of it is all zero bytes, so
    /// a `static` of it costs no program memory on the AVR. Set the real one with
    /// [`Module::set_identity`](crate::Module::set_identity) before [`Module::start`](crate::Module::start).
    pub const UNKNOWN: Self = Self { mcu: Mcu::Unknown(0), firmware_version: [0; 3] };

    /// The status bytes: the version, then the MCU's wire byte (protocol §4.3 bytes 1–4).
    pub(crate) const fn to_bytes(self) -> [u8; 4] {
        let [major, minor, patch] = self.firmware_version;
        [major, minor, patch, self.mcu.to_byte()]
    }
}

impl State {
    /// The status (protocol §4.3) into `payload`, in place at the positions of
    /// [`emr_proto::status_field`] (building a [`Status`] first would cost the AVR its copy);
    /// returns its length.
    #[inline(never)]
    pub(crate) fn status<B: Board>(&self, board: &mut B, payload: &mut [u8; MAX_PAYLOAD]) -> usize {
        use status_field as f;
        let moving = board.with_axis(MotorId::One, |a| a.is_moving())
            || board.with_axis(MotorId::Two, |a| a.is_moving());
        let state = match self.state {
            ModuleState::Ready if self.scan.running() => ModuleState::Scanning,
            ModuleState::Ready if moving => ModuleState::Moving,
            other => other,
        };
        let available = self.scan.available;
        let uptime_ms = board.now_ms().wrapping_sub(self.started_ms);
        let points = if available { self.scan.stored } else { 0 };
        // Byte by byte at constant positions: the AVR stores each at its address.
        let [v0, v1, v2, mcu] = self.identity;
        let [u0, u1, u2, u3] = uptime_ms.to_le_bytes();
        let [p0, p1] = points.to_le_bytes();
        let [t0, t1, t2, t3] = self.scan.last_ms.to_le_bytes();
        let [s0, s1] = self.counters.scan_end_sample.to_le_bytes();
        payload[f::PROTOCOL_VERSION] = PROTOCOL_VERSION;
        [payload[1], payload[2], payload[3], payload[f::MCU]] = [v0, v1, v2, mcu];
        payload[f::STATE] = state.to_byte();
        payload[f::RESET_CAUSE] = self.reset_cause.0;
        payload[f::FLAGS] = self.flags.with(StatusFlags::SCAN_AVAILABLE, available).0;
        [payload[8], payload[9], payload[10], payload[11]] = [u0, u1, u2, u3];
        payload[f::LAST_ERROR] = self.counters.last_error[0];
        payload[f::SLOTS].copy_from_slice(&self.images.slots.0);
        [payload[29], payload[30]] = [p0, p1];
        [payload[31], payload[32], payload[33], payload[34]] = [t0, t1, t2, t3];
        payload[f::SCAN_END] = self.counters.scan_end.to_byte();
        [payload[36], payload[37]] = [s0, s1];
        Status::LEN
    }
}

// The status fits the payload.
const _: () = assert!(Status::LEN <= MAX_PAYLOAD);
// The byte positions written one by one in `State::status`.
const _: () = {
    use status_field as f;
    assert!(f::FIRMWARE_VERSION.start == 1 && f::MCU == 4 && f::UPTIME_MS.start == 8);
    assert!(f::SCAN_POINTS.start == 29 && f::SCAN_MS.start == 31 && f::SCAN_END_SAMPLE.start == 36);
};
