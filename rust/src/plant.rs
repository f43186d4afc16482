//! The rig: actuator (motor of the paper's eq. 1 on a lead screw, or an
//! identified position-loop block), unilateral contact spring, force sensor
//! and its analog anti-aliasing filter, discretized exactly for the servo
//! period.
//!
//! # Coordinates and units
//!
//! `z` is the tool position in mm, positive **toward** the workpiece; the
//! surface is at `z_s`. Penetration `δ = z − z_s`; the contact force (N,
//! compressive positive) is
//!
//! ```text
//! F = k·δ + c·ż   when that is > 0 (touching), else 0      (unilateral)
//! ```
//!
//! # Motor (paper eq. 1) in linear coordinates
//!
//! `J·Ω̇ + (Kt·Ke/Ra)·Ω = (Kt/Ra)·u + T_l`, `ż = (L/2π)·Ω` with the lead
//! `L` in mm per revolution and the load torque `T_l = −F·L_m/2π`
//! (`L_m = L/1000` m) give
//!
//! ```text
//! v̇ = −a·v + K·u − b_F·F,   a = Kt·Ke/(Ra·J),  K = (L/2π)·Kt/(Ra·J),
//! b_F = 1000·(L_m/2π)²/J  [mm/s² per N],   back-EMF e = Ke·Ω = β·v, β = Ke/(L/2π)
//! ```
//!
//! From an identified `V(s)/U(s) = K/(s + a)` (mm/s per V) the physical
//! constants follow with `Kt = Ke` (SI units): `Ke = (L/2π)/(K/a)`,
//! `J = Kt·Ke/(Ra·a)`; then `β = a/K` V per mm/s and the reflected mass
//! `m = J·(2π/L_m)²`. For the paper's 397/(s + 2.95) and 1.04 Ω that is
//! `β = 7.43 mV/(mm/s)` and `m ≈ 18 kg`, whatever the lead.
//!
//! # Anti-aliasing filter
//!
//! The analog Butterworth low-pass ahead of the sampler is simulated as the
//! analog filter it is: its states join the plant's, driven by the sensor
//! signal `g·F + offset`.
//!
//! # Discretization
//!
//! In each contact mode the whole plant is linear, `ẋ = A·x + B_w·w + B_1`,
//! with `w` the actuator input held over the period (ZOH). Both modes are
//! discretized exactly, `x[k+1] = Φ·x[k] + Γ_w·w[k] + Γ_1`, from the matrix
//! exponential of the augmented matrix. The mode is chosen at the start of
//! each period from the state and input (a touch inside a period is seen at
//! the next tick, within one servo period).

use crate::error::{check, ConfigError, Requirement};
use crate::linalg::{expm, Mat, MAX};

/// Largest actuator block order.
pub const MAX_BLOCK_ORDER: usize = 6;
/// Largest anti-aliasing filter order.
pub const MAX_AAF_ORDER: usize = 8;

/// The motor and lead screw as linear-coordinate constants.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotorModel {
    /// Velocity gain `K`, mm/s² per V.
    pub k_mm_per_s2_per_v: f64,
    /// Velocity pole `a`, 1/s.
    pub a_rad_s: f64,
    /// Back-EMF `β`, V per mm/s.
    pub back_emf_v_per_mm_s: f64,
    /// Load coupling `b_F`, mm/s² per N of contact force.
    pub load_mm_per_s2_per_n: f64,
    /// Winding resistance `Ra`, Ω.
    pub resistance_ohm: f64,
}

impl MotorModel {
    /// From an identified `K/(s + a)` (mm/s per V), the winding resistance and
    /// the lead, assuming `Kt = Ke` in SI units.
    ///
    /// ```
    /// use forcectl::plant::MotorModel;
    /// let m = MotorModel::identified(397.0, 2.95, 1.04, 5.0).unwrap();
    /// assert_eq!((m.k_mm_per_s2_per_v, m.a_rad_s), (397.0, 2.95)); // as identified
    /// assert!((m.back_emf_v_per_mm_s - 2.95 / 397.0).abs() < 1e-15);
    /// assert!((m.reflected_mass_kg() - 18.0).abs() < 0.05);
    /// ```
    ///
    /// # Errors
    /// When a value is not finite and > 0.
    pub fn identified(k: f64, a: f64, resistance_ohm: f64, pitch_mm: f64) -> Result<Self, ConfigError> {
        check::positive("motor.k_mm_per_s2_per_v", k)?;
        check::positive("motor.a_rad_s", a)?;
        check::positive("motor.resistance_ohm", resistance_ohm)?;
        let l = check::positive("motor.pitch_mm", pitch_mm)?;
        let lead_mm_per_rad = l / (2.0 * core::f64::consts::PI);
        let ke = lead_mm_per_rad / (k / a);
        let j = ke * ke / (resistance_ohm * a);
        // the velocity model is the one identified, to the bit; the
        // physical constants only give the back-EMF and the load coupling
        Ok(Self { k_mm_per_s2_per_v: k, a_rad_s: a, ..Self::physical(j, ke, ke, resistance_ohm, l)? })
    }

    /// From the physical constants of eq. (1): inertia `J` (kg·m²), torque
    /// constant `Kt` (N·m/A), back-EMF constant `Ke` (V·s/rad), winding
    /// resistance `Ra` (Ω) and the lead `L` (mm/rev).
    ///
    /// # Errors
    /// When a value is not finite and > 0.
    pub fn physical(
        inertia_kg_m2: f64,
        kt_n_m_per_a: f64,
        ke_v_s_per_rad: f64,
        resistance_ohm: f64,
        pitch_mm: f64,
    ) -> Result<Self, ConfigError> {
        let j = check::positive("motor.inertia_kg_m2", inertia_kg_m2)?;
        let kt = check::positive("motor.torque_constant_n_m_per_a", kt_n_m_per_a)?;
        let ke = check::positive("motor.back_emf_v_s_per_rad", ke_v_s_per_rad)?;
        let r = check::positive("motor.resistance_ohm", resistance_ohm)?;
        let l = check::positive("motor.pitch_mm", pitch_mm)?;
        let lead_mm_per_rad = l / (2.0 * core::f64::consts::PI);
        let lead_m_per_rad = lead_mm_per_rad / 1000.0;
        Ok(Self {
            k_mm_per_s2_per_v: lead_mm_per_rad * kt / (r * j),
            a_rad_s: kt * ke / (r * j),
            back_emf_v_per_mm_s: ke / lead_mm_per_rad,
            load_mm_per_s2_per_n: 1000.0 * lead_m_per_rad * lead_m_per_rad / j,
            resistance_ohm: r,
        })
    }

    /// The reflected (equivalent linear) mass `1000/b_F`, kg.
    pub fn reflected_mass_kg(&self) -> f64 {
        1000.0 / self.load_mm_per_s2_per_n
    }
}

/// A continuous SISO block `X(s)/Xc(s)` from position command to position,
/// e.g. the identified closed position loop `19.5/(s + 23.4)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LtiBlock {
    /// Order (1..=6).
    pub n: usize,
    /// State matrix (leading `n × n`).
    pub a: [[f64; MAX_BLOCK_ORDER]; MAX_BLOCK_ORDER],
    /// Input vector.
    pub b: [f64; MAX_BLOCK_ORDER],
    /// Output vector (position, mm); no direct feed-through.
    pub c: [f64; MAX_BLOCK_ORDER],
}

impl LtiBlock {
    /// `k/(s + a)`.
    pub fn first_order(k: f64, a: f64) -> Result<Self, ConfigError> {
        check::finite("block.k_per_s", k)?;
        check::positive("block.a_rad_s", a)?;
        let mut blk = Self { n: 1, a: [[0.0; MAX_BLOCK_ORDER]; MAX_BLOCK_ORDER], b: [0.0; MAX_BLOCK_ORDER], c: [0.0; MAX_BLOCK_ORDER] };
        blk.a[0][0] = -a;
        blk.b[0] = k;
        blk.c[0] = 1.0;
        Ok(blk)
    }

    fn validate(&self) -> Result<(), ConfigError> {
        if self.n == 0 || self.n > MAX_BLOCK_ORDER {
            return Err(ConfigError::new("block.n", self.n as f64, Requirement::InRange(1.0, MAX_BLOCK_ORDER as f64)));
        }
        for i in 0..self.n {
            check::finite("block.b", self.b[i])?;
            check::finite("block.c", self.c[i])?;
            for j in 0..self.n {
                check::finite("block.a", self.a[i][j])?;
            }
        }
        Ok(())
    }
}

/// What moves the tool.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Actuator {
    /// The motor: input is the amplifier voltage, V.
    Motor(MotorModel),
    /// An identified closed position loop: input is the position command, mm.
    Block(LtiBlock),
}

/// The contact between tool and workpiece.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactConfig {
    /// Stiffness `k`, N/mm.
    pub stiffness_n_per_mm: f64,
    /// Surface position `z_s`, mm.
    pub surface_mm: f64,
    /// Damping `c`, N·s/mm (≥ 0).
    pub damping_n_s_per_mm: f64,
    /// `true`: no force out of contact (the real rig). `false`: a linear
    /// spring that also pulls (the paper's Figure 5 block diagram).
    pub unilateral: bool,
}

/// Analog Butterworth low-pass ahead of the sampler.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AntiAliasConfig {
    /// Order, 1..=8.
    pub order: usize,
    /// −3 dB frequency, Hz.
    pub cutoff_hz: f64,
}

/// Everything [`Plant::new`] needs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantConfig {
    /// Servo period, s.
    pub dt_s: f64,
    /// The actuator.
    pub actuator: Actuator,
    /// The contact.
    pub contact: ContactConfig,
    /// Force sensor gain `g` (sensor units per N).
    pub sensor_gain: f64,
    /// Force sensor offset, sensor units.
    pub sensor_offset: f64,
    /// Anti-aliasing filter, if fitted.
    pub antialias: Option<AntiAliasConfig>,
    /// Initial tool position, mm (at rest).
    pub z0_mm: f64,
}

/// The discretized plant.
#[derive(Debug, Clone, PartialEq)]
pub struct Plant {
    cfg: PlantConfig,
    n: usize,
    n_mech: usize,
    /// `[free, contact]` transition matrices.
    phi: [Mat; 2],
    /// `[free, contact]` input columns `[Γ_w, Γ_1]` per state.
    gam: [[[f64; 2]; MAX]; 2],
    /// Position, velocity and AAF-output rows: `z = cz·x`, `ż = cv·x + dv·w`.
    cz: [f64; MAX],
    cv: [f64; MAX],
    dv: f64,
    aaf_out: Option<usize>,
}

/// Plant state: `Default` is all zero; use [`Plant::initial_state`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantState {
    x: [f64; MAX],
}

/// What the plant shows at a tick, before its input for the coming period is
/// applied.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PlantOutputs {
    /// Tool position, mm.
    pub z_mm: f64,
    /// Tool velocity, mm/s.
    pub v_mm_s: f64,
    /// True contact force, N.
    pub force_n: f64,
    /// The analog sensor signal at the A/D input (after the anti-aliasing
    /// filter when fitted), sensor units.
    pub sensor: f64,
    /// `true` when in contact.
    pub contact: bool,
}

impl Plant {
    /// Validate and discretize.
    ///
    /// # Errors
    /// When a parameter is invalid or the anti-aliasing cut-off is not below
    /// the servo Nyquist frequency.
    pub fn new(cfg: PlantConfig) -> Result<Self, ConfigError> {
        let dt = check::positive("plant.dt_s", cfg.dt_s)?;
        check::positive("contact.stiffness_n_per_mm", cfg.contact.stiffness_n_per_mm)?;
        check::finite("contact.surface_mm", cfg.contact.surface_mm)?;
        check::non_negative("contact.damping_n_s_per_mm", cfg.contact.damping_n_s_per_mm)?;
        check::positive("plant.sensor_gain", cfg.sensor_gain)?;
        check::finite("plant.sensor_offset", cfg.sensor_offset)?;
        check::finite("z0_mm", cfg.z0_mm)?;
        check_filter(cfg.antialias, FORCE_FILTER_FIELDS)?;
        let mech = Mech::new(&cfg)?;
        let n_mech = mech.n;
        let (n, af, bf, aaf_out) = analog_filter(cfg.antialias, dt, n_mech, FORCE_FILTER_FIELDS)?;
        let signal = SensorSignal::force(&cfg, &mech);
        let (phi, gam) = discretize(&mech, n, &af, &bf, &signal, dt, FORCE_FILTER_FIELDS)?;
        let Mech { cz, cv, dv, .. } = mech;
        Ok(Self { cfg, n, n_mech, phi, gam, cz, cv, dv, aaf_out })
    }

    /// The configuration.
    pub fn config(&self) -> &PlantConfig {
        &self.cfg
    }

    /// Number of states.
    pub fn order(&self) -> usize {
        self.n
    }

    /// At rest at `z0_mm`, with the filter settled on the sensor signal
    /// there. For an actuator block the command that holds `z0` is assumed
    /// (its states are scaled to give `z = z0` at DC).
    pub fn initial_state(&self) -> PlantState {
        let mut x = [0.0; MAX];
        match self.cfg.actuator {
            Actuator::Motor(_) => x[0] = self.cfg.z0_mm,
            Actuator::Block(b) => {
                // steady state for input w0: x = −A⁻¹·B·w0; find w0 with z = z0
                // by solving A·x = −B·w0 for w0 = 1 and scaling.
                let xs = solve_steady(&b);
                let z1: f64 = (0..b.n).map(|i| b.c[i] * xs[i]).sum();
                let scale = if z1 != 0.0 { self.cfg.z0_mm / z1 } else { 0.0 };
                for i in 0..b.n {
                    x[i] = xs[i] * scale;
                }
            }
        }
        let out = self.outputs_at(&x, self.hold_input_for(&x));
        if self.aaf_out.is_some() {
            settle_filter(&mut x, self.n_mech, self.cfg.antialias.map_or(0, |f| f.order), out.sensor_in);
        }
        PlantState { x }
    }

    /// The input that holds the initial state at rest: 0 V for the motor,
    /// the DC-equivalent command for a block.
    pub fn hold_input(&self, s: &PlantState) -> f64 {
        self.hold_input_for(&s.x)
    }

    fn hold_input_for(&self, x: &[f64; MAX]) -> f64 {
        match self.cfg.actuator {
            Actuator::Motor(_) => 0.0,
            Actuator::Block(b) => {
                let xs = solve_steady(&b);
                let z1: f64 = (0..b.n).map(|i| b.c[i] * xs[i]).sum();
                let z: f64 = (0..b.n).map(|i| b.c[i] * x[i]).sum();
                if z1 != 0.0 {
                    z / z1
                } else {
                    0.0
                }
            }
        }
    }

    #[inline]
    fn outputs_at(&self, x: &[f64; MAX], w: f64) -> Outputs {
        let mut z = 0.0;
        let mut v = self.dv * w;
        for ((cz, cv), xj) in self.cz.iter().zip(&self.cv).zip(x).take(self.n_mech) {
            z += cz * xj;
            v += cv * xj;
        }
        let c = &self.cfg.contact;
        let f_lin = c.stiffness_n_per_mm * (z - c.surface_mm) + c.damping_n_s_per_mm * v;
        let contact = !c.unilateral || f_lin > 0.0;
        let f = if contact { f_lin } else { 0.0 };
        let sensor_in = self.cfg.sensor_gain * f + self.cfg.sensor_offset;
        let sensor = match self.aaf_out {
            // i < n ≤ MAX: the mask only spares the bounds check
            Some(i) => x[i % MAX],
            None => sensor_in,
        };
        Outputs { z, v, f, contact, sensor, sensor_in }
    }

    /// The plant's outputs now, given the input `w` that is about to be held
    /// (a block's velocity and a damped contact force depend on it).
    #[inline]
    pub fn outputs(&self, s: &PlantState, w: f64) -> PlantOutputs {
        let o = self.outputs_at(&s.x, w);
        PlantOutputs { z_mm: o.z, v_mm_s: o.v, force_n: o.f, sensor: o.sensor, contact: o.contact }
    }

    /// `self.outputs(s, w).contact`, given `o = self.outputs(s, w_o)` at the
    /// same state for another input `w_o`: without recomputing the outputs
    /// when the input cannot change the contact. With no feed-through to the
    /// velocity (`dv = 0`, the motor) and both inputs finite, the two
    /// velocities differ at most in the sign of a zero (`0·w`), and so the
    /// contact forces, which a zero's sign cannot put above 0.
    #[inline]
    pub fn contact(&self, s: &PlantState, w: f64, o: &PlantOutputs, w_o: f64) -> bool {
        if self.dv == 0.0 && w.is_finite() && w_o.is_finite() {
            o.contact
        } else {
            self.outputs(s, w).contact
        }
    }

    /// Advance one period with `w` held; the contact mode is the one at the
    /// start of the period. Inlined into the tick: only the arm of the
    /// plant's order runs.
    #[inline(always)]
    pub fn advance(&self, s: &mut PlantState, w: f64, contact: bool) {
        let m = contact as usize;
        let (phi, gam) = (&self.phi[m], &self.gam[m]);
        // One matrix update per plant order, unrolled with its bounds known
        // (no bounds checks, no loop counters): a run-time `n` cost a sixth
        // of the physical tick in loop overhead. The order is fixed for a
        // plant, so the jump is always predicted.
        macro_rules! fixed {
            ($($n:literal)*) => {
                match self.n {
                    $($n => advance_fixed::<$n>(phi, gam, &mut s.x, w),)*
                    _ => advance_any(self.n, phi, gam, &mut s.x, w),
                }
            };
        }
        fixed!(1 2 3 4 5 6 7 8 9 10 11 12 13 14);
    }
}

/// `x ← Φ·x + Γ_w·w + Γ_1` over the leading `N` states, each row summed in
/// the order `Γ_w·w + Γ_1 + Φ[i][0]·x[0] + … + Φ[i][N−1]·x[N−1]`.
///
/// The state at the start of the period is copied and the new one stored
/// element by element: building it in a local and copying that back wide
/// stalls the copy on the narrow stores just made (no store-to-load
/// forwarding).
#[inline(always)]
fn advance_fixed<const N: usize>(phi: &Mat, gam: &[[f64; 2]; MAX], x: &mut [f64; MAX], w: f64) {
    const { assert!(N <= MAX) };
    let x0: [f64; N] = core::array::from_fn(|j| x[j]);
    for i in 0..N {
        let row = &phi.a[i];
        let mut acc = gam[i][0] * w + gam[i][1];
        for j in 0..N {
            acc += row[j] * x0[j];
        }
        x[i] = acc;
    }
}

/// [`advance_fixed`] for an order known only at run time (same sums).
fn advance_any(n: usize, phi: &Mat, gam: &[[f64; 2]; MAX], x: &mut [f64; MAX], w: f64) {
    let x0 = *x;
    for ((xi, row), g) in x.iter_mut().zip(&phi.a).zip(gam).take(n) {
        let mut acc = g[0] * w + g[1];
        for (r, xj) in row.iter().zip(&x0).take(n) {
            acc += r * xj;
        }
        *xi = acc;
    }
}

#[derive(Debug, Clone, Copy)]
struct Outputs {
    z: f64,
    v: f64,
    f: f64,
    contact: bool,
    sensor: f64,
    sensor_in: f64,
}

/// A settled filter: every section output equals the input level and the
/// derivative states are zero; section outputs sit on the even offsets from
/// `first` (and the first-order one on the last state).
fn settle_filter(x: &mut [f64], first: usize, order: usize, level: f64) {
    let mut i = first;
    for _ in 0..order / 2 {
        x[i] = level;
        i += 2;
    }
    if order % 2 == 1 {
        x[i] = level;
    }
}

/// The displacement sensor (an eddy-current probe or LVDT between tool and
/// workpiece) ahead of its A/D: it puts out `g·(gap + offset)` with the gap
/// `surface − z` (mm, negative when the tool is pressed in), through its own
/// analog Butterworth low-pass.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GapSensorConfig {
    /// Sensor gain `g`, sensor units per mm.
    pub gain: f64,
    /// Sensor offset, sensor units.
    pub offset: f64,
    /// Its anti-aliasing filter, if fitted.
    pub antialias: Option<AntiAliasConfig>,
}

/// The gap sensor's analog side, discretized exactly with the plant's
/// mechanics it reads (the same [`discretize`] as the force sensor's): its
/// filter states advance from the plant's state at the start of the period,
/// so fitting it does not change the plant by a bit.
#[derive(Debug, Clone, PartialEq)]
pub struct GapSensor {
    cfg: GapSensorConfig,
    n_mech: usize,
    n_f: usize,
    surface_mm: f64,
    cz: [f64; MAX],
    /// `[free, contact]` filter rows of the augmented transition matrix over
    /// `[mechanical states, filter states]`.
    phi: [[[f64; MAX]; MAX_AAF_ORDER]; 2],
    /// `[free, contact]` filter rows of `[Γ_w, Γ_1]`.
    gam: [[[f64; 2]; MAX_AAF_ORDER]; 2],
    /// Output state, counted from the first filter state.
    out: Option<usize>,
}

/// The gap sensor's filter states; `Default` is all zero, use
/// [`GapSensor::initial_state`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct GapSensorState {
    x: [f64; MAX_AAF_ORDER],
}

impl GapSensor {
    /// Validate and discretize for `plant`.
    ///
    /// # Errors
    /// A gain not finite and > 0, an offset not finite, a filter order
    /// outside 1..=8 or a cut-off not below the servo Nyquist frequency.
    pub fn new(plant: &Plant, cfg: GapSensorConfig) -> Result<Self, ConfigError> {
        let pc = plant.config();
        check::positive("displacement_sensor.gain", cfg.gain)?;
        check::finite("displacement_sensor.offset", cfg.offset)?;
        check_filter(cfg.antialias, GAP_FILTER_FIELDS)?;
        let mech = Mech::new(pc)?;
        let (n, af, bf, out) = analog_filter(cfg.antialias, pc.dt_s, mech.n, GAP_FILTER_FIELDS)?;
        let signal = SensorSignal::gap(pc, &cfg, &mech);
        let (full_phi, full_gam) = discretize(&mech, n, &af, &bf, &signal, pc.dt_s, GAP_FILTER_FIELDS)?;
        let n_f = n - mech.n;
        let mut phi = [[[0.0; MAX]; MAX_AAF_ORDER]; 2];
        let mut gam = [[[0.0; 2]; MAX_AAF_ORDER]; 2];
        for mode in 0..2 {
            for i in 0..n_f {
                phi[mode][i][..n].copy_from_slice(&full_phi[mode].a[mech.n + i][..n]);
                gam[mode][i] = full_gam[mode][mech.n + i];
            }
        }
        Ok(Self { cfg, n_mech: mech.n, n_f, surface_mm: pc.contact.surface_mm, cz: mech.cz, phi, gam, out: out.map(|o| o - mech.n) })
    }

    /// The configuration.
    pub fn config(&self) -> &GapSensorConfig {
        &self.cfg
    }

    /// The true gap `surface − z` at a plant state, mm.
    #[inline]
    pub fn gap_mm(&self, p: &PlantState) -> f64 {
        let mut z = 0.0;
        for j in 0..self.n_mech {
            z += self.cz[j] * p.x[j];
        }
        self.surface_mm - z
    }

    /// The sensor signal ahead of the filter, sensor units.
    #[inline]
    fn signal_in(&self, p: &PlantState) -> f64 {
        self.cfg.offset + self.cfg.gain * self.gap_mm(p)
    }

    /// The filter settled on the signal of the plant's state `p`.
    pub fn initial_state(&self, p: &PlantState) -> GapSensorState {
        let mut s = GapSensorState::default();
        if self.out.is_some() {
            settle_filter(&mut s.x, 0, self.n_f, self.signal_in(p));
        }
        s
    }

    /// The signal at the A/D input (after the filter when fitted), sensor units.
    #[inline]
    pub fn signal(&self, p: &PlantState, s: &GapSensorState) -> f64 {
        match self.out {
            Some(i) => s.x[i],
            None => self.signal_in(p),
        }
    }

    /// Advance the filter one period from the plant's state `p` at its
    /// start, with the plant's input `w` held and its contact mode.
    #[inline]
    pub fn advance(&self, s: &mut GapSensorState, p: &PlantState, w: f64, contact: bool) {
        let m = contact as usize;
        let x = s.x;
        for i in 0..self.n_f {
            let row = &self.phi[m][i];
            let mut acc = self.gam[m][i][0] * w + self.gam[m][i][1];
            for j in 0..self.n_mech {
                acc += row[j] * p.x[j];
            }
            for j in 0..self.n_f {
                acc += row[self.n_mech + j] * x[j];
            }
            s.x[i] = acc;
        }
    }
}

/// The rig-file keys an analog filter's errors name: `(order, cut-off)`.
type FilterFields = (&'static str, &'static str);

const FORCE_FILTER_FIELDS: FilterFields = ("antialias.order", "antialias.cutoff_hz");
const GAP_FILTER_FIELDS: FilterFields = ("displacement_sensor.antialias_order", "displacement_sensor.antialias_cutoff_hz");

fn check_filter(f: Option<AntiAliasConfig>, fields: FilterFields) -> Result<(), ConfigError> {
    if let Some(f) = f {
        if f.order == 0 || f.order > MAX_AAF_ORDER {
            return Err(ConfigError::new(fields.0, f.order as f64, Requirement::InRange(1.0, MAX_AAF_ORDER as f64)));
        }
        check::positive(fields.1, f.cutoff_hz)?;
    }
    Ok(())
}

/// The mechanical part as continuous matrices: states, input column, load
/// column, the z/ż rows, and the contact force as an affine function of
/// state and input, `F = fx·x + fw·w + f1` (contact mode; 0 free).
#[derive(Debug, Clone, Copy)]
struct Mech {
    n: usize,
    am: Mat,
    bm: [f64; MAX],
    lm: [f64; MAX],
    cz: [f64; MAX],
    cv: [f64; MAX],
    dv: f64,
    fx: [f64; MAX],
    fw: f64,
    f1: f64,
}

impl Mech {
    fn new(cfg: &PlantConfig) -> Result<Self, ConfigError> {
        let mut am = Mat::zeros(0);
        let (mut bm, mut lm) = ([0.0; MAX], [0.0; MAX]);
        let (mut cz, mut cv) = ([0.0; MAX], [0.0; MAX]);
        let dv;
        let n_mech = match cfg.actuator {
            Actuator::Motor(m) => {
                check::positive("motor.k_mm_per_s2_per_v", m.k_mm_per_s2_per_v)?;
                check::positive("motor.a_rad_s", m.a_rad_s)?;
                check::positive("motor.load_mm_per_s2_per_n", m.load_mm_per_s2_per_n)?;
                am.n = 2;
                am.a[0][1] = 1.0;
                am.a[1][1] = -m.a_rad_s;
                bm[1] = m.k_mm_per_s2_per_v;
                lm[1] = m.load_mm_per_s2_per_n;
                cz[0] = 1.0;
                cv[1] = 1.0;
                dv = 0.0;
                2
            }
            Actuator::Block(b) => {
                b.validate()?;
                am.n = b.n;
                for i in 0..b.n {
                    bm[i] = b.b[i];
                    cz[i] = b.c[i];
                    for j in 0..b.n {
                        am.a[i][j] = b.a[i][j];
                    }
                }
                // ż = C·ẋ = C·A·x + C·B·w
                let mut d = 0.0;
                for i in 0..b.n {
                    d += b.c[i] * b.b[i];
                    for j in 0..b.n {
                        cv[j] += b.c[i] * b.a[i][j];
                    }
                }
                dv = d;
                b.n
            }
        };
        let c = cfg.contact;
        let mut fx = [0.0; MAX];
        for j in 0..n_mech {
            fx[j] = c.stiffness_n_per_mm * cz[j] + c.damping_n_s_per_mm * cv[j];
        }
        let fw = c.damping_n_s_per_mm * dv;
        let f1 = -c.stiffness_n_per_mm * c.surface_mm;
        Ok(Self { n: n_mech, am, bm, lm, cz, cv, dv, fx, fw, f1 })
    }
}

/// An analog sensor's signal ahead of its filter, affine in the plant's
/// state and input: `offset + g·(lx·x + lw·w + l1)` in the modes where the
/// measured quantity is live, `offset` in the others (sensor units).
#[derive(Debug, Clone, Copy)]
struct SensorSignal {
    gain: f64,
    offset: f64,
    lx: [f64; MAX],
    lw: f64,
    l1: f64,
    /// `[free, contact]`.
    live: [bool; 2],
}

impl SensorSignal {
    /// The force sensor: the contact force, live in contact only.
    fn force(cfg: &PlantConfig, m: &Mech) -> Self {
        Self { gain: cfg.sensor_gain, offset: cfg.sensor_offset, lx: m.fx, lw: m.fw, l1: m.f1, live: [false, true] }
    }

    /// The gap sensor: `surface − z`, live in both modes.
    fn gap(cfg: &PlantConfig, g: &GapSensorConfig, m: &Mech) -> Self {
        let mut lx = [0.0; MAX];
        for j in 0..m.n {
            lx[j] = -m.cz[j];
        }
        Self { gain: g.gain, offset: g.offset, lx, lw: 0.0, l1: cfg.contact.surface_mm, live: [true, true] }
    }
}

/// The analog Butterworth low-pass as states `first..`: a cascade of
/// sections; a second-order section uses the states `[y, ẏ/ωc]` to keep the
/// matrix entries of one size. Returns the total order `first + n_f`, the
/// filter's matrix and input column (the sensor signal) and the index of its
/// output state (`None` without a filter).
fn analog_filter(
    f: Option<AntiAliasConfig>,
    dt: f64,
    first: usize,
    fields: FilterFields,
) -> Result<(usize, Mat, [f64; MAX], Option<usize>), ConfigError> {
    let n_f = f.map_or(0, |f| f.order);
    let n = first + n_f;
    let mut af = Mat::zeros(n);
    let mut bf = [0.0; MAX];
    let mut out = None;
    if let Some(f) = f {
        let wc = 2.0 * core::f64::consts::PI * f.cutoff_hz;
        let nyquist = 0.5 / dt;
        if !(f.cutoff_hz < nyquist) {
            return Err(ConfigError::new(fields.1, f.cutoff_hz, Requirement::Consistent("must be below half the servo rate")));
        }
        if n + 2 > MAX {
            return Err(ConfigError::new(fields.0, n_f as f64, Requirement::Consistent("too many plant states")));
        }
        let mut idx = first;
        let mut prev_out: Option<usize> = None;
        let pairs = f.order / 2;
        for k in 1..=pairs {
            let zeta = libm::sin((2 * k - 1) as f64 * core::f64::consts::PI / (2 * f.order) as f64);
            let (y, w) = (idx, idx + 1);
            af.a[y][w] = wc;
            af.a[w][y] = -wc;
            af.a[w][w] = -2.0 * zeta * wc;
            match prev_out {
                None => bf[w] = wc,
                Some(p) => af.a[w][p] = wc,
            }
            prev_out = Some(y);
            idx += 2;
        }
        if f.order % 2 == 1 {
            let y = idx;
            af.a[y][y] = -wc;
            match prev_out {
                None => bf[y] = wc,
                Some(p) => af.a[y][p] = wc,
            }
            prev_out = Some(y);
        }
        out = prev_out;
    }
    Ok((n, af, bf, out))
}

/// `[free, contact]` transition matrices and input columns `[Γ_w, Γ_1]`.
type Discrete = ([Mat; 2], [[[f64; 2]; MAX]; 2]);

/// Discretize the mechanics and one sensor's filter (states `mech.n..n`,
/// driven by `sig`) exactly for the period `dt`, in both contact modes,
/// from the matrix exponential of the augmented matrix.
fn discretize(mech: &Mech, n: usize, af: &Mat, bf: &[f64; MAX], sig: &SensorSignal, dt: f64, fields: FilterFields) -> Result<Discrete, ConfigError> {
    let n_mech = mech.n;
    let g = sig.gain;
    let mut phi = [Mat::zeros(n), Mat::zeros(n)];
    let mut gam = [[[0.0; 2]; MAX]; 2];
    for (mode, touching) in [(0usize, false), (1usize, true)] {
        let m = n + 2;
        if m > MAX {
            return Err(ConfigError::new(fields.0, (n - n_mech) as f64, Requirement::Consistent("too many plant states")));
        }
        let mut aug = Mat::zeros(m);
        let (wcol, ocol) = (n, n + 1);
        for i in 0..n_mech {
            for j in 0..n_mech {
                aug.a[i][j] = mech.am.a[i][j];
            }
            aug.a[i][wcol] = mech.bm[i];
        }
        for i in n_mech..n {
            for j in n_mech..n {
                aug.a[i][j] = af.a[i][j];
            }
            aug.a[i][ocol] = bf[i] * sig.offset;
        }
        if touching {
            for i in 0..n_mech {
                for j in 0..n_mech {
                    aug.a[i][j] -= mech.lm[i] * mech.fx[j];
                }
                aug.a[i][wcol] -= mech.lm[i] * mech.fw;
                aug.a[i][ocol] -= mech.lm[i] * mech.f1;
            }
        }
        if sig.live[mode] {
            for i in n_mech..n {
                if bf[i] != 0.0 {
                    for j in 0..n_mech {
                        aug.a[i][j] += bf[i] * g * sig.lx[j];
                    }
                    aug.a[i][wcol] += bf[i] * g * sig.lw;
                    aug.a[i][ocol] += bf[i] * g * sig.l1;
                }
            }
        }
        let e = expm(&aug.scale(dt));
        if !e.is_finite() {
            return Err(ConfigError::new("plant.dt_s", dt, Requirement::Consistent("the plant cannot be discretized at this period")));
        }
        let mut p = Mat::zeros(n);
        for i in 0..n {
            for j in 0..n {
                p.a[i][j] = e.a[i][j];
            }
            gam[mode][i] = [e.a[i][wcol], e.a[i][ocol]];
        }
        phi[mode] = p;
    }
    Ok((phi, gam))
}

/// Steady state of a block for a unit input: solve `A·x = −B` by Gaussian
/// elimination with partial pivoting (zeros when `A` is singular). The sweep's
/// LTI kernel (`linear.rs`) starts its points from the same state.
pub(crate) fn solve_steady(b: &LtiBlock) -> [f64; MAX_BLOCK_ORDER] {
    let n = b.n;
    let mut m = [[0.0; MAX_BLOCK_ORDER + 1]; MAX_BLOCK_ORDER];
    for i in 0..n {
        for j in 0..n {
            m[i][j] = b.a[i][j];
        }
        m[i][n] = -b.b[i];
    }
    for col in 0..n {
        let mut piv = col;
        for r in col + 1..n {
            if libm::fabs(m[r][col]) > libm::fabs(m[piv][col]) {
                piv = r;
            }
        }
        if m[piv][col] == 0.0 {
            return [0.0; MAX_BLOCK_ORDER];
        }
        m.swap(col, piv);
        for r in 0..n {
            if r != col {
                let f = m[r][col] / m[col][col];
                for c in col..=n {
                    m[r][c] -= f * m[col][c];
                }
            }
        }
    }
    let mut x = [0.0; MAX_BLOCK_ORDER];
    for i in 0..n {
        x[i] = m[i][n] / m[i][i];
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    const T: f64 = 442.7e-6;

    fn motor() -> MotorModel {
        MotorModel::identified(397.0, 2.95, 1.04, 5.0).unwrap()
    }

    fn cfg(actuator: Actuator, antialias: Option<AntiAliasConfig>) -> PlantConfig {
        PlantConfig {
            dt_s: T,
            actuator,
            contact: ContactConfig { stiffness_n_per_mm: 233.0, surface_mm: 0.2, damping_n_s_per_mm: 0.0, unilateral: true },
            sensor_gain: 1.0,
            sensor_offset: 0.0,
            antialias,
            z0_mm: 0.0,
        }
    }

    #[test]
    fn identified_and_physical_constants_agree() {
        let m = motor();
        assert!((m.k_mm_per_s2_per_v - 397.0).abs() < 1e-9);
        assert!((m.a_rad_s - 2.95).abs() < 1e-12);
    }

    #[test]
    fn free_motor_velocity_follows_the_first_order_step_response() {
        let mut c = cfg(Actuator::Motor(motor()), None);
        c.contact.surface_mm = 1e6; // never touched
        let p = Plant::new(c).unwrap();
        let mut s = p.initial_state();
        let steps = 2000;
        for _ in 0..steps {
            p.advance(&mut s, 1.0, false);
        }
        let t = steps as f64 * T;
        // v(t) = K/a·(1 − e^{−a t}), z(t) = K/a·(t − (1 − e^{−a t})/a)
        let (k, a) = (397.0, 2.95);
        let v = k / a * (1.0 - libm::exp(-a * t));
        let z = k / a * (t - (1.0 - libm::exp(-a * t)) / a);
        let o = p.outputs(&s, 1.0);
        assert!((o.v_mm_s - v).abs() < 1e-9 * v, "{} vs {v}", o.v_mm_s);
        assert!((o.z_mm - z).abs() < 1e-9 * z, "{} vs {z}", o.z_mm);
        assert_eq!(o.force_n, 0.0);
    }

    #[test]
    fn contact_force_is_zero_out_of_contact_and_spring_inside() {
        let p = Plant::new(cfg(Actuator::Motor(motor()), None)).unwrap();
        let mut s = p.initial_state();
        assert_eq!(p.outputs(&s, 0.0).force_n, 0.0);
        s.x[0] = 0.25; // 0.05 mm into the surface
        let o = p.outputs(&s, 0.0);
        assert!(o.contact);
        assert!((o.force_n - 233.0 * 0.05).abs() < 1e-9);
    }

    #[test]
    fn held_in_contact_the_motor_settles_where_torque_balances_the_spring() {
        // K·u = b_F·k·δ at rest: δ = K·u/(b_F·k)
        let m = motor();
        let p = Plant::new(cfg(Actuator::Motor(m), None)).unwrap();
        let mut s = p.initial_state();
        s.x[0] = 0.2 + 1e-9; // touching
        for _ in 0..200_000 {
            let c = p.outputs(&s, 0.5).contact;
            p.advance(&mut s, 0.5, c);
        }
        let delta = m.k_mm_per_s2_per_v * 0.5 / (m.load_mm_per_s2_per_n * 233.0);
        let o = p.outputs(&s, 0.5);
        assert!((o.z_mm - 0.2 - delta).abs() < 1e-6, "{} vs {}", o.z_mm - 0.2, delta);
    }

    #[test]
    fn antialias_filter_settles_on_the_sensor_signal_with_unit_gain() {
        let mut c = cfg(Actuator::Block(LtiBlock::first_order(19.5, 23.4).unwrap()), Some(AntiAliasConfig { order: 4, cutoff_hz: 500.0 }));
        c.contact.unilateral = false;
        c.contact.surface_mm = 0.0;
        let p = Plant::new(c).unwrap();
        assert_eq!(p.order(), 5);
        let mut s = p.initial_state();
        for _ in 0..20_000 {
            p.advance(&mut s, 1.0, true);
        }
        // block DC gain 19.5/23.4 mm per mm, spring 233 N/mm, filter DC gain 1
        let o = p.outputs(&s, 1.0);
        let f = 233.0 * 19.5 / 23.4;
        assert!((o.force_n - f).abs() < 1e-6 * f);
        assert!((o.sensor - f).abs() < 1e-6 * f, "{} vs {f}", o.sensor);
    }

    #[test]
    fn block_initial_state_sits_at_z0() {
        let mut c = cfg(Actuator::Block(LtiBlock::first_order(19.5, 23.4).unwrap()), None);
        c.z0_mm = 0.1;
        let p = Plant::new(c).unwrap();
        let mut s = p.initial_state();
        let w = p.hold_input(&s);
        assert!((w - 0.1 * 23.4 / 19.5).abs() < 1e-12);
        for _ in 0..100 {
            p.advance(&mut s, w, false);
        }
        assert!((p.outputs(&s, w).z_mm - 0.1).abs() < 1e-12);
    }

    #[test]
    fn the_contact_shortcut_is_the_recomputed_contact() {
        // the motor (no feed-through) with and without damping, and a block
        // whose velocity feeds through from its command (then recomputed)
        let mut damped = cfg(Actuator::Motor(motor()), Some(AntiAliasConfig { order: 2, cutoff_hz: 500.0 }));
        damped.contact.damping_n_s_per_mm = 0.7;
        let mut block = cfg(Actuator::Block(LtiBlock::first_order(19.5, 23.4).unwrap()), None);
        block.contact.damping_n_s_per_mm = 0.3;
        for c in [cfg(Actuator::Motor(motor()), None), damped, block] {
            let p = Plant::new(c).unwrap();
            let mut s = p.initial_state();
            let mut n = 0;
            for k in 0..4000 {
                // drive it through the surface and back, stopping on it
                let w = if k < 1500 { 2.0 } else if k < 2500 { -3.0 } else { 0.5 };
                for w_o in [0.0, -0.0, w, -w, 7.5, f64::NAN, f64::INFINITY] {
                    for w_new in [w, 0.0, -0.0, 1e300, f64::NAN] {
                        let o = p.outputs(&s, w_o);
                        assert_eq!(p.contact(&s, w_new, &o, w_o), p.outputs(&s, w_new).contact, "k = {k}, {w_o} -> {w_new}");
                    }
                }
                let o = p.outputs(&s, w);
                n += o.contact as usize;
                p.advance(&mut s, w, o.contact);
            }
            assert!(n > 100 && n < 3900, "{n} ticks in contact");
        }
    }

    #[test]
    fn bad_plant_configs_name_the_field() {
        let mut c = cfg(Actuator::Motor(motor()), Some(AntiAliasConfig { order: 4, cutoff_hz: 2000.0 }));
        assert_eq!(Plant::new(c).unwrap_err().field, "antialias.cutoff_hz");
        c.antialias = None;
        c.contact.stiffness_n_per_mm = 0.0;
        assert_eq!(Plant::new(c).unwrap_err().field, "contact.stiffness_n_per_mm");
        assert_eq!(MotorModel::identified(397.0, -1.0, 1.04, 5.0).unwrap_err().field, "motor.a_rad_s");
    }
    #[test]
    fn gap_filter_settles_on_the_gap_and_lags_a_ramp_as_the_butterworth_does() {
        // the motor ramps at constant speed toward a far surface: a 4th-order
        // Butterworth lags a ramp by its group delay at DC, Σ 2ζ_k/ωc =
        // 2(sin(π/8) + sin(3π/8))/ωc
        let mut c = cfg(Actuator::Motor(motor()), Some(AntiAliasConfig { order: 4, cutoff_hz: 500.0 }));
        c.contact.surface_mm = 1e3;
        let p = Plant::new(c).unwrap();
        let aa = AntiAliasConfig { order: 4, cutoff_hz: 500.0 };
        let g = GapSensor::new(&p, GapSensorConfig { gain: 3.0, offset: 0.3, antialias: Some(aa) }).unwrap();
        let mut s = p.initial_state();
        let mut gs = g.initial_state(&s);
        // settled on 3·(1000 − 0) + 0.3
        assert_eq!(g.signal(&s, &gs), 3000.3);
        for _ in 0..20_000 {
            g.advance(&mut gs, &s, 1.0, false);
            p.advance(&mut s, 1.0, false);
        }
        let o = p.outputs(&s, 1.0);
        let wc = 2.0 * core::f64::consts::PI * 500.0;
        let tau = 2.0 * (libm::sin(core::f64::consts::PI / 8.0) + libm::sin(3.0 * core::f64::consts::PI / 8.0)) / wc;
        let lagged = 3.0 * (1e3 - o.z_mm + o.v_mm_s * tau) + 0.3;
        // the speed changes little over τ (a = 2.95/s): the lag is v·τ to 1e-5 of it
        assert!((g.signal(&s, &gs) - lagged).abs() < 1e-5 * 3.0 * o.v_mm_s * tau + 1e-9, "{} vs {lagged}", g.signal(&s, &gs));
        assert!((g.gap_mm(&s) - (1e3 - o.z_mm)).abs() < 1e-12);
    }

    #[test]
    fn gap_filter_names_its_keys() {
        let c = cfg(Actuator::Motor(motor()), Some(AntiAliasConfig { order: 4, cutoff_hz: 500.0 }));
        let p = Plant::new(c).unwrap();
        let bad = GapSensor::new(&p, GapSensorConfig { gain: 1.0, offset: 0.0, antialias: Some(AntiAliasConfig { order: 9, cutoff_hz: 300.0 }) });
        assert_eq!(bad.unwrap_err().field, "displacement_sensor.antialias_order");
    }
}
