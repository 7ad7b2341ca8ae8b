//! The simulated module: a board model — room, sensors, steppers, EEPROM, converters,
//! energy — and the module's logic on it, behind the client's [`Transport`].
//!
//! Two backends run the module on one [`BoardModel`]:
//!
//! - [`Backend::Native`]: [`emr_module::Module`] compiled for the host ([`native`]), fast,
//!   always available;
//! - [`Backend::Avr`]: the firmware ELF in simavr ([`avr`], feature `avr`), cycle-exact.
//!
//! Both speak the protocol over a simulated UART, so the same [`emr_client::Scanner`] code
//! talks to them as to a serial port; `host/tests/sim_agreement.rs` checks that they answer
//! the same requests with the same bytes.
//!
//! # Time
//!
//! Simulated time is counted in cycles of the module's 16 MHz clock ([`clock`]); nothing
//! happens between calls. [`SimModule::run_for`] runs it forward; waiting for a response
//! ([`Transport::receive_frame`]) runs it until the response is out or the timeout — simulated,
//! not wall-clock — has passed.
//!
//! # Determinism
//!
//! Every random value (sensor noise, the warm-up's garbage) derives from
//! [`SimConfig::seed`] and what it belongs to ([`noise`]): a configuration run with the same
//! requests at the same simulated times gives the same bytes, run after run.
//!
//! ```
//! use std::time::Duration;
//! use emr_client::Scanner;
//! use emr_host::sim::{SimConfig, SimModule};
//! use emr_proto::SensorId;
//!
//! let sim = SimModule::new(SimConfig::default())?;
//! let mut scanner = Scanner::new(sim).with_timeout(Duration::from_secs(2));
//! let raw = scanner.adc(SensorId::HEAD)?;
//! let sim = scanner.transport_mut();
//! let range = sim.model().true_range_m(1);
//! println!("code {raw} for a wall at {range:?} m after {:?}", sim.elapsed());
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! [`Transport`]: emr_client::Transport

#[cfg(feature = "avr")]
pub mod avr;
#[cfg(feature = "avr")]
pub mod bare;
pub mod clock;
pub mod energy;
pub mod model;
pub mod native;
pub mod noise;
pub mod sharp;
pub mod stepper;

use std::cell::{Ref, RefCell, RefMut};
use std::collections::VecDeque;
use std::path::PathBuf;
use std::rc::Rc;
use std::time::Duration;

use emr_module::{Identity, parse_version_part};
use emr_proto::Mcu;

use crate::mapping::pose::{Pose, pose};
use crate::room::Room;
use emr_client::{FrameCollector, Transport, TransportError, uart_bytes};

pub use energy::{Energy, EnergyParams, EnergySplit};
pub use model::{BoardModel, HeadGeometry, ModelConfig, Mount, SensorMount};
pub use sharp::SharpParams;
pub use stepper::{Holding, StepperLimits, StepperState};

/// Which implementation of the module runs.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum Backend {
    /// `emr_module::Module` compiled for the host.
    #[default]
    Native,
    /// The firmware ELF in simavr (needs the `avr` feature).
    Avr {
        /// The ATmega328P ELF; the one `cargo xtask firmware` builds when `None`.
        firmware: Option<PathBuf>,
    },
}

/// Everything a simulated module is made of.
#[derive(Debug, Clone)]
pub struct SimConfig {
    /// The implementation of the module.
    pub backend: Backend,
    /// The room.
    pub room: Room,
    /// The robot's pose in it (REP 103: x east, y north, yaw counter-clockwise).
    pub pose: Pose,
    /// The seed of every random value.
    pub seed: u64,
    /// The EEPROM's contents (padded with `0xFF` to 32 KiB); `None`: an erased chip.
    pub eeprom: Option<Vec<u8>>,
    /// The EEPROM's write-protect pin.
    pub eeprom_write_protected: bool,
    /// The sensors and their inputs.
    pub sensors: Vec<SensorMount>,
    /// The PCF8591s on the bus, by k (address `0x48 + k`).
    pub converters: Vec<u8>,
    /// The turntable.
    pub head: HeadGeometry,
    /// The steppers' limits.
    pub stepper: StepperLimits,
    /// Supplies and currents.
    pub energy: EnergyParams,
}

impl SimConfig {
    /// The pose of [`SimConfig::default`]: the middle of the default room, facing east.
    #[must_use]
    pub fn default_pose() -> Pose {
        pose(1.5, 1.25, 0.0)
    }

    /// The board part of the configuration.
    #[must_use]
    pub fn model_config(&self) -> ModelConfig {
        ModelConfig {
            room: self.room.clone(),
            pose: self.pose,
            seed: self.seed,
            sensors: self.sensors.clone(),
            converters: self.converters.clone(),
            head: self.head,
            stepper: self.stepper,
            energy: self.energy,
            eeprom: self.eeprom.clone(),
            eeprom_write_protected: self.eeprom_write_protected,
        }
    }
}

impl Default for SimConfig {
    /// The native backend in the default room ([`Room::default`]) at
    /// [`SimConfig::default_pose`], seed 0, an erased EEPROM, the default sensors
    /// ([`SensorMount::defaults`]), one PCF8591 at `0x48`, the default head, stepper limits and
    /// supplies.
    fn default() -> Self {
        Self {
            backend: Backend::Native,
            room: Room::default(),
            pose: Self::default_pose(),
            seed: 0,
            eeprom: None,
            eeprom_write_protected: false,
            sensors: SensorMount::defaults(),
            converters: vec![0],
            head: HeadGeometry::default(),
            stepper: StepperLimits::default(),
            energy: EnergyParams::default(),
        }
    }
}

/// What can go wrong running a simulated module.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The `avr` backend was asked for, but this program was built without simavr.
    #[error("the avr backend needs emr-host built with `--features avr`")]
    AvrUnavailable,
    /// The firmware ELF could not be loaded.
    #[error("firmware: {0}")]
    Firmware(String),
    /// simavr stopped: the firmware crashed or slept with interrupts off.
    #[error("simavr: {0}")]
    Crashed(String),
    /// The module did not announce itself in time.
    #[error("no ready event from the module within {0} ms of simulated time")]
    NoReadyEvent(u64),
}

impl From<SimError> for TransportError {
    fn from(error: SimError) -> Self {
        Self::Simulator(error.to_string())
    }
}

/// The identity of the host build of the module: the MCU "host simulation" and this crate's
/// version.
#[must_use]
pub fn native_identity() -> Identity {
    Identity {
        mcu: Mcu::HostSimulation,
        firmware_version: [
            parse_version_part(env!("CARGO_PKG_VERSION_MAJOR")),
            parse_version_part(env!("CARGO_PKG_VERSION_MINOR")),
            parse_version_part(env!("CARGO_PKG_VERSION_PATCH")),
        ],
    }
}

enum Runner {
    Native(Box<native::NativeSim>),
    #[cfg(feature = "avr")]
    Avr(Box<avr::AvrSim>),
}

/// A simulated module: the board model and a backend running the module on it.
///
/// It is a [`Transport`]: wrap it in a [`emr_client::Scanner`] to talk to it. Between
/// requests, [`SimModule::run_for`] lets simulated time pass; [`SimModule::model`] shows the
/// ground truth (head angle, true ranges, steppers, energy, EEPROM).
pub struct SimModule {
    runner: Runner,
    model: Rc<RefCell<BoardModel>>,
    collector: FrameCollector,
    frames: VecDeque<Vec<u8>>,
    /// The module's UART bytes as sent, once [`SimModule::take_output_bytes`] was called.
    raw_output: Option<Vec<u8>>,
    backend: Backend,
    /// The wall clock when the board was built: [`Transport::now`] is it plus the simulated
    /// time.
    epoch: std::time::SystemTime,
}

impl std::fmt::Debug for SimModule {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimModule")
            .field("backend", &self.backend)
            .field("now_cycles", &self.now_cycles())
            .finish_non_exhaustive()
    }
}

/// How long [`SimModule::new`] waits for the ready event, simulated ms.
pub const READY_TIMEOUT_MS: u64 = 5_000;

impl SimModule {
    /// Builds the board, powers it on and runs until the module has announced itself. The
    /// ready event stays queued: the first [`Transport::receive_frame`] returns it (a
    /// [`emr_client::Scanner`] counts it as the module's start).
    ///
    /// # Errors
    /// [`SimError`]: the avr backend is unavailable, its firmware cannot be loaded or crashes,
    /// or no ready event comes within [`READY_TIMEOUT_MS`].
    pub fn new(config: SimConfig) -> Result<Self, SimError> {
        let model = Rc::new(RefCell::new(BoardModel::new(&config.model_config())));
        let runner = match &config.backend {
            Backend::Native => Runner::Native(Box::new(native::NativeSim::boot(
                Rc::clone(&model),
                native_identity(),
            ))),
            #[cfg(feature = "avr")]
            Backend::Avr { firmware } => {
                let elf = firmware.clone().unwrap_or_else(|| {
                    crate::sim::bare::default_firmware(emr_avrsim::Mcu::Atmega328p)
                });
                Runner::Avr(Box::new(avr::AvrSim::load(Rc::clone(&model), &elf)?))
            }
            #[cfg(not(feature = "avr"))]
            Backend::Avr { .. } => return Err(SimError::AvrUnavailable),
        };
        let mut sim = Self {
            runner,
            model,
            collector: FrameCollector::default(),
            frames: VecDeque::new(),
            raw_output: None,
            epoch: std::time::SystemTime::now(),
            backend: config.backend,
        };
        let deadline = sim.now_cycles() + READY_TIMEOUT_MS * clock::CYCLES_PER_MS;
        while sim.frames.is_empty() {
            if sim.now_cycles() >= deadline {
                return Err(SimError::NoReadyEvent(READY_TIMEOUT_MS));
            }
            sim.run_until(sim.now_cycles() + clock::CYCLES_PER_MS)?;
        }
        Ok(sim)
    }

    /// The backend this module runs on.
    #[must_use]
    pub const fn backend(&self) -> &Backend {
        &self.backend
    }

    /// Simulated time since power-on, cycles.
    #[must_use]
    pub fn now_cycles(&self) -> u64 {
        match &self.runner {
            Runner::Native(native) => native.now(),
            #[cfg(feature = "avr")]
            Runner::Avr(avr) => avr.now(),
        }
    }

    /// Simulated time since power-on.
    #[must_use]
    pub fn elapsed(&self) -> Duration {
        clock::duration_from_cycles(self.now_cycles())
    }

    /// Runs simulated time forward to `cycles` (nothing happens if it has passed).
    ///
    /// # Errors
    /// [`SimError::Crashed`] when simavr stops.
    pub fn run_until(&mut self, cycles: u64) -> Result<(), SimError> {
        match &mut self.runner {
            Runner::Native(native) => native.run_until(cycles),
            #[cfg(feature = "avr")]
            Runner::Avr(avr) => avr.run_until(cycles)?,
        }
        self.collect();
        Ok(())
    }

    /// Runs simulated time forward by `duration`.
    ///
    /// # Errors
    /// As [`SimModule::run_until`].
    pub fn run_for(&mut self, duration: Duration) -> Result<(), SimError> {
        let target = self.now_cycles().saturating_add(clock::cycles_from_duration(duration));
        self.run_until(target)
    }

    fn collect(&mut self) {
        let bytes = match &mut self.runner {
            Runner::Native(native) => native.take_output(),
            #[cfg(feature = "avr")]
            Runner::Avr(avr) => avr.take_output(),
        };
        match &mut self.raw_output {
            Some(raw) => raw.extend(bytes),
            None => self.frames.extend(self.collector.push(&bytes)),
        }
    }

    /// Sends raw UART bytes to the module (COBS framing is the caller's), paced at the line's
    /// rate from now on.
    pub fn send_bytes(&mut self, bytes: &[u8]) {
        match &mut self.runner {
            Runner::Native(native) => native.send(bytes),
            #[cfg(feature = "avr")]
            Runner::Avr(avr) => avr.send(bytes),
        }
    }

    /// The raw UART bytes the module has sent since the last call, without running time: for
    /// a byte-level bridge (a pseudo-terminal, an `embedded-io` port). The first call switches
    /// the module to bytes: frames collected and not taken yet come first, as the module sent
    /// them, and [`SimModule::take_frame`] and [`Transport::receive_frame`] see nothing from
    /// then on.
    pub fn take_output_bytes(&mut self) -> Vec<u8> {
        if self.raw_output.is_none() {
            let mut raw: Vec<u8> = self.frames.drain(..).flat_map(|f| uart_bytes(&f)).collect();
            // Bytes of a frame the collector holds half-way are lost: the client repeats.
            self.collector = FrameCollector::default();
            raw.extend(self.drain_runner());
            self.raw_output = Some(raw);
        }
        self.collect();
        self.raw_output.as_mut().map(std::mem::take).unwrap_or_default()
    }

    fn drain_runner(&mut self) -> Vec<u8> {
        match &mut self.runner {
            Runner::Native(native) => native.take_output(),
            #[cfg(feature = "avr")]
            Runner::Avr(avr) => avr.take_output(),
        }
    }

    /// The next complete frame the module has sent, if any, without running time.
    pub fn take_frame(&mut self) -> Option<Vec<u8>> {
        self.collect();
        self.frames.pop_front()
    }

    /// The board model: the ground truth.
    ///
    /// # Panics
    /// If called while the model is borrowed mutably, which only this type's own methods do
    /// and never across a return.
    #[must_use]
    pub fn model(&self) -> Ref<'_, BoardModel> {
        self.model.borrow()
    }

    /// The board model, to change (move the robot, set the EEPROM's write protect).
    ///
    /// # Panics
    /// As [`SimModule::model`].
    pub fn model_mut(&mut self) -> RefMut<'_, BoardModel> {
        self.model.borrow_mut()
    }

    /// The energy account so far.
    #[must_use]
    pub fn energy(&self) -> Energy {
        self.model.borrow().energy()
    }

    /// The head's true angle, degrees clockwise from the robot's forward axis.
    #[must_use]
    pub fn head_angle_deg(&self) -> f64 {
        self.model.borrow().head_angle_deg()
    }

    /// The true range along the beam of the sensor on `input`, metres.
    #[must_use]
    pub fn true_range_m(&self, input: u8) -> Option<f64> {
        self.model.borrow().true_range_m(input)
    }

    /// Stepper `motor`'s true state (0 is the head's).
    #[must_use]
    pub fn stepper(&self, motor: usize) -> Option<StepperState> {
        self.model.borrow().stepper(motor)
    }

    /// The EEPROM's contents now.
    #[must_use]
    pub fn eeprom_contents(&self) -> Vec<u8> {
        self.model.borrow().eeprom().memory.clone()
    }

    /// Moves the robot.
    pub fn set_pose(&mut self, pose: Pose) {
        self.model.borrow_mut().set_pose(pose);
    }

    /// Whether the native backend's step timers run (`None` for the avr backend, whose timer
    /// state is inside the firmware).
    #[must_use]
    pub fn motors_moving(&self) -> Option<bool> {
        match &self.runner {
            Runner::Native(native) => Some(native.moving()),
            #[cfg(feature = "avr")]
            Runner::Avr(_) => None,
        }
    }

    /// The simulated MCU of the avr backend.
    #[cfg(feature = "avr")]
    pub fn avr(&mut self) -> Option<&mut emr_avrsim::Avr> {
        match &mut self.runner {
            Runner::Native(_) => None,
            Runner::Avr(avr) => Some(avr.avr()),
        }
    }

    /// Cuts the board's power and brings it back: the MCU restarts from power-on (its RAM
    /// lost), the EEPROM keeps its contents and answers again. The ready event follows as
    /// after [`SimModule::new`]; frames not yet received are dropped.
    pub fn power_cycle(&mut self) {
        self.model.borrow_mut().power_on_eeprom();
        match &mut self.runner {
            Runner::Native(native) => {
                let _ = native.take_output();
                native.power_cycle();
            }
            #[cfg(feature = "avr")]
            Runner::Avr(avr) => {
                let _ = avr.take_output();
                avr.power_cycle();
            }
        }
        self.frames.clear();
        self.collector = FrameCollector::default();
    }

    /// The room.
    #[must_use]
    pub fn room(&self) -> Room {
        self.model.borrow().room().clone()
    }
}

impl Transport for SimModule {
    fn send_frame(&mut self, raw: &[u8]) -> Result<(), TransportError> {
        self.send_bytes(&uart_bytes(raw));
        Ok(())
    }

    /// Runs simulated time until a frame is complete or `timeout` (simulated) has passed.
    fn receive_frame(&mut self, timeout: Duration) -> Result<Option<Vec<u8>>, TransportError> {
        let deadline = self.now_cycles().saturating_add(clock::cycles_from_duration(timeout));
        loop {
            if let Some(frame) = self.take_frame() {
                return Ok(Some(frame));
            }
            let now = self.now_cycles();
            if now >= deadline {
                return Ok(None);
            }
            self.run_until(deadline.min(now + clock::CYCLES_PER_MS))?;
        }
    }

    /// The wall clock at the board's start plus the simulated time since.
    fn now(&self) -> std::time::SystemTime {
        self.epoch + self.elapsed()
    }
}
