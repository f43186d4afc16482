//! Many closed-loop runs over parameter grids, in parallel (feature `std`).
//!
//! Each run builds its [`Cascade`], runs the shared reference and reduces the
//! record to [`StepMetrics`] and [`ActuatorMetrics`] on the spot; threads take
//! the next configuration from a shared counter and reuse their buffers, so
//! a sweep allocates once per thread, not per run.

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::vec::Vec;

use crate::cascade::{Cascade, CascadeConfig, TickRecord};
use crate::error::ConfigError;
use crate::linear::{self, LaneBuffers, LANES};
use crate::metrics::{actuator_metrics, step_metrics, ActuatorMetrics, StepMetrics, StepSpec};

/// Which force the step metrics are taken on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Signal {
    /// What the A/D reports (noise, quantization): what an experiment sees.
    #[default]
    Measured,
    /// The true contact force.
    True,
}

impl crate::options::Named for Signal {
    const CHOICES: &'static [(&'static str, Self)] = &[("measured", Self::Measured), ("true", Self::True)];
    const LIST: &'static str = "'measured', 'true'";
}

/// The outcome of one run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SweepPoint {
    /// Step metrics, or why they could not be computed (or why the
    /// configuration was rejected).
    pub step: Result<StepMetrics, ConfigError>,
    /// Actuator peaks and saturation time (zeros when the run was rejected).
    pub actuator: ActuatorMetrics,
    /// OR of the fault flags of all ticks.
    pub faults: u8,
}

/// Run every configuration on `reference` (one value per servo tick) and
/// return one point per configuration, in order. `progress` counts finished
/// runs; setting `cancel` stops the remaining ones (they report an error).
pub fn sweep(
    configs: &[CascadeConfig],
    reference: &[f64],
    spec: &StepSpec,
    signal: Signal,
    threads: usize,
    progress: &AtomicUsize,
    cancel: &AtomicBool,
) -> Vec<SweepPoint> {
    let n = configs.len();
    let mut out: Vec<Option<SweepPoint>> = (0..n).map(|_| None).collect();
    let next = AtomicUsize::new(0);
    let threads = threads.clamp(1, n.max(1));
    let results: Vec<Vec<(usize, SweepPoint)>> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..threads)
            .map(|_| {
                scope.spawn(|| {
                    let mut mine = Vec::new();
                    let mut buf = Buffers::with_capacity(reference.len());
                    let mut lanes = LaneBuffers::with_capacity(reference.len());
                    let mut points = Vec::with_capacity(LANES);
                    loop {
                        // a block of points: those with a direct block run
                        // together on the fast path, the others one by one
                        let i0 = next.fetch_add(LANES, Ordering::Relaxed);
                        if i0 >= n {
                            break;
                        }
                        let block = i0..(i0 + LANES).min(n);
                        if cancel.load(Ordering::Relaxed) {
                            for i in block {
                                mine.push((i, cancelled()));
                                progress.fetch_add(1, Ordering::Relaxed);
                            }
                            continue;
                        }
                        let fast: Vec<&CascadeConfig> = block.clone().map(|i| &configs[i]).filter(|c| linear::fits(c)).collect();
                        points.clear();
                        linear::run_lanes(&fast, reference, spec, signal, &mut lanes, &mut points);
                        let mut fast_points = points.iter();
                        for i in block {
                            let point = if linear::fits(&configs[i]) {
                                *fast_points.next().expect("one point per fast configuration")
                            } else {
                                run_one(&configs[i], reference, spec, signal, &mut buf)
                            };
                            mine.push((i, point));
                            progress.fetch_add(1, Ordering::Relaxed);
                        }
                    }
                    mine
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap_or_default()).collect()
    });
    for (i, p) in results.into_iter().flatten() {
        out[i] = Some(p);
    }
    out.into_iter().map(|p| p.unwrap_or_else(cancelled)).collect()
}

fn cancelled() -> SweepPoint {
    SweepPoint {
        step: Err(ConfigError::cancelled("sweep")),
        actuator: ActuatorMetrics::default(),
        faults: 0,
    }
}

/// Per-thread record buffers, reused from run to run.
pub struct Buffers {
    t: Vec<f64>,
    y: Vec<f64>,
    u: Vec<f64>,
    i: Vec<f64>,
    p: Vec<f64>,
    flags: Vec<u8>,
    scratch: Vec<f64>,
}

impl Buffers {
    /// Buffers for runs of `n` ticks.
    pub fn with_capacity(n: usize) -> Self {
        Self {
            t: Vec::with_capacity(n),
            y: Vec::with_capacity(n),
            u: Vec::with_capacity(n),
            i: Vec::with_capacity(n),
            p: Vec::with_capacity(n),
            flags: Vec::with_capacity(n),
            scratch: std::vec![0.0; n],
        }
    }
    fn clear(&mut self) {
        self.t.clear();
        self.y.clear();
        self.u.clear();
        self.i.clear();
        self.p.clear();
        self.flags.clear();
    }
}

/// One run reduced to its metrics.
pub fn run_one(cfg: &CascadeConfig, reference: &[f64], spec: &StepSpec, signal: Signal, buf: &mut Buffers) -> SweepPoint {
    let cascade = match Cascade::new(*cfg) {
        Ok(c) => c,
        Err(e) => return SweepPoint { step: Err(e), actuator: ActuatorMetrics::default(), faults: 0 },
    };
    buf.clear();
    let mut s = cascade.initial_state();
    let mut faults = 0u8;
    let mut first_touch = None;
    cascade.run(&mut s, reference, |r: &TickRecord| {
        if r.contact && first_touch.is_none() {
            first_touch = Some(r.t_s);
        }
        buf.t.push(r.t_s);
        buf.y.push(match signal {
            Signal::Measured => r.force_measured_n,
            Signal::True => r.force_n,
        });
        buf.u.push(r.voltage_applied_v);
        buf.i.push(r.current_a);
        buf.p.push(r.power_w);
        buf.flags.push(r.limit_flags);
        faults |= r.fault_flags;
    });
    // a run that starts out of contact is judged from the first touch
    let spec = StepSpec { t0_s: spec.t0_s.max(first_touch.unwrap_or(spec.t0_s)), ..*spec };
    let step = step_metrics(&buf.t, &buf.y, &spec, &mut buf.scratch);
    let actuator = actuator_metrics(&buf.t, &buf.u, &buf.i, &buf.p, &buf.flags);
    SweepPoint { step, actuator, faults }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cascade::{InnerLoop, SensorConfig};
    use crate::pid::PidConfig;
    use crate::plant::{Actuator, ContactConfig, LtiBlock, PlantConfig};

    const T: f64 = 442.7e-6;

    fn linear(zero: f64) -> CascadeConfig {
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
            force_pi: PidConfig::pi_from_zero(3.0 / 233.0, zero, 10.0 * T),
            decimation: 10,
            inner: InnerLoop::Direct { counts_per_mm: 0.0 },
            computation_delay: 0,
            force_delay: 0,
            force_output_next_tick: false,
            seed: 1,
            gap: None,
        }
    }

    #[test]
    fn parallel_sweep_equals_sequential_runs_in_order() {
        let zeros = [1.0, 2.0, 3.0, 5.0, 8.0];
        let configs: Vec<_> = zeros.iter().map(|&z| linear(z)).collect();
        let reference = std::vec![5.0; (3.0 / T) as usize];
        let spec = StepSpec { t0_s: 0.0, y0: 0.0, r0: 0.0, r1: 5.0, band: 0.02, final_window_s: 0.3 };
        let (p, c) = (AtomicUsize::new(0), AtomicBool::new(false));
        let par = sweep(&configs, &reference, &spec, Signal::Measured, 3, &p, &c);
        assert_eq!(p.load(Ordering::Relaxed), zeros.len());
        let mut buf = Buffers::with_capacity(reference.len());
        for (cfg, got) in configs.iter().zip(&par) {
            let want = run_one(cfg, &reference, &spec, Signal::Measured, &mut buf);
            assert_eq!(*got, want);
        }
        // a faster zero gives a faster 90 % rise (the paper's Figure 9 trend)
        let rise: Vec<f64> = par.iter().map(|p| p.step.unwrap().rise_time_s).collect();
        assert!(rise.windows(2).all(|w| w[1] < w[0]), "{rise:?}");
    }

    #[test]
    fn a_bad_configuration_reports_its_error_and_the_rest_still_run() {
        let mut bad = linear(2.0);
        bad.decimation = 0;
        let configs = [linear(2.0), bad, linear(3.0)];
        let reference = std::vec![5.0; 2000];
        let spec = StepSpec { t0_s: 0.0, y0: 0.0, r0: 0.0, r1: 5.0, band: 0.02, final_window_s: 0.1 };
        let (p, c) = (AtomicUsize::new(0), AtomicBool::new(false));
        let out = sweep(&configs, &reference, &spec, Signal::True, 2, &p, &c);
        assert!(out[0].step.is_ok() && out[2].step.is_ok());
        assert_eq!(out[1].step.unwrap_err().field, "cascade.decimation");
    }
}
