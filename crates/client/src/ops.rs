//! The client's higher-level operations: scans with their ranges and maps, EEPROM access, image
//! uploads with the A/B commit protocol (`docs/eeprom.md` §3.2), all readings.

use std::ops::ControlFlow;
use std::time::{Duration, SystemTime};

use emr_eeprom::{Directory, directory, layout};
use emr_proto::request::{COMMIT_CHANGE_MODEL, EEPROM_READ_MAX, EEPROM_WRITE_MAX};
use emr_proto::{
    ErrorCode, FaultReport, GridKind, ModuleState, MotorCommand, MotorId, OptionCommand,
    RangeSample, Request, Response, ScanConfig, ScanEnd, ScanStarted, SensorId, Status,
};

use super::{ClientError, Scanner, Transport, duration_ms, unexpected};

fn no_scan() -> ClientError {
    ClientError::Unexpected { opcode: 'e', what: "no scan was started (start_scan first)".into() }
}

/// A finished scan, fetched from the module.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LocalScan {
    /// The configuration it ran with.
    pub config: ScanConfig,
    /// What the module said when it started.
    pub started: ScanStarted,
    /// The module's acquisition time, ms (status `scan_ms`).
    pub scan_ms: u32,
    /// The samples in order.
    pub samples: Vec<RangeSample>,
    /// The map, as the module packs it (protocol §3.8).
    pub grid: LocalGrid,
    /// The module's clock (status `uptime_ms`) at the first sample: the end of the scan, which
    /// lies between the last poll that saw it running and the first that saw it over (taken in
    /// the middle), less `scan_ms`.
    pub first_sample_uptime_ms: u32,
    /// The host's clock at the first sample: [`LocalScan::first_sample_uptime_ms`] carried over
    /// to the transport's clock ([`Transport::now`]: the wall clock, or a
    /// simulated module's) at the poll that saw the scan over. Uncertain by half the time between
    /// two polls (100 ms) and by how long a status request takes.
    pub first_sample_at: SystemTime,
}

impl LocalScan {
    /// Each sample's time after the first, in order: the acquisition's `scan_ms` spread evenly
    /// over the samples (the module measures at a steady pace).
    pub fn sample_offsets(&self) -> impl Iterator<Item = Duration> + '_ {
        let gaps = u64::try_from(self.samples.len().saturating_sub(1)).unwrap_or(u64::MAX).max(1);
        let scan_us = u64::from(self.scan_ms) * 1000;
        (0u64..).take(self.samples.len()).map(move |i| Duration::from_micros(i * scan_us / gaps))
    }

    /// The host's time of sample `index` ([`LocalScan::first_sample_at`] plus its offset).
    #[must_use]
    pub fn sample_time(&self, index: usize) -> Option<SystemTime> {
        self.sample_offsets().nth(index).map(|offset| self.first_sample_at + offset)
    }
}

/// A scan that was started and not fetched yet.
#[derive(Debug, Clone, Copy)]
pub(crate) struct PendingScan {
    config: ScanConfig,
    started: ScanStarted,
    /// The module's clock when it had started.
    start_uptime_ms: u32,
    /// The module's clock at the last poll that saw it running.
    last_running_uptime_ms: u32,
    /// The status read when it started, not yet handed out by a poll.
    fresh: Option<Status>,
}

/// Where a scan is, from one poll ([`Scanner::poll`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScanProgress {
    /// Whether the module has stopped scanning (complete, stopped, or ended by a fault).
    pub done: bool,
    /// Elapsed fraction of the module's estimate, 0 … 1.
    pub fraction: f64,
    /// The status the poll read.
    pub status: Status,
}

/// Who the module is and how it is ([`Scanner::info`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DeviceInfo {
    /// The status: protocol and firmware versions, MCU, state, reset cause, image slots.
    pub status: Status,
    /// Its health.
    pub health: Health,
}

/// The module's health: the latched faults and link counters (`f`, which clears the latches).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Health {
    /// The fault report.
    pub faults: FaultReport,
}

impl Health {
    /// Whether nothing is latched and no input is faulty.
    #[must_use]
    pub const fn is_ok(&self) -> bool {
        self.faults.flags.0 == 0 && self.faults.faulty_sensors == 0
    }
}

/// One scan after another ([`Scanner::scans`]); each item is a finished scan or the error that
/// ended it. It ends after an error.
pub struct Scans<'s, T: Transport> {
    scanner: &'s mut Scanner<T>,
    kind: GridKind,
    failed: bool,
}

impl<T: Transport> Iterator for Scans<'_, T> {
    type Item = Result<LocalScan, ClientError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.failed {
            return None;
        }
        let scan = self.scanner.scan(self.kind, |_| ControlFlow::Continue(()));
        self.failed = scan.is_err();
        Some(scan)
    }
}

/// A local map as the module sends it (protocol §3.8, §4.8).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LocalGrid {
    /// Cell format.
    pub kind: GridKind,
    /// Cells per row (along +x, the robot's right).
    pub width: u16,
    /// Rows (along +y, straight ahead).
    pub height: u16,
    /// Cell edge, mm.
    pub cell_mm: u16,
    /// Packed cells, least significant bits first.
    pub bytes: Vec<u8>,
}

/// A cell of a [`LocalGrid`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Cell {
    /// Nothing known (two-bit maps only; a one-bit map's empty cell is [`Cell::Free`]).
    Unknown,
    /// Free.
    Free,
    /// An obstacle.
    Occupied,
}

impl LocalGrid {
    /// The two-bit map (unknown / free / occupied) of `samples` on the geometry of the module's
    /// one-bit map `occupancy`, drawn here with the module's rasteriser (`emr_localmap`): the
    /// module serves only the one-bit map (protocol §3.8). Its occupied cells are the one-bit
    /// map's, bit for bit; the beams add the free cells. `offset_mm` is the head sensor's face
    /// from the turntable's axis (option 7, [`Scanner::head_offset_mm`]): each range is drawn
    /// that much further out, as the module draws its map.
    ///
    /// # Errors
    /// [`ClientError::Unexpected`] when the one-bit map's geometry is not a rasteriser's (a
    /// protocol mismatch).
    pub fn ternary_like(
        occupancy: &Self,
        samples: &[RangeSample],
        offset_mm: u8,
    ) -> Result<Self, ClientError> {
        let mismatch = |what: String| ClientError::Unexpected { opcode: 'g', what };
        // The map is 2·l_mmax / cell wide (docs/scanning.md), so l_mmax = width · cell / 2.
        let max_range_mm = u32::from(occupancy.width) * u32::from(occupancy.cell_mm) / 2;
        let rasteriser = u16::try_from(max_range_mm)
            .ok()
            .and_then(|max| emr_localmap::Rasteriser::try_new(max, occupancy.cell_mm).ok())
            .filter(|r| r.width_cells() == occupancy.width && r.height_cells() == occupancy.height)
            .ok_or_else(|| {
                mismatch(format!(
                    "a {} × {} map of {} mm cells fits no rasteriser",
                    occupancy.width, occupancy.height, occupancy.cell_mm
                ))
            })?;
        let len = usize::from(rasteriser.byte_len(emr_localmap::GridKind::Ternary));
        let mut grid = emr_localmap::TernaryGrid::try_new(rasteriser, vec![0u8; len])
            .map_err(|e| mismatch(format!("{e:?}")))?;
        for sample in samples {
            grid.insert(sample.angle_cdeg, sample.axis_range_mm(u16::from(offset_mm)));
        }
        Ok(Self {
            kind: GridKind::Ternary,
            width: occupancy.width,
            height: occupancy.height,
            cell_mm: occupancy.cell_mm,
            bytes: grid.as_bytes().to_vec(),
        })
    }

    /// The cell at column `x`, row `y`.
    #[must_use]
    pub fn cell(&self, x: u16, y: u16) -> Cell {
        let index = usize::from(y) * usize::from(self.width) + usize::from(x);
        match self.kind {
            GridKind::Occupancy => {
                let bit = self.bytes.get(index / 8).map_or(0, |b| b >> (index % 8) & 1);
                if bit == 1 { Cell::Occupied } else { Cell::Free }
            }
            GridKind::Ternary => {
                match self.bytes.get(index / 4).map_or(0, |b| b >> (2 * (index % 4)) & 3) {
                    1 => Cell::Free,
                    2 => Cell::Occupied,
                    _ => Cell::Unknown,
                }
            }
        }
    }

    /// The map as text, one character per cell, the top row the farthest ahead.
    #[must_use]
    pub fn to_text(&self) -> String {
        let mut out = String::new();
        for y in (0..self.height).rev() {
            for x in 0..self.width {
                out.push(match self.cell(x, y) {
                    Cell::Occupied => '#',
                    Cell::Free if self.kind == GridKind::Ternary => '.',
                    Cell::Free => ' ',
                    Cell::Unknown => ' ',
                });
            }
            out.push('\n');
        }
        out
    }

    /// Grey values for an image, row by row from the top (farthest) row: ROS map_server's
    /// trinary convention, 254 free, 0 occupied, 205 unknown.
    #[must_use]
    pub fn to_gray(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(usize::from(self.width) * usize::from(self.height));
        for y in (0..self.height).rev() {
            for x in 0..self.width {
                out.push(match self.cell(x, y) {
                    Cell::Occupied => 0,
                    Cell::Free => 254,
                    Cell::Unknown => 205,
                });
            }
        }
        out
    }
}

/// How to pick the bank an image goes into.
fn choose_bank(directory: &Directory, input: u8) -> Option<u8> {
    if let Some(bank) = directory.bank_of(input) {
        return Some(bank);
    }
    let used: Vec<u8> =
        directory.slots.iter().copied().filter(|&b| b != directory::NO_BANK).collect();
    (0..layout::BANK_COUNT).find(|bank| !used.contains(bank))
}

impl<T: Transport> Scanner<T> {
    /// `c` + config: sets the scan configuration; returns it as the module applied it.
    ///
    /// # Errors
    /// As [`Scanner::request`]; `BadArgument` detail 6 when the map would not fit.
    pub fn set_scan_config(&mut self, config: ScanConfig) -> Result<ScanConfig, ClientError> {
        match self.request(Request::SetScanConfig(config))?.response() {
            Response::ScanConfig(config) => Ok(config),
            other => Err(unexpected('c', &other)),
        }
    }

    /// `e`: starts a scan with the configuration in force and returns the module's
    /// announcement (points, estimated time). Fetch it with [`Scanner::grab_scan`].
    ///
    /// # Errors
    /// As [`Scanner::request`]; `Busy` while a scan runs.
    pub fn start_scan(&mut self) -> Result<ScanStarted, ClientError> {
        let config = self.scan_config()?;
        let started = match self.request(Request::Scan)?.response() {
            Response::ScanStarted(started) => started,
            other => return Err(unexpected('e', &other)),
        };
        let status = self.status()?;
        self.pending = Some(PendingScan {
            config,
            started,
            start_uptime_ms: status.uptime_ms,
            last_running_uptime_ms: status.uptime_ms,
            fresh: Some(status),
        });
        Ok(started)
    }

    /// One look at the scan [`Scanner::start_scan`] started: a status request (the first poll
    /// after the start uses the status the start read).
    ///
    /// # Errors
    /// As [`Scanner::request`]; [`ClientError::Unexpected`] when no scan was started.
    pub fn poll(&mut self) -> Result<ScanProgress, ClientError> {
        let mut pending = self.pending.ok_or_else(no_scan)?;
        let status = match pending.fresh.take() {
            Some(status) => status,
            None => self.status()?,
        };
        self.pending = Some(pending);
        let done = status.state != ModuleState::Scanning;
        if !done {
            pending.last_running_uptime_ms = status.uptime_ms;
            self.pending = Some(pending);
        }
        let elapsed_ms = status.uptime_ms.wrapping_sub(pending.start_uptime_ms);
        let estimate_ms = f64::from(pending.started.estimate_ms.max(1));
        let fraction = if done { 1.0 } else { (f64::from(elapsed_ms) / estimate_ms).min(1.0) };
        Ok(ScanProgress { done, fraction, status })
    }

    /// Whether the scan [`Scanner::start_scan`] started is over ([`Scanner::poll`]).
    ///
    /// # Errors
    /// As [`Scanner::poll`].
    pub fn is_done(&mut self) -> Result<bool, ClientError> {
        Ok(self.poll()?.done)
    }

    /// `m x`: stops the head, and with it a scan in either mode (step or continuous); the
    /// scan then ends as [`ScanEnd::Stopped`]. Harmless when no scan runs.
    ///
    /// # Errors
    /// As [`Scanner::request`].
    pub fn stop_scan(&mut self) -> Result<(), ClientError> {
        self.pending = None;
        self.motor(MotorId::One, MotorCommand::Stop)?;
        Ok(())
    }

    /// Waits at most `timeout` (the module's time) for the scan [`Scanner::start_scan`]
    /// started, then fetches its samples and its map of `kind`. On a timeout the scan goes on
    /// and can be grabbed again.
    ///
    /// # Errors
    /// As [`Scanner::request`]; [`ClientError::Timeout`] when it is not over in time,
    /// [`ClientError::ScanEnded`] when it ended without data.
    pub fn grab_scan(&mut self, timeout: Duration) -> Result<LocalScan, ClientError> {
        self.grab_scan_of(GridKind::Occupancy, timeout, |_| ControlFlow::Continue(()))
    }

    /// [`Scanner::grab_scan`] with the map of `kind`, and `progress` called with the elapsed
    /// fraction of the estimate after every poll: returning [`ControlFlow::Break`] stops the
    /// scan ([`Scanner::stop_scan`]) and ends in [`ClientError::Cancelled`].
    ///
    /// # Errors
    /// As [`Scanner::grab_scan`]; [`ClientError::Cancelled`].
    pub fn grab_scan_of(
        &mut self,
        kind: GridKind,
        timeout: Duration,
        mut progress: impl FnMut(f64) -> ControlFlow<()>,
    ) -> Result<LocalScan, ClientError> {
        let pending = self.pending.ok_or_else(no_scan)?;
        let budget_ms = duration_ms(timeout);
        // A module whose clock stalls must not keep the host here for ever: at most four
        // polls per 100 ms of budget.
        let mut polls_left = budget_ms / 25 + 1;
        let first = self.poll()?;
        let mut poll = first;
        while !poll.done {
            if progress(poll.fraction).is_break() {
                self.stop_scan()?;
                return Err(ClientError::Cancelled);
            }
            let waited_ms = poll.status.uptime_ms.wrapping_sub(first.status.uptime_ms);
            if u64::from(waited_ms) > budget_ms || polls_left == 0 {
                return Err(ClientError::Timeout {
                    opcode: 'e',
                    attempts: 1,
                    timeout_ms: budget_ms,
                });
            }
            polls_left -= 1;
            self.pause(Duration::from_millis(100))?;
            poll = self.poll()?;
        }
        let seen_over = self.transport.now();
        let last_running =
            self.pending.map_or(pending.last_running_uptime_ms, |p| p.last_running_uptime_ms);
        self.pending = None;
        let _ = progress(1.0);
        let status = poll.status;
        if status.scan_end != ScanEnd::Complete {
            return Err(ClientError::ScanEnded {
                end: status.scan_end,
                sample: status.scan_end_sample,
                points: pending.started.points,
            });
        }
        // The end lies between the last poll that saw the scan running and this one.
        let end_uptime_ms =
            last_running.wrapping_add(status.uptime_ms.wrapping_sub(last_running) / 2);
        let first_sample_uptime_ms = end_uptime_ms.wrapping_sub(status.scan_ms);
        let before_now =
            Duration::from_millis(u64::from(status.uptime_ms.wrapping_sub(first_sample_uptime_ms)));
        let first_sample_at = seen_over.checked_sub(before_now).unwrap_or(SystemTime::UNIX_EPOCH);
        let samples = self.ranges()?;
        let occupancy = self.module_grid()?;
        let grid = match kind {
            GridKind::Occupancy => occupancy,
            GridKind::Ternary => {
                LocalGrid::ternary_like(&occupancy, &samples, self.head_offset_mm()?)?
            }
        };
        Ok(LocalScan {
            config: pending.config,
            started: pending.started,
            scan_ms: status.scan_ms,
            samples,
            grid,
            first_sample_uptime_ms,
            first_sample_at,
        })
    }

    /// A whole scan: [`Scanner::start_scan`], then [`Scanner::grab_scan_of`] with the map of
    /// `kind` and a timeout of twice the module's estimate plus 10 s.
    ///
    /// # Errors
    /// As [`Scanner::grab_scan_of`].
    pub fn scan(
        &mut self,
        kind: GridKind,
        progress: impl FnMut(f64) -> ControlFlow<()>,
    ) -> Result<LocalScan, ClientError> {
        let started = self.start_scan()?;
        let timeout = Duration::from_millis(u64::from(started.estimate_ms) * 2 + 10_000);
        self.grab_scan_of(kind, timeout, progress)
    }

    /// One scan after another, each as [`Scanner::scan`] with the map of `kind`.
    pub fn scans(&mut self, kind: GridKind) -> Scans<'_, T> {
        Scans { scanner: self, kind, failed: false }
    }

    /// The module's identity and health in one call: `s`, then `f` (which clears the latched
    /// faults it reports).
    ///
    /// # Errors
    /// As [`Scanner::request`].
    pub fn info(&mut self) -> Result<DeviceInfo, ClientError> {
        let status = self.status()?;
        let faults = self.faults()?;
        Ok(DeviceInfo { status, health: Health { faults } })
    }

    /// Lets `duration` pass for the module (a simulated module runs on meanwhile); an event
    /// that arrives is noted.
    ///
    /// # Errors
    /// [`ClientError::Transport`] when the link fails.
    pub fn pause(&mut self, duration: Duration) -> Result<(), ClientError> {
        // Waiting for a frame that does not come is exactly a pause, on every transport.
        if let Some(frame) = self.transport.receive_frame(duration)? {
            self.note_event(&frame);
        }
        Ok(())
    }

    /// `r`, repeated: every sample of the last scan.
    ///
    /// # Errors
    /// As [`Scanner::request`]; `NoData` before the first scan.
    pub fn ranges(&mut self) -> Result<Vec<RangeSample>, ClientError> {
        let mut samples = Vec::new();
        loop {
            let first = u16::try_from(samples.len()).unwrap_or(u16::MAX);
            let reply = self.request(Request::Ranges { first })?;
            let Response::Ranges(chunk) = reply.response() else {
                return Err(unexpected('r', &reply.response()));
            };
            if chunk.is_empty() || usize::from(chunk.total) <= samples.len() {
                return Ok(samples);
            }
            samples.extend(chunk.samples());
            if samples.len() >= usize::from(chunk.total) {
                return Ok(samples);
            }
        }
    }

    /// The last scan's map of `kind`: the module's one-bit map (`g`, repeated), or the two-bit
    /// map drawn here from it and the ranges (`r`; [`LocalGrid::ternary_like`]).
    ///
    /// # Errors
    /// As [`Scanner::request`]; `NoData` before the first scan.
    pub fn grid(&mut self, kind: GridKind) -> Result<LocalGrid, ClientError> {
        let occupancy = self.module_grid()?;
        match kind {
            GridKind::Occupancy => Ok(occupancy),
            GridKind::Ternary => {
                let offset_mm = self.head_offset_mm()?;
                LocalGrid::ternary_like(&occupancy, &self.ranges()?, offset_mm)
            }
        }
    }

    /// The head sensor's face from the turntable's axis, mm (option 7), with which the module
    /// draws its local map; 0 from a module that does not know the option (it draws from the
    /// axis).
    ///
    /// # Errors
    /// As [`Scanner::request`], but for the refusal of an unknown key.
    pub fn head_offset_mm(&mut self) -> Result<u8, ClientError> {
        let key = emr_proto::request::option_key::HEAD_OFFSET_MM;
        match self.option(OptionCommand::Get { key }) {
            Ok(value) => Ok(u8::try_from(value).unwrap_or(u8::MAX)),
            Err(ClientError::Refused { reply, .. })
                if reply.code == emr_proto::ErrorCode::BadArgument && reply.detail == 0 =>
            {
                Ok(0)
            }
            Err(error) => Err(error),
        }
    }

    /// `g`, repeated: the module's one-bit map of its last scan.
    fn module_grid(&mut self) -> Result<LocalGrid, ClientError> {
        let kind = GridKind::Occupancy;
        let mut bytes = Vec::new();
        loop {
            let offset = u16::try_from(bytes.len()).unwrap_or(u16::MAX);
            let reply = self.request(Request::Grid { kind, offset })?;
            let Response::Grid(chunk) = reply.response() else {
                return Err(unexpected('g', &reply.response()));
            };
            bytes.extend_from_slice(chunk.data);
            if chunk.data.is_empty() || bytes.len() >= usize::from(chunk.total_bytes) {
                return Ok(LocalGrid {
                    kind,
                    width: chunk.width,
                    height: chunk.height,
                    cell_mm: chunk.cell_mm,
                    bytes,
                });
            }
        }
    }

    /// `y`: raw readings of all inputs (`u16::MAX` where there is no converter).
    ///
    /// # Errors
    /// As [`Scanner::request`].
    pub fn all_adc(&mut self) -> Result<Vec<u16>, ClientError> {
        match self.request(Request::AllAdc)?.response() {
            Response::AllAdc(values) => Ok(values.iter().collect()),
            other => Err(unexpected('y', &other)),
        }
    }

    /// `x`, repeated: `len` EEPROM bytes from `address`.
    ///
    /// # Errors
    /// As [`Scanner::request`].
    pub fn eeprom_read(&mut self, address: u16, len: usize) -> Result<Vec<u8>, ClientError> {
        let mut out = Vec::with_capacity(len);
        while out.len() < len {
            let at = address.wrapping_add(u16::try_from(out.len()).unwrap_or(0));
            let take = (len - out.len()).min(usize::from(EEPROM_READ_MAX));
            let reply = self.request(Request::EepromRead {
                address: at,
                len: u8::try_from(take).unwrap_or(1),
            })?;
            match reply.response() {
                Response::EepromData(data) => out.extend_from_slice(data),
                other => return Err(unexpected('x', &other)),
            }
        }
        Ok(out)
    }

    /// `u` then `w`, repeated: writes `data` at `address`, never crossing a 64-byte page.
    ///
    /// # Errors
    /// As [`Scanner::request`].
    pub fn eeprom_write(&mut self, address: u16, data: &[u8]) -> Result<(), ClientError> {
        self.request(Request::Unlock)?;
        let mut at = 0usize;
        while at < data.len() {
            let here = address.wrapping_add(u16::try_from(at).unwrap_or(0));
            let room = usize::from(layout::PAGE_BYTES - here % layout::PAGE_BYTES);
            let end = (at + room.min(EEPROM_WRITE_MAX)).min(data.len());
            self.request(Request::EepromWrite { address: here, data: &data[at..end] })?;
            at = end;
        }
        Ok(())
    }

    /// The module's current EEPROM directory (`docs/eeprom.md` §3), if it has one.
    ///
    /// # Errors
    /// As [`Scanner::request`].
    pub fn directory(&mut self) -> Result<Option<Directory>, ClientError> {
        let first = self.eeprom_read(layout::DIRECTORY[0], directory::RECORD_BYTES)?;
        let second = self.eeprom_read(layout::DIRECTORY[1], directory::RECORD_BYTES)?;
        Ok(Directory::select(Directory::parse(&first), Directory::parse(&second)).map(|(d, _)| d))
    }

    /// Uploads a network image for sensor input `sensor` (protocol §3.12): writes it into the
    /// inactive copy of the input's bank (or of a free bank), then commits it. `change_model`
    /// lets an input with a valid image of another sensor model take this one. Returns the bank.
    ///
    /// # Errors
    /// As [`Scanner::upload_shared`].
    pub fn upload(
        &mut self,
        image: &[u8],
        sensor: SensorId,
        change_model: bool,
    ) -> Result<u8, ClientError> {
        self.upload_shared(image, &[sensor], change_model)
    }

    /// Uploads one network image for several inputs of the same sensor model and ADC: one
    /// bank (the first input's, or a free one), one commit naming every input.
    ///
    /// # Errors
    /// As [`Scanner::request`]; the module's `BadImage` (detail 2: another model) when the image
    /// does not fit an input; [`ClientError::Unexpected`] for an invalid image, no input, or
    /// no free bank. The previous image stays in use on any error.
    pub fn upload_shared(
        &mut self,
        image: &[u8],
        sensors: &[SensorId],
        change_model: bool,
    ) -> Result<u8, ClientError> {
        let refuse = |what: String| ClientError::Unexpected { opcode: 'l', what };
        let parsed = emr_eeprom::NetworkImage::new_checked(image)
            .map_err(|e| refuse(format!("the image is not valid: {e}")))?;
        let first =
            sensors.first().ok_or_else(|| refuse("no sensor input to upload for".into()))?;
        let model = parsed.header().sensor_model;
        let directory = self.directory()?.unwrap_or(Directory::EMPTY);
        let bank = choose_bank(&directory, first.number())
            .ok_or_else(|| refuse("every EEPROM bank is in use".into()))?;
        let copy = directory.inactive_copy(bank);
        let address = layout::image_address(bank, copy).ok_or_else(|| refuse("bad bank".into()))?;
        self.eeprom_write(address, image)?;
        let flags = if change_model { COMMIT_CHANGE_MODEL } else { 0 };
        let inputs = sensors.iter().fold(0u32, |mask, s| mask | 1 << (s.number() - 1));
        self.request(Request::CommitImage { bank, model, inputs, flags })?;
        Ok(bank)
    }

    /// `o`: reads, sets or saves an option; returns its value.
    ///
    /// # Errors
    /// As [`Scanner::request`].
    pub fn option(&mut self, command: OptionCommand) -> Result<u16, ClientError> {
        match self.request(Request::Option(command))?.response() {
            Response::OptionValue { value, .. } => Ok(value),
            other => Err(unexpected('o', &other)),
        }
    }
}

/// Whether `error` says the module lacks a converter for the input.
#[must_use]
pub fn is_absent(error: &ClientError) -> bool {
    matches!(error, ClientError::Refused { reply, .. }
        if reply.code == ErrorCode::HardwareFault && reply.detail == emr_proto::FaultSource::Converter as u8)
}
