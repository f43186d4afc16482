//! The force-control cascade, one servo tick at a time:
//!
//! ```text
//!  r ─► force PI ──z_cmd──► position PID ─u─► limiter ─u_a─► delay ─► plant ─┬─► z ─► encoder ─┐
//!        ▲  (every D ticks)      ▲                                            └─► F ─► AAF ─► A/D ┐
//!        │                       └──────────────── z_meas ◄──────────────────────────────────────┘│
//!        └──────────────────────────────────── F_meas ◄────────────────────────────────────────────┘
//! ```
//!
//! # One tick `k` (time `t = k·T`)
//!
//! 1. Sense: the A/D samples the (filtered) sensor signal, adds seeded noise
//!    and quantizes; the encoder reports `floor(z·counts/mm)`.
//! 2. Every `decimation` ticks the force PI runs on the measured force and
//!    sets the position command `z_cmd` (mm).
//! 3. The position PID turns `z_cmd − z_meas` into a voltage, the limiter
//!    (rails, winding power with back-EMF at the present speed) cuts it, and
//!    the PID's integrator is committed with the applied voltage. When the
//!    limiter acted (or the PID's own output clamp, which is a rail of the
//!    amplifier command and is flagged as one), the force PI's last step is
//!    committed with the position
//!    command the inner loop could really follow
//!    ([`Pid::realizable_setpoint`]): anti-windup through both loops.
//! 4. The applied voltage enters a delay line of `computation_delay` ticks
//!    (the one-sample computation delay of a real servo); what leaves it is
//!    cut again by the amplifier's current and power band around the
//!    back-EMF at the present speed (the speed has moved since the limiter
//!    saw it), and held over the period (ZOH) while the plant advances
//!    exactly.
//!
//! With [`InnerLoop::Direct`] the actuator is an identified position-loop
//! block taking `z_cmd` itself; with a linear contact spring, no filter, no
//! noise, no quantization and no delay this is the paper's Figure 5 block
//! diagram, on the same code.

use crate::adc::{AdcChannel, AdcScale};
use crate::error::{check, ConfigError, Requirement};
use crate::limit::{flags as lf, Limiter, LimiterConfig, LimiterState};
use crate::noise::Rng;
use crate::pid::{Pid, PidConfig, PidState};
use crate::plant::{Actuator, GapSensor, GapSensorConfig, GapSensorState, Plant, PlantConfig, PlantState};

/// Longest computation delay, servo ticks.
pub const MAX_DELAY: usize = 4;

/// Longest delay of the force PI's output, force-loop periods.
pub const MAX_FORCE_DELAY: usize = 4;

// The delay lines index their rings modulo these: powers of two, so that is a mask.
const _: () = assert!(MAX_DELAY.is_power_of_two() && MAX_FORCE_DELAY.is_power_of_two());

/// Bits of [`TickRecord::fault_flags`].
pub mod faults {
    /// The position PID had a non-finite input (the limiter output 0 V).
    pub const POSITION_PID: u8 = 1 << 0;
    /// The limiter faulted on a non-finite command or speed.
    pub const LIMITER: u8 = 1 << 1;
    /// The force sample clipped at the A/D full scale.
    pub const ADC_CLIPPED: u8 = 1 << 2;
    /// The force PI had a non-finite input; the command was held.
    pub const FORCE_PI: u8 = 1 << 3;
    /// A non-finite position command (held at the last one), or a voltage
    /// drive asked of an actuator block (it takes positions).
    pub const DRIVE: u8 = 1 << 4;
}

/// What drives the cascade in a tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Drive {
    /// The closed force loop with this reference, N.
    Force(f64),
    /// The force loop open: this position command, mm, goes to the position
    /// loop (or the block): position-loop identification.
    Position(f64),
    /// A commanded trajectory point: position (mm), velocity (mm/s) and
    /// acceleration (mm/s²) for the position PID's feed-forward terms (PMAC
    /// jogs and moves).
    Move {
        /// Commanded position, mm.
        position: f64,
        /// Commanded velocity, mm/s.
        velocity: f64,
        /// Commanded acceleration, mm/s².
        acceleration: f64,
    },
    /// Both loops open: this voltage, V, goes through the limiter to the
    /// motor: open-loop identification (the PMAC's `O` command).
    Voltage(f64),
}

impl Drive {
    fn mode(self) -> u8 {
        match self {
            Drive::Force(_) => 0,
            Drive::Position(_) | Drive::Move { .. } => 1,
            Drive::Voltage(_) => 2,
        }
    }
}

/// The force sensor's A/D side.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorConfig {
    /// Noise at the A/D input, N rms (0 = none).
    pub noise_rms_n: f64,
    /// A/D resolution in bits, 2..=31; 0 = no quantization.
    pub adc_bits: u32,
    /// A/D full scale, ± sensor units (N at unit sensor gain): the force at
    /// which it clips is `adc_range_n / plant.sensor_gain` (see [`AdcScale`]).
    pub adc_range_n: f64,
}

/// The displacement (gap) sensor and its A/D: a second analog channel, the
/// same chain as the force's ([`GapSensor`] for its analog side,
/// [`AdcChannel`] for noise and conversion). It only measures: nothing in the
/// cascade feeds back from it, and its noise has its own generator, so fitting
/// it leaves every force record as it was, bit for bit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GapChannelConfig {
    /// Sensor gain, offset and anti-aliasing filter.
    pub sensor: GapSensorConfig,
    /// Noise at the A/D input, mm rms (0 = none).
    pub noise_rms_mm: f64,
    /// A/D resolution in bits, 2..=31; 0 = no quantization.
    pub adc_bits: u32,
    /// A/D full scale, ± sensor units (mm at unit gain): the gap at which it
    /// clips is `adc_range_mm / gain`.
    pub adc_range_mm: f64,
}

/// What the gap channel's noise generator is seeded with: the cascade's seed
/// with these bits flipped, a stream of its own.
pub const GAP_SEED_SALT: u64 = 0x6761_705F_7365_6E73; // "gap_sens"

/// The loop between the position command and the actuator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum InnerLoop {
    /// Position PID on the encoder, amplifier limiter, motor
    /// ([`Actuator::Motor`]).
    Position {
        /// PID from position error (mm) to voltage (V); its period must be
        /// the servo period.
        pid: PidConfig,
        /// Amplifier limits; its back-EMF constant is taken from the motor.
        limiter: LimiterConfig,
        /// Encoder resolution, counts/mm (0 = ideal, unquantized).
        counts_per_mm: f64,
        /// Time constant of a first-order smoothing of the position command
        /// ahead of the PID, s (0 = none). The PMAC's move smoothing plays
        /// this part: behind a fast servo it makes the closed position loop
        /// look like the paper's identified `19.5/(s + 23.4)`.
        command_filter_s: f64,
    },
    /// The actuator is an identified closed position loop
    /// ([`Actuator::Block`]) driven by the position command directly.
    Direct {
        /// Encoder resolution of the reported position, counts/mm (0 =
        /// ideal): the block's position is read as `floor(z·counts/mm)`, as
        /// the motor's is (it does not feed back: the block is closed).
        counts_per_mm: f64,
    },
}

/// Everything a [`Cascade`] is built from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CascadeConfig {
    /// The rig.
    pub plant: PlantConfig,
    /// The force A/D.
    pub sensor: SensorConfig,
    /// Force PI from force error (N) to position command (mm); its period
    /// must be `decimation` servo periods.
    pub force_pi: PidConfig,
    /// Servo ticks per force-loop step (≥ 1).
    pub decimation: u32,
    /// Position loop.
    pub inner: InnerLoop,
    /// Servo ticks between computing and applying the actuator command.
    pub computation_delay: u32,
    /// Force-loop periods between the force sample and the position command
    /// the PI makes of it (≤ [`MAX_FORCE_DELAY`]). A host that sends each
    /// target on the line that also reads the next force sample applies
    /// `u[k]` one period after sampling the force it came from: 1. The PI's
    /// output is then `z_cmd[k] = PI(e[k − d])`, a `z^-d` in the loop.
    pub force_delay: u32,
    /// The force loop runs on the controller, in the real-time interrupt
    /// after the servo update (a PMAC's PLC 0): the smoothed command it
    /// writes, `z_ref[k] = z_ref[k−1] + α (z_cmd[k] − z_ref[k−1])`, reaches
    /// the position PID at the next servo cycle, `k + 1`. The force PI then
    /// knows nothing of the amplifier's rails: it is clamped by its own
    /// output limits only (no tracking of the limiter), as a PLC is.
    /// `false`: the command reaches the PID in the tick it is made.
    pub force_output_next_tick: bool,
    /// Seed of the sensor noise.
    pub seed: u64,
    /// The displacement sensor, if fitted.
    pub gap: Option<GapChannelConfig>,
}

/// Validated cascade.
#[derive(Debug, Clone, PartialEq)]
pub struct Cascade {
    cfg: CascadeConfig,
    plant: Plant,
    force_pi: Pid,
    inner: Inner,
    adc: AdcChannel,
    gap: Option<(GapSensor, AdcChannel)>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Inner {
    Position { pid: Pid, limiter: Limiter, counts_per_mm: f64, resistance_ohm: f64, back_emf: f64, alpha: f64 },
    Direct { counts_per_mm: f64 },
}

/// The encoder's reading of position `z_mm`: `(counts, position)` with
/// counts `floor(z·counts/mm)` and the position they stand for, mm; the true
/// position and 0 counts for an ideal encoder (`counts_per_mm = 0`).
fn encoder(z_mm: f64, counts_per_mm: f64) -> (i64, f64) {
    if counts_per_mm > 0.0 {
        let c = libm::floor(z_mm * counts_per_mm);
        (c as i64, c / counts_per_mm)
    } else {
        (0, z_mm)
    }
}

fn check_counts(counts_per_mm: f64) -> Result<f64, ConfigError> {
    if counts_per_mm.is_finite() && counts_per_mm >= 0.0 {
        Ok(counts_per_mm)
    } else {
        Err(ConfigError::new("inner.counts_per_mm", counts_per_mm, Requirement::NonNegative))
    }
}

/// Mutable state of a cascade run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CascadeState {
    plant: PlantState,
    force_pi: PidState,
    position_pid: PidState,
    limiter: LimiterState,
    rng: Rng,
    // the next force and gap samples' noise deviates, drawn a tick ahead
    // (AdcChannel::sample_ahead)
    noise_ahead: f64,
    gap_noise_ahead: f64,
    gap: GapSensorState,
    gap_rng: Rng,
    k: u64,
    // k modulo the decimation, counted so that a tick needs no division
    phase: u32,
    z_cmd: f64,
    z_ref: f64,
    w_prev: f64,
    delay: [f64; MAX_DELAY],
    delay_head: usize,
    // force PI outputs not yet applied, oldest at force_head
    force_queue: [f64; MAX_FORCE_DELAY],
    force_head: usize,
    mode: u8,
    faults: InjectedFaults,
}

/// Faults put into a run on purpose (reliability tests of the virtual PMAC).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct InjectedFaults {
    /// Added to the encoder's position, mm (a glitch burst is a step here).
    pub encoder_offset_mm: f64,
    /// When set, the A/D keeps reporting this code (a stuck sensor).
    pub adc_stuck_code: Option<i64>,
    /// Extra noise at the A/D input, N rms (a noisy sensor).
    pub extra_noise_rms_n: f64,
}

impl CascadeState {
    /// Ticks run so far.
    pub fn ticks(&self) -> u64 {
        self.k
    }
    /// The faults injected into this run.
    pub fn faults(&self) -> &InjectedFaults {
        &self.faults
    }
    /// Inject faults (see [`InjectedFaults`]); `InjectedFaults::default()`
    /// clears them.
    pub fn inject(&mut self, faults: InjectedFaults) {
        self.faults = faults;
    }
    /// The position PID's state.
    pub fn position_pid(&self) -> &PidState {
        &self.position_pid
    }
    /// The force PI's state.
    pub fn force_pi(&self) -> &PidState {
        &self.force_pi
    }
}

/// What happened in one tick; everything is at the tick's start time except
/// the applied voltage, which is held over the coming period.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TickRecord {
    /// Time, s.
    pub t_s: f64,
    /// Force reference, N.
    pub reference_n: f64,
    /// True contact force, N.
    pub force_n: f64,
    /// Force at the A/D input, after the anti-aliasing filter, N (sensor
    /// reading divided by its gain, offset included).
    pub force_filtered_n: f64,
    /// Force as the A/D reports it (noise, quantization), N.
    pub force_measured_n: f64,
    /// The A/D code.
    pub adc_code: i64,
    /// True gap between tool and workpiece, `surface − z`, mm (negative when
    /// pressed in; 0 without a displacement sensor: records compare equal).
    pub gap_mm: f64,
    /// The gap as its A/D reports it (filter, offset, noise, quantization),
    /// mm (0 without a displacement sensor).
    pub gap_measured_mm: f64,
    /// The gap A/D's code (0 without a displacement sensor).
    pub gap_code: i64,
    /// True tool position, mm.
    pub position_mm: f64,
    /// True tool velocity, mm/s.
    pub velocity_mm_s: f64,
    /// Encoder position, mm.
    pub position_measured_mm: f64,
    /// Encoder count.
    pub encoder_counts: i64,
    /// Position command from the force PI, mm.
    pub position_command_mm: f64,
    /// Position PID output, V (NaN for a direct block).
    pub voltage_command_v: f64,
    /// Voltage on the motor over the coming period, V (NaN for a block).
    pub voltage_applied_v: f64,
    /// Winding current, A (NaN for a block).
    pub current_a: f64,
    /// Winding power `i²R`, W (NaN for a block).
    pub power_w: f64,
    /// Limiter flags of the command computed this tick ([`crate::limit::flags`]);
    /// the position PID's own output clamp shows as the rail it holds
    /// (`VOLTAGE_HIGH` / `VOLTAGE_LOW`), and the amplifier's cut of the
    /// delayed voltage as it is applied is included.
    pub limit_flags: u8,
    /// [`faults`] bits.
    pub fault_flags: u8,
    /// In contact at this tick.
    pub contact: bool,
    /// The force PI ran at this tick.
    pub force_update: bool,
}

impl Cascade {
    /// Validate the whole cascade.
    ///
    /// # Errors
    /// When a part is invalid, the force PI period is not `decimation` servo
    /// periods, the position PID period is not the servo period, or the
    /// inner loop does not fit the actuator.
    pub fn new(cfg: CascadeConfig) -> Result<Self, ConfigError> {
        let plant = Plant::new(cfg.plant)?;
        let dt = cfg.plant.dt_s;
        if cfg.decimation == 0 {
            return Err(ConfigError::new("cascade.decimation", 0.0, Requirement::GreaterThan(0.0)));
        }
        let pi_dt = dt * cfg.decimation as f64;
        if (cfg.force_pi.dt_s - pi_dt).abs() > 1e-9 * pi_dt {
            return Err(ConfigError::new(
                "force_pi.dt_s",
                cfg.force_pi.dt_s,
                Requirement::Consistent("must be decimation × the servo period"),
            ));
        }
        let force_pi = Pid::new(cfg.force_pi)?;
        if cfg.computation_delay as usize > MAX_DELAY {
            return Err(ConfigError::new(
                "cascade.computation_delay",
                cfg.computation_delay as f64,
                Requirement::InRange(0.0, MAX_DELAY as f64),
            ));
        }
        if cfg.force_delay as usize > MAX_FORCE_DELAY {
            return Err(ConfigError::new(
                "cascade.force_delay",
                cfg.force_delay as f64,
                Requirement::InRange(0.0, MAX_FORCE_DELAY as f64),
            ));
        }
        let adc = AdcChannel::new(
            AdcScale::new(cfg.sensor.adc_bits, cfg.sensor.adc_range_n, cfg.plant.sensor_gain)?,
            cfg.sensor.noise_rms_n,
            "sensor.noise_rms_n",
        )?;
        let gap = match cfg.gap {
            Some(g) => {
                let sensor = GapSensor::new(&plant, g.sensor)?;
                let scale = AdcScale::new(g.adc_bits, g.adc_range_mm, g.sensor.gain).map_err(|e| ConfigError {
                    field: match e.field {
                        "adc.bits" => "displacement_sensor.adc_bits",
                        "adc.range_n" => "displacement_sensor.adc_range_mm",
                        _ => "displacement_sensor.gain",
                    },
                    ..e
                })?;
                Some((sensor, AdcChannel::new(scale, g.noise_rms_mm, "displacement_sensor.noise_rms_mm")?))
            }
            None => None,
        };
        let inner = match (cfg.inner, cfg.plant.actuator) {
            (InnerLoop::Position { pid, limiter, counts_per_mm, command_filter_s }, Actuator::Motor(m)) => {
                let tau = check::non_negative("inner.command_filter_s", command_filter_s)?;
                // exact discretization of 1/(τs + 1) under ZOH
                let alpha = if tau > 0.0 { 1.0 - libm::exp(-dt / tau) } else { 1.0 };
                if (pid.dt_s - dt).abs() > 1e-12 * dt {
                    return Err(ConfigError::new("inner.pid.dt_s", pid.dt_s, Requirement::Consistent("must be the servo period")));
                }
                let counts_per_mm = check_counts(counts_per_mm)?;
                let limiter = Limiter::new(LimiterConfig { back_emf_v_per_unit: m.back_emf_v_per_mm_s, dt_s: dt, ..limiter })?;
                Inner::Position {
                    pid: Pid::new(pid)?,
                    limiter,
                    counts_per_mm,
                    resistance_ohm: m.resistance_ohm,
                    back_emf: m.back_emf_v_per_mm_s,
                    alpha,
                }
            }
            (InnerLoop::Direct { counts_per_mm }, Actuator::Block(_)) => {
                Inner::Direct { counts_per_mm: check_counts(counts_per_mm)? }
            }
            (InnerLoop::Position { .. }, Actuator::Block(_)) => {
                return Err(ConfigError::new(
                    "inner",
                    0.0,
                    Requirement::Consistent("a position PID needs the motor; an identified position loop is driven directly"),
                ))
            }
            (InnerLoop::Direct { .. }, Actuator::Motor(_)) => {
                return Err(ConfigError::new(
                    "inner",
                    1.0,
                    Requirement::Consistent("the motor needs a position PID between command and voltage"),
                ))
            }
        };
        Ok(Self { cfg, plant, force_pi, inner, adc, gap })
    }

    /// The configuration.
    pub fn config(&self) -> &CascadeConfig {
        &self.cfg
    }

    /// The plant.
    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    /// The force A/D's scale (codes ↔ newtons), the one the host uses too.
    #[inline]
    pub fn adc(&self) -> &AdcScale {
        self.adc.scale()
    }

    /// The gap A/D's scale (codes ↔ mm), when a displacement sensor is fitted.
    #[inline]
    pub fn gap_adc(&self) -> Option<&AdcScale> {
        self.gap.as_ref().map(|(_, c)| c.scale())
    }

    /// At rest at the start position, the force PI holding the command that
    /// keeps the tool there, seeded noise.
    pub fn initial_state(&self) -> CascadeState {
        let plant = self.plant.initial_state();
        let w0 = self.plant.hold_input(&plant);
        let z0 = match self.inner {
            Inner::Position { .. } => self.cfg.plant.z0_mm,
            Inner::Direct { .. } => w0,
        };
        let mut force_pi = PidState::default();
        self.force_pi.reset(&mut force_pi, z0);
        // At rest nothing has been asked or felt: the error before the first
        // step was zero. Prime the PI with it, so that a Tustin integral
        // starts its trapezoid from 0 as the discretized PI does from rest
        // (a bare reset assumes the unknown past error of a hand-over equals
        // the first one, which doubles the first half-step of a step input).
        let _ = self.force_pi.step(&mut force_pi, 0.0, 0.0);
        let mut position_pid = PidState::default();
        if let Inner::Position { pid, .. } = &self.inner {
            pid.reset(&mut position_pid, 0.0);
        }
        let gap = self.gap.as_ref().map_or_else(GapSensorState::default, |(g, _)| g.initial_state(&plant));
        let mut rng = Rng::new(self.cfg.seed);
        let noise_ahead = self.adc.first_deviate(&mut rng);
        let mut gap_rng = Rng::new(self.cfg.seed ^ GAP_SEED_SALT);
        let gap_noise_ahead = self.gap.as_ref().map_or(0.0, |(_, adc)| adc.first_deviate(&mut gap_rng));
        CascadeState {
            plant,
            gap,
            gap_rng,
            noise_ahead,
            gap_noise_ahead,
            force_pi,
            position_pid,
            limiter: LimiterState::default(),
            rng,
            k: 0,
            phase: 0,
            z_cmd: z0,
            z_ref: z0,
            w_prev: w0,
            delay: [w0; MAX_DELAY],
            delay_head: 0,
            force_queue: [z0; MAX_FORCE_DELAY],
            force_head: 0,
            mode: 0,
            faults: InjectedFaults::default(),
        }
    }

    /// The same cascade with another position PID (e.g. new PMAC gains), its
    /// state carried over without a bump ([`Pid::retune`]).
    ///
    /// # Errors
    /// When the PID is invalid, its period is not the servo period, or the
    /// cascade has no position PID.
    pub fn with_position_pid(&self, pid: PidConfig, s: &mut CascadeState) -> Result<Cascade, ConfigError> {
        let mut cfg = self.cfg;
        match &mut cfg.inner {
            InnerLoop::Position { pid: p, .. } => *p = pid,
            InnerLoop::Direct { .. } => {
                return Err(ConfigError::new("inner", 0.0, Requirement::Consistent("this cascade has no position PID")))
            }
        }
        let new = Cascade::new(cfg)?;
        if let (Inner::Position { pid: old, .. }, Inner::Position { pid: fresh, .. }) = (&self.inner, &new.inner) {
            fresh.retune(old, &mut s.position_pid);
        }
        Ok(new)
    }

    /// One servo tick of the closed force loop with reference `r` (N).
    #[inline]
    pub fn tick(&self, s: &mut CascadeState, r: f64) -> TickRecord {
        self.tick_drive(s, Drive::Force(r))
    }

    /// One servo tick driven as `drive` says. Changing the drive is
    /// bumpless: closing the force loop again starts the force PI from the
    /// present position command; closing the position loop after an
    /// open-loop voltage starts it from the present position and voltage.
    ///
    /// Inlined into its callers (the run loops, the bindings' batches and
    /// sweeps): the record is then built where it is kept, and only the
    /// fields the caller reads are stored.
    #[inline(always)]
    pub fn tick_drive(&self, s: &mut CascadeState, drive: Drive) -> TickRecord {
        let dt = self.cfg.plant.dt_s;
        let t = s.k as f64 * dt;
        let mut faults = 0u8;

        // 1. sense
        let o = self.plant.outputs(&s.plant, s.w_prev);
        // the A/D converts the sensor signal (sensor units; its noise is
        // given in newtons of force, so it enters scaled by the gain) and
        // the reading comes back in newtons with the nominal gain only: an
        // offset of the sensor shows as a force error, as on the rig
        let gain = self.adc.scale().gain();
        // x/1 is x to the bit: no division at the paper's unit gain
        let filtered = if gain == 1.0 { o.sensor } else { o.sensor / gain };
        let sample =
            self.adc.sample_ahead(o.sensor, &mut s.noise_ahead, &mut s.rng, s.faults.extra_noise_rms_n, s.faults.adc_stuck_code);
        if sample.clipped {
            faults |= faults::ADC_CLIPPED;
        }
        let (measured, code) = (sample.force_n, sample.code);
        // the gap sensor: the same chain on its own channel; it only measures
        let (gap_true, gap_measured, gap_code) = match &self.gap {
            Some((sensor, adc)) => {
                let g = adc.sample_ahead(sensor.signal(&s.plant, &s.gap), &mut s.gap_noise_ahead, &mut s.gap_rng, 0.0, None);
                (sensor.gap_mm(&s.plant), g.force_n, g.code)
            }
            None => (0.0, 0.0, 0),
        };

        // mode changes: hand over without a bump
        let mode = drive.mode();
        if mode != s.mode {
            if s.mode == 2 {
                // from open loop: hold where the tool is, from the voltage on it
                s.z_cmd = o.z_mm;
                s.z_ref = o.z_mm;
                if let Inner::Position { pid, .. } = &self.inner {
                    pid.reset(&mut s.position_pid, s.w_prev);
                }
            }
            if mode == 0 {
                self.force_pi.reset(&mut s.force_pi, s.z_cmd);
                s.force_queue = [s.z_cmd; MAX_FORCE_DELAY];
            }
            s.mode = mode;
        }

        // 2. force loop
        let r = match drive {
            Drive::Force(r) => r,
            _ => f64::NAN,
        };
        let force_update = mode == 0 && s.phase == 0;
        if force_update {
            let out = self.force_pi.step(&mut s.force_pi, r, measured);
            if !out.valid {
                faults |= faults::FORCE_PI;
            }
            let d = self.cfg.force_delay as usize;
            // an invalid step holds the command: the last output goes round again
            let fresh = if out.valid { out.output } else if d == 0 { s.z_cmd } else { s.force_queue[(s.force_head + d - 1) % d % MAX_FORCE_DELAY] };
            if d == 0 {
                s.z_cmd = fresh;
            } else {
                // force_head < d ≤ MAX_FORCE_DELAY: the mask only spares the bounds check
                let head = s.force_head % MAX_FORCE_DELAY;
                s.z_cmd = s.force_queue[head];
                s.force_queue[head] = fresh;
                s.force_head = if head + 1 == d { 0 } else { head + 1 };
            }
        }
        let (mut rv, mut ra) = (0.0, 0.0);
        // the force loop on the controller: its command reaches the PID one servo cycle later
        let plc_timing = self.cfg.force_output_next_tick && mode == 0;
        let z_new = match drive {
            Drive::Position(z) => Some(z),
            Drive::Move { position, velocity, acceleration } => {
                rv = velocity;
                ra = acceleration;
                Some(position)
            }
            _ => None,
        };
        if let Some(z) = z_new {
            if z.is_finite() && rv.is_finite() && ra.is_finite() {
                s.z_cmd = z;
            } else {
                faults |= faults::DRIVE;
                rv = 0.0;
                ra = 0.0;
            }
        }

        // 3. position loop and amplifier
        let (counts, z_meas, u_cmd, w, lim_flags) = match &self.inner {
            Inner::Position { pid, limiter, counts_per_mm, alpha, .. } => {
                let (counts, z_meas) = encoder(o.z_mm + s.faults.encoder_offset_mm, *counts_per_mm);
                let z_ref_before = s.z_ref;
                // the PID's own output clamp is a rail of the amplifier
                // command: when it holds, the amplifier is saturated as
                // surely as when the limiter cuts
                let mut clamp_flags = 0u8;
                let u_cmd = if let Drive::Voltage(v) = drive {
                    v
                } else {
                    s.z_ref += alpha * (s.z_cmd - s.z_ref);
                    // on the controller the PID uses what the RTI wrote after the last servo update
                    let z_used = if plc_timing { z_ref_before } else { s.z_ref };
                    // committed by the track below, with the voltage applied
                    let u = pid.step_ff_then_track(&mut s.position_pid, z_used, z_meas, rv, ra);
                    if !u.valid {
                        faults |= faults::POSITION_PID;
                    }
                    if u.saturated > 0 {
                        clamp_flags = lf::VOLTAGE_HIGH;
                    } else if u.saturated < 0 {
                        clamp_flags = lf::VOLTAGE_LOW;
                    }
                    u.output
                };
                // the rails and the band at this speed, for the command now and
                // for the amplifier's cut of the delayed one below
                let win = limiter.window(o.v_mm_s);
                let lo = limiter.step_in(&win, &mut s.limiter, u_cmd, o.v_mm_s);
                if lo.flags & lf::FAULT != 0 {
                    faults |= faults::LIMITER;
                }
                if mode != 2 {
                    pid.track(&mut s.position_pid, lo.value);
                }
                let mut lim_flags = lo.flags | clamp_flags;
                if lim_flags != 0 && mode == 0 && !plc_timing {
                    // the smoothed reference the PID could follow, mapped back
                    // through the command filter to the force PI's output
                    let ref_star = pid.realizable_setpoint(&s.position_pid, lo.value);
                    let cmd_star = z_ref_before + (ref_star - z_ref_before) / alpha;
                    self.force_pi.track(&mut s.force_pi, cmd_star);
                }
                // 4. delay line, then hold over the period. Behind a
                // computation delay the command reaches the motor at a later
                // speed than the limiter saw: the amplifier's own current and
                // power limit act on what it applies, against the back-EMF
                // now. (Without a delay this is the cut already made; the
                // slew window is centred on the command, so only the rails
                // and the band can act.)
                let w = self.delayed(s, lo.value);
                let w = if self.cfg.computation_delay > 0 {
                    let mut amp = LimiterState::default();
                    amp.reset(w);
                    let cut = limiter.step_in(&win, &mut amp, w, o.v_mm_s);
                    lim_flags |= cut.flags;
                    cut.value
                } else {
                    w
                };
                (counts, z_meas, u_cmd, w, lim_flags)
            }
            Inner::Direct { counts_per_mm } => {
                if mode == 2 {
                    faults |= faults::DRIVE;
                }
                let (counts, z_meas) = encoder(o.z_mm + s.faults.encoder_offset_mm, *counts_per_mm);
                let z_cmd = s.z_cmd;
                (counts, z_meas, f64::NAN, self.delayed(s, z_cmd), 0)
            }
        };

        let (voltage_applied, current, power) = match &self.inner {
            Inner::Position { resistance_ohm, back_emf, .. } => {
                let i = (w - back_emf * o.v_mm_s) / resistance_ohm;
                (w, i, i * i * resistance_ohm)
            }
            Inner::Direct { .. } => (f64::NAN, f64::NAN, f64::NAN),
        };
        // the contact mode over the coming period, at the input held over it
        let contact_now = self.plant.contact(&s.plant, w, &o, s.w_prev);
        if let Some((sensor, _)) = &self.gap {
            sensor.advance(&mut s.gap, &s.plant, w, contact_now);
        }
        self.plant.advance(&mut s.plant, w, contact_now);
        s.w_prev = w;
        s.k += 1;
        s.phase = if s.phase + 1 == self.cfg.decimation { 0 } else { s.phase + 1 };

        TickRecord {
            t_s: t,
            reference_n: r,
            force_n: o.force_n,
            force_filtered_n: filtered,
            force_measured_n: measured,
            adc_code: code,
            gap_mm: gap_true,
            gap_measured_mm: gap_measured,
            gap_code,
            position_mm: o.z_mm,
            velocity_mm_s: o.v_mm_s,
            position_measured_mm: z_meas,
            encoder_counts: counts,
            position_command_mm: s.z_cmd,
            voltage_command_v: u_cmd,
            voltage_applied_v: voltage_applied,
            current_a: current,
            power_w: power,
            limit_flags: lim_flags,
            fault_flags: faults,
            contact: o.contact,
            force_update,
        }
    }

    /// `u` into the computation delay line; what leaves it (`u` itself
    /// without a delay).
    #[inline(always)]
    fn delayed(&self, s: &mut CascadeState, u: f64) -> f64 {
        let d = self.cfg.computation_delay as usize;
        if d == 0 {
            return u;
        }
        // delay_head < d ≤ MAX_DELAY: the mask only spares the bounds check
        let head = s.delay_head % MAX_DELAY;
        let out = s.delay[head];
        s.delay[head] = u;
        s.delay_head = if head + 1 == d { 0 } else { head + 1 };
        out
    }

    /// Run one tick per drive sample, calling `sink` with each record.
    pub fn run_drive(&self, s: &mut CascadeState, drive: &[Drive], mut sink: impl FnMut(&TickRecord)) {
        for &d in drive {
            let rec = self.tick_drive(s, d);
            sink(&rec);
        }
    }

    /// Run `reference.len()` ticks, calling `sink` with each record.
    pub fn run(&self, s: &mut CascadeState, reference: &[f64], mut sink: impl FnMut(&TickRecord)) {
        for &r in reference {
            let rec = self.tick(s, r);
            sink(&rec);
        }
    }
}


impl crate::process::Process for Cascade {
    type State = CascadeState;
    type Input = Drive;
    type Output = TickRecord;

    #[inline]
    fn process(&self, s: &mut CascadeState, drive: Drive) -> TickRecord {
        self.tick_drive(s, drive)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::limit::LimiterConfig;
    use crate::plant::{AntiAliasConfig, ContactConfig, LtiBlock, MotorModel};

    const T: f64 = 442.7e-6;

    fn linear(decimation: u32) -> CascadeConfig {
        CascadeConfig {
            plant: PlantConfig {
                dt_s: T,
                actuator: Actuator::Block(LtiBlock::first_order(19.5, 23.4).unwrap()),
                contact: ContactConfig { stiffness_n_per_mm: 233.0, surface_mm: 0.0, damping_n_s_per_mm: 0.0, unilateral: false },
                sensor_gain: 1.0,
                sensor_offset: 0.0,
                antialias: None,
                z0_mm: 0.0,
            },
            sensor: SensorConfig { noise_rms_n: 0.0, adc_bits: 0, adc_range_n: 50.0 },
            force_pi: PidConfig::pi_from_zero(3.0 / 233.0, 2.0, T * decimation as f64),
            decimation,
            inner: InnerLoop::Direct { counts_per_mm: 0.0 },
            computation_delay: 0,
            force_delay: 0,
            force_output_next_tick: false,
            seed: 1,
            gap: None,
        }
    }

    fn physical() -> CascadeConfig {
        let motor = MotorModel::identified(397.0, 2.95, 1.04, 5.0).unwrap();
        let mut pid = PidConfig::new(160.0, 0.0, 0.8, T);
        pid.derivative_filter = crate::pid::DerivativeFilter::TimeConstant(0.0005);
        CascadeConfig {
            plant: PlantConfig {
                dt_s: T,
                actuator: Actuator::Motor(motor),
                contact: ContactConfig { stiffness_n_per_mm: 233.0, surface_mm: 0.2, damping_n_s_per_mm: 0.0, unilateral: true },
                sensor_gain: 1.0,
                sensor_offset: 0.0,
                antialias: Some(AntiAliasConfig { order: 4, cutoff_hz: 500.0 }),
                z0_mm: 0.0,
            },
            sensor: SensorConfig { noise_rms_n: 0.02, adc_bits: 16, adc_range_n: 50.0 },
            force_pi: PidConfig::pi_from_zero(3.0 / 233.0, 2.0, 10.0 * T),
            decimation: 10,
            inner: InnerLoop::Position {
                pid,
                limiter: LimiterConfig { power_max_w: 120.0, resistance_ohm: 1.04, ..LimiterConfig::symmetric(24.0, T) },
                counts_per_mm: 400.0,
                command_filter_s: 1.0 / 23.4,
            },
            computation_delay: 1,
            force_delay: 0,
            force_output_next_tick: false,
            seed: 1,
            gap: None,
        }
    }

    fn gap_channel(gain: f64, offset_mm: f64, noise_rms_mm: f64, antialias: Option<AntiAliasConfig>) -> GapChannelConfig {
        GapChannelConfig {
            sensor: crate::plant::GapSensorConfig { gain, offset: gain * offset_mm, antialias },
            noise_rms_mm,
            adc_bits: 16,
            adc_range_mm: 2.0,
        }
    }

    #[test]
    fn gap_channel_leaves_every_force_record_as_it_was() {
        let plain = Cascade::new(physical()).unwrap();
        let mut cfg = physical();
        cfg.gap = Some(gap_channel(2.5, 0.01, 0.0005, Some(AntiAliasConfig { order: 4, cutoff_hz: 500.0 })));
        let with = Cascade::new(cfg).unwrap();
        let (mut a, mut b) = (plain.initial_state(), with.initial_state());
        for k in 0..6000 {
            let r = if k < 200 { 0.0 } else { 3.0 };
            let (ra, rb) = (plain.tick(&mut a, r), with.tick(&mut b, r));
            assert!(ra.gap_mm == 0.0 && ra.gap_measured_mm == 0.0 && ra.gap_code == 0);
            assert!(rb.gap_measured_mm > 0.0 || k > 200);
            // every field but the gap's is the same (the physical rig's are all finite)
            let blank = |r: TickRecord| TickRecord { gap_mm: 0.0, gap_measured_mm: 0.0, gap_code: 0, ..r };
            assert_eq!(blank(ra), blank(rb), "tick {k}");
            assert_eq!(ra.force_measured_n.to_bits(), rb.force_measured_n.to_bits());
        }
    }

    #[test]
    fn gap_reads_surface_minus_position_through_gain_offset_and_quantization() {
        // no filter, no noise: the reading is round(g·(gap + off)/q)·q/g,
        // q = 2 / 2^15 sensor units; the gap is 0.2 − z, the offset shows as
        // a gap error of `off`
        let mut cfg = physical();
        cfg.gap = Some(gap_channel(2.5, 0.01, 0.0, None));
        let c = Cascade::new(cfg).unwrap();
        let q = 2.0 / 32768.0;
        let mut s = c.initial_state();
        for k in 0..8000 {
            let rec = c.tick(&mut s, if k < 100 { 0.0 } else { 3.0 });
            assert!((rec.gap_mm - (0.2 - rec.position_mm)).abs() < 1e-15);
            let code = libm::round(2.5 * (rec.gap_mm + 0.01) / q);
            assert_eq!(rec.gap_code, code as i64, "tick {k}");
            assert_eq!(rec.gap_measured_mm, code * (q / 2.5));
        }
        // pressed in at the end: a negative gap, F / 233 N/mm deep
        let rec = c.tick(&mut s, 3.0);
        assert!(rec.force_n > 2.0);
        assert!((rec.gap_mm + rec.force_n / 233.0).abs() < 1e-12, "{}", rec.gap_mm);
    }

    #[test]
    fn gap_adc_clips_at_its_range_and_names_its_keys() {
        let mut cfg = physical();
        let mut g = gap_channel(4.0, 0.0, 0.0, None);
        g.adc_bits = 8;
        g.adc_range_mm = 0.4; // clips at 0.1 mm of gap; the tool starts 0.2 mm away
        cfg.gap = Some(g);
        let c = Cascade::new(cfg).unwrap();
        let mut s = c.initial_state();
        let rec = c.tick(&mut s, 0.0);
        assert_eq!(rec.gap_code, 127);
        assert_eq!(rec.gap_measured_mm, 127.0 * (0.4 / 128.0) / 4.0);
        assert_eq!(c.gap_adc().unwrap().full_scale_n(), 0.1);
        let mut bad = physical();
        bad.gap = Some(GapChannelConfig { adc_bits: 40, ..g });
        assert_eq!(Cascade::new(bad).unwrap_err().field, "displacement_sensor.adc_bits");
        bad.gap = Some(GapChannelConfig { noise_rms_mm: -1.0, ..g });
        assert_eq!(Cascade::new(bad).unwrap_err().field, "displacement_sensor.noise_rms_mm");
        bad.gap = Some(gap_channel(4.0, 0.0, 0.0, Some(AntiAliasConfig { order: 4, cutoff_hz: 2000.0 })));
        assert_eq!(Cascade::new(bad).unwrap_err().field, "displacement_sensor.antialias_cutoff_hz");
        bad.gap = Some(gap_channel(0.0, 0.0, 0.0, None));
        assert_eq!(Cascade::new(bad).unwrap_err().field, "displacement_sensor.gain");
    }

    #[test]
    fn gap_noise_is_seeded_and_has_its_rms() {
        let mut cfg = physical();
        let mut g = gap_channel(1.0, 0.0, 0.001, None);
        g.adc_bits = 0;
        cfg.gap = Some(g);
        let c = Cascade::new(cfg).unwrap();
        let (mut s1, mut s2) = (c.initial_state(), c.initial_state());
        let (mut sum2, n) = (0.0, 20_000);
        for _ in 0..n {
            let (a, b) = (c.tick(&mut s1, 0.0), c.tick(&mut s2, 0.0));
            assert_eq!(a.gap_measured_mm, b.gap_measured_mm);
            let e = a.gap_measured_mm - a.gap_mm;
            sum2 += e * e;
        }
        let rms = libm::sqrt(sum2 / n as f64);
        // standard error of an rms estimate: σ/√(2n) = 5e-6
        assert!((rms - 0.001).abs() < 3e-5, "{rms}");
    }

    #[test]
    fn linear_loop_reaches_the_set_point_without_error() {
        let c = Cascade::new(linear(10)).unwrap();
        let mut s = c.initial_state();
        let mut last = TickRecord::default();
        // the slow closed-loop pole at −1.45 rad/s leaves 5·0.281·e^(−1.45·t)
        for _ in 0..(20.0 / T) as usize {
            last = c.tick(&mut s, 5.0);
        }
        assert!((last.force_n - 5.0).abs() < 1e-9, "{}", last.force_n);
    }

    #[test]
    fn physical_rig_approaches_touches_and_settles_within_limits() {
        let c = Cascade::new(physical()).unwrap();
        let mut s = c.initial_state();
        let (mut touched_at, mut max_v, mut max_p) = (None, 0.0f64, 0.0f64);
        let n = (6.0 / T) as usize;
        let (mut sum, mut count) = (0.0, 0);
        for k in 0..n {
            let last = c.tick(&mut s, 5.0);
            if k >= n - (1.0 / T) as usize {
                sum += last.force_n;
                count += 1;
            }
            if last.contact && touched_at.is_none() {
                touched_at = Some(k);
            }
            if k < 10 {
                assert_eq!(last.force_n, 0.0); // starts above the surface
            }
            max_v = max_v.max(last.voltage_applied_v.abs());
            max_p = max_p.max(last.power_w);
        }
        // 0.2 mm gap closed at ~0.13 mm/s: contact after about a second
        assert!(touched_at.is_some_and(|k| (k as f64 * T) > 0.8), "{touched_at:?}");
        let mean = sum / count as f64;
        assert!((mean - 5.0).abs() < 0.15, "mean force over the last second {mean}");
        assert!(max_v <= 24.0 + 1e-12 && max_p <= 120.0 + 1e-9, "{max_v} V, {max_p} W");
    }

    #[test]
    fn same_seed_same_run() {
        let c = Cascade::new(physical()).unwrap();
        let (mut a, mut b) = (c.initial_state(), c.initial_state());
        for _ in 0..2000 {
            assert_eq!(c.tick(&mut a, 5.0), c.tick(&mut b, 5.0));
        }
    }

    #[test]
    fn open_loop_voltage_drives_the_free_motor_as_k_over_s_plus_a() {
        let mut cfg = physical();
        cfg.plant.contact.surface_mm = 1e6; // keep off the surface
        cfg.computation_delay = 0;
        let c = Cascade::new(cfg).unwrap();
        let mut s = c.initial_state();
        let mut last = TickRecord::default();
        for _ in 0..4000 {
            last = c.tick_drive(&mut s, Drive::Voltage(1.0));
        }
        // after t = 4000·T at 1 V: v = K/a·(1 − e^{−a t}) (the record is at the tick's start)
        let t = 3999.0 * T;
        let v = 397.0 / 2.95 * (1.0 - libm::exp(-2.95 * t));
        assert!((last.velocity_mm_s - v).abs() < 1e-6 * v, "{} vs {v}", last.velocity_mm_s);
        assert_eq!(last.voltage_applied_v, 1.0);
    }

    #[test]
    fn closing_the_loop_after_open_loop_holds_the_position_without_a_jump() {
        let c = Cascade::new(physical()).unwrap();
        let mut s = c.initial_state();
        for _ in 0..200 {
            c.tick_drive(&mut s, Drive::Voltage(0.5));
        }
        let before = c.tick_drive(&mut s, Drive::Voltage(0.0));
        let r = c.tick_drive(&mut s, Drive::Position(f64::NAN));
        // a NaN position command is refused; closing the loop held the tool
        // where it was at that tick
        assert!(r.fault_flags & faults::DRIVE != 0);
        assert_eq!(r.position_command_mm, r.position_mm);
        // no jump: the PID resumes from the voltage on the motor (0.5 V, one
        // tick late through the delay) plus kp times the encoder's
        // quantization (< 1 count = 2.5 µm)
        assert_eq!(before.voltage_applied_v, 0.5);
        let jump = r.voltage_command_v - before.voltage_applied_v;
        assert!(jump.abs() <= 160.0 * 0.0025, "{jump}");
        let z = r.position_command_mm;
        let r = c.tick_drive(&mut s, Drive::Position(z));
        assert_eq!(r.position_command_mm, z);
    }

    #[test]
    fn a_position_pid_clamped_at_the_rails_saturates_like_the_limiter() {
        // Rails of ±2 V and a 40 N step: the amplifier saturates. Whether the
        // rail is held by the PID's own clamp or by the limiter, the run is
        // the same, flagged, with the force PI conditioned on it.
        let mut by_limiter = physical();
        by_limiter.sensor.noise_rms_n = 0.0;
        if let InnerLoop::Position { limiter, .. } = &mut by_limiter.inner {
            *limiter = LimiterConfig { resistance_ohm: 1.04, ..LimiterConfig::symmetric(2.0, T) };
        }
        let mut by_pid = by_limiter;
        if let InnerLoop::Position { pid, .. } = &mut by_pid.inner {
            pid.output_min = -2.0;
            pid.output_max = 2.0;
        }
        let (a, b) = (Cascade::new(by_limiter).unwrap(), Cascade::new(by_pid).unwrap());
        let (mut sa, mut sb) = (a.initial_state(), b.initial_state());
        let mut held = 0;
        for _ in 0..(3.0 / T) as usize {
            let (ra, rb) = (a.tick(&mut sa, 40.0), b.tick(&mut sb, 40.0));
            assert_eq!(ra.limit_flags, rb.limit_flags, "at {} s", ra.t_s);
            assert_eq!(ra.voltage_applied_v, rb.voltage_applied_v);
            assert_eq!(ra.position_command_mm, rb.position_command_mm);
            assert_eq!(rb.voltage_command_v, ra.voltage_command_v.clamp(-2.0, 2.0));
            if rb.limit_flags & lf::VOLTAGE_HIGH != 0 {
                held += 1;
            }
        }
        assert!(held > 1000, "the rail held for {held} ticks");
    }

    #[test]
    fn behind_the_computation_delay_the_power_cap_holds_at_the_applied_speed() {
        // A loop gain of 30 drives the motor into the 120 W cap while it
        // accelerates: the voltage cut for the speed at one tick is applied
        // at the next, faster one; the amplifier must still hold 120 W.
        let mut cfg = physical();
        cfg.force_pi = PidConfig::pi_from_zero(30.0 / 233.0, 2.0, 10.0 * T);
        let c = Cascade::new(cfg).unwrap();
        let mut s = c.initial_state();
        let (mut max_p, mut max_i) = (0.0f64, 0.0f64);
        for _ in 0..(3.0 / T) as usize {
            let r = c.tick(&mut s, 40.0);
            max_p = max_p.max(r.power_w);
            max_i = max_i.max(r.current_a.abs());
        }
        assert!(max_p > 119.0, "the cap never bound: {max_p} W");
        assert!(max_p <= 120.0 * (1.0 + 1e-12), "{max_p} W");
        assert!(max_i <= libm::sqrt(120.0 / 1.04) * (1.0 + 1e-12), "{max_i} A");
    }

    #[test]
    fn a_tustin_force_pi_from_rest_is_its_transfer_function() {
        // The loop by hand at the force period Tf = 10 T: block x' = −a x + k w
        // under ZOH, F = 233 x, PI u[n] = kp e[n] + I[n] with the trapezoid
        // I[n] = I[n−1] + ki Tf/2 (e[n] + e[n−1]) and e[−1] = 0 (at rest).
        let mut cfg = linear(10);
        cfg.force_pi.discretization = crate::pid::Discretization::Tustin;
        let c = Cascade::new(cfg).unwrap();
        let mut s = c.initial_state();
        let tf = 10.0 * T;
        let (kp, ki) = (3.0 / 233.0, 6.0 / 233.0);
        let phi = libm::exp(-23.4 * tf);
        let gam = 19.5 / 23.4 * (1.0 - phi);
        let (mut x, mut i, mut e_prev) = (0.0f64, 0.0f64, 0.0f64);
        for n in 0..400 {
            let f = 233.0 * x;
            let e = 5.0 - f;
            i += ki * tf / 2.0 * (e + e_prev);
            e_prev = e;
            let u = kp * e + i;
            let rec = c.tick(&mut s, 5.0);
            assert!((rec.force_n - f).abs() <= 1e-12 * 5.0, "n = {n}: {} vs {f}", rec.force_n);
            assert!((rec.position_command_mm - u).abs() <= 1e-12, "n = {n}");
            for _ in 1..10 {
                c.tick(&mut s, 5.0);
            }
            x = phi * x + gam * u;
        }
    }

    #[test]
    fn on_the_controller_the_pid_follows_the_command_written_after_the_last_servo_update() {
        // force_output_next_tick: the position PID at tick k is the PID of
        // (z_ref[k-1], z_meas[k]), z_ref the smoothed command; rebuilt here
        // from the records with an independent PID and smoothing
        let mut cfg = physical();
        cfg.sensor.noise_rms_n = 0.0;
        cfg.computation_delay = 0;
        cfg.force_output_next_tick = true;
        let c = Cascade::new(cfg).unwrap();
        let mut s = c.initial_state();
        let (pid_cfg, alpha) = match (&cfg.inner, &c.inner) {
            (InnerLoop::Position { pid, .. }, Inner::Position { alpha, .. }) => (*pid, *alpha),
            _ => unreachable!(),
        };
        let pid = Pid::new(pid_cfg).unwrap();
        let mut ps = PidState::default();
        pid.reset(&mut ps, 0.0);
        let mut z_ref = 0.0f64;
        let mut differs = 0usize;
        for k in 0..4000 {
            let rec = c.tick(&mut s, 0.5);
            let u = pid.step_ff(&mut ps, z_ref, rec.position_measured_mm, 0.0, 0.0);
            assert!((u.output - rec.voltage_command_v).abs() <= 1e-12, "k = {k}: {} vs {}", u.output, rec.voltage_command_v);
            pid.track(&mut ps, rec.voltage_applied_v);
            let z_next = z_ref + alpha * (rec.position_command_mm - z_ref);
            if z_next != z_ref {
                differs += 1;
            }
            z_ref = z_next;
        }
        assert!(differs > 1000, "the command moved: {differs}");
        // and it is not the same-tick law: off, the first force tick moves the PID at once
        let mut cfg0 = cfg;
        cfg0.force_output_next_tick = false;
        let c0 = Cascade::new(cfg0).unwrap();
        let mut s0 = c0.initial_state();
        let (a, b) = (c0.tick(&mut s0, 0.5), c.tick(&mut c.initial_state(), 0.5));
        assert!(a.voltage_command_v != 0.0 && b.voltage_command_v == 0.0, "{} {}", a.voltage_command_v, b.voltage_command_v);
    }

    #[test]
    fn a_force_delay_applies_each_pi_output_d_periods_late() {
        // the Figure 5 loop with z^-d after the PI, by hand: backward-Euler PI
        // u[n] = u[n-1] + kp (e[n] - e[n-1]) + ki T e[n], applied d periods
        // later, the block sampled exactly under ZOH over the force period
        for d in [1usize, 2] {
            let mut cfg = linear(10);
            cfg.force_delay = d as u32;
            let c = Cascade::new(cfg).unwrap();
            let mut s = c.initial_state();
            let tf = 10.0 * T;
            let (kp, ki) = (3.0 / 233.0, 6.0 / 233.0);
            let phi = libm::exp(-23.4 * tf);
            let gam = 19.5 / 23.4 * (1.0 - phi);
            let (mut x, mut u, mut e_prev) = (0.0f64, 0.0f64, 0.0f64);
            let mut pending = [0.0f64; 4];
            for n in 0..300 {
                let f = 233.0 * x;
                let e = 5.0 - f;
                u += kp * (e - e_prev) + ki * tf * e;
                e_prev = e;
                let applied = pending[n % d];
                pending[n % d] = u;
                let rec = c.tick(&mut s, 5.0);
                assert!((rec.force_n - f).abs() <= 1e-9, "d = {d}, n = {n}: {} vs {f}", rec.force_n);
                assert!((rec.position_command_mm - applied).abs() <= 1e-12, "d = {d}, n = {n}");
                for _ in 1..10 {
                    c.tick(&mut s, 5.0);
                }
                x = phi * x + gam * applied;
            }
        }
        let mut bad = linear(10);
        bad.force_delay = MAX_FORCE_DELAY as u32 + 1;
        assert_eq!(Cascade::new(bad).unwrap_err().field, "cascade.force_delay");
    }

    #[test]
    fn an_identified_block_reports_its_position_through_the_encoder() {
        // 2000 counts/mm: the reading is floor(z·2000) counts and that many
        // half-microns, the true position stays in position_mm
        let mut cfg = linear(10);
        cfg.inner = InnerLoop::Direct { counts_per_mm: 2000.0 };
        let c = Cascade::new(cfg).unwrap();
        let mut s = c.initial_state();
        let mut seen = 0;
        for _ in 0..2000 {
            let rec = c.tick_drive(&mut s, Drive::Position(0.0123456));
            let want = libm::floor(rec.position_mm * 2000.0);
            assert_eq!(rec.encoder_counts, want as i64);
            assert_eq!(rec.position_measured_mm, want / 2000.0);
            assert!(rec.position_mm - rec.position_measured_mm < 1.0 / 2000.0);
            seen = rec.encoder_counts;
        }
        assert!(seen > 0);
        // an ideal encoder reads the true position
        let c = Cascade::new(linear(10)).unwrap();
        let mut s = c.initial_state();
        let rec = c.tick_drive(&mut s, Drive::Position(0.01));
        assert_eq!((rec.encoder_counts, rec.position_measured_mm), (0, rec.position_mm));
        let mut bad = linear(10);
        bad.inner = InnerLoop::Direct { counts_per_mm: -1.0 };
        assert_eq!(Cascade::new(bad).unwrap_err().field, "inner.counts_per_mm");
    }

    #[test]
    fn mismatched_parts_are_rejected() {
        let mut c = linear(10);
        c.force_pi.dt_s = T;
        assert_eq!(Cascade::new(c).unwrap_err().field, "force_pi.dt_s");
        let mut c = physical();
        c.inner = InnerLoop::Direct { counts_per_mm: 0.0 };
        assert_eq!(Cascade::new(c).unwrap_err().field, "inner");
    }
}
