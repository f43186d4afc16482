//! Discrete PID / PI controller with a fixed step.
//!
//! # Control law
//!
//! Parallel (non-interacting) form, continuous prototype
//!
//! ```text
//! u(t) = kp·(b·r − y) + ki·∫ e dt + kd·d/dt(x) / (1 + Tf·s) + kv·ṙ + ka·r̈ + bias
//! e = r − y,   x = −y (derivative on measurement, default) or x = e
//! ```
//!
//! Units: `kp` is output per input unit, `ki` output per (input unit · s),
//! `kd` output · s per input unit, `Tf` s, `dt` s. For the force PI of the
//! paper the input is N and the output mm, so `kp` is mm/N and `ki` mm/(N·s).
//!
//! # Discretization (`T` = `dt_s`)
//!
//! | method | integral | derivative filter `kd·s/(1 + Tf·s)` |
//! |---|---|---|
//! | backward Euler, `s ← (z−1)/(T·z)` | `I[k] = I[k−1] + ki·T·e[k]` | `D[k] = Tf/(Tf+T)·D[k−1] + kd/(Tf+T)·(x[k]−x[k−1])` |
//! | Tustin, `s ← 2(z−1)/(T(z+1))` | `I[k] = I[k−1] + ki·T/2·(e[k]+e[k−1])` | `D[k] = (2Tf−T)/(2Tf+T)·D[k−1] + 2kd/(2Tf+T)·(x[k]−x[k−1])` |
//! | forward Euler, `s ← (z−1)/T` | `I[k+1] = I[k] + ki·T·e[k]` (output uses `I[k]`) | `D[k] = (1−T/Tf)·D[k−1] + kd/Tf·(x[k]−x[k−1])` |
//!
//! Tustin and forward Euler need a derivative filter when `kd ≠ 0`
//! (Tustin's pure differentiator has its pole at z = −1, forward Euler's is
//! non-causal); forward Euler also needs `Tf > T/2` for a stable filter.
//! The filter can be given as `Tf` directly or as `N` with `Tf = kd/(kp·N)`.
//!
//! # The paper's PI
//!
//! The force controller `G_FC(s) = Kp·(s + Ki/Kp)/s = Kp + Ki/s` is exactly
//! `kp = Kp`, `ki = Ki`, `kd = 0`. The paper quotes it as a loop gain
//! `Kp·k = 3` (k = 233 N/mm contact stiffness) and a zero at `Ki/Kp = 2`
//! rad/s, i.e. `kp = 3/233 mm/N` and `ki = 2·kp mm/(N·s)`;
//! [`PidConfig::pi_from_zero`] builds it from those two numbers.
//!
//! # Anti-windup and the applied output
//!
//! The integrator is stored in output units (`I = ki·∫e`), so a change of
//! `ki` does not step the output. After the output `v` is formed and clamped
//! to `[output_min, output_max]`, the integrator update is *committed* with
//! the output that was really applied, `u`:
//!
//! * [`AntiWindup::Clamping`] (conditional integration): the increment is
//!   dropped when `u ≠ v` and the increment would push further into the
//!   limit.
//! * [`AntiWindup::BackCalculation`]: `I ← I + inc + (T/Tt)·(u − v)`.
//!
//! By default `u` is the PID's own clamp. When a limiter further downstream
//! cuts the command again (the amplifier's voltage or power limit),
//! [`Pid::track`] re-commits the last step with that limiter's real output,
//! which is what keeps a cascade free of windup. [`Pid::realizable_setpoint`]
//! tells an outer loop which set point this PID could actually have followed.
//!
//! The derivative is filtered and starts without a kick: the first step after
//! a reset takes `x[k−1] = x[k]`.

use crate::error::{check, ConfigError, Requirement};

/// How the continuous PID is mapped to a difference equation (see the module
/// table).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Discretization {
    /// `s ← (z−1)/(T·z)`; the current error enters the integral at once.
    #[default]
    BackwardEuler,
    /// Bilinear (trapezoidal) `s ← 2(z−1)/(T(z+1))`.
    Tustin,
    /// `s ← (z−1)/T`; the current error enters the integral one step later.
    ForwardEuler,
}

/// What the derivative term differentiates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum DerivativeOn {
    /// `x = −y`: no derivative kick on set-point steps (the PMAC's Ix31 acts
    /// on actual velocity the same way).
    #[default]
    Measurement,
    /// `x = e = r − y`.
    Error,
}

/// First-order low-pass on the derivative term, `kd·s/(1 + Tf·s)`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum DerivativeFilter {
    /// No filter (`Tf = 0`); allowed with backward Euler only.
    #[default]
    None,
    /// Filter time constant `Tf` in s.
    TimeConstant(f64),
    /// Filter coefficient `N`, `Tf = kd/(kp·N)` (Åström–Hägglund); needs `kp > 0`.
    N(f64),
}

/// Integrator protection when the output is limited.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum AntiWindup {
    /// Integrate regardless of saturation.
    None,
    /// Conditional integration: skip the increment while the applied output is
    /// limited in the direction the increment would push.
    #[default]
    Clamping,
    /// Back-calculation with tracking time constant `Tt` in s.
    BackCalculation {
        /// Tracking time constant `Tt` in s (> `dt_s/2`, else the tracking
        /// loop is unstable). `Tt = √(Ti·Td)` or `Ti` are the usual choices.
        tracking_time_s: f64,
    },
}

/// A PID in physical units; validated and turned into [`Pid`] by [`Pid::new`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PidConfig {
    /// Proportional gain, output per input unit.
    pub kp: f64,
    /// Integral gain, output per (input unit · s).
    pub ki: f64,
    /// Derivative gain, output · s per input unit.
    pub kd: f64,
    /// Sample period `T` in s (> 0).
    pub dt_s: f64,
    /// Difference-equation mapping of the integral and derivative terms.
    pub discretization: Discretization,
    /// Derivative on measurement (default) or on error.
    pub derivative_on: DerivativeOn,
    /// Derivative low-pass.
    pub derivative_filter: DerivativeFilter,
    /// Set-point weight `b` of the proportional term, `kp·(b·r − y)`; 1 = plain error.
    pub setpoint_weight: f64,
    /// Lower output limit (may be `-inf`).
    pub output_min: f64,
    /// Upper output limit (may be `+inf`).
    pub output_max: f64,
    /// Lower limit of the integral contribution, output units (PMAC Ix63 style).
    pub integral_min: f64,
    /// Upper limit of the integral contribution, output units.
    pub integral_max: f64,
    /// Integrator protection.
    pub anti_windup: AntiWindup,
    /// Velocity feed-forward `kv`: output per (set-point unit / s) (PMAC Ix32 style).
    pub velocity_ff: f64,
    /// Acceleration feed-forward `ka`: output per (set-point unit / s²) (PMAC Ix35 style).
    pub acceleration_ff: f64,
    /// Constant added to the output, output units (PMAC Ix29 style).
    pub bias: f64,
    /// Dead band half-width on the error, input units (≥ 0). Inside `±deadband`
    /// the error counts as zero; outside it is reduced by `deadband`, so the
    /// control law has no step at the band edge.
    pub deadband: f64,
    /// When `false`, the integrator holds while the set-point velocity input is
    /// non-zero (PMAC Ix34 = 1: integrate only when the commanded motion stops).
    pub integrate_while_moving: bool,
}

impl PidConfig {
    /// A PID with gains `kp`, `ki`, `kd` at period `dt_s`, no limits, clamping
    /// anti-windup, derivative on measurement without filter, backward Euler.
    pub const fn new(kp: f64, ki: f64, kd: f64, dt_s: f64) -> Self {
        Self {
            kp,
            ki,
            kd,
            dt_s,
            discretization: Discretization::BackwardEuler,
            derivative_on: DerivativeOn::Measurement,
            derivative_filter: DerivativeFilter::None,
            setpoint_weight: 1.0,
            output_min: f64::NEG_INFINITY,
            output_max: f64::INFINITY,
            integral_min: f64::NEG_INFINITY,
            integral_max: f64::INFINITY,
            anti_windup: AntiWindup::Clamping,
            velocity_ff: 0.0,
            acceleration_ff: 0.0,
            bias: 0.0,
            deadband: 0.0,
            integrate_while_moving: true,
        }
    }

    /// The paper's PI `Kp·(s + z)/s`: `kp = Kp`, `ki = Kp·z`, with the zero `z`
    /// in rad/s. For the force loop, `Kp = loop_gain / stiffness` in mm/N.
    ///
    /// ```
    /// use forcectl::pid::PidConfig;
    /// // loop gain Kp·k = 3 with k = 233 N/mm, zero at Ki/Kp = 2 rad/s
    /// let c = PidConfig::pi_from_zero(3.0 / 233.0, 2.0, 10.0 * 442.7e-6);
    /// assert_eq!(c.ki, 2.0 * 3.0 / 233.0);
    /// assert_eq!(c.kd, 0.0);
    /// ```
    pub const fn pi_from_zero(kp: f64, zero_rad_s: f64, dt_s: f64) -> Self {
        Self::new(kp, kp * zero_rad_s, 0.0, dt_s)
    }

    /// The derivative filter time constant `Tf` in s this configuration asks for.
    pub fn filter_time_constant_s(&self) -> f64 {
        match self.derivative_filter {
            DerivativeFilter::None => 0.0,
            DerivativeFilter::TimeConstant(tf) => tf,
            DerivativeFilter::N(n) => self.kd / (self.kp * n),
        }
    }
}

/// Validated PID coefficients. Immutable in the loop; build a new one to
/// retune and keep the [`PidState`] (see [`Pid::retune`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pid {
    cfg: PidConfig,
    /// Integral increment per unit error: `ki·T` or `ki·T/2` (Tustin).
    ki_t: f64,
    /// Derivative filter pole: `D[k] = d_a·D[k−1] + d_b·Δx`.
    d_a: f64,
    d_b: f64,
    /// Back-calculation gain `T/Tt` (0 unless back-calculation).
    aw_gain: f64,
    /// Output change per unit set-point change within one step (used to
    /// back out the realizable set point).
    dv_dr: f64,
    /// `setpoint_weight − 1`.
    sw_m1: f64,
    // Which optional features are on, so the step skips the others with a
    // predictable branch instead of doing neutral arithmetic.
    tustin: bool,
    forward: bool,
    d_on_error: bool,
    has_deadband: bool,
    has_integral_limits: bool,
    hold_while_moving: bool,
    has_feedforward: bool,
    has_setpoint_weight: bool,
}

/// Per-term contributions of one step, for logging and tests.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PidOutput {
    /// The output after the PID's own limits, output units.
    pub output: f64,
    /// The output before the limits (`p + i + d + ff`).
    pub unlimited: f64,
    /// Proportional contribution `kp·(b·r − y)` (dead band applied).
    pub p: f64,
    /// Integral contribution used in this output.
    pub i: f64,
    /// Filtered derivative contribution.
    pub d: f64,
    /// Feed-forward and bias contribution.
    pub ff: f64,
    /// +1 when clamped at `output_max`, −1 at `output_min`, 0 otherwise.
    pub saturated: i8,
    /// `false` when an input was not finite; the state was left untouched and
    /// `output` is NaN (a downstream [`crate::limit::Limiter`] turns that into
    /// a safe zero and a fault flag).
    pub valid: bool,
}

/// Mutable PID state. `Default` is at rest with zero integral.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PidState {
    /// Integral contribution carried to the next step, output units.
    integral: f64,
    /// Derivative filter output, output units.
    d: f64,
    x_prev: f64,
    /// Error (after the dead band) of the last step.
    e_prev: f64,
    primed: bool,
    // The last step, kept so that `track` can re-commit it with the real
    // applied output, `realizable_setpoint` can back out the set point and
    // `retune` can keep the output continuous.
    last_valid: bool,
    last_i_base: f64,
    last_inc: f64,
    last_v: f64,
    last_r: f64,
    last_rv: f64,
    last_ra: f64,
    // The last step call had a non-finite input: there is no step for
    // `track` to re-commit (the one before it was already committed).
    last_invalid: bool,
}

impl PidState {
    /// The integral contribution that the next step starts from, output units.
    pub fn integral(&self) -> f64 {
        self.integral
    }

    /// The unlimited output of the last valid step.
    pub fn last_unlimited(&self) -> f64 {
        self.last_v
    }

    /// `true` once a step has run since the last reset.
    pub fn is_primed(&self) -> bool {
        self.primed
    }
}

/// `v` limited to `[lo, hi]`, for a finite `v` and validated bounds: no
/// `f64::clamp` panic path and no NaN handling (one `maxsd`/`minsd` each).
#[inline(always)]
pub(crate) fn clampf(v: f64, lo: f64, hi: f64) -> f64 {
    let v = if v < lo { lo } else { v };
    if v > hi {
        hi
    } else {
        v
    }
}

impl Pid {
    /// Validate `cfg` and compute the difference-equation coefficients.
    ///
    /// # Errors
    /// A [`ConfigError`] naming the field when a gain or period is not finite,
    /// `dt_s ≤ 0`, the limits are not ordered, the filter is missing or
    /// unstable for the chosen discretization, or a time constant is not > 0.
    pub fn new(cfg: PidConfig) -> Result<Self, ConfigError> {
        check::finite("kp", cfg.kp)?;
        check::finite("ki", cfg.ki)?;
        check::finite("kd", cfg.kd)?;
        let t = check::positive("dt_s", cfg.dt_s)?;
        check::finite("setpoint_weight", cfg.setpoint_weight)?;
        check::ordered("output_min", cfg.output_min, "output_max", cfg.output_max)?;
        check::ordered("integral_min", cfg.integral_min, "integral_max", cfg.integral_max)?;
        check::finite("velocity_ff", cfg.velocity_ff)?;
        check::finite("acceleration_ff", cfg.acceleration_ff)?;
        check::finite("bias", cfg.bias)?;
        check::non_negative("deadband", cfg.deadband)?;

        let tf = match cfg.derivative_filter {
            DerivativeFilter::None => 0.0,
            DerivativeFilter::TimeConstant(tf) => check::positive("tf_s", tf)?,
            DerivativeFilter::N(n) => {
                check::positive("n", n)?;
                if !(cfg.kp > 0.0) {
                    return Err(ConfigError::new(
                        "kp",
                        cfg.kp,
                        Requirement::Consistent("must be > 0 to set the derivative filter by N (Tf = kd/(kp·N)); give tf_s instead"),
                    ));
                }
                cfg.kd.abs() / (cfg.kp * n)
            }
        };

        let (ki_t, d_a, d_b) = match cfg.discretization {
            Discretization::BackwardEuler => (cfg.ki * t, tf / (tf + t), cfg.kd / (tf + t)),
            Discretization::Tustin => {
                if cfg.kd != 0.0 && tf == 0.0 {
                    return Err(ConfigError::new(
                        "tf_s",
                        0.0,
                        Requirement::Consistent("a Tustin derivative needs a filter (tf_s > 0 or n > 0): without one its pole sits at z = -1"),
                    ));
                }
                let den = 2.0 * tf + t;
                (cfg.ki * t * 0.5, (2.0 * tf - t) / den, 2.0 * cfg.kd / den)
            }
            Discretization::ForwardEuler => {
                if cfg.kd != 0.0 && !(tf > 0.5 * t) {
                    return Err(ConfigError::new(
                        "tf_s",
                        tf,
                        Requirement::Consistent("a forward-Euler derivative needs a filter with tf_s > dt_s/2, else it is non-causal or unstable"),
                    ));
                }
                if cfg.kd == 0.0 {
                    (cfg.ki * t, 0.0, 0.0)
                } else {
                    (cfg.ki * t, 1.0 - t / tf, cfg.kd / tf)
                }
            }
        };

        let aw_gain = match cfg.anti_windup {
            AntiWindup::BackCalculation { tracking_time_s } => {
                let tt = check::positive("tracking_time_s", tracking_time_s)?;
                // While saturated the integrator error obeys Δ' = (1 − T/Tt)·Δ + …:
                // stable only for Tt > T/2 (as the forward-Euler filter's Tf).
                if !(tt > 0.5 * t) {
                    return Err(ConfigError::new(
                        "tracking_time_s",
                        tt,
                        Requirement::Consistent("must be > dt_s/2, else back-calculation makes the saturated integrator oscillate"),
                    ));
                }
                t / tt
            }
            _ => 0.0,
        };

        // Within one step: v depends on r through kp·b, through the derivative
        // when it acts on the error, and through the integral increment when
        // the current error enters it at once.
        let di_dr = match cfg.discretization {
            Discretization::ForwardEuler => 0.0,
            _ => ki_t,
        };
        let dd_dr = match cfg.derivative_on {
            DerivativeOn::Error => d_b,
            DerivativeOn::Measurement => 0.0,
        };
        let dv_dr = cfg.kp * cfg.setpoint_weight + dd_dr + di_dr;

        Ok(Self {
            cfg,
            ki_t,
            d_a,
            d_b,
            aw_gain,
            dv_dr,
            sw_m1: cfg.setpoint_weight - 1.0,
            tustin: cfg.discretization == Discretization::Tustin,
            forward: cfg.discretization == Discretization::ForwardEuler,
            d_on_error: cfg.derivative_on == DerivativeOn::Error,
            has_deadband: cfg.deadband > 0.0,
            has_integral_limits: cfg.integral_min.is_finite() || cfg.integral_max.is_finite(),
            hold_while_moving: !cfg.integrate_while_moving,
            has_feedforward: cfg.velocity_ff != 0.0 || cfg.acceleration_ff != 0.0,
            has_setpoint_weight: cfg.setpoint_weight != 1.0,
        })
    }

    /// The configuration these coefficients were built from.
    pub fn config(&self) -> &PidConfig {
        &self.cfg
    }

    /// Dead band on the error: zero inside `±db`, shifted by `db` outside, so
    /// the law is continuous at the band edge.
    #[inline]
    fn deadband(&self, e: f64) -> f64 {
        let db = self.cfg.deadband;
        if e > db {
            e - db
        } else if e < -db {
            e + db
        } else {
            0.0
        }
    }

    /// One step with set point `r` and measurement `y`; set-point velocity and
    /// acceleration feed-forward inputs are zero.
    #[inline(always)]
    pub fn step(&self, s: &mut PidState, r: f64, y: f64) -> PidOutput {
        self.step_ff(s, r, y, 0.0, 0.0)
    }

    /// One step with set point `r`, measurement `y` and the set point's
    /// velocity `rv` (unit/s) and acceleration `ra` (unit/s²) for the
    /// feed-forward terms. The integrator is committed with the PID's own
    /// clamp as the applied output; call [`Pid::track`] afterwards when a
    /// downstream limiter changed it.
    ///
    /// Cost is constant; no allocation, no panic.
    #[inline(always)]
    pub fn step_ff(&self, s: &mut PidState, r: f64, y: f64, rv: f64, ra: f64) -> PidOutput {
        let o = self.step_ff_then_track(s, r, y, rv, ra);
        if o.valid {
            s.integral = self.commit(s.last_i_base, s.last_inc, o.unlimited, o.output);
        }
        o
    }

    /// [`Pid::step_ff`] for a caller that commits the step with the output a
    /// downstream limiter really applied: the integrator is left as it was
    /// for [`Pid::track`] to commit, which must follow (a cascade's position
    /// loop tracks every step). `step_ff` followed by `track(u)` and this
    /// followed by `track(u)` leave the same state: `step_ff`'s own commit
    /// is the one `track` replaces.
    #[inline(always)]
    pub fn step_ff_then_track(&self, s: &mut PidState, r: f64, y: f64, rv: f64, ra: f64) -> PidOutput {
        // `&`, not `&&`: four independent tests, one branch.
        if !(r.is_finite() & y.is_finite() & rv.is_finite() & ra.is_finite()) {
            s.last_invalid = true;
            return PidOutput { output: f64::NAN, unlimited: f64::NAN, valid: false, ..PidOutput::default() };
        }
        s.last_invalid = false;
        let c = &self.cfg;
        let e_raw = r - y;
        let e = if self.has_deadband { self.deadband(e_raw) } else { e_raw };
        // kp·(b·r − y) with the dead band acting on the error part.
        let p = if self.has_setpoint_weight { c.kp * (e + self.sw_m1 * r) } else { c.kp * e };
        let x = if self.d_on_error { e_raw } else { -y };
        if !s.primed {
            // No derivative kick and no Tustin half-step from a stale error.
            s.x_prev = x;
            s.e_prev = e;
            s.primed = true;
        }
        let d = self.d_a * s.d + self.d_b * (x - s.x_prev);
        let mut inc = if self.tustin { self.ki_t * (e + s.e_prev) } else { self.ki_t * e };
        if self.hold_while_moving && rv != 0.0 {
            inc = 0.0;
        }
        let i_base = s.integral;
        let i = if self.forward {
            i_base
        } else if self.has_integral_limits {
            clampf(i_base + inc, c.integral_min, c.integral_max)
        } else {
            i_base + inc
        };
        let ff = if self.has_feedforward { c.velocity_ff * rv + c.acceleration_ff * ra + c.bias } else { c.bias };
        // In the documented order, so that the reported terms sum to it exactly.
        let v = p + i + d + ff;
        let u = clampf(v, c.output_min, c.output_max);
        let saturated = (v > u) as i8 - (v < u) as i8;

        s.d = d;
        s.x_prev = x;
        s.e_prev = e;
        s.last_valid = true;
        s.last_i_base = i_base;
        s.last_inc = inc;
        s.last_v = v;
        s.last_r = r;
        s.last_rv = rv;
        s.last_ra = ra;
        PidOutput { output: u, unlimited: v, p, i, d, ff, saturated, valid: true }
    }

    /// The integrator value after a step whose unlimited output was `v` and
    /// whose really applied output was `u`.
    #[inline]
    fn commit(&self, i_base: f64, inc: f64, v: f64, u: f64) -> f64 {
        let c = &self.cfg;
        let i = match c.anti_windup {
            AntiWindup::None => i_base + inc,
            AntiWindup::Clamping => {
                if (v > u && inc > 0.0) || (v < u && inc < 0.0) {
                    i_base
                } else {
                    i_base + inc
                }
            }
            AntiWindup::BackCalculation { .. } => i_base + inc + self.aw_gain * (u - v),
        };
        if self.has_integral_limits {
            clampf(i, c.integral_min, c.integral_max)
        } else {
            i
        }
    }

    /// Re-commit the last step's integrator update with the output that was
    /// really applied downstream (e.g. after the amplifier limiter), so that
    /// anti-windup sees the true saturation. Idempotent; a non-finite
    /// `applied`, or a last step whose input was not finite, is ignored and
    /// `false` returned.
    #[inline]
    pub fn track(&self, s: &mut PidState, applied: f64) -> bool {
        if !applied.is_finite() || !s.last_valid || s.last_invalid {
            return false;
        }
        s.integral = self.commit(s.last_i_base, s.last_inc, s.last_v, applied);
        true
    }

    /// The set point that would have produced `applied` in the last step, all
    /// else equal: `r* = r + (applied − v)/(∂v/∂r)`. An outer loop feeds `r*`
    /// to its own [`Pid::track`] so that it stops winding up while this loop
    /// saturates (conditioning technique). Returns the last set point when
    /// the output does not depend on it.
    #[inline]
    pub fn realizable_setpoint(&self, s: &PidState, applied: f64) -> f64 {
        if !s.last_valid || !applied.is_finite() || self.dv_dr == 0.0 {
            return s.last_r;
        }
        s.last_r + (applied - s.last_v) / self.dv_dr
    }

    /// Start over at rest with the output at `output` (the integrator takes
    /// `output − bias`, clipped to the integral limits): bumpless hand-over
    /// from manual or from another controller.
    pub fn reset(&self, s: &mut PidState, output: f64) {
        *s = PidState::default();
        let i = if output.is_finite() { output - self.cfg.bias } else { 0.0 };
        s.integral = clampf(i, self.cfg.integral_min, self.cfg.integral_max);
    }

    /// Move `s` from the coefficients `old` to `self` without a bump: the
    /// derivative state is rescaled to the new `kd` and the integrator takes
    /// up the change in the proportional, derivative and feed-forward terms,
    /// so the same inputs give the same unlimited output as before.
    pub fn retune(&self, old: &Pid, s: &mut PidState) {
        if !s.last_valid {
            return;
        }
        let (a, b) = (&old.cfg, &self.cfg);
        let (e, r) = (s.e_prev, s.last_r);
        let p_old = a.kp * (e + (a.setpoint_weight - 1.0) * r);
        let p_new = b.kp * (e + (b.setpoint_weight - 1.0) * r);
        let ff_old = a.velocity_ff * s.last_rv + a.acceleration_ff * s.last_ra + a.bias;
        let ff_new = b.velocity_ff * s.last_rv + b.acceleration_ff * s.last_ra + b.bias;
        // D is kd times the filtered derivative: divide first, so that a tiny
        // old kd cannot overflow the ratio (0·inf would make the state NaN).
        let d_new = if a.kd != 0.0 { (s.d / a.kd) * b.kd } else { 0.0 };
        let shift = (p_old - p_new) + (s.d - d_new) + (ff_old - ff_new);
        s.d = d_new;
        s.integral = clampf(s.integral + shift, b.integral_min, b.integral_max);
        // The old terms are recomputed from the old gains, so retunes compose;
        // shifting the last step's integral base keeps a later `track` of that
        // step from undoing the hand-over.
        s.last_i_base += shift;
    }
}


impl crate::process::Process for Pid {
    type State = PidState;
    /// Set point, measurement, set-point velocity and acceleration.
    type Input = (f64, f64, f64, f64);
    type Output = PidOutput;

    #[inline]
    fn process(&self, s: &mut PidState, (r, y, rv, ra): Self::Input) -> PidOutput {
        self.step_ff(s, r, y, rv, ra)
    }
}

impl crate::options::Named for Discretization {
    const CHOICES: &'static [(&'static str, Self)] =
        &[("backward_euler", Self::BackwardEuler), ("tustin", Self::Tustin), ("forward_euler", Self::ForwardEuler)];
    const LIST: &'static str = "'backward_euler', 'tustin', 'forward_euler'";
}

impl crate::options::Named for DerivativeOn {
    const CHOICES: &'static [(&'static str, Self)] = &[("measurement", Self::Measurement), ("error", Self::Error)];
    const LIST: &'static str = "'measurement', 'error'";
}

#[cfg(test)]
mod tests {
    use super::*;

    const T: f64 = 0.01;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-12 * (1.0 + a.abs().max(b.abs()))
    }

    #[test]
    fn a_step_left_for_track_then_tracked_is_step_ff_then_tracked() {
        // every anti-windup, integral limits, clamps that bind, feed-forward
        // holding the integrator, and a non-finite input on the way
        let mut base = PidConfig::new(2.0, 30.0, 0.05, T);
        base.derivative_filter = DerivativeFilter::TimeConstant(0.02);
        base.output_min = -1.0;
        base.output_max = 1.5;
        base.integral_min = -0.8;
        base.integral_max = 0.9;
        base.integrate_while_moving = false;
        let mut variants = [base; 4];
        variants[1].anti_windup = AntiWindup::None;
        variants[2].anti_windup = AntiWindup::BackCalculation { tracking_time_s: 0.05 };
        variants[3].discretization = Discretization::Tustin;
        for cfg in variants {
            let pid = Pid::new(cfg).unwrap();
            let (mut a, mut b) = (PidState::default(), PidState::default());
            for k in 0..600 {
                let r = if k % 97 < 50 { 1.0 } else { -0.7 };
                let y = if k == 300 { f64::NAN } else { 0.3 * libm::sin(k as f64 * 0.05) };
                let rv = if k % 40 < 5 { 0.2 } else { 0.0 };
                let (oa, ob) = (pid.step_ff(&mut a, r, y, rv, 0.0), pid.step_ff_then_track(&mut b, r, y, rv, 0.0));
                let bits = |o: PidOutput| (o.valid, o.saturated, [o.output, o.unlimited, o.p, o.i, o.d, o.ff].map(f64::to_bits));
                assert_eq!(bits(oa), bits(ob), "k = {k}");
                // the limiter downstream cuts some steps further
                let applied = if oa.output.is_finite() { oa.output.clamp(-0.6, 1.2) } else { 0.0 };
                assert_eq!(pid.track(&mut a, applied), pid.track(&mut b, applied));
                assert_eq!(a, b, "k = {k}");
            }
        }
    }

    #[test]
    fn proportional_only_is_kp_times_error() {
        let pid = Pid::new(PidConfig::new(2.0, 0.0, 0.0, T)).unwrap();
        let mut s = PidState::default();
        let o = pid.step(&mut s, 1.5, 0.5);
        assert_eq!(o.output, 2.0); // 2·(1.5 − 0.5)
        assert_eq!(o.p, 2.0);
    }

    #[test]
    fn backward_euler_integral_includes_current_error() {
        let pid = Pid::new(PidConfig::new(0.0, 10.0, 0.0, T)).unwrap();
        let mut s = PidState::default();
        assert!(close(pid.step(&mut s, 1.0, 0.0).output, 0.1)); // 10·0.01·1
        assert!(close(pid.step(&mut s, 1.0, 0.0).output, 0.2));
    }

    #[test]
    fn forward_euler_integral_lags_one_step() {
        let mut c = PidConfig::new(0.0, 10.0, 0.0, T);
        c.discretization = Discretization::ForwardEuler;
        let pid = Pid::new(c).unwrap();
        let mut s = PidState::default();
        assert_eq!(pid.step(&mut s, 1.0, 0.0).output, 0.0);
        assert!(close(pid.step(&mut s, 1.0, 0.0).output, 0.1));
    }

    #[test]
    fn tustin_integral_averages_errors() {
        let mut c = PidConfig::new(0.0, 10.0, 0.0, T);
        c.discretization = Discretization::Tustin;
        let pid = Pid::new(c).unwrap();
        let mut s = PidState::default();
        // first step after reset: e[k−1] := e[k] → 0.05·(1 + 1) = 0.1
        assert!(close(pid.step(&mut s, 1.0, 0.0).output, 0.1));
        // 0.1 + 0.05·(3 + 1) = 0.3
        assert!(close(pid.step(&mut s, 3.0, 0.0).output, 0.3));
    }

    #[test]
    fn derivative_on_measurement_has_no_setpoint_kick() {
        let pid = Pid::new(PidConfig::new(0.0, 0.0, 1.0, T)).unwrap();
        let mut s = PidState::default();
        pid.step(&mut s, 0.0, 0.0);
        assert_eq!(pid.step(&mut s, 5.0, 0.0).d, 0.0);
        // y rises by 0.02 in one step: D = −1·0.02/0.01 = −2
        assert!(close(pid.step(&mut s, 5.0, 0.02).d, -2.0));
    }

    #[test]
    fn filtered_derivative_backward_euler_matches_hand_numbers() {
        let mut c = PidConfig::new(0.0, 0.0, 1.0, T);
        c.derivative_on = DerivativeOn::Error;
        c.derivative_filter = DerivativeFilter::TimeConstant(0.01);
        let pid = Pid::new(c).unwrap();
        let mut s = PidState::default();
        pid.step(&mut s, 0.0, 0.0);
        // D = 0.5·0 + 1/0.02·(1 − 0) = 50
        assert!(close(pid.step(&mut s, 1.0, 0.0).d, 50.0));
        // D = 0.5·50 + 0 = 25
        assert!(close(pid.step(&mut s, 1.0, 0.0).d, 25.0));
    }

    #[test]
    fn setpoint_weight_scales_the_reference_in_p_only() {
        let mut c = PidConfig::new(2.0, 0.0, 0.0, T);
        c.setpoint_weight = 0.5;
        let pid = Pid::new(c).unwrap();
        let mut s = PidState::default();
        assert_eq!(pid.step(&mut s, 4.0, 1.0).p, 2.0); // 2·(0.5·4 − 1)
    }

    #[test]
    fn deadband_has_no_step_at_the_edge() {
        let mut c = PidConfig::new(1.0, 0.0, 0.0, T);
        c.deadband = 0.5;
        let pid = Pid::new(c).unwrap();
        let mut s = PidState::default();
        assert_eq!(pid.step(&mut s, 0.4, 0.0).output, 0.0);
        assert!(close(pid.step(&mut s, 0.5000001, 0.0).output, 1e-7));
        assert_eq!(pid.step(&mut s, -2.0, 0.0).output, -1.5);
    }

    #[test]
    fn feedforward_and_bias_add_to_output() {
        let mut c = PidConfig::new(0.0, 0.0, 0.0, T);
        c.velocity_ff = 2.0;
        c.acceleration_ff = 0.5;
        c.bias = 1.0;
        let pid = Pid::new(c).unwrap();
        let mut s = PidState::default();
        assert_eq!(pid.step_ff(&mut s, 0.0, 0.0, 3.0, 4.0).output, 9.0); // 2·3 + 0.5·4 + 1
    }

    #[test]
    fn clamping_stops_integration_while_saturated() {
        let mut c = PidConfig::new(0.0, 100.0, 0.0, T);
        c.output_max = 1.0;
        let pid = Pid::new(c).unwrap();
        let mut s = PidState::default();
        for _ in 0..100 {
            pid.step(&mut s, 1.0, 0.0);
        }
        // 1 per step until the limit; the step that crosses 1 is dropped
        assert!(s.integral() <= 1.0);
        // leaves saturation on the first negative error
        assert!(pid.step(&mut s, -1.0, 0.0).output < 1.0);
    }

    #[test]
    fn back_calculation_pulls_integrator_to_the_limit() {
        let mut c = PidConfig::new(0.0, 100.0, 0.0, T);
        c.output_max = 1.0;
        c.anti_windup = AntiWindup::BackCalculation { tracking_time_s: T };
        let pid = Pid::new(c).unwrap();
        let mut s = PidState::default();
        for _ in 0..1000 {
            pid.step(&mut s, 1.0, 0.0);
        }
        // T/Tt = 1 and ki·T = 1: I ← I + 1 + (1 − (I + 1)) = 1 at every step
        assert!(close(s.integral(), 1.0), "integral {}", s.integral());
    }

    #[test]
    fn track_uses_the_downstream_applied_output() {
        let pid = Pid::new(PidConfig::new(0.0, 100.0, 0.0, T)).unwrap();
        let mut s = PidState::default();
        let o = pid.step(&mut s, 1.0, 0.0);
        assert!(close(s.integral(), 1.0));
        // a limiter downstream let only 0.5 through: the increment is dropped
        assert!(pid.track(&mut s, 0.5));
        assert_eq!(s.integral(), 0.0);
        assert_eq!(o.output, 1.0);
        // idempotent
        pid.track(&mut s, 0.5);
        assert_eq!(s.integral(), 0.0);
        // and undone when the applied output equals the command again
        pid.track(&mut s, 1.0);
        assert!(close(s.integral(), 1.0));
    }

    #[test]
    fn realizable_setpoint_reproduces_applied_output() {
        let pid = Pid::new(PidConfig::new(4.0, 0.0, 0.0, T)).unwrap();
        let mut s = PidState::default();
        pid.step(&mut s, 10.0, 0.0); // v = 40
        let r = pid.realizable_setpoint(&s, 8.0);
        assert!(close(r, 2.0)); // 4·2 = 8
    }

    #[test]
    fn reset_to_output_is_bumpless() {
        let mut c = PidConfig::new(1.0, 5.0, 0.0, T);
        c.bias = 0.25;
        let pid = Pid::new(c).unwrap();
        let mut s = PidState::default();
        pid.reset(&mut s, 3.0);
        assert!(close(pid.step(&mut s, 0.0, 0.0).output, 3.0));
    }

    #[test]
    fn retune_keeps_output_continuous() {
        let a = Pid::new(PidConfig::new(1.0, 1.0, 0.0, T)).unwrap();
        let b = Pid::new(PidConfig::new(5.0, 1.0, 0.0, T)).unwrap();
        let mut s = PidState::default();
        let before = a.step(&mut s, 2.0, 0.0).output;
        b.retune(&a, &mut s);
        let after = b.step(&mut s, 2.0, 0.0).output;
        // only the new integral increment ki·T·e = 0.02 separates them
        assert!(close(after - before, 0.02), "{before} → {after}");
    }

    #[test]
    fn two_retunes_in_a_row_equal_one_combined_retune() {
        // kp 1 → 3 then ki 2 → 0.5 (two setters in Python) must equal one
        // change of both; before the fix the second retune took the
        // proportional hand-over again from the stale last.p.
        let a = Pid::new(PidConfig::new(1.0, 2.0, 0.0, T)).unwrap();
        let b = Pid::new(PidConfig::new(3.0, 2.0, 0.0, T)).unwrap();
        let c = Pid::new(PidConfig::new(3.0, 0.5, 0.0, T)).unwrap();
        let mut s1 = PidState::default();
        let before = a.step(&mut s1, 2.0, 0.0).output; // 1·2 + 2·0.01·2 = 2.04
        let mut s2 = s1;
        b.retune(&a, &mut s1);
        c.retune(&b, &mut s1);
        c.retune(&a, &mut s2);
        assert_eq!(s1.integral(), s2.integral());
        // I = 0.04 − (6 − 2) = −3.96; next output 6 − 3.96 + 0.5·0.01·2 = 2.05
        let after = c.step(&mut s1, 2.0, 0.0).output;
        assert!(close(after, 2.05), "{before} → {after}");
    }

    #[test]
    fn retune_from_a_tiny_kd_keeps_the_state_finite() {
        let a = Pid::new(PidConfig::new(0.0, 0.0, 1e-300, T)).unwrap();
        let b = Pid::new(PidConfig::new(0.0, 0.0, 1e10, T)).unwrap();
        let mut s = PidState::default();
        a.step(&mut s, 0.0, 0.0);
        b.retune(&a, &mut s); // the ratio 1e310 overflows to inf, and 0·inf = NaN
        assert_eq!(b.step(&mut s, 0.0, 0.0).output, 0.0);
        assert_eq!(s.integral(), 0.0);
    }

    #[test]
    fn track_after_a_non_finite_step_is_ignored() {
        // step → limiter → track: a NaN input makes the limiter output 0 V,
        // and tracking that 0 V must not re-commit the step before the NaN.
        let pid = Pid::new(PidConfig::new(1.0, 10.0, 0.0, T)).unwrap();
        let mut s = PidState::default();
        pid.step(&mut s, 0.5, 0.0);
        let integral = s.integral(); // 0.05
        assert!(pid.step(&mut s, f64::NAN, 0.0).output.is_nan());
        assert!(!pid.track(&mut s, 0.0));
        assert_eq!(s.integral(), integral);
        // the next valid step can be tracked again
        pid.step(&mut s, 0.5, 0.0);
        assert!(pid.track(&mut s, 0.0));
    }

    #[test]
    fn hold_integral_while_moving_like_pmac_ix34() {
        let mut c = PidConfig::new(0.0, 10.0, 0.0, T);
        c.integrate_while_moving = false;
        let pid = Pid::new(c).unwrap();
        let mut s = PidState::default();
        assert_eq!(pid.step_ff(&mut s, 1.0, 0.0, 1.0, 0.0).output, 0.0);
        assert!(close(pid.step_ff(&mut s, 1.0, 0.0, 0.0, 0.0).output, 0.1));
    }

    #[test]
    fn non_finite_input_leaves_state_untouched() {
        let pid = Pid::new(PidConfig::new(1.0, 1.0, 1.0, T)).unwrap();
        let mut s = PidState::default();
        pid.step(&mut s, 1.0, 0.0);
        let before = s;
        let o = pid.step(&mut s, f64::NAN, 0.0);
        assert!(!o.valid && o.output.is_nan());
        // untouched apart from the note that the last call was invalid
        assert_eq!(PidState { last_invalid: false, ..s }, before);
        let mut clean = before;
        assert_eq!(pid.step(&mut s, 1.0, 0.5), pid.step(&mut clean, 1.0, 0.5));
    }

    #[test]
    fn back_calculation_faster_than_half_a_period_is_rejected() {
        let mut c = PidConfig::new(0.0, 100.0, 0.0, T);
        c.anti_windup = AntiWindup::BackCalculation { tracking_time_s: 0.4 * T };
        assert_eq!(Pid::new(c).unwrap_err().field, "tracking_time_s");
        c.anti_windup = AntiWindup::BackCalculation { tracking_time_s: 0.6 * T };
        assert!(Pid::new(c).is_ok());
    }

    #[test]
    fn invalid_configs_name_the_field() {
        assert_eq!(Pid::new(PidConfig::new(1.0, 0.0, 0.0, 0.0)).unwrap_err().field, "dt_s");
        assert_eq!(Pid::new(PidConfig::new(f64::NAN, 0.0, 0.0, T)).unwrap_err().field, "kp");
        let mut c = PidConfig::new(1.0, 0.0, 1.0, T);
        c.discretization = Discretization::Tustin;
        assert_eq!(Pid::new(c).unwrap_err().field, "tf_s");
        c.discretization = Discretization::ForwardEuler;
        c.derivative_filter = DerivativeFilter::TimeConstant(T / 4.0);
        assert_eq!(Pid::new(c).unwrap_err().field, "tf_s");
        let mut c = PidConfig::new(1.0, 0.0, 0.0, T);
        c.output_min = 1.0;
        c.output_max = -1.0;
        assert_eq!(Pid::new(c).unwrap_err().field, "output_max");
    }
}
