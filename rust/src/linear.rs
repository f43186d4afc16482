//! The sweep's fast path for a cascade whose position loop is an identified
//! block ([`InnerLoop::Direct`]): the linear fidelity (the paper's Figure 5)
//! and the physical fidelity with an identified position loop.
//!
//! # The same simulation, without the record
//!
//! With a direct block nothing in a tick depends on the position PID, the
//! limiter, the encoder or the gap sensor's channel (the block is closed; the
//! encoder and the gap sensor only measure): a tick is the plant's outputs,
//! the force A/D, the force PI every `decimation` ticks, the force and
//! computation delay lines, and the plant's exact ZOH step. This module runs
//! exactly those, through the very same kernels the [`Cascade`] calls
//! ([`Plant::outputs`], [`AdcChannel::sample`], [`Pid::step`],
//! [`Plant::advance`]) in the same order on the same values, so every force
//! sample is the cascade's bit for bit (noise, quantization, one-way or
//! damped contact, anti-aliasing filter, PI output limits included). What it
//! leaves out is what a sweep point throws away: the 200-byte record per
//! tick, the columns of the position PID, limiter and gap channel, and the
//! per-tick branching over drive modes.
//!
//! # Several points at once
//!
//! One run is a chain of dependent floating-point operations (the state
//! at tick `k + 1` needs the state at `k`), so a single run waits on the
//! latency of its multiply-adds. [`run_lanes`] advances up to [`LANES`]
//! points tick by tick together: their chains are independent, so the core
//! overlaps them. Each lane's arithmetic is unchanged (no reassociation, no
//! fused multiply-add), so lockstep changes no bit.
//!
//! The reduction to metrics is [`step_metrics`] on the force record, as in
//! [`crate::sweep::run_one`]; a direct block has no amplifier, so its
//! actuator metrics are zero (no voltage, current or power, never limited),
//! as `run_one` computes them from its all-NaN columns.

use std::boxed::Box;
use std::vec::Vec;

use crate::adc::{AdcChannel, AdcScale};
use crate::cascade::{faults, Cascade, CascadeConfig, InnerLoop, MAX_DELAY, MAX_FORCE_DELAY};
use crate::error::ConfigError;
use crate::linalg::{expm, Mat};
use crate::metrics::{step_metrics, ActuatorMetrics, StepSpec};
use crate::noise::Rng;
use crate::pid::{Pid, PidState};
use crate::plant::{solve_steady, Actuator, LtiBlock, Plant, PlantState};
use crate::sweep::{Signal, SweepPoint};

/// Points advanced together by [`run_lanes`].
pub const LANES: usize = 4;

/// Whether [`run_lanes`] runs this configuration (an identified position
/// loop driven directly); the others take the per-tick [`Cascade`] path.
pub fn fits(cfg: &CascadeConfig) -> bool {
    matches!(cfg.inner, InnerLoop::Direct { .. })
}

/// One point's model and state.
#[derive(Clone)]
struct Lane {
    // only for the generic lanes (the LTI kernel has its own arrays); boxed:
    // a lane moves by pointer, its ~5 KB of matrices stay put
    plant: Option<Box<Plant>>,
    pi: Pid,
    adc: AdcChannel,
    // no noise and no quantization: the A/D only divides by the gain (by
    // 1.0, exactly nothing), as `AdcScale::convert` does for 0 bits
    ideal_adc: Option<f64>,
    decimation: u64,
    force_delay: usize,
    computation_delay: usize,
    // contact depends on the input about to be held only for a one-way contact
    unilateral: bool,
    dt: f64,
    ps: PlantState,
    pis: PidState,
    rng: Rng,
    z_cmd: f64,
    w_prev: f64,
    delay: [f64; MAX_DELAY],
    delay_head: usize,
    queue: [f64; MAX_FORCE_DELAY],
    head: usize,
    faults: u8,
    first_touch: Option<f64>,
}

impl Lane {
    /// The cascade's validation (its errors), then its initial state as
    /// [`Cascade::initial_state`] makes it; with the plant when `with_plant`.
    fn new(cfg: &CascadeConfig, known: &mut Option<Validated>, with_plant: bool) -> Result<Self, ConfigError> {
        let plant: &Plant = validate(cfg, known)?;
        let adc = AdcChannel::new(
            AdcScale::new(cfg.sensor.adc_bits, cfg.sensor.adc_range_n, cfg.plant.sensor_gain)?,
            cfg.sensor.noise_rms_n,
            "sensor.noise_rms_n",
        )?;
        let pi = Pid::new(cfg.force_pi)?;
        let ps = plant.initial_state();
        let w0 = plant.hold_input(&ps);
        // a direct block starts holding the command that keeps it at z0
        let z0 = w0;
        let mut pis = PidState::default();
        pi.reset(&mut pis, z0);
        let _ = pi.step(&mut pis, 0.0, 0.0);
        let ideal_adc = (adc.noise_rms() == 0.0 && adc.scale().bits() == 0).then(|| adc.scale().gain());
        Ok(Self {
            ideal_adc,
            decimation: cfg.decimation as u64,
            force_delay: cfg.force_delay as usize,
            computation_delay: cfg.computation_delay as usize,
            unilateral: cfg.plant.contact.unilateral,
            dt: cfg.plant.dt_s,
            plant: with_plant.then(|| Box::new(plant.clone())),
            pi,
            adc,
            ps,
            pis,
            rng: Rng::new(cfg.seed),
            z_cmd: z0,
            w_prev: w0,
            delay: [w0; MAX_DELAY],
            delay_head: 0,
            queue: [z0; MAX_FORCE_DELAY],
            head: 0,
            faults: 0,
            first_touch: None,
        })
    }

    /// The force PI on the measured force, its output through the force
    /// delay line into the position command (an invalid step holds it).
    #[inline(always)]
    fn force_step(&mut self, r: f64, measured: f64) {
        let out = self.pi.step(&mut self.pis, r, measured);
        if !out.valid {
            self.faults |= faults::FORCE_PI;
        }
        let d = self.force_delay;
        // an invalid step holds the command: the last output goes round again
        let fresh = if out.valid {
            out.output
        } else if d == 0 {
            self.z_cmd
        } else {
            self.queue[(self.head + d - 1) % d]
        };
        if d == 0 {
            self.z_cmd = fresh;
        } else {
            self.z_cmd = self.queue[self.head];
            self.queue[self.head] = fresh;
            self.head = (self.head + 1) % d;
        }
    }

    /// Tick `k` with reference `r`: `(measured, true)` force, N, at the
    /// tick's start, as [`Cascade::tick`] reports them. `force_update` is
    /// `k % decimation == 0`, counted by the caller (a division a tick is a
    /// fifth of the tick).
    #[inline(always)]
    fn tick(&mut self, k: u64, r: f64, force_update: bool) -> (f64, f64) {
        // out of the lane while it ticks (a box: a pointer moves)
        let plant = self.plant.take().expect("a generic lane has its plant");
        let o = plant.outputs(&self.ps, self.w_prev);
        let measured = match self.ideal_adc {
            Some(1.0) => o.sensor,
            Some(g) => o.sensor / g,
            None => {
                let sample = self.adc.sample(o.sensor, &mut self.rng, 0.0, None);
                if sample.clipped {
                    self.faults |= faults::ADC_CLIPPED;
                }
                sample.force_n
            }
        };
        if o.contact && self.first_touch.is_none() {
            self.first_touch = Some(k as f64 * self.dt);
        }
        if force_update {
            self.force_step(r, measured);
        }
        let w = if self.computation_delay == 0 {
            self.z_cmd
        } else {
            let out = self.delay[self.delay_head];
            self.delay[self.delay_head] = self.z_cmd;
            self.delay_head = (self.delay_head + 1) % self.computation_delay;
            out
        };
        let contact = !self.unilateral || plant.outputs(&self.ps, w).contact;
        plant.advance(&mut self.ps, w, contact);
        self.plant = Some(plant);
        self.w_prev = w;
        (measured, o.force_n)
    }
}

/// The last configuration [`Cascade::new`] accepted on this thread, and its plant.
pub struct Validated {
    cfg: CascadeConfig,
    plant: Box<Plant>,
}

/// [`Cascade::new`]'s verdict on `cfg`, and its plant. A configuration that
/// differs from the last accepted one only in the force PI's gains and
/// limits (the same period: a sweep over the PI) passes every check that one
/// passed; of its own only [`Pid::new`] is left, the same call
/// [`Cascade::new`] makes, so the discretization and the rest are not
/// repeated. Anything else, and every refusal, is [`Cascade::new`]'s own.
fn validate<'a>(cfg: &CascadeConfig, known: &'a mut Option<Validated>) -> Result<&'a Plant, ConfigError> {
    let same = known.as_ref().is_some_and(|k| {
        CascadeConfig { force_pi: cfg.force_pi, ..k.cfg } == *cfg
            && k.cfg.force_pi.dt_s.to_bits() == cfg.force_pi.dt_s.to_bits()
            && Pid::new(cfg.force_pi).is_ok()
    });
    if !same {
        let cascade = Cascade::new(*cfg)?;
        *known = Some(Validated { cfg: *cfg, plant: Box::new(cascade.plant().clone()) });
    }
    Ok(&known.as_ref().expect("a validated configuration").plant)
}

/// Reusable buffers of [`run_lanes`]: one force record per lane, the times
/// and the median's scratch.
pub struct LaneBuffers {
    y: [Vec<f64>; LANES],
    t: Vec<f64>,
    t_dt: f64,
    scratch: Vec<f64>,
    known: Option<Validated>,
    affine: Option<(crate::plant::PlantConfig, Affine)>,
}

impl LaneBuffers {
    /// Buffers for runs of `n` ticks.
    pub fn with_capacity(n: usize) -> Self {
        Self {
            y: core::array::from_fn(|_| std::vec![0.0; n]),
            t: Vec::with_capacity(n),
            t_dt: f64::NAN,
            scratch: std::vec![0.0; n],
            known: None,
            affine: None,
        }
    }
}

/// Run up to [`LANES`] configurations (each one that [`fits`]) on
/// `reference` together and reduce each to its metrics: the same
/// [`SweepPoint`] as [`crate::sweep::run_one`] gives, bit for bit.
///
/// # Panics
/// When given more than [`LANES`] configurations.
pub fn run_lanes(
    cfgs: &[&CascadeConfig],
    reference: &[f64],
    spec: &StepSpec,
    signal: Signal,
    buf: &mut LaneBuffers,
    out: &mut Vec<SweepPoint>,
) {
    assert!(cfgs.len() <= LANES, "at most {LANES} lanes");
    let n = reference.len();
    let mut lanes: Vec<(usize, Lane)> = Vec::with_capacity(LANES);
    let first = out.len();
    // the LTI kernel needs no plant of the lanes'
    let with_plant = !uniform(cfgs);
    for (i, cfg) in cfgs.iter().enumerate() {
        match Lane::new(cfg, &mut buf.known, with_plant) {
            Ok(l) => lanes.push((i, l)),
            Err(e) => out.push(SweepPoint { step: Err(e), actuator: ActuatorMetrics::default(), faults: 0 }),
        }
    }
    // placeholders for the good lanes, filled below in configuration order
    let mut slots: [Option<SweepPoint>; LANES] = [None; LANES];
    for y in buf.y.iter_mut() {
        if y.len() < n {
            y.resize(n, 0.0);
        }
    }
    let take_true = signal == Signal::True;
    let good: Vec<&CascadeConfig> = lanes.iter().map(|(i, _)| cfgs[*i]).collect();
    if !kernel(&good, &mut lanes, reference, &mut buf.y, &mut buf.affine, take_true) {
        match lanes.len() {
            0 => {}
            1 => advance::<1>(&mut lanes, reference, &mut buf.y, take_true),
            2 => advance::<2>(&mut lanes, reference, &mut buf.y, take_true),
            3 => advance::<3>(&mut lanes, reference, &mut buf.y, take_true),
            _ => advance::<LANES>(&mut lanes, reference, &mut buf.y, take_true),
        }
    }
    for (slot, (i, lane)) in lanes.iter().enumerate() {
        if buf.t_dt.to_bits() != lane.dt.to_bits() || buf.t.len() != n {
            buf.t.clear();
            buf.t.extend((0..n as u64).map(|k| k as f64 * lane.dt));
            buf.t_dt = lane.dt;
        }
        // a run that starts out of contact is judged from the first touch
        let spec = StepSpec { t0_s: spec.t0_s.max(lane.first_touch.unwrap_or(spec.t0_s)), ..*spec };
        if buf.scratch.len() < n {
            buf.scratch.resize(n, 0.0);
        }
        let step = step_metrics(&buf.t, &buf.y[slot][..n], &spec, &mut buf.scratch);
        slots[*i] = Some(SweepPoint { step, actuator: ActuatorMetrics::default(), faults: lane.faults });
    }
    // interleave the good lanes back between the rejected configurations
    let mut rejected: Vec<SweepPoint> = out.drain(first..).collect();
    rejected.reverse();
    for slot in slots.iter().take(cfgs.len()) {
        match slot {
            Some(p) => out.push(*p),
            None => out.push(rejected.pop().expect("a rejected configuration's point")),
        }
    }
}

/// Every one of `cfgs` fits the LTI kernel with the same order and decimation.
fn uniform(cfgs: &[&CascadeConfig]) -> bool {
    let Some(&first) = cfgs.first() else { return false };
    let Some(n) = kernel_order(first) else { return false };
    cfgs.iter().all(|c| kernel_order(c) == Some(n) && c.decimation == first.decimation)
}

/// Run the points on the LTI kernel when every one of them fits it with the
/// same order and decimation; false (nothing run) otherwise.
fn kernel(
    cfgs: &[&CascadeConfig],
    lanes: &mut [(usize, Lane)],
    reference: &[f64],
    y: &mut [Vec<f64>; LANES],
    affine: &mut Option<(crate::plant::PlantConfig, Affine)>,
    take_true: bool,
) -> bool {
    if !uniform(cfgs) {
        return false;
    }
    let n = kernel_order(cfgs[0]).expect("a kernel order");
    macro_rules! go {
        ($n:literal, $l:literal) => {{
            let c: &[&CascadeConfig; $l] = cfgs.try_into().expect("L configurations");
            run_kernel::<$n, $l>(c, lanes, reference, y, affine, take_true);
        }};
    }
    macro_rules! widths {
        ($n:literal) => {
            match cfgs.len() {
                1 => go!($n, 1),
                2 => go!($n, 2),
                3 => go!($n, 3),
                _ => go!($n, 4),
            }
        };
    }
    match n {
        1 => widths!(1),
        2 => widths!(2),
        3 => widths!(3),
        _ => widths!(4),
    }
    true
}

#[inline(never)]
fn advance<const L: usize>(lanes: &mut [(usize, Lane)], reference: &[f64], y: &mut [Vec<f64>; LANES], take_true: bool) {
    let lanes: &mut [(usize, Lane); L] = lanes.try_into().expect("L lanes");
    let mut countdown = [0u64; L];
    for (k, &r) in reference.iter().enumerate() {
        for (l, (_, lane)) in lanes.iter_mut().enumerate() {
            let update = countdown[l] == 0;
            countdown[l] = if update { lane.decimation - 1 } else { countdown[l] - 1 };
            let (measured, truth) = lane.tick(k as u64, r, update);
            y[l][k] = if take_true { truth } else { measured };
        }
    }
}

// ---------------------------------------------------------------------------
// The LTI kernel: a block on a two-way spring, an ideal A/D, no computation
// delay. Between force-loop samples the loop is then linear and
// time-invariant; it is stepped at the servo rate (the metrics need every
// sample) with the plant's discrete model held in the kernel's own arrays,
// `L` points side by side in each (struct of arrays), so that the points'
// independent chains fill the core and the compiler can pack them into
// vector registers. The arithmetic of each point is the cascade's, operation
// for operation (the same augmented matrix through the same `expm`, the same
// sums in the same order): the tests hold it to `run_one` bit for bit.
// ---------------------------------------------------------------------------

/// Largest block order the LTI kernel takes (larger ones take [`Lane`]).
const KERNEL_ORDER: usize = 4;

/// Whether the LTI kernel reproduces this (validated) configuration: a
/// block of order ≤ [`KERNEL_ORDER`], a two-way contact (always in contact:
/// one discrete model), no anti-aliasing filter, no noise, no quantization,
/// no computation delay.
fn kernel_order(cfg: &CascadeConfig) -> Option<usize> {
    let b = match cfg.plant.actuator {
        Actuator::Block(b) => b,
        Actuator::Motor(_) => return None,
    };
    let fits = matches!(cfg.inner, InnerLoop::Direct { .. })
        && b.n <= KERNEL_ORDER
        && !cfg.plant.contact.unilateral
        && cfg.plant.antialias.is_none()
        && cfg.sensor.noise_rms_n == 0.0
        && cfg.sensor.adc_bits == 0
        && cfg.computation_delay == 0;
    fits.then_some(b.n)
}

/// One point's discrete model, as [`Plant::new`] discretizes a block in
/// contact, and its initial state, as [`Plant::initial_state`] and
/// [`Plant::hold_input`] make it (order `n`, the leading entries).
#[derive(Clone, Copy)]
struct Affine {
    phi: [[f64; KERNEL_ORDER]; KERNEL_ORDER],
    g_w: [f64; KERNEL_ORDER],
    g_1: [f64; KERNEL_ORDER],
    cz: [f64; KERNEL_ORDER],
    cv: [f64; KERNEL_ORDER],
    dv: f64,
    x0: [f64; KERNEL_ORDER],
    w0: f64,
}

impl Affine {
    fn new(cfg: &CascadeConfig, b: &LtiBlock) -> Self {
        let n = b.n;
        let c = cfg.plant.contact;
        // the mechanical rows (Mech::new for a block): ż = C·A·x + C·B·w
        let (mut cz, mut cv, mut dv) = ([0.0; KERNEL_ORDER], [0.0; KERNEL_ORDER], 0.0);
        cz[..n].copy_from_slice(&b.c[..n]);
        for i in 0..n {
            dv += b.c[i] * b.b[i];
            for j in 0..n {
                cv[j] += b.c[i] * b.a[i][j];
            }
        }
        let mut fx = [0.0; KERNEL_ORDER];
        for j in 0..n {
            fx[j] = c.stiffness_n_per_mm * cz[j] + c.damping_n_s_per_mm * cv[j];
        }
        let fw = c.damping_n_s_per_mm * dv;
        let f1 = -c.stiffness_n_per_mm * c.surface_mm;
        // [A B 0; 0 0 0; 0 0 0]·dt through expm; in contact the block's load
        // column is zero (a closed position loop is not pushed back)
        let mut aug = Mat::zeros(n + 2);
        for i in 0..n {
            aug.a[i][..n].copy_from_slice(&b.a[i][..n]);
            aug.a[i][n] = b.b[i];
        }
        let lm = 0.0;
        for i in 0..n {
            for j in 0..n {
                aug.a[i][j] -= lm * fx[j];
            }
            aug.a[i][n] -= lm * fw;
            aug.a[i][n + 1] -= lm * f1;
        }
        let e = expm(&aug.scale(cfg.plant.dt_s));
        let mut phi = [[0.0; KERNEL_ORDER]; KERNEL_ORDER];
        let (mut g_w, mut g_1) = ([0.0; KERNEL_ORDER], [0.0; KERNEL_ORDER]);
        for i in 0..n {
            phi[i][..n].copy_from_slice(&e.a[i][..n]);
            g_w[i] = e.a[i][n];
            g_1[i] = e.a[i][n + 1];
        }
        // at rest at z0: x = xs·z0/z1, xs the steady state for a unit input
        let xs = solve_steady(b);
        let z1: f64 = (0..n).map(|i| b.c[i] * xs[i]).sum();
        let scale = if z1 != 0.0 { cfg.plant.z0_mm / z1 } else { 0.0 };
        let mut x0 = [0.0; KERNEL_ORDER];
        for i in 0..n {
            x0[i] = xs[i] * scale;
        }
        let z: f64 = (0..n).map(|i| b.c[i] * x0[i]).sum();
        let w0 = if z1 != 0.0 { z / z1 } else { 0.0 };
        Self { phi, g_w, g_1, cz, cv, dv, x0, w0 }
    }
}

/// `L` points of order `N` in struct-of-arrays form.
struct Kernel<const N: usize, const L: usize> {
    phi: [[[f64; L]; N]; N],
    g_w: [[f64; L]; N],
    g_1: [[f64; L]; N],
    cz: [[f64; L]; N],
    cv: [[f64; L]; N],
    dv: [f64; L],
    k: [f64; L],
    surface: [f64; L],
    damping: [f64; L],
    gain: [f64; L],
    offset: [f64; L],
    x: [[f64; L]; N],
    w_prev: [f64; L],
}

/// Run `L` kernel points (all of order `N` and the same decimation) over
/// `reference`: their force records into `y`, their PI, delay and fault
/// state in `lanes` (the generic lanes' own, so that both paths share the
/// force loop's code).
fn run_kernel<const N: usize, const L: usize>(
    cfgs: &[&CascadeConfig; L],
    lanes: &mut [(usize, Lane)],
    reference: &[f64],
    y: &mut [Vec<f64>; LANES],
    affine: &mut Option<(crate::plant::PlantConfig, Affine)>,
    take_true: bool,
) {
    let mut kern = Kernel::<N, L> {
        phi: [[[0.0; L]; N]; N],
        g_w: [[0.0; L]; N],
        g_1: [[0.0; L]; N],
        cz: [[0.0; L]; N],
        cv: [[0.0; L]; N],
        dv: [0.0; L],
        k: [0.0; L],
        surface: [0.0; L],
        damping: [0.0; L],
        gain: [0.0; L],
        offset: [0.0; L],
        x: [[0.0; L]; N],
        w_prev: [0.0; L],
    };
    for l in 0..L {
        let cfg = cfgs[l];
        let Actuator::Block(b) = cfg.plant.actuator else { unreachable!("a kernel point has a block") };
        // the model depends on the plant only: a sweep over the PI discretizes it once
        let a = match affine {
            Some((p, a)) if *p == cfg.plant => *a,
            _ => {
                let a = Affine::new(cfg, &b);
                *affine = Some((cfg.plant, a));
                a
            }
        };
        for i in 0..N {
            for j in 0..N {
                kern.phi[i][j][l] = a.phi[i][j];
            }
            kern.g_w[i][l] = a.g_w[i];
            kern.g_1[i][l] = a.g_1[i];
            kern.cz[i][l] = a.cz[i];
            kern.cv[i][l] = a.cv[i];
            kern.x[i][l] = a.x0[i];
        }
        kern.dv[l] = a.dv;
        let c = cfg.plant.contact;
        kern.k[l] = c.stiffness_n_per_mm;
        kern.surface[l] = c.surface_mm;
        kern.damping[l] = c.damping_n_s_per_mm;
        kern.gain[l] = cfg.plant.sensor_gain;
        kern.offset[l] = cfg.plant.sensor_offset;
        kern.w_prev[l] = a.w0;
        // the lane's force loop started from the plant's own hold input
        debug_assert!(lanes[l].1.w_prev.to_bits() == a.w0.to_bits());
        debug_assert!(b.n == N);
        // always in contact, from the first tick
        lanes[l].1.first_touch = Some(0.0);
    }
    // x / 1.0 is x: skip the division when every gain is one
    if kern.gain.iter().all(|&g| g == 1.0) {
        ticks::<N, L, true>(&mut kern, lanes, reference, y, take_true);
    } else {
        ticks::<N, L, false>(&mut kern, lanes, reference, y, take_true);
    }
}

/// The ticks of [`run_kernel`]; `UNIT`: every sensor gain is 1.
#[inline(always)]
fn ticks<const N: usize, const L: usize, const UNIT: bool>(
    kern: &mut Kernel<N, L>,
    lanes: &mut [(usize, Lane)],
    reference: &[f64],
    y: &mut [Vec<f64>; LANES],
    take_true: bool,
) {
    let lanes: &mut [(usize, Lane); L] = lanes.try_into().expect("L lanes");
    let decimation = lanes[0].1.decimation;
    let mut countdown = 0u64;
    let (mut meas, mut truth) = ([0.0; L], [0.0; L]);
    let n = reference.len();
    let y: [&mut [f64]; L] = {
        let mut it = y.iter_mut();
        core::array::from_fn(|_| &mut it.next().expect("a record per lane")[..n])
    };
    for (k, &r) in reference.iter().enumerate() {
        // 1. sense: the plant's outputs with the input held over the last period
        for l in 0..L {
            let mut z = 0.0;
            let mut v = kern.dv[l] * kern.w_prev[l];
            for j in 0..N {
                z += kern.cz[j][l] * kern.x[j][l];
                v += kern.cv[j][l] * kern.x[j][l];
            }
            let f = kern.k[l] * (z - kern.surface[l]) + kern.damping[l] * v;
            let sensor = kern.gain[l] * f + kern.offset[l];
            truth[l] = f;
            meas[l] = if UNIT { sensor } else { sensor / kern.gain[l] };
        }
        for l in 0..L {
            y[l][k] = if take_true { truth[l] } else { meas[l] };
        }
        // 2. the force loop, every `decimation` ticks
        if countdown == 0 {
            countdown = decimation;
            for l in 0..L {
                lanes[l].1.force_step(r, meas[l]);
            }
        }
        countdown -= 1;
        // 3. hold the command over the period: x ← Φ·x + Γ_w·w + Γ_1
        let x0 = kern.x;
        for l in 0..L {
            let w = lanes[l].1.z_cmd;
            for i in 0..N {
                let mut acc = kern.g_w[i][l] * w + kern.g_1[i][l];
                for j in 0..N {
                    acc += kern.phi[i][j][l] * x0[j][l];
                }
                kern.x[i][l] = acc;
            }
            kern.w_prev[l] = w;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cascade::{GapChannelConfig, SensorConfig};
    use crate::limit::LimiterConfig;
    use crate::pid::{Discretization, PidConfig};
    use crate::plant::{Actuator, AntiAliasConfig, ContactConfig, GapSensorConfig, LtiBlock, MotorModel, PlantConfig};
    use crate::sweep::{run_one, sweep, Buffers};
    use std::sync::atomic::{AtomicBool, AtomicUsize};

    const T: f64 = 442.7e-6;

    fn linear(zero: f64, gain: f64) -> CascadeConfig {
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
            sensor: SensorConfig { noise_rms_n: 0.0, adc_bits: 0, adc_range_n: 0.0 },
            force_pi: PidConfig::pi_from_zero(gain / 233.0, zero, 10.0 * T),
            decimation: 10,
            inner: InnerLoop::Direct { counts_per_mm: 0.0 },
            computation_delay: 0,
            force_delay: 0,
            force_output_next_tick: false,
            seed: 1,
            gap: None,
        }
    }

    /// A 2-state block: the first-order loop behind a 1/(τs + 1) command filter.
    fn second_order() -> LtiBlock {
        let mut b = LtiBlock::first_order(19.5, 23.4).unwrap();
        b.n = 2;
        b.a[0] = [-23.4, 19.5, 0.0, 0.0, 0.0, 0.0];
        b.a[1] = [0.0, -40.0, 0.0, 0.0, 0.0, 0.0];
        b.b = [0.0, 40.0, 0.0, 0.0, 0.0, 0.0];
        b.c = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        b
    }

    fn motor_rig() -> CascadeConfig {
        let mut pid = PidConfig::new(160.0, 0.0, 0.8, T);
        pid.output_min = -24.0;
        pid.output_max = 24.0;
        let mut c = linear(2.0, 3.0);
        c.plant.actuator = Actuator::Motor(MotorModel::identified(397.0, 2.95, 1.04, 5.0).unwrap());
        c.plant.contact = ContactConfig { stiffness_n_per_mm: 233.0, surface_mm: 0.05, damping_n_s_per_mm: 0.0, unilateral: true };
        c.inner = InnerLoop::Position {
            pid,
            limiter: LimiterConfig { power_max_w: 120.0, resistance_ohm: 1.04, ..LimiterConfig::symmetric(24.0, T) },
            counts_per_mm: 2000.0,
            command_filter_s: 1.0 / 23.4,
        };
        c.computation_delay = 1;
        c
    }

    /// Rigs the fast path must reproduce, each differing from the paper's
    /// linear loop where the paper leaves a 1 or a 0.
    fn varied() -> Vec<CascadeConfig> {
        let mut v = std::vec![linear(2.0, 3.0), linear(0.5, 0.5), linear(20.0, 6.0)];
        let mut c = linear(3.0, 2.0);
        c.plant.sensor_gain = 2.5;
        c.plant.sensor_offset = 0.04 * 2.5; // 0.04 N of offset, in sensor units
        v.push(c);
        // another servo period and force-loop divisor
        let mut c = linear(4.0, 2.5);
        c.plant.dt_s = 250e-6;
        c.decimation = 7;
        c.force_pi = PidConfig::pi_from_zero(2.5 / 233.0, 4.0, 7.0 * 250e-6);
        v.push(c);
        // the host's output delay, and a computation delay
        let mut c = linear(2.0, 4.0);
        c.force_delay = 2;
        c.computation_delay = 1;
        v.push(c);
        // on the PMAC (no effect on a direct block, which has no position PID)
        let mut c = linear(2.0, 3.0);
        c.force_output_next_tick = true;
        v.push(c);
        // a 2-state block, Tustin, an offset start
        let mut c = linear(5.0, 3.0);
        c.plant.actuator = Actuator::Block(second_order());
        c.plant.z0_mm = 0.01;
        c.force_pi.discretization = Discretization::Tustin;
        v.push(c);
        // the PI's output clamp acting (5 N asks for 0.0215 mm)
        let mut c = linear(8.0, 5.0);
        c.force_pi.output_min = -0.015;
        c.force_pi.output_max = 0.015;
        v.push(c);
        // the physical fidelity with an identified loop: one-way damped
        // contact below the start, filter, noise, a 12-bit A/D that clips,
        // an encoder and a gap sensor
        let mut c = linear(2.0, 3.0);
        c.plant.contact = ContactConfig { stiffness_n_per_mm: 233.0, surface_mm: 0.01, damping_n_s_per_mm: 0.05, unilateral: true };
        c.plant.antialias = Some(AntiAliasConfig { order: 4, cutoff_hz: 500.0 });
        c.sensor = SensorConfig { noise_rms_n: 0.05, adc_bits: 12, adc_range_n: 4.5 };
        c.inner = InnerLoop::Direct { counts_per_mm: 2000.0 };
        c.gap = Some(GapChannelConfig {
            sensor: GapSensorConfig { gain: 2.0, offset: 0.0, antialias: None },
            noise_rms_mm: 0.001,
            adc_bits: 16,
            adc_range_mm: 2.0,
        });
        c.seed = 7;
        v.push(c);
        v
    }

    fn bits(p: &SweepPoint) -> (std::vec::Vec<u64>, u8, Option<std::string::String>) {
        let mut b: std::vec::Vec<u64> = match &p.step {
            Ok(m) => m.values().iter().map(|v| v.to_bits()).collect(),
            Err(_) => std::vec::Vec::new(),
        };
        b.extend(p.actuator.values().iter().map(|v| v.to_bits()));
        (b, p.faults, p.step.as_ref().err().map(|e| std::format!("{e} [{}]", e.field)))
    }

    fn spec() -> StepSpec {
        StepSpec { t0_s: 0.0, y0: 0.0, r0: 0.0, r1: 5.0, band: 0.02, final_window_s: 0.3 }
    }

    #[test]
    fn every_fast_point_is_the_per_tick_cascades_bit_for_bit() {
        let n = (2.0 / T) as usize;
        // a step at 0.1 s, so that the start is judged too
        let reference: std::vec::Vec<f64> = (0..n).map(|k| if k as f64 * T >= 0.1 { 5.0 } else { 0.0 }).collect();
        let spec = StepSpec { t0_s: 0.1, ..spec() };
        let mut configs = varied();
        assert!(configs.iter().all(fits));
        // the fallback and a rejected configuration among them
        configs.insert(2, motor_rig());
        let mut bad = linear(2.0, 3.0);
        bad.decimation = 0;
        configs.insert(5, bad);
        assert!(!fits(&motor_rig()));
        let mut buf = Buffers::with_capacity(n);
        for signal in [Signal::Measured, Signal::True] {
            for threads in [1, 2] {
                let (p, c) = (AtomicUsize::new(0), AtomicBool::new(false));
                let got = sweep(&configs, &reference, &spec, signal, threads, &p, &c);
                assert_eq!(got.len(), configs.len());
                for (i, (cfg, g)) in configs.iter().zip(&got).enumerate() {
                    let want = run_one(cfg, &reference, &spec, signal, &mut buf);
                    assert_eq!(bits(g), bits(&want), "configuration {i}, {signal:?}, {threads} threads");
                }
                assert_eq!(got[5].step.unwrap_err().field, "cascade.decimation");
            }
        }
        // the cases are what they claim: the clamp held, the A/D clipped and
        // the one-way contact was judged from its first touch
        let mut buf = Buffers::with_capacity(n);
        let clipped = run_one(configs.last().unwrap(), &reference, &spec, Signal::Measured, &mut buf);
        assert!(clipped.faults & faults::ADC_CLIPPED != 0);
        let at = configs.iter().position(|c| c.force_pi.output_max < 1.0).unwrap();
        let clamped = run_one(&configs[at], &reference, &spec, Signal::True, &mut buf).step.unwrap();
        assert!(clamped.final_value < 0.015 * 233.0 * 19.5 / 23.4 * 1.01 + 1e-9, "{}", clamped.final_value);
    }

    #[test]
    fn the_lti_kernel_is_the_per_tick_cascade_bit_for_bit() {
        let n = (2.0 / T) as usize;
        let reference: std::vec::Vec<f64> = (0..n).map(|k| if k >= 300 { 4.0 } else { -1.0 }).collect();
        let spec = StepSpec { t0_s: 300.0 * T, r0: -1.0, r1: 4.0, ..spec() };
        // first-order points that differ where the paper has 1 or 0
        let mut a = linear(2.0, 3.0);
        a.plant.sensor_gain = 2.5;
        a.plant.sensor_offset = 0.1;
        let mut b = linear(6.0, 4.0);
        b.plant.z0_mm = -0.02;
        b.plant.contact.surface_mm = 0.03;
        b.plant.contact.damping_n_s_per_mm = 0.4;
        let mut c = linear(8.0, 5.0);
        c.force_pi.output_min = -0.015;
        c.force_pi.output_max = 0.012;
        c.force_delay = 1;
        let mut d = linear(1.0, 2.0);
        d.force_pi.discretization = Discretization::Tustin;
        d.plant.actuator = Actuator::Block(LtiBlock::first_order(30.0, 25.0).unwrap());
        // higher orders, another period and decimation
        let mut e = linear(3.0, 3.0);
        e.plant.actuator = Actuator::Block(second_order());
        e.plant.z0_mm = 0.01;
        let mut f = e;
        f.plant.contact.damping_n_s_per_mm = 0.2;
        f.plant.sensor_gain = 0.5;
        let mut g = linear(4.0, 2.0);
        let mut third = second_order();
        third.n = 3;
        third.a[1][2] = 50.0;
        third.a[2] = [0.0, 0.0, -50.0, 0.0, 0.0, 0.0];
        third.b = [0.0, 0.0, 50.0, 0.0, 0.0, 0.0];
        g.plant.actuator = Actuator::Block(third);
        g.plant.dt_s = 200e-6;
        g.decimation = 5;
        g.force_pi = PidConfig::pi_from_zero(2.0 / 233.0, 4.0, 5.0 * 200e-6);
        let groups: [&[CascadeConfig]; 4] = [&[a, b, c, d], &[b, d], &[e, f, e], &[g]];
        let mut buf = LaneBuffers::with_capacity(n);
        let mut one = Buffers::with_capacity(n);
        for group in groups {
            let refs: std::vec::Vec<&CascadeConfig> = group.iter().collect();
            assert!(refs.iter().all(|c| kernel_order(c).is_some()));
            for signal in [Signal::Measured, Signal::True] {
                let mut out = std::vec::Vec::new();
                run_lanes(&refs, &reference, &spec, signal, &mut buf, &mut out);
                for (cfg, got) in group.iter().zip(&out) {
                    let want = run_one(cfg, &reference, &spec, signal, &mut one);
                    assert!(want.step.is_ok(), "{:?}", want.step);
                    assert_eq!(bits(got), bits(&want), "{cfg:?}, {signal:?}");
                }
            }
        }
        // and what does not fit it takes the generic lanes
        let mut noisy = a;
        noisy.sensor.noise_rms_n = 0.01;
        let mut one_way = a;
        one_way.plant.contact.unilateral = true;
        let mut filtered = a;
        filtered.plant.antialias = Some(AntiAliasConfig { order: 2, cutoff_hz: 300.0 });
        let mut delayed = a;
        delayed.computation_delay = 2;
        for cfg in [noisy, one_way, filtered, delayed] {
            assert!(kernel_order(&cfg).is_none() && fits(&cfg));
        }
    }

    #[test]
    fn a_sweep_over_the_pi_reuses_the_validation_and_keeps_every_refusal() {
        // neighbours that differ only in the force PI skip the cascade's
        // discretization; a PI that does not build, a PI of another period
        // and another plant are still judged by Cascade::new itself
        let n = 3000;
        let reference = std::vec![5.0; n];
        let mut nan_gain = linear(2.0, 3.0);
        nan_gain.force_pi.kp = f64::NAN;
        let mut other_period = linear(2.0, 3.0);
        other_period.force_pi.dt_s *= 2.0;
        let mut limits = linear(2.0, 3.0);
        limits.force_pi.output_min = 1.0;
        limits.force_pi.output_max = -1.0;
        let mut stiffer = linear(2.0, 3.0);
        stiffer.plant.contact.stiffness_n_per_mm = 400.0;
        let mut bad_plant = linear(2.0, 3.0);
        bad_plant.plant.dt_s = -1.0;
        let configs = [
            linear(2.0, 3.0), linear(5.0, 1.0), nan_gain, linear(1.0, 2.0), other_period, limits, stiffer,
            linear(3.0, 3.0), bad_plant, linear(4.0, 4.0), motor_rig(), linear(6.0, 2.0),
        ];
        let mut one = Buffers::with_capacity(n);
        for threads in [1, 2] {
            let (p, c) = (AtomicUsize::new(0), AtomicBool::new(false));
            let got = sweep(&configs, &reference, &spec(), Signal::Measured, threads, &p, &c);
            for (i, (cfg, g)) in configs.iter().zip(&got).enumerate() {
                assert_eq!(bits(g), bits(&run_one(cfg, &reference, &spec(), Signal::Measured, &mut one)), "{i}");
            }
            let refused: std::vec::Vec<usize> = (0..configs.len()).filter(|&i| got[i].step.is_err()).collect();
            assert_eq!(refused, [2, 4, 5, 8]);
        }
    }

    #[test]
    fn lanes_of_any_width_give_the_same_points() {
        let n = (1.0 / T) as usize;
        let reference = std::vec![5.0; n];
        let configs = varied();
        let mut buf = LaneBuffers::with_capacity(n);
        let mut one = Buffers::with_capacity(n);
        for width in 1..=LANES {
            for group in configs.chunks(width) {
                let refs: std::vec::Vec<&CascadeConfig> = group.iter().collect();
                let mut out = std::vec::Vec::new();
                run_lanes(&refs, &reference, &spec(), Signal::Measured, &mut buf, &mut out);
                assert_eq!(out.len(), group.len());
                for (cfg, got) in group.iter().zip(&out) {
                    assert_eq!(bits(got), bits(&run_one(cfg, &reference, &spec(), Signal::Measured, &mut one)));
                }
            }
        }
    }

    #[test]
    fn the_figure5_loop_is_its_hand_sampled_transfer_function() {
        // independent of the cascade: the block 19.5/(s + 23.4) under ZOH at
        // the servo period, F = 233 x, the backward-Euler PI every 10 ticks;
        // its record through the same metrics
        let (kp, zero) = (3.0 / 233.0, 2.0);
        let n = (3.0 / T) as usize;
        let phi = libm::exp(-23.4 * T);
        let gam = 19.5 / 23.4 * (1.0 - phi);
        let (mut x, mut u, mut e_prev) = (0.0f64, 0.0f64, 0.0f64);
        let (mut t, mut y) = (std::vec::Vec::new(), std::vec::Vec::new());
        for k in 0..n {
            let f = 233.0 * x;
            if k % 10 == 0 {
                let e = 5.0 - f;
                u += kp * (e - e_prev) + kp * zero * 10.0 * T * e;
                e_prev = e;
            }
            t.push(k as f64 * T);
            y.push(f);
            x = phi * x + gam * u;
        }
        let mut scratch = std::vec![0.0; n];
        let want = step_metrics(&t, &y, &spec(), &mut scratch).unwrap();
        let mut buf = LaneBuffers::with_capacity(n);
        let mut out = std::vec::Vec::new();
        run_lanes(&[&linear(zero, 3.0)], &std::vec![5.0; n], &spec(), Signal::True, &mut buf, &mut out);
        let got = out[0].step.unwrap();
        for (name, (g, w)) in crate::metrics::StepMetrics::NAMES.iter().zip(got.values().iter().zip(want.values())) {
            assert!((g - w).abs() <= 1e-9 * (1.0 + w.abs()), "{name}: {g} vs {w}");
        }
        assert!(got.rise_time_s > 0.1 && got.rise_time_s < 2.0 && got.overshoot_pct > 0.0, "{got:?}");
    }
}
