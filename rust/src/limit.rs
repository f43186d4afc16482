//! Amplifier command limiting: voltage clamp, current and winding-power
//! limits with back-EMF, slew rate. Every step says which limit acted.
//!
//! # The limits as one interval
//!
//! With back-EMF `e = ke·ω` (ω the velocity input, `ke` in V per velocity
//! unit) the winding current for a command `v` is `i = (v − e)/R`, and the
//! copper loss `p = i²·R`. A current limit `|i| ≤ Imax` and a power limit
//! `p ≤ Pmax` are both a band around the back-EMF:
//!
//! ```text
//! |v − e| ≤ w,   w = min(R·Imax, √(Pmax·R))
//! ```
//!
//! For the paper's amplifier, `Pmax = 120 W` and `R = 1.04 Ω` give
//! `w = √(124.8) ≈ 11.17 V`: at stall the power cap binds at about 11 V,
//! well inside the ±24 V rails. Moving, the band follows the back-EMF.
//!
//! The output is the command clamped to the intersection of
//! `[v_min, v_max]`, the band, and the slew window
//! `[v_prev − S·dt, v_prev + S·dt]`. When they cannot all hold, precedence
//! is: voltage rails, then current/power, then slew; the output then sits on
//! the bound nearest to the lower-precedence interval and
//! [`flags::UNREACHABLE`] is set. This happens only when the back-EMF lies
//! beyond the rails (the motor is driven faster than the supply can) or the
//! band moved further in one step than the slew rate allows.
//!
//! A non-finite command or velocity gives a zero output and [`flags::FAULT`]:
//! NaN never reaches the amplifier.

use crate::error::{check, ConfigError, Requirement};

/// Bits of [`LimitOutput::flags`], which limit acted in a step.
pub mod flags {
    /// Clamped at the upper voltage rail.
    pub const VOLTAGE_HIGH: u8 = 1 << 0;
    /// Clamped at the lower voltage rail.
    pub const VOLTAGE_LOW: u8 = 1 << 1;
    /// Held by the slew-rate limit.
    pub const SLEW: u8 = 1 << 2;
    /// Held by the current limit.
    pub const CURRENT: u8 = 1 << 3;
    /// Held by the winding-power limit.
    pub const POWER: u8 = 1 << 4;
    /// Non-finite command or velocity: output forced to zero.
    pub const FAULT: u8 = 1 << 5;
    /// A lower-precedence limit could not be met (see the module docs).
    pub const UNREACHABLE: u8 = 1 << 6;
}

/// Amplifier limits in physical units. Use `f64::INFINITY` to switch a limit
/// off.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LimiterConfig {
    /// Lower voltage rail, V.
    pub v_min: f64,
    /// Upper voltage rail, V.
    pub v_max: f64,
    /// Slew-rate limit, V/s (`inf` = off).
    pub slew_v_per_s: f64,
    /// Step period, s (used by the slew limit).
    pub dt_s: f64,
    /// Current limit, A (`inf` = off).
    pub current_max_a: f64,
    /// Winding-power limit `i²R`, W (`inf` = off).
    pub power_max_w: f64,
    /// Winding resistance, Ω; 0 = unknown (then current and power are not
    /// reported and cannot be limited).
    pub resistance_ohm: f64,
    /// Back-EMF constant, V per unit of the velocity input (e.g. V·s/mm for a
    /// linear velocity in mm/s); 0 ignores back-EMF.
    pub back_emf_v_per_unit: f64,
}

impl LimiterConfig {
    /// A symmetric voltage clamp `±v_max` and nothing else.
    pub const fn symmetric(v_max: f64, dt_s: f64) -> Self {
        Self {
            v_min: -v_max,
            v_max,
            slew_v_per_s: f64::INFINITY,
            dt_s,
            current_max_a: f64::INFINITY,
            power_max_w: f64::INFINITY,
            resistance_ohm: 0.0,
            back_emf_v_per_unit: 0.0,
        }
    }
}

/// Validated limiter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limiter {
    cfg: LimiterConfig,
    /// Half-width of the current/power band around the back-EMF, V.
    band: f64,
    band_flag: u8,
    slew_step: f64,
    inv_r: f64,
}

/// State: the previous output (for the slew limit). `Default`: 0 V.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LimiterState {
    prev: f64,
    faults: u64,
}

impl LimiterState {
    /// The last output, V.
    pub fn previous(&self) -> f64 {
        self.prev
    }
    /// Number of faulted (non-finite) steps seen.
    pub fn faults(&self) -> u64 {
        self.faults
    }
    /// Start from output `v` (e.g. the amplifier's present command).
    pub fn reset(&mut self, v: f64) {
        self.prev = if v.is_finite() { v } else { 0.0 };
    }
}

/// One limiter step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LimitOutput {
    /// The limited command, V. Always finite.
    pub value: f64,
    /// Which limits acted ([`flags`]); 0 when the command passed unchanged.
    pub flags: u8,
    /// Winding current `(value − e)/R`, A (NaN when R is unknown).
    pub current_a: f64,
    /// Winding power `i²R`, W (NaN when R is unknown).
    pub power_w: f64,
}

impl Limiter {
    /// Validate the limits.
    ///
    /// # Errors
    /// When a rail is NaN, `v_max ≤ v_min`, the rails exclude 0 V, `dt_s ≤ 0`,
    /// a limit is not > 0, or a current or power limit is set without a
    /// winding resistance.
    pub fn new(cfg: LimiterConfig) -> Result<Self, ConfigError> {
        check::ordered("v_min", cfg.v_min, "v_max", cfg.v_max)?;
        if cfg.v_min > 0.0 || cfg.v_max < 0.0 {
            let (f, v) = if cfg.v_min > 0.0 { ("v_min", cfg.v_min) } else { ("v_max", cfg.v_max) };
            return Err(ConfigError::new(f, v, Requirement::Consistent("the rails must include 0 V (the safe output)")));
        }
        check::positive("dt_s", cfg.dt_s)?;
        check::positive_or_inf("slew_v_per_s", cfg.slew_v_per_s)?;
        check::positive_or_inf("current_max_a", cfg.current_max_a)?;
        check::positive_or_inf("power_max_w", cfg.power_max_w)?;
        check::finite("back_emf_v_per_unit", cfg.back_emf_v_per_unit)?;
        let r = cfg.resistance_ohm;
        if !(r.is_finite() && r >= 0.0) {
            return Err(ConfigError::new("resistance_ohm", r, Requirement::NonNegative));
        }
        if r == 0.0 && (cfg.current_max_a.is_finite() || cfg.power_max_w.is_finite()) {
            return Err(ConfigError::new(
                "resistance_ohm",
                r,
                Requirement::Consistent("must be > 0 to limit current or winding power"),
            ));
        }
        let w_i = r * cfg.current_max_a;
        let w_p = libm::sqrt(cfg.power_max_w * r);
        let (band, band_flag) = if w_i <= w_p { (w_i, flags::CURRENT) } else { (w_p, flags::POWER) };
        let (band, band_flag) = if band.is_finite() { (band, band_flag) } else { (f64::INFINITY, 0) };
        Ok(Self {
            cfg,
            band,
            band_flag,
            slew_step: cfg.slew_v_per_s * cfg.dt_s,
            inv_r: if r > 0.0 { 1.0 / r } else { f64::NAN },
        })
    }

    /// The configuration.
    pub fn config(&self) -> &LimiterConfig {
        &self.cfg
    }

    /// Half-width of the current/power band, V (`inf` when neither is set).
    pub fn band_v(&self) -> f64 {
        self.band
    }

    /// Limit one command `v` (V) given the velocity `velocity` (the unit of
    /// `back_emf_v_per_unit`; pass 0 when unknown).
    #[inline]
    pub fn step(&self, s: &mut LimiterState, v: f64, velocity: f64) -> LimitOutput {
        self.step_in(&self.window(velocity), s, v, velocity)
    }

    /// The rails and the current/power band at `velocity`, before the slew
    /// limit: what [`Limiter::step`] computes first. Two commands cut at the
    /// same speed (the cascade's command and, behind a computation delay, the
    /// amplifier's cut of the delayed one) share it.
    #[inline(always)]
    pub fn window(&self, velocity: f64) -> LimitWindow {
        let c = &self.cfg;
        let e = c.back_emf_v_per_unit * velocity;
        let mut w = LimitWindow {
            e,
            hi: c.v_max,
            hi_flag: flags::VOLTAGE_HIGH,
            lo: c.v_min,
            lo_flag: flags::VOLTAGE_LOW,
            extra: 0,
        };
        if self.band_flag != 0 {
            let bh = e + self.band;
            let bl = e - self.band;
            if bl > w.hi {
                // back-EMF above the upper rail: the least current is at the rail
                w.lo = w.hi;
                w.lo_flag = w.hi_flag | self.band_flag;
                w.hi_flag = w.lo_flag;
                w.extra = flags::UNREACHABLE;
            } else if bh < w.lo {
                w.hi = w.lo;
                w.hi_flag = w.lo_flag | self.band_flag;
                w.lo_flag = w.hi_flag;
                w.extra = flags::UNREACHABLE;
            } else {
                if bh < w.hi {
                    w.hi = bh;
                    w.hi_flag = self.band_flag;
                }
                if bl > w.lo {
                    w.lo = bl;
                    w.lo_flag = self.band_flag;
                }
            }
        }
        w
    }

    /// [`Limiter::step`] with its window `win` computed already by
    /// [`Limiter::window`] at this `velocity`.
    #[inline(always)]
    pub fn step_in(&self, win: &LimitWindow, s: &mut LimiterState, v: f64, velocity: f64) -> LimitOutput {
        if !(v.is_finite() && velocity.is_finite()) {
            s.prev = 0.0;
            s.faults += 1;
            return LimitOutput { value: 0.0, flags: flags::FAULT, current_a: f64::NAN, power_w: f64::NAN };
        }
        let LimitWindow { e, mut hi, mut hi_flag, mut lo, mut lo_flag, mut extra } = *win;

        if self.slew_step.is_finite() {
            let shi = s.prev + self.slew_step;
            let slo = s.prev - self.slew_step;
            // Both bounds collapse onto the one point and carry the same
            // flags, whichever side the command comes from (as for the band).
            if shi < lo {
                hi = lo;
                hi_flag = lo_flag | flags::SLEW;
                lo_flag = hi_flag;
                extra |= flags::UNREACHABLE;
            } else if slo > hi {
                lo = hi;
                lo_flag = hi_flag | flags::SLEW;
                hi_flag = lo_flag;
                extra |= flags::UNREACHABLE;
            } else {
                if shi < hi {
                    hi = shi;
                    hi_flag = flags::SLEW;
                }
                if slo > lo {
                    lo = slo;
                    lo_flag = flags::SLEW;
                }
            }
        }

        let (value, mut fl) = if v > hi {
            (hi, hi_flag)
        } else if v < lo {
            (lo, lo_flag)
        } else {
            (v, 0)
        };
        if extra != 0 {
            fl |= extra | lo_flag;
        }
        s.prev = value;
        let i = (value - e) * self.inv_r;
        LimitOutput { value, flags: fl, current_a: i, power_w: i * i * self.cfg.resistance_ohm }
    }
}

/// The rails and the current/power band at one speed ([`Limiter::window`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LimitWindow {
    /// Back-EMF, V.
    e: f64,
    hi: f64,
    hi_flag: u8,
    lo: f64,
    lo_flag: u8,
    extra: u8,
}


impl crate::process::Process for Limiter {
    type State = LimiterState;
    /// Command (V) and velocity (for the back-EMF).
    type Input = (f64, f64);
    type Output = LimitOutput;

    #[inline]
    fn process(&self, s: &mut LimiterState, (v, velocity): (f64, f64)) -> LimitOutput {
        self.step(s, v, velocity)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper() -> LimiterConfig {
        LimiterConfig {
            v_min: -24.0,
            v_max: 24.0,
            slew_v_per_s: f64::INFINITY,
            dt_s: 442.7e-6,
            current_max_a: f64::INFINITY,
            power_max_w: 120.0,
            resistance_ohm: 1.04,
            back_emf_v_per_unit: 0.0,
        }
    }

    #[test]
    fn power_cap_binds_near_11_volts_at_stall() {
        let l = Limiter::new(paper()).unwrap();
        let mut s = LimiterState::default();
        let o = l.step(&mut s, 24.0, 0.0);
        // √(120·1.04) = 11.1714
        assert!((o.value - 11.171_392_035_015_153).abs() < 1e-12);
        assert_eq!(o.flags, flags::POWER);
        assert!((o.power_w - 120.0).abs() < 1e-9);
        let o = l.step(&mut s, -5.0, 0.0);
        assert_eq!((o.value, o.flags), (-5.0, 0));
    }

    #[test]
    fn back_emf_moves_the_band() {
        let mut c = paper();
        c.back_emf_v_per_unit = 0.01; // V per mm/s
        let l = Limiter::new(c).unwrap();
        let mut s = LimiterState::default();
        // at 1000 mm/s the back-EMF is 10 V: up to 21.17 V may be applied
        let o = l.step(&mut s, 24.0, 1000.0);
        assert!((o.value - 21.171_392_035_015_153).abs() < 1e-12);
        // at 2000 mm/s, e = 20 V: the rail binds first
        let o = l.step(&mut s, 30.0, 2000.0);
        assert_eq!((o.value, o.flags), (24.0, flags::VOLTAGE_HIGH));
    }

    #[test]
    fn back_emf_beyond_the_rail_is_reported_unreachable() {
        let mut c = paper();
        c.back_emf_v_per_unit = 0.01;
        let l = Limiter::new(c).unwrap();
        let mut s = LimiterState::default();
        let o = l.step(&mut s, 0.0, 4000.0); // e = 40 V, band 28.8..51.2 V
        assert_eq!(o.value, 24.0);
        assert!(o.flags & flags::UNREACHABLE != 0);
    }

    #[test]
    fn current_limit_is_the_tighter_band_when_set() {
        let mut c = paper();
        c.current_max_a = 5.0;
        let l = Limiter::new(c).unwrap();
        let mut s = LimiterState::default();
        let o = l.step(&mut s, -24.0, 0.0);
        assert!((o.value + 5.2).abs() < 1e-12); // 5 A · 1.04 Ω
        assert_eq!(o.flags, flags::CURRENT);
    }

    #[test]
    fn slew_limits_the_change_per_step() {
        let mut c = LimiterConfig::symmetric(24.0, 0.001);
        c.slew_v_per_s = 1000.0; // 1 V per step
        let l = Limiter::new(c).unwrap();
        let mut s = LimiterState::default();
        assert_eq!(l.step(&mut s, 10.0, 0.0).value, 1.0);
        assert_eq!(l.step(&mut s, 10.0, 0.0).value, 2.0);
        let o = l.step(&mut s, -10.0, 0.0);
        assert_eq!((o.value, o.flags), (1.0, flags::SLEW));
    }

    #[test]
    fn unreachable_slew_is_flagged_from_either_side() {
        // e = 20 V: band ∩ rails = [8.83, 24] V, slew window around 0 V is
        // [−1, 1] V. The output sits at 8.83 V and the slew limit cannot be
        // met, whether the command is below, inside or above the window;
        // before the fix a command below 8.83 V lost the SLEW flag.
        let mut c = paper();
        c.back_emf_v_per_unit = 0.01;
        c.slew_v_per_s = 1.0 / c.dt_s; // 1 V per step
        let l = Limiter::new(c).unwrap();
        let want = flags::POWER | flags::SLEW | flags::UNREACHABLE;
        for (v, vel) in [(-30.0, 2000.0), (0.0, 2000.0), (30.0, 2000.0), (-30.0, -2000.0), (30.0, -2000.0)] {
            let mut s = LimiterState::default();
            let o = l.step(&mut s, v, vel);
            assert!((o.value.abs() - 8.828_607_964_984_846).abs() < 1e-12, "{v} {vel}: {}", o.value);
            assert_eq!(o.flags, want, "{v} {vel}");
        }
    }

    #[test]
    fn non_finite_command_gives_zero_and_fault() {
        let l = Limiter::new(paper()).unwrap();
        let mut s = LimiterState::default();
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let o = l.step(&mut s, bad, 0.0);
            assert_eq!((o.value, o.flags), (0.0, flags::FAULT));
        }
        let o = l.step(&mut s, 1.0, f64::NAN);
        assert_eq!((o.value, o.flags), (0.0, flags::FAULT));
        assert_eq!(s.faults(), 4);
    }

    #[test]
    fn invalid_limits_name_the_field() {
        let mut c = paper();
        c.v_min = 30.0;
        assert_eq!(Limiter::new(c).unwrap_err().field, "v_max");
        let mut c = paper();
        c.v_min = 1.0;
        assert_eq!(Limiter::new(c).unwrap_err().field, "v_min");
        let mut c = paper();
        c.resistance_ohm = 0.0;
        assert_eq!(Limiter::new(c).unwrap_err().field, "resistance_ohm");
        let mut c = paper();
        c.power_max_w = -1.0;
        assert_eq!(Limiter::new(c).unwrap_err().field, "power_max_w");
    }
}
