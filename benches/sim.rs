//! ns per servo tick of the paper's rig in the full-fidelity cascade, next to
//! a hand-written plain loop doing the same arithmetic, so that the ratio
//! (not the absolute time, which is noisy on a shared machine) is what to
//! read. Also one whole 3 s run reduced to its metrics, as a sweep point
//! does. `cargo bench -p forcectl --bench sim`.
//!
//! The rig is `examples/paper-rig.toml` as `forcectl.sim` builds it for the
//! physical fidelity: identified motor 397/(s + 2.95) on a 1 mm lead, 233 N/mm
//! one-way contact 0.2 mm below the start, 4th-order 500 Hz analog
//! Butterworth ahead of a 16-bit ±50 N A/D with 0.02 N noise, 2000
//! counts/mm encoder, PD 160 V/mm + 0.8 V·s/mm (Tf 0.5 ms) behind a 1/23.4 s
//! command filter, ±24 V / 120 W / 1.04 Ω amplifier, one tick of
//! computation delay, force PI Kp = 3/233 mm/N, zero 2 rad/s, every 10
//! ticks of 442.708 µs.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use forcectl::cascade::{Cascade, CascadeConfig, InnerLoop, SensorConfig, TickRecord};
use forcectl::limit::LimiterConfig;
use forcectl::linalg::{expm, Mat};
use forcectl::metrics::StepSpec;
use forcectl::pid::{DerivativeFilter, PidConfig};
use forcectl::plant::{Actuator, AntiAliasConfig, ContactConfig, LtiBlock, MotorModel, PlantConfig};
use forcectl::sweep::{run_one, Buffers, Signal};
use std::hint::black_box;

/// PMAC I10 = 3713707: 442.708 µs.
const DT: f64 = 3713707.0 / 8388608.0 * 1e-3;
const K_SPRING: f64 = 233.0;
const SURFACE_MM: f64 = 0.2;
const BLOCK: usize = 1024;
const R_OHM: f64 = 1.04;

fn motor() -> MotorModel {
    MotorModel::identified(397.0, 2.95, R_OHM, 1.0).unwrap()
}

fn paper_rig() -> CascadeConfig {
    let mut pid = PidConfig::new(160.0, 0.0, 0.8, DT);
    pid.derivative_filter = DerivativeFilter::TimeConstant(0.0005);
    pid.output_min = -24.0;
    pid.output_max = 24.0;
    CascadeConfig {
        plant: PlantConfig {
            dt_s: DT,
            actuator: Actuator::Motor(motor()),
            contact: ContactConfig {
                stiffness_n_per_mm: K_SPRING,
                surface_mm: SURFACE_MM,
                damping_n_s_per_mm: 0.0,
                unilateral: true,
            },
            sensor_gain: 1.0,
            sensor_offset: 0.0,
            antialias: Some(AntiAliasConfig { order: 4, cutoff_hz: 500.0 }),
            z0_mm: 0.0,
        },
        sensor: SensorConfig { noise_rms_n: 0.02, adc_bits: 16, adc_range_n: 50.0 },
        force_pi: PidConfig::pi_from_zero(3.0 / K_SPRING, 2.0, 10.0 * DT),
        decimation: 10,
        inner: InnerLoop::Position {
            pid,
            limiter: LimiterConfig { power_max_w: 120.0, resistance_ohm: R_OHM, ..LimiterConfig::symmetric(24.0, DT) },
            counts_per_mm: 2000.0,
            command_filter_s: 0.042735,
        },
        computation_delay: 1,
        force_delay: 0,
        force_output_next_tick: false,
        seed: 1,
        gap: None,
    }
}

/// The paper's Figure 5 on the same servo clock: PI -> 19.5/(s + 23.4) -> spring.
fn linear_rig() -> CascadeConfig {
    CascadeConfig {
        plant: PlantConfig {
            dt_s: DT,
            actuator: Actuator::Block(LtiBlock::first_order(19.5, 23.4).unwrap()),
            contact: ContactConfig { stiffness_n_per_mm: K_SPRING, surface_mm: 0.0, damping_n_s_per_mm: 0.0, unilateral: false },
            sensor_gain: 1.0,
            sensor_offset: 0.0,
            antialias: None,
            z0_mm: 0.0,
        },
        sensor: SensorConfig { noise_rms_n: 0.0, adc_bits: 0, adc_range_n: 0.0 },
        force_pi: PidConfig::pi_from_zero(3.0 / K_SPRING, 2.0, 10.0 * DT),
        decimation: 10,
        inner: InnerLoop::Direct { counts_per_mm: 0.0 },
        computation_delay: 0,
        force_delay: 0,
        force_output_next_tick: false,
        seed: 1,
        gap: None,
    }
}

/// The same tick written plainly: a fixed 6-state plant matrix update (the
/// two contact modes of motor + 4th-order filter, discretized once below),
/// noise (xoshiro256++ and Acklam's central rational), A/D rounding and
/// clipping, the force PI every 10 ticks, the command filter, encoder floor,
/// the PD with its filtered derivative and clamp, the rails and the power
/// band around the back-EMF, the one-tick delay and the cut at application.
struct Plain {
    phi: [[[f64; 6]; 6]; 2],
    gam: [[[f64; 2]; 6]; 2],
    x: [f64; 6],
    rng: [u64; 4],
    k: u64,
    i_f: f64,
    z_cmd: f64,
    z_ref: f64,
    alpha: f64,
    d: f64,
    y_prev: f64,
    d_a: f64,
    d_b: f64,
    beta: f64,
    band: f64,
    held: f64,
}

impl Plain {
    fn new() -> Self {
        let m = motor();
        let wc = 2.0 * std::f64::consts::PI * 500.0;
        let z1 = (std::f64::consts::PI / 8.0).sin();
        let z2 = (3.0 * std::f64::consts::PI / 8.0).sin();
        let mut phi = [[[0.0; 6]; 6]; 2];
        let mut gam = [[[0.0; 2]; 6]; 2];
        for (mode, touching) in [(0usize, false), (1usize, true)] {
            // states z, v, y1, w1, y2, w2; augmented columns 6: input, 7: one
            let mut a = Mat::zeros(8);
            a.a[0][1] = 1.0;
            a.a[1][1] = -m.a_rad_s;
            a.a[1][6] = m.k_mm_per_s2_per_v;
            a.a[2][3] = wc;
            a.a[3][2] = -wc;
            a.a[3][3] = -2.0 * z1 * wc;
            a.a[4][5] = wc;
            a.a[5][4] = -wc;
            a.a[5][5] = -2.0 * z2 * wc;
            a.a[5][2] = wc;
            if touching {
                let bf = m.load_mm_per_s2_per_n;
                a.a[1][0] -= bf * K_SPRING;
                a.a[1][7] += bf * K_SPRING * SURFACE_MM;
                a.a[3][0] += wc * K_SPRING;
                a.a[3][7] -= wc * K_SPRING * SURFACE_MM;
            }
            let e = expm(&a.scale(DT));
            for i in 0..6 {
                for j in 0..6 {
                    phi[mode][i][j] = e.a[i][j];
                }
                gam[mode][i] = [e.a[i][6], e.a[i][7]];
            }
        }
        let tf = 0.0005;
        Self {
            phi,
            gam,
            x: [0.0; 6],
            rng: [0x9E37_79B9_7F4A_7C15, 0xBF58_476D_1CE4_E5B9, 0x94D0_49BB_1331_11EB, 12345],
            k: 0,
            i_f: 0.0,
            z_cmd: 0.0,
            z_ref: 0.0,
            alpha: 1.0 - (-DT / 0.042735f64).exp(),
            d: 0.0,
            y_prev: 0.0,
            d_a: tf / (tf + DT),
            d_b: 0.8 / (tf + DT),
            beta: m.back_emf_v_per_mm_s,
            band: (120.0f64 * R_OHM).sqrt(),
            held: 0.0,
        }
    }

    #[inline(always)]
    fn normal(&mut self) -> f64 {
        let s = &mut self.rng;
        let bits = s[0].wrapping_add(s[3]).rotate_left(23).wrapping_add(s[0]);
        let t = s[1] << 17;
        s[2] ^= s[0];
        s[3] ^= s[1];
        s[1] ^= s[2];
        s[0] ^= s[3];
        s[2] ^= t;
        s[3] = s[3].rotate_left(45);
        let p = ((bits >> 11) as f64 + 0.5) * (1.0 / (1u64 << 53) as f64);
        let q = p - 0.5;
        if q.abs() <= 0.5 - 0.02425 {
            let r = q * q;
            (((((-3.969683028665376e1 * r + 2.209460984245205e2) * r - 2.759285104469687e2) * r + 1.38357751867269e2) * r
                - 3.066479806614716e1)
                * r
                + 2.506628277459239)
                * q
                / (((((-5.447609879822406e1 * r + 1.615858368580409e2) * r - 1.556989798598866e2) * r + 6.680131188771972e1)
                    * r
                    - 1.328068155288572e1)
                    * r
                    + 1.0)
        } else {
            let u = if q < 0.0 { p } else { 1.0 - p };
            let v = (-2.0 * u.ln()).sqrt();
            let z = (((((-7.784894002430293e-3 * v - 3.223964580411365e-1) * v - 2.400758277161838) * v - 2.549732539343734)
                * v
                + 4.374664141464968)
                * v
                + 2.938163982698783)
                / ((((7.784695709041462e-3 * v + 3.224671290700398e-1) * v + 2.445134137142996) * v + 3.754408661907416) * v
                    + 1.0);
            if q < 0.0 {
                z
            } else {
                -z
            }
        }
    }

    /// One tick; returns (true force, measured force, applied voltage, power).
    #[inline(always)]
    fn tick(&mut self, r: f64) -> (f64, f64, f64, f64) {
        let (z, v) = (self.x[0], self.x[1]);
        let f_lin = K_SPRING * (z - SURFACE_MM);
        let contact = f_lin > 0.0;
        let f = if contact { f_lin } else { 0.0 };
        // A/D: filter output, noise, 16 bits over ±50 N
        let lsb = 50.0 / 32768.0;
        let c = ((self.x[4] + 0.02 * self.normal()) / lsb).round().clamp(-32768.0, 32767.0);
        let meas = c * lsb;
        if self.k % 10 == 0 {
            let e = r - meas;
            self.i_f += 6.0 / K_SPRING * (10.0 * DT) * e;
            self.z_cmd = 3.0 / K_SPRING * e + self.i_f;
        }
        self.z_ref += self.alpha * (self.z_cmd - self.z_ref);
        let zm = (z * 2000.0).floor() / 2000.0;
        self.d = self.d_a * self.d - self.d_b * (zm - self.y_prev);
        self.y_prev = zm;
        let u_pid = (160.0 * (self.z_ref - zm) + self.d).clamp(-24.0, 24.0);
        let emf = self.beta * v;
        let (lo, hi) = ((emf - self.band).max(-24.0), (emf + self.band).min(24.0));
        let u = u_pid.clamp(lo, hi);
        let w = self.held.clamp(lo, hi); // computed last tick, cut at today's speed
        self.held = u;
        let i = (w - emf) / R_OHM;
        let p = i * i * R_OHM;
        let m = contact as usize;
        let (phi, gam) = (&self.phi[m], &self.gam[m]);
        let mut next = [0.0; 6];
        for (row, out) in next.iter_mut().enumerate() {
            let mut acc = gam[row][0] * w + gam[row][1];
            for j in 0..6 {
                acc += phi[row][j] * self.x[j];
            }
            *out = acc;
        }
        self.x = next;
        self.k += 1;
        (f, meas, w, p)
    }
}

/// Both loops must do the work they claim: 6 s of the 5 N experiment end in
/// contact near 5 N (the plain one is not left idling or diverging).
fn check_same_experiment(phys: &Cascade) {
    let n = (6.0 / DT) as usize;
    let mut s = phys.initial_state();
    let mut p = Plain::new();
    let (mut fa, mut fb) = (0.0, 0.0);
    for k in 0..n {
        let a = phys.tick(&mut s, 5.0).force_n;
        let b = p.tick(5.0).0;
        if k >= n - 2000 {
            fa += a / 2000.0;
            fb += b / 2000.0;
        }
    }
    assert!((fa - 5.0f64).abs() < 0.1 && (fb - 5.0f64).abs() < 0.1, "mean force at the end: forcectl {fa} N, plain {fb} N");
}

fn bench_tick(c: &mut Criterion) {
    let phys = Cascade::new(paper_rig()).unwrap();
    check_same_experiment(&phys);
    let lin = Cascade::new(linear_rig()).unwrap();
    let mut g = c.benchmark_group("tick");
    g.bench_function("forcectl/physical", |b| {
        let mut s = phys.initial_state();
        b.iter(|| phys.tick(&mut s, black_box(5.0)))
    });
    g.bench_function("plain/physical", |b| {
        let mut p = Plain::new();
        b.iter(|| p.tick(black_box(5.0)))
    });
    g.bench_function("forcectl/linear", |b| {
        let mut s = lin.initial_state();
        b.iter(|| lin.tick(&mut s, black_box(5.0)))
    });
    // A block of ticks into a sink that keeps what a sweep keeps.
    g.throughput(Throughput::Elements(BLOCK as u64));
    let reference = vec![5.0; BLOCK];
    let mut kept = vec![(0.0, 0.0, 0.0, 0.0); BLOCK];
    g.bench_function(BenchmarkId::new("forcectl/physical_block", BLOCK), |b| {
        let mut s = phys.initial_state();
        b.iter(|| {
            let mut k = 0;
            phys.run(&mut s, black_box(&reference), |r: &TickRecord| {
                kept[k] = (r.force_n, r.force_measured_n, r.voltage_applied_v, r.power_w);
                k += 1;
            });
            black_box(&kept);
        })
    });
    g.bench_function(BenchmarkId::new("plain/physical_block", BLOCK), |b| {
        let mut p = Plain::new();
        b.iter(|| {
            for (o, &r) in kept.iter_mut().zip(black_box(&reference)) {
                *o = p.tick(r);
            }
            black_box(&kept);
        })
    });
    g.finish();
}

fn bench_run(c: &mut Criterion) {
    // One sweep point: build the cascade, run 3 s of the 5 N step, reduce to
    // step and actuator metrics (what forcectl.sim.sweep does per point).
    let n = (3.0 / DT) as usize;
    let reference = vec![5.0; n];
    let spec = StepSpec { t0_s: 0.0, y0: 0.0, r0: 0.0, r1: 5.0, band: 0.02, final_window_s: 0.3 };
    let mut g = c.benchmark_group("run_3s");
    g.sample_size(30);
    g.throughput(Throughput::Elements(n as u64));
    for (name, cfg) in [("linear", linear_rig()), ("physical", paper_rig())] {
        g.bench_function(name, |b| {
            let mut buf = Buffers::with_capacity(n);
            b.iter(|| run_one(black_box(&cfg), &reference, &spec, Signal::Measured, &mut buf))
        });
    }
    g.finish();
}


fn bench_linear_sweep(c: &mut Criterion) {
    // The sweep's fast path for a direct block (forcectl::linear, issue 14):
    // 3 s runs of the linear rig reduced to their metrics, one lane (next to
    // run_3s/linear, the per-tick path) and four points in lockstep; and a
    // whole 1000-point sweep (40 PI zeros x 25 loop gains) on one thread.
    use forcectl::linear::{run_lanes, LaneBuffers, LANES};
    use forcectl::sweep::sweep;
    use std::sync::atomic::{AtomicBool, AtomicUsize};
    let n = (3.0 / DT) as usize;
    let reference = vec![5.0; n];
    let spec = StepSpec { t0_s: 0.0, y0: 0.0, r0: 0.0, r1: 5.0, band: 0.02, final_window_s: 0.3 };
    let grid: Vec<CascadeConfig> = (0..40)
        .flat_map(|i| (0..25).map(move |j| (0.5 + 19.5 * i as f64 / 39.0, 0.5 + 5.5 * j as f64 / 24.0)))
        .map(|(zero, gain)| CascadeConfig { force_pi: PidConfig::pi_from_zero(gain / K_SPRING, zero, 10.0 * DT), ..linear_rig() })
        .collect();
    let mut g = c.benchmark_group("linear_sweep");
    g.sample_size(20);
    g.throughput(Throughput::Elements(n as u64));
    let cfg = linear_rig();
    g.bench_function("run_3s/1_lane", |b| {
        let mut buf = LaneBuffers::with_capacity(n);
        let mut out = Vec::new();
        b.iter(|| {
            out.clear();
            run_lanes(&[black_box(&cfg)], &reference, &spec, Signal::Measured, &mut buf, &mut out);
        })
    });
    g.throughput(Throughput::Elements((LANES * n) as u64));
    g.bench_function(BenchmarkId::new("run_3s/lanes", LANES), |b| {
        let mut buf = LaneBuffers::with_capacity(n);
        let mut out = Vec::new();
        let four: Vec<&CascadeConfig> = grid[..LANES].iter().collect();
        b.iter(|| {
            out.clear();
            run_lanes(black_box(&four), &reference, &spec, Signal::Measured, &mut buf, &mut out);
        })
    });
    g.sample_size(10);
    g.throughput(Throughput::Elements((grid.len() * n) as u64));
    g.bench_function("sweep_1000/1_thread", |b| {
        b.iter(|| {
            let (p, c) = (AtomicUsize::new(0), AtomicBool::new(false));
            sweep(black_box(&grid), &reference, &spec, Signal::Measured, 1, &p, &c)
        })
    });
    g.finish();
}

criterion_group!(benches, bench_tick, bench_run);
criterion_group!(linear_benches, bench_linear_sweep);
criterion_main!(benches, linear_benches);
