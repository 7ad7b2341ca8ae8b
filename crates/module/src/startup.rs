//! The start-up sequence (seed §6.6.2) and the start-up variables (`o 0xFF`; `docs/eeprom.md`
//! §5): the defaults, the EEPROM, the network images, then the stored configuration.

use emr_proto::{ErrorCode, ErrorReply, StatusFlags};

use crate::board::Board;
use crate::eeprom::Eeprom;
use crate::module::{Answer, State};
use crate::motion;
use crate::motors::{DriverLines, MOTORS, configure_axis};
use crate::options::Options;

impl State {
    /// The defaults, the EEPROM (polled: a reset may have caught it in a write cycle), the
    /// images and the motors' drivers. `scratch` (at least 48 bytes: a response buffer, unused
    /// before the first response) holds the default ramp's points on their way to the axes.
    pub(crate) fn start_up<B: Board>(&mut self, board: &mut B, scratch: &mut [u8]) {
        self.scan.config = crate::scan::DEFAULT_CONFIG;
        self.options = Options::DEFAULT;
        let present = Eeprom::new(board.bus()).is_present();
        self.flags = self.flags.with(StatusFlags::EEPROM_PRESENT, present);
        board.feed_watchdog();
        self.load_images(board);
        let points = scratch.get_mut(..4 * motion::DEFAULT_POINTS.1).unwrap_or(&mut []);
        board.default_ramp_points(points);
        for motor in MOTORS {
            let _ = configure_axis(board, motor, &motion::DEFAULT_RAMP, points);
            board.set_driver(motor, DriverLines::OFF);
        }
    }

    /// `o 0xFF`: stores the options, the scan configuration, the ramps and the drive modes as
    /// start-up variables.
    pub(crate) fn save_startup<B: Board>(&mut self, _board: &mut B) -> Answer {
        Err(ErrorReply::new(ErrorCode::NotImplemented, 0))
    }
}
