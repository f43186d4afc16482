//! The force A/D: one scale between the sensor signal, the converter's code
//! and newtons, used by the simulator, the virtual PMAC and the host loop.
//!
//! The sensor puts out `s = g·(F + F_off)` (sensor units: N at unit gain,
//! `g` its gain in N/N, `F_off` its offset in N); an anti-aliasing filter
//! may sit between it and the converter. An `n`-bit bipolar converter with
//! full scale `±S` (in sensor units) has the step
//!
//! ```text
//! q = S / 2^(n-1)                      (sensor units per code)
//! c = clamp(round(s / q), -2^(n-1), 2^(n-1) - 1)
//! ```
//!
//! and the host, which knows the sensor's nominal gain but not its offset,
//! turns a code back into newtons as
//!
//! ```text
//! F_read = c · q / g                   (N)
//! ```
//!
//! so a sensor offset shows as a force error, as on the rig; the force at
//! which the converter clips is `S / g`, and one code is `q / g` newtons.
//! With `n = 0` the converter is ideal: no quantization, no clipping,
//! `F_read = s / g`.
//!
//! Every place that converts between codes and newtons goes through
//! [`AdcScale`]: a gain ≠ 1 applied on one side and not the other presses
//! the workpiece with the wrong force.

use crate::error::{check, ConfigError, Requirement};
use crate::noise::Rng;

/// Largest converter resolution, bits (the code must fit an `i64` and its
/// step a `f64` mantissa with room).
pub const MAX_ADC_BITS: u32 = 31;
/// Smallest converter resolution, bits.
pub const MIN_ADC_BITS: u32 = 2;

/// One A/D conversion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdcSample {
    /// The converter's code (0 for an ideal converter).
    pub code: i64,
    /// The force the code stands for, `code · q / g`, N.
    pub force_n: f64,
    /// The signal was outside the converter's range and the code clipped.
    pub clipped: bool,
}

/// The scale of a force A/D: resolution, full scale and the sensor's gain.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdcScale {
    bits: u32,
    range: f64,
    gain: f64,
    /// Step `q`, sensor units per code (0 for an ideal converter).
    lsb: f64,
    /// `q / g`, N per code.
    lsb_n: f64,
    /// `2^(n-1)`.
    half: f64,
}

impl AdcScale {
    /// A converter of `bits` bits (0 = ideal) with full scale `±range`
    /// (sensor units) reading a sensor of gain `gain` (N/N).
    ///
    /// # Errors
    /// `force_sensor.adc_bits` outside `0` or [`MIN_ADC_BITS`]..=[`MAX_ADC_BITS`],
    /// `force_sensor.adc_range_n` not finite and > 0 (for a real converter),
    /// `force_sensor.gain` not finite and > 0.
    pub fn new(bits: u32, range: f64, gain: f64) -> Result<Self, ConfigError> {
        let gain = check::positive("adc.gain", gain)?;
        if bits == 0 {
            return Ok(Self { bits, range: f64::INFINITY, gain, lsb: 0.0, lsb_n: 0.0, half: f64::INFINITY });
        }
        if !(MIN_ADC_BITS..=MAX_ADC_BITS).contains(&bits) {
            return Err(ConfigError::new(
                "adc.bits",
                bits as f64,
                Requirement::InRange(MIN_ADC_BITS as f64, MAX_ADC_BITS as f64),
            ));
        }
        let range = check::positive("adc.range_n", range)?;
        let half = (1u64 << (bits - 1)) as f64;
        let lsb = range / half;
        Ok(Self { bits, range, gain, lsb, lsb_n: lsb / gain, half })
    }

    /// Resolution, bits (0 = ideal).
    #[inline]
    pub fn bits(&self) -> u32 {
        self.bits
    }

    /// The sensor's gain `g`, N/N.
    #[inline]
    pub fn gain(&self) -> f64 {
        self.gain
    }

    /// Full scale `S`, sensor units (infinite for an ideal converter).
    #[inline]
    pub fn range(&self) -> f64 {
        self.range
    }

    /// Step `q`, sensor units per code (0 for an ideal converter).
    #[inline]
    pub fn lsb(&self) -> f64 {
        self.lsb
    }

    /// One code in newtons, `q / g`, N (0 for an ideal converter).
    #[inline]
    pub fn resolution_n(&self) -> f64 {
        self.lsb_n
    }

    /// The converter's full scale in force, `S / g`, N: it clips below
    /// `-S/g` and above `(S - q/2)/g` (the top code is `2^(n-1) - 1`).
    #[inline]
    pub fn full_scale_n(&self) -> f64 {
        self.range / self.gain
    }

    /// Lowest code, `-2^(n-1)` (`i64::MIN` for an ideal converter).
    #[inline]
    pub fn code_min(&self) -> i64 {
        if self.bits == 0 {
            i64::MIN
        } else {
            -(self.half as i64)
        }
    }

    /// Highest code, `2^(n-1) - 1` (`i64::MAX` for an ideal converter).
    #[inline]
    pub fn code_max(&self) -> i64 {
        if self.bits == 0 {
            i64::MAX
        } else {
            self.half as i64 - 1
        }
    }

    /// Convert the sensor signal `s` (sensor units, noise included).
    ///
    /// A NaN signal (a model that diverged) converts to code 0, a NaN
    /// force and the clipped flag, so that nothing downstream mistakes it
    /// for a reading.
    #[inline(always)]
    pub fn convert(&self, signal: f64) -> AdcSample {
        if self.bits == 0 {
            return AdcSample { code: 0, force_n: signal / self.gain, clipped: false };
        }
        let mut c = libm::round(signal / self.lsb);
        let mut clipped = false;
        if c > self.half - 1.0 {
            c = self.half - 1.0;
            clipped = true;
        } else if c < -self.half {
            c = -self.half;
            clipped = true;
        } else if c.is_nan() {
            return AdcSample { code: 0, force_n: f64::NAN, clipped: true };
        }
        AdcSample { code: c as i64, force_n: c * self.lsb_n, clipped }
    }

    /// The force a code stands for, `code · q / g`, N.
    #[inline]
    pub fn force_n(&self, code: i64) -> f64 {
        code as f64 * self.lsb_n
    }

    /// The force a code read as a float stands for (a PMAC answers an
    /// M-variable as a decimal number), N.
    #[inline]
    pub fn force_n_f64(&self, code: f64) -> f64 {
        code * self.lsb_n
    }

    /// The code a true force `F` (N) converts to with no offset or noise.
    #[inline]
    pub fn code_of_force(&self, force_n: f64) -> i64 {
        self.convert(force_n * self.gain).code
    }
}

/// The A/D side of one analog channel (the force sensor's, the gap
/// sensor's): seeded white noise at the converter's input and the converter.
/// The noise is given in the measured quantity's unit (N, mm), so it enters
/// the signal scaled by the sensor's gain.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdcChannel {
    scale: AdcScale,
    noise_rms: f64,
}

impl AdcChannel {
    /// A channel converting through `scale` with `noise_rms` of noise (in the
    /// quantity's unit) at its input.
    ///
    /// # Errors
    /// `noise_field` when the noise is not finite and ≥ 0.
    pub fn new(scale: AdcScale, noise_rms: f64, noise_field: &'static str) -> Result<Self, ConfigError> {
        let noise_rms = check::non_negative(noise_field, noise_rms)?;
        Ok(Self { scale, noise_rms })
    }

    /// The channel's scale.
    #[inline]
    pub fn scale(&self) -> &AdcScale {
        &self.scale
    }

    /// Noise at the input, RMS, in the quantity's unit.
    #[inline]
    pub fn noise_rms(&self) -> f64 {
        self.noise_rms
    }

    /// Sample the analog `signal` (sensor units): the channel's noise, then
    /// `extra_noise_rms` more (a fault), drawn from `rng` in that order and
    /// only when non-zero; a `stuck` code (a fault) replaces the conversion of
    /// a real converter.
    #[inline(always)]
    pub fn sample(&self, signal: f64, rng: &mut Rng, extra_noise_rms: f64, stuck: Option<i64>) -> AdcSample {
        let g = self.scale.gain();
        let mut signal = signal;
        if self.noise_rms > 0.0 {
            signal += g * self.noise_rms * rng.normal();
        }
        if extra_noise_rms > 0.0 {
            signal += g * extra_noise_rms * rng.normal();
        }
        match stuck {
            Some(c) if self.scale.bits() > 0 => AdcSample { code: c, force_n: self.scale.force_n(c), clipped: false },
            _ => self.scale.convert(signal),
        }
    }

    /// The standard normal deviate of the channel's first sample, drawn from
    /// `rng` ahead of it (0, drawing nothing, for a channel without noise):
    /// the `ahead` that [`AdcChannel::sample_ahead`] starts from.
    #[inline]
    pub fn first_deviate(&self, rng: &mut Rng) -> f64 {
        if self.noise_rms > 0.0 {
            rng.normal()
        } else {
            0.0
        }
    }

    /// [`AdcChannel::sample`] with the channel's own deviate drawn one sample
    /// ahead: `ahead` holds this sample's (from [`AdcChannel::first_deviate`]
    /// or the last call) and is replaced by the next one, drawn after the
    /// extra noise. `rng` gives the same draws in the same order as with
    /// [`AdcChannel::sample`], so the samples are the same to the bit; but
    /// the long chain of a deviate (its inverse CDF) is computed a sample
    /// before it is needed, off the path of the conversion.
    #[inline(always)]
    pub fn sample_ahead(&self, signal: f64, ahead: &mut f64, rng: &mut Rng, extra_noise_rms: f64, stuck: Option<i64>) -> AdcSample {
        let g = self.scale.gain();
        let mut signal = signal;
        if self.noise_rms > 0.0 {
            signal += g * self.noise_rms * *ahead;
        }
        if extra_noise_rms > 0.0 {
            signal += g * extra_noise_rms * rng.normal();
        }
        if self.noise_rms > 0.0 {
            *ahead = rng.normal();
        }
        match stuck {
            Some(c) if self.scale.bits() > 0 => AdcSample { code: c, force_n: self.scale.force_n(c), clipped: false },
            _ => self.scale.convert(signal),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_numbers_16_bit_50_n() {
        let a = AdcScale::new(16, 50.0, 1.0).unwrap();
        assert_eq!(a.lsb(), 50.0 / 32768.0);
        assert_eq!(a.code_min(), -32768);
        assert_eq!(a.code_max(), 32767);
        let s = a.convert(5.0);
        assert_eq!(s.code, 3277); // 5 / (50/32768) = 3276.8
        assert!(!s.clipped);
        assert!((s.force_n - 3277.0 * 50.0 / 32768.0).abs() < 1e-15);
    }

    #[test]
    fn gain_applies_once_each_way() {
        // a sensor of gain 2 puts out 10 units for 5 N; the host reads 5 N back
        let a = AdcScale::new(16, 50.0, 2.0).unwrap();
        let s = a.convert(2.0 * 5.0);
        assert_eq!(s.code, 6554); // 10 / (50/32768) = 6553.6
        assert!((s.force_n - 5.0).abs() <= a.resolution_n() / 2.0);
        assert_eq!(a.force_n(s.code), s.force_n);
        assert_eq!(a.full_scale_n(), 25.0);
        assert_eq!(a.code_of_force(5.0), 6554);
    }

    #[test]
    fn clips_at_full_scale_and_flags_it() {
        let a = AdcScale::new(12, 10.0, 0.5).unwrap();
        let hi = a.convert(100.0);
        assert_eq!((hi.code, hi.clipped), (2047, true));
        let lo = a.convert(-100.0);
        assert_eq!((lo.code, lo.clipped), (-2048, true));
        let nan = a.convert(f64::NAN);
        assert_eq!((nan.code, nan.clipped), (0, true));
        assert!(nan.force_n.is_nan());
        assert!(!a.convert(9.99).clipped);
    }

    #[test]
    fn ideal_converter_divides_by_the_gain_only() {
        let a = AdcScale::new(0, 0.0, 4.0).unwrap();
        let s = a.convert(8.0);
        assert_eq!((s.code, s.force_n, s.clipped), (0, 2.0, false));
    }

    #[test]
    fn refuses_bad_configuration() {
        assert_eq!(AdcScale::new(1, 50.0, 1.0).unwrap_err().field, "adc.bits");
        assert_eq!(AdcScale::new(32, 50.0, 1.0).unwrap_err().field, "adc.bits");
        assert_eq!(AdcScale::new(16, 0.0, 1.0).unwrap_err().field, "adc.range_n");
        assert_eq!(AdcScale::new(16, f64::INFINITY, 1.0).unwrap_err().field, "adc.range_n");
        assert_eq!(AdcScale::new(16, 50.0, 0.0).unwrap_err().field, "adc.gain");
        assert_eq!(AdcScale::new(16, 50.0, f64::NAN).unwrap_err().field, "adc.gain");
    }
}
