//! Step-response metrics, defined once and used for simulations, sweeps and
//! recorded experiments alike.
//!
//! # Definitions
//!
//! The record is `(t[k], y[k])`, the reference steps at `t0` from `r0` to
//! `r1` (`Δr = r1 − r0`), and `y0` is the response before the step. A force
//! run that starts out of contact is judged from the first touch: the
//! callers (sweeps, the simulator, the experiment) pass
//! `t0 = max(reference start, first contact)`, so the approach is not part
//! of the rise time while the contact overshoot is part of the response.
//!
//! * **final value** `y∞`: the median of `y` over the last `final_window_s`
//!   of the record (robust to sensor noise and quantization; at least one
//!   sample).
//! * **final drift**: the least-squares slope of `y` over that window times
//!   its length. When it exceeds the settling band the response is still
//!   moving at the end of the record: the final value is not final and the
//!   settling time is reported as undefined (NaN), not measured against it.
//! * **rise time (0–90 %)**: from `t0` to the first time `y` reaches
//!   `y0 + 0.9·(y∞ − y0)` (the paper's "90 % rise time").
//! * **rise time (10–90 %)**: between the first times `y` reaches 10 % and
//!   90 % of the way from `y0` to `y∞`.
//! * **settling time (2 %)**: from `t0` to the last time `|y − y∞|` exceeds
//!   `band·|Δr|`, the band taken relative to the **step size** (NaN when the
//!   record ends outside the band).
//! * **overshoot**: `100·max(0, max s·(y − y∞))/|y∞ − y0|` %, with `s` the
//!   sign of the step; **undershoot** likewise for the opposite direction
//!   below `y0`.
//! * **steady-state error**: `r1 − y∞`, also in % of `|Δr|`.
//!
//! Crossing times are interpolated linearly between samples.

use crate::error::{ConfigError, Requirement};

/// Where the step is and how to judge it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepSpec {
    /// Time at which the reference starts to change, s.
    pub t0_s: f64,
    /// Response before the step.
    pub y0: f64,
    /// Reference before the step.
    pub r0: f64,
    /// Reference after the step.
    pub r1: f64,
    /// Settling band as a fraction of the step size (0.02 for 2 %).
    pub band: f64,
    /// Length of the end of the record whose median is the final value, s.
    pub final_window_s: f64,
}

/// The metrics of one step response (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepMetrics {
    /// 0–90 % rise time, s (NaN if never reached).
    pub rise_time_s: f64,
    /// 10–90 % rise time, s (NaN if never reached).
    pub rise_time_10_90_s: f64,
    /// Settling time into the band, s after `t0` (NaN if not settled).
    pub settling_time_s: f64,
    /// Overshoot, % of the response's change.
    pub overshoot_pct: f64,
    /// Undershoot (initial motion the wrong way), % of the response's change.
    pub undershoot_pct: f64,
    /// Largest value in the step direction.
    pub peak_value: f64,
    /// Time of the peak after `t0`, s.
    pub peak_time_s: f64,
    /// Final value (median of the final window).
    pub final_value: f64,
    /// `r1 − final_value`.
    pub steady_state_error: f64,
    /// Steady-state error in % of `|r1 − r0|`.
    pub steady_state_error_pct: f64,
    /// Change of the fitted line over the final window (same unit as `y`).
    pub final_drift: f64,
}

/// Peak and saturation figures of the actuator.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ActuatorMetrics {
    /// Largest `|u|`, V.
    pub peak_voltage_v: f64,
    /// Largest winding power, W.
    pub peak_power_w: f64,
    /// Largest `|i|`, A.
    pub peak_current_a: f64,
    /// Time the limiter held the command (any of rails, current, power), s.
    pub saturation_time_s: f64,
}

/// Compute the step metrics of `y(t)`. `scratch` must hold at least as many
/// samples as the final window (it is used to take the median).
///
/// # Errors
/// When the slices differ in length or are shorter than 2 samples, `t` is
/// not increasing, a value is not finite, the step is zero, or `scratch` is
/// too short.
pub fn step_metrics(t: &[f64], y: &[f64], spec: &StepSpec, scratch: &mut [f64]) -> Result<StepMetrics, ConfigError> {
    let n = t.len();
    if y.len() != n {
        return Err(ConfigError::data("y", y.len() as f64, Requirement::Consistent("must have the length of t")));
    }
    if n < 2 {
        return Err(ConfigError::data("t", n as f64, Requirement::Consistent("needs at least 2 samples")));
    }
    let dr = spec.r1 - spec.r0;
    let s = if dr > 0.0 { 1.0 } else { -1.0 };
    let start = t.iter().position(|&tk| tk >= spec.t0_s).unwrap_or(n - 1);
    check_record(t, y)?;
    let (peak, peak_t, under) = extremes(&t[start..], &y[start..], s, spec.y0, spec.t0_s);
    if !(dr.abs() > 0.0) || !dr.is_finite() {
        return Err(ConfigError::new("step", dr, Requirement::Consistent("the reference must change (r1 != r0)")));
    }
    if !(spec.band > 0.0) {
        return Err(ConfigError::new("band", spec.band, Requirement::Positive));
    }

    // final value: median of the window at the end
    let t_end = t[n - 1];
    let mut first = n - 1;
    while first > 0 && t[first - 1] >= t_end - spec.final_window_s {
        first -= 1;
    }
    let w = n - first;
    if scratch.len() < w {
        return Err(ConfigError::new("scratch", scratch.len() as f64, Requirement::Consistent("shorter than the final window")));
    }
    let buf = &mut scratch[..w];
    buf.copy_from_slice(&y[first..]);
    let y_inf = median(buf);
    let drift = window_drift(&t[first..], &y[first..]);

    let change = y_inf - spec.y0;

    let crossing = |frac: f64| -> f64 {
        let level = spec.y0 + frac * change;
        let dir = if change >= 0.0 { 1.0 } else { -1.0 };
        for k in start..n {
            if dir * (y[k] - level) >= 0.0 {
                if k == start {
                    return t[k];
                }
                let (ya, yb) = (y[k - 1], y[k]);
                let f = if yb != ya { (level - ya) / (yb - ya) } else { 1.0 };
                return t[k - 1] + f * (t[k] - t[k - 1]);
            }
        }
        f64::NAN
    };
    let t10 = crossing(0.1);
    let t90 = crossing(0.9);

    let peak_value = s * peak;
    let denom = change.abs();
    let overshoot = if denom > 0.0 { 100.0 * (s * (peak_value - y_inf)).max(0.0) / denom } else { f64::NAN };
    let undershoot = if denom > 0.0 { 100.0 * under / denom } else { f64::NAN };

    // settling: last sample outside the band (searched from the end), then
    // the exit crossing
    let band = spec.band * dr.abs();
    let outside = |k: usize| (y[k] - y_inf).abs() > band;
    // whole blocks of samples in the band are skipped without a branch each
    let mut end = n;
    while end >= start + 8 && !y[end - 8..end].iter().fold(false, |any, &v| any | ((v - y_inf).abs() > band)) {
        end -= 8;
    }
    let last_out = (start..end).rev().find(|&k| outside(k));
    let settling = match last_out {
        _ if drift.abs() > band => f64::NAN,
        None => 0.0,
        Some(k) if k == n - 1 => f64::NAN,
        Some(k) => {
            let (ya, yb) = (y[k], y[k + 1]);
            let edge = if ya > y_inf { y_inf + band } else { y_inf - band };
            let f = if yb != ya { ((edge - ya) / (yb - ya)).clamp(0.0, 1.0) } else { 1.0 };
            t[k] + f * (t[k + 1] - t[k]) - spec.t0_s
        }
    };

    let sse = spec.r1 - y_inf;
    Ok(StepMetrics {
        rise_time_s: t90 - spec.t0_s,
        rise_time_10_90_s: t90 - t10,
        settling_time_s: settling,
        overshoot_pct: overshoot,
        undershoot_pct: undershoot,
        peak_value,
        peak_time_s: peak_t - spec.t0_s,
        final_value: y_inf,
        steady_state_error: sse,
        steady_state_error_pct: 100.0 * sse / dr.abs(),
        final_drift: drift,
    })
}

/// Every `t` and `y` finite and `t` strictly increasing; the first
/// offending sample's error otherwise. (One branch-free pass decides; only
/// a bad record is searched for its first fault.)
fn check_record(t: &[f64], y: &[f64]) -> Result<(), ConfigError> {
    let mut ok = t[0].is_finite() & y[0].is_finite();
    for k in 1..t.len() {
        ok &= t[k].is_finite() & y[k].is_finite() & (t[k] > t[k - 1]);
    }
    if ok {
        return Ok(());
    }
    for k in 0..t.len() {
        if !t[k].is_finite() {
            return Err(ConfigError::data("t", t[k], Requirement::Finite));
        }
        if !y[k].is_finite() {
            return Err(ConfigError::data("y", y[k], Requirement::Finite));
        }
        if k > 0 && !(t[k] > t[k - 1]) {
            return Err(ConfigError::data("t", t[k], Requirement::Consistent("must be strictly increasing")));
        }
    }
    Ok(())
}

/// The peak in the step direction `s` (its value, `s·y`, and time: the
/// first sample of the largest value), and the undershoot below `y0`
/// (`max(0, max −s·(y − y0))`) of a finite record; `(−∞, t0, 0)` when empty.
///
/// The same numbers, to the bit, as the sequential scan
/// `if s·y > peak { peak = s·y }`, `under = under.max(−s·(y − y0))`: the
/// maxima are taken in four interleaved partial maxima (no chain from one
/// sample to the next), then the peak is the first sample equal to the
/// largest value, and the undershoot that value when it is non-zero; a
/// largest value of zero folds the zero samples in order, as the scan does
/// (which zero it keeps is a matter of `max`'s operand order).
fn extremes(t: &[f64], y: &[f64], s: f64, y0: f64, t0: f64) -> (f64, f64, f64) {
    // two lanes: one SSE2 register per quantity, none spilled
    const W: usize = 2;
    let n = y.len();
    let (mut top, mut low) = ([f64::NEG_INFINITY; W], [f64::NEG_INFINITY; W]);
    // per partial maximum: its first sample, and the first and last sample
    // at y0 (u = ±0); sample numbers as floats, so that every lane is a
    // vector select
    let (mut at, mut zlo, mut zhi) = ([f64::INFINITY; W], [f64::INFINITY; W], [f64::NEG_INFINITY; W]);
    let mut kf = [0.0, 1.0];
    let whole = n - n % W;
    for c in y[..whole].chunks_exact(W) {
        for l in 0..W {
            let v = s * c[l];
            let u = -s * (c[l] - y0);
            let up = v > top[l];
            top[l] = if up { v } else { top[l] };
            at[l] = if up { kf[l] } else { at[l] };
            low[l] = if u > low[l] { u } else { low[l] };
            let zero = u == 0.0;
            zlo[l] = if zero && kf[l] < zlo[l] { kf[l] } else { zlo[l] };
            zhi[l] = if zero { kf[l] } else { zhi[l] };
            kf[l] += W as f64;
        }
    }
    for k in whole..n {
        let (v, u) = (s * y[k], -s * (y[k] - y0));
        if v > top[0] {
            top[0] = v;
            at[0] = k as f64;
        }
        low[0] = if u > low[0] { u } else { low[0] };
        if u == 0.0 {
            zlo[0] = zlo[0].min(k as f64);
            zhi[0] = k as f64;
        }
    }
    let zlo = zlo.iter().fold(f64::INFINITY, |a, &b| if b < a { b } else { a });
    let zhi = zhi.iter().fold(f64::NEG_INFINITY, |a, &b| if b > a { b } else { a });
    // the first sample of the largest value: the earliest among the partial
    // maxima that hold it
    let best = top.iter().fold(f64::NEG_INFINITY, |a, &b| if b > a { b } else { a });
    let (mut peak, mut peak_t) = (f64::NEG_INFINITY, t0);
    let first = (0..W).filter(|&l| top[l] == best).map(|l| at[l]).fold(f64::INFINITY, |a, b| if b < a { b } else { a });
    if first.is_finite() {
        // a sample number below 2^53: exact as a float
        let k = first as usize;
        peak = s * y[k];
        peak_t = t[k];
    }
    let low = low.iter().fold(f64::NEG_INFINITY, |a, &b| if b > a { b } else { a });
    let under = if low > 0.0 {
        low
    } else if low < 0.0 || zlo > zhi {
        0.0
    } else {
        let mut under = 0.0f64;
        for &yk in &y[zlo as usize..=zhi as usize] {
            let u = -s * (yk - y0);
            if u == 0.0 {
                under = under.max(u);
            }
        }
        under
    };
    (peak, peak_t, under)
}

/// Least-squares slope of `y(t)` times the span of `t` (0 for fewer than two
/// samples).
fn window_drift(t: &[f64], y: &[f64]) -> f64 {
    let n = t.len();
    if n < 2 {
        return 0.0;
    }
    let nf = n as f64;
    let tm = t.iter().sum::<f64>() / nf;
    let ym = y.iter().sum::<f64>() / nf;
    let (mut sty, mut stt) = (0.0, 0.0);
    for (ti, yi) in t.iter().zip(y) {
        let dt = ti - tm;
        sty += dt * (yi - ym);
        stt += dt * dt;
    }
    if stt > 0.0 {
        sty / stt * (t[n - 1] - t[0])
    } else {
        0.0
    }
}

/// Peak voltage, power, current and the time spent limited. `flags` are the
/// [`crate::limit::flags`] of each sample; a sample's duration is the time to
/// the next one (the last repeats the one before).
pub fn actuator_metrics(t: &[f64], voltage: &[f64], current: &[f64], power: &[f64], flags: &[u8]) -> ActuatorMetrics {
    use crate::limit::flags as lf;
    let limiting = lf::VOLTAGE_HIGH | lf::VOLTAGE_LOW | lf::CURRENT | lf::POWER;
    let mut m = ActuatorMetrics::default();
    let n = t.len().min(voltage.len()).min(current.len()).min(power.len()).min(flags.len());
    for k in 0..n {
        if voltage[k].is_finite() {
            m.peak_voltage_v = m.peak_voltage_v.max(voltage[k].abs());
        }
        if power[k].is_finite() {
            m.peak_power_w = m.peak_power_w.max(power[k]);
        }
        if current[k].is_finite() {
            m.peak_current_a = m.peak_current_a.max(current[k].abs());
        }
        if flags[k] & limiting != 0 {
            let dt = if k + 1 < n { t[k + 1] - t[k] } else if k > 0 { t[k] - t[k - 1] } else { 0.0 };
            m.saturation_time_s += dt;
        }
    }
    m
}

/// Median of `buf` (reordered in place), by quickselect; the mean of the two
/// middle values for an even count.
pub fn median(buf: &mut [f64]) -> f64 {
    let n = buf.len();
    if n == 0 {
        return f64::NAN;
    }
    let hi = select(buf, n / 2);
    if n % 2 == 1 {
        hi
    } else {
        // the lower middle is the largest of the lower half after selection
        let lo = buf[..n / 2].iter().copied().fold(f64::NEG_INFINITY, f64::max);
        0.5 * (lo + hi)
    }
}

/// The `k`-th smallest value; afterwards `buf[..k]` holds values ≤ it.
fn select(buf: &mut [f64], k: usize) -> f64 {
    let (mut lo, mut hi) = (0usize, buf.len() - 1);
    loop {
        if lo == hi {
            return buf[lo];
        }
        // median of three as the pivot
        let mid = lo + (hi - lo) / 2;
        let pivot = {
            let (a, b, c) = (buf[lo], buf[mid], buf[hi]);
            if (a <= b) == (b <= c) {
                b
            } else if (b <= a) == (a <= c) {
                a
            } else {
                c
            }
        };
        // three-way partition: [< pivot][== pivot][> pivot]
        let (mut lt, mut i, mut gt) = (lo, lo, hi);
        while i <= gt {
            if buf[i] < pivot {
                buf.swap(lt, i);
                lt += 1;
                i += 1;
            } else if buf[i] > pivot {
                buf.swap(i, gt);
                if gt == 0 {
                    break;
                }
                gt -= 1;
            } else {
                i += 1;
            }
        }
        if k < lt {
            hi = lt - 1;
        } else if k > gt {
            lo = gt + 1;
        } else {
            return pivot;
        }
    }
}


impl StepMetrics {
    /// Every metric undefined (a run that could not be judged).
    pub const NAN: Self = Self {
        rise_time_s: f64::NAN,
        rise_time_10_90_s: f64::NAN,
        settling_time_s: f64::NAN,
        overshoot_pct: f64::NAN,
        undershoot_pct: f64::NAN,
        peak_value: f64::NAN,
        peak_time_s: f64::NAN,
        final_value: f64::NAN,
        steady_state_error: f64::NAN,
        steady_state_error_pct: f64::NAN,
        final_drift: f64::NAN,
    };

    /// The field names, in the order of [`values`](Self::values).
    pub const NAMES: [&'static str; 11] = [
        "rise_time_s",
        "rise_time_10_90_s",
        "settling_time_s",
        "overshoot_pct",
        "undershoot_pct",
        "peak_value",
        "peak_time_s",
        "final_value",
        "steady_state_error",
        "steady_state_error_pct",
        "final_drift",
    ];

    /// The values, in the order of [`NAMES`](Self::NAMES).
    pub const fn values(&self) -> [f64; 11] {
        [
            self.rise_time_s,
            self.rise_time_10_90_s,
            self.settling_time_s,
            self.overshoot_pct,
            self.undershoot_pct,
            self.peak_value,
            self.peak_time_s,
            self.final_value,
            self.steady_state_error,
            self.steady_state_error_pct,
            self.final_drift,
        ]
    }
}

impl ActuatorMetrics {
    /// The field names, in the order of [`values`](Self::values).
    pub const NAMES: [&'static str; 4] = ["peak_voltage_v", "peak_power_w", "peak_current_a", "saturation_time_s"];

    /// The values, in the order of [`NAMES`](Self::NAMES).
    pub const fn values(&self) -> [f64; 4] {
        [self.peak_voltage_v, self.peak_power_w, self.peak_current_a, self.saturation_time_s]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(t0: f64) -> StepSpec {
        StepSpec { t0_s: t0, y0: 0.0, r0: 0.0, r1: 1.0, band: 0.02, final_window_s: 0.5 }
    }

    #[test]
    fn first_order_step_metrics_match_the_formulas() {
        // y = 1 − e^{−t/τ}: 0–90 % at τ·ln 10, 10–90 % = τ·ln 9, 2 % settling at τ·ln 50
        let tau = 0.1;
        let mut tt = [0.0f64; 4001];
        let mut yy = [0.0f64; 4001];
        for k in 0..4001 {
            tt[k] = k as f64 * 0.001;
            yy[k] = 1.0 - libm::exp(-tt[k] / tau);
        }
        let mut scratch = [0.0f64; 4001];
        let m = step_metrics(&tt, &yy, &spec(0.0), &mut scratch).unwrap();
        assert!((m.rise_time_s - tau * libm::log(10.0)).abs() < 1e-6, "{}", m.rise_time_s);
        assert!((m.rise_time_10_90_s - tau * libm::log(9.0)).abs() < 1e-6);
        // the band is 2 % of the step, the final value 1 − e^{−40} = 1
        assert!((m.settling_time_s - tau * libm::log(50.0)).abs() < 1e-6, "{}", m.settling_time_s);
        assert_eq!(m.overshoot_pct, 0.0);
        assert!(m.steady_state_error.abs() < 1e-12);
    }

    #[test]
    fn overshoot_of_a_second_order_response() {
        // ζ = 0.5: overshoot exp(−πζ/√(1−ζ²)) = 16.303 %
        let (wn, z) = (10.0f64, 0.5f64);
        let wd = wn * libm::sqrt(1.0 - z * z);
        let mut tt = [0.0f64; 5001];
        let mut yy = [0.0f64; 5001];
        for k in 0..5001 {
            let t = k as f64 * 0.001;
            tt[k] = t;
            yy[k] = 1.0 - libm::exp(-z * wn * t) * (libm::cos(wd * t) + z / libm::sqrt(1.0 - z * z) * libm::sin(wd * t));
        }
        let mut scratch = [0.0f64; 5001];
        let m = step_metrics(&tt, &yy, &spec(0.0), &mut scratch).unwrap();
        let want = 100.0 * libm::exp(-core::f64::consts::PI * z / libm::sqrt(1.0 - z * z));
        assert!((m.overshoot_pct - want).abs() < 1e-3, "{} vs {want}", m.overshoot_pct);
        assert!((m.peak_time_s - core::f64::consts::PI / wd).abs() < 1e-3);
    }

    #[test]
    fn final_value_is_robust_to_an_outlier() {
        let mut tt = [0.0f64; 101];
        let mut yy = [1.0f64; 101];
        for k in 0..101 {
            tt[k] = k as f64 * 0.01;
        }
        yy[0] = 0.0;
        yy[100] = 50.0; // a spike at the very end
        let mut scratch = [0.0f64; 101];
        let m = step_metrics(&tt, &yy, &StepSpec { final_window_s: 0.2, ..spec(0.0) }, &mut scratch).unwrap();
        assert_eq!(m.final_value, 1.0);
        assert!(m.settling_time_s.is_nan()); // the record ends outside the band
    }

    #[test]
    fn a_response_still_moving_at_the_end_has_no_settling_time() {
        // a slow ramp the record ends on: the median of the window is no
        // final value, and nothing is measured against it
        let mut tt = [0.0f64; 1001];
        let mut yy = [0.0f64; 1001];
        for k in 0..1001 {
            tt[k] = k as f64 * 0.001;
            yy[k] = 0.9 + 0.1 * tt[k];
        }
        yy[0] = 0.0;
        let mut scratch = [0.0f64; 1001];
        let m = step_metrics(&tt, &yy, &StepSpec { final_window_s: 0.3, ..spec(0.0) }, &mut scratch).unwrap();
        assert!((m.final_drift - 0.03).abs() < 1e-9, "{}", m.final_drift); // 0.1/s over 0.3 s
        assert!(m.settling_time_s.is_nan());
    }

    #[test]
    fn median_of_even_and_odd_counts() {
        let mut a = [3.0, 1.0, 2.0];
        assert_eq!(median(&mut a), 2.0);
        let mut b = [4.0, 1.0, 3.0, 2.0];
        assert_eq!(median(&mut b), 2.5);
        let mut c = [5.0, 5.0, 5.0, 1.0];
        assert_eq!(median(&mut c), 5.0);
    }

    #[test]
    fn bad_records_are_rejected_with_the_reason() {
        let mut scratch = [0.0f64; 4];
        assert_eq!(step_metrics(&[0.0, 1.0], &[0.0], &spec(0.0), &mut scratch).unwrap_err().field, "y");
        assert_eq!(step_metrics(&[0.0, 0.0], &[0.0, 1.0], &spec(0.0), &mut scratch).unwrap_err().field, "t");
        let flat = StepSpec { r1: 0.0, ..spec(0.0) };
        assert_eq!(step_metrics(&[0.0, 1.0], &[0.0, 1.0], &flat, &mut scratch).unwrap_err().field, "step");
    }

    #[test]
    fn actuator_metrics_count_time_limited() {
        use crate::limit::flags;
        let t = [0.0, 0.1, 0.2, 0.3];
        let m = actuator_metrics(&t, &[1.0, -12.0, 3.0, 0.0], &[1.0, -2.0, 0.5, 0.0], &[1.0, 120.0, 4.0, 0.0], &[0, flags::POWER, flags::SLEW, 0]);
        assert_eq!((m.peak_voltage_v, m.peak_power_w, m.peak_current_a), (12.0, 120.0, 2.0));
        assert!((m.saturation_time_s - 0.1).abs() < 1e-15); // slew does not count as saturation
    }

    // step_metrics as it was before its single pass (issue 14), verbatim:
    // the reference the faster one must equal to the bit
    fn step_metrics_before(t: &[f64], y: &[f64], spec: &StepSpec, scratch: &mut [f64]) -> Result<StepMetrics, ConfigError> {
        let n = t.len();
        if y.len() != n {
            return Err(ConfigError::data("y", y.len() as f64, Requirement::Consistent("must have the length of t")));
        }
        if n < 2 {
            return Err(ConfigError::data("t", n as f64, Requirement::Consistent("needs at least 2 samples")));
        }
        for k in 0..n {
            if !t[k].is_finite() {
                return Err(ConfigError::data("t", t[k], Requirement::Finite));
            }
            if !y[k].is_finite() {
                return Err(ConfigError::data("y", y[k], Requirement::Finite));
            }
            if k > 0 && !(t[k] > t[k - 1]) {
                return Err(ConfigError::data("t", t[k], Requirement::Consistent("must be strictly increasing")));
            }
        }
        let dr = spec.r1 - spec.r0;
        if !(dr.abs() > 0.0) || !dr.is_finite() {
            return Err(ConfigError::new("step", dr, Requirement::Consistent("the reference must change (r1 != r0)")));
        }
        if !(spec.band > 0.0) {
            return Err(ConfigError::new("band", spec.band, Requirement::Positive));
        }

        // final value: median of the window at the end
        let t_end = t[n - 1];
        let mut first = n - 1;
        while first > 0 && t[first - 1] >= t_end - spec.final_window_s {
            first -= 1;
        }
        let w = n - first;
        if scratch.len() < w {
            return Err(ConfigError::new("scratch", scratch.len() as f64, Requirement::Consistent("shorter than the final window")));
        }
        let buf = &mut scratch[..w];
        buf.copy_from_slice(&y[first..]);
        let y_inf = median(buf);
        let drift = window_drift(&t[first..], &y[first..]);

        let change = y_inf - spec.y0;
        let s = if dr > 0.0 { 1.0 } else { -1.0 };
        let start = t.iter().position(|&tk| tk >= spec.t0_s).unwrap_or(n - 1);

        let crossing = |frac: f64| -> f64 {
            let level = spec.y0 + frac * change;
            let dir = if change >= 0.0 { 1.0 } else { -1.0 };
            for k in start..n {
                if dir * (y[k] - level) >= 0.0 {
                    if k == start {
                        return t[k];
                    }
                    let (ya, yb) = (y[k - 1], y[k]);
                    let f = if yb != ya { (level - ya) / (yb - ya) } else { 1.0 };
                    return t[k - 1] + f * (t[k] - t[k - 1]);
                }
            }
            f64::NAN
        };
        let t10 = crossing(0.1);
        let t90 = crossing(0.9);

        // peak in the step direction, and undershoot below y0
        let (mut peak, mut peak_t, mut under) = (f64::NEG_INFINITY, spec.t0_s, 0.0f64);
        for k in start..n {
            let v = s * y[k];
            if v > peak {
                peak = v;
                peak_t = t[k];
            }
            under = under.max(-s * (y[k] - spec.y0));
        }
        let peak_value = s * peak;
        let denom = change.abs();
        let overshoot = if denom > 0.0 { 100.0 * (s * (peak_value - y_inf)).max(0.0) / denom } else { f64::NAN };
        let undershoot = if denom > 0.0 { 100.0 * under / denom } else { f64::NAN };

        // settling: last sample outside the band, then the exit crossing
        let band = spec.band * dr.abs();
        let mut last_out = None;
        for k in start..n {
            if (y[k] - y_inf).abs() > band {
                last_out = Some(k);
            }
        }
        let settling = match last_out {
            _ if drift.abs() > band => f64::NAN,
            None => 0.0,
            Some(k) if k == n - 1 => f64::NAN,
            Some(k) => {
                let (ya, yb) = (y[k], y[k + 1]);
                let edge = if ya > y_inf { y_inf + band } else { y_inf - band };
                let f = if yb != ya { ((edge - ya) / (yb - ya)).clamp(0.0, 1.0) } else { 1.0 };
                t[k] + f * (t[k + 1] - t[k]) - spec.t0_s
            }
        };

        let sse = spec.r1 - y_inf;
        Ok(StepMetrics {
            rise_time_s: t90 - spec.t0_s,
            rise_time_10_90_s: t90 - t10,
            settling_time_s: settling,
            overshoot_pct: overshoot,
            undershoot_pct: undershoot,
            peak_value,
            peak_time_s: peak_t - spec.t0_s,
            final_value: y_inf,
            steady_state_error: sse,
            steady_state_error_pct: 100.0 * sse / dr.abs(),
            final_drift: drift,
        })
    }

    #[test]
    fn the_single_pass_gives_the_sequential_scans_numbers_to_the_bit() {
        use crate::noise::Rng;
        let mut rng = Rng::new(14);
        let key = |r: &Result<StepMetrics, ConfigError>| match r {
            Ok(m) => std::format!("{:?}", m.values().map(f64::to_bits)),
            Err(e) => std::format!("{e}"),
        };
        let mut scratch = std::vec![0.0; 4000];
        let mut checked = 0;
        for case in 0..600 {
            let n = 2 + (rng.next_u64() % 3000) as usize;
            let dt = 1e-3 * (1.0 + (case % 3) as f64);
            let t: std::vec::Vec<f64> = (0..n).map(|k| k as f64 * dt).collect();
            let (r0, r1) = if case % 4 == 1 { (2.0, -3.0) } else { (0.0, 5.0) };
            let tau = 0.02 + 0.3 * rng.uniform_open();
            let wn = 5.0 + 60.0 * rng.uniform_open();
            let noise = [0.0, 0.0, 0.01, 0.3][case % 4];
            let q = [0.0, 0.05, 0.0, 0.01][(case / 4) % 4];
            let t_on = [0.0, 0.2, 0.0, 1.0][(case / 16) % 4];
            let mut y: std::vec::Vec<f64> = t
                .iter()
                .map(|&tk| {
                    let x = if tk < t_on { 0.0 } else { tk - t_on };
                    let step = 1.0 - libm::exp(-x / tau) * libm::cos(wn * x);
                    let v = r0 + (r1 - r0) * step + noise * rng.normal();
                    if q > 0.0 { libm::round(v / q) * q } else { v }
                })
                .collect();
            // exact zeros of both signs, flat stretches and ties
            if case % 5 == 0 {
                for v in y.iter_mut().take(n / 3) {
                    *v = if rng.next_u64() % 2 == 0 { 0.0 } else { -0.0 };
                }
            }
            if case % 7 == 0 {
                let v = y[n / 2];
                for k in n / 2..n.min(n / 2 + 50) {
                    y[k] = v;
                }
            }
            if case % 29 == 0 {
                y[rng.next_u64() as usize % n] = f64::NAN;
            }
            let mut tt = t.clone();
            if case % 31 == 0 && n > 3 {
                tt[n / 2] = tt[n / 2 - 1];
            }
            for y0 in [0.0, r0] {
                for t0 in [0.0, t_on, 0.5 * n as f64 * dt] {
                    let spec = StepSpec { t0_s: t0, y0, r0, r1, band: 0.02, final_window_s: 0.1 + 0.2 * (case % 2) as f64 };
                    let (a, b) = (step_metrics(&tt, &y, &spec, &mut scratch), step_metrics_before(&tt, &y, &spec, &mut scratch));
                    assert_eq!(key(&a), key(&b), "case {case}, t0 {t0}, y0 {y0}");
                    checked += 1;
                }
            }
        }
        assert_eq!(checked, 3600);
    }

}
