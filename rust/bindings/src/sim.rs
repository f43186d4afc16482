//! The cascade, step metrics and sweeps for `forcectl.sim`.
//!
//! Configurations arrive as the typed dicts `forcectl.sim.build` makes from a
//! rig file and are extracted by `config.rs`; records and columns come from
//! `records.rs`; the loops are the core's `Process`. Long runs and sweeps work
//! on owned copies with the GIL released.

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use forcectl::cascade::{Cascade, CascadeConfig, CascadeState, Drive};
use forcectl::metrics::{self, StepSpec};
use forcectl::Process;
use forcectl::sweep::{self, Signal, SweepPoint};
use numpy::{AllowTypeChange, IntoPyArray, PyArrayLike1};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use crate::arrays::{as_slice, check_len};
use crate::config::{self, CascadeDict, MotorDict, PidDict};
use crate::errors::{core_error, new_config_error};
use crate::records::{AxisColumns, AxisRecordPy, TickColumns, TickRecordPy};

/// Build a core configuration from the dict `forcectl.sim` makes.
pub(crate) fn cascade_config(py: Python<'_>, d: &Bound<'_, PyAny>) -> PyResult<CascadeConfig> {
    config::extract::<CascadeDict>(py, "cascade", d)?.into_core(py)
}

/// `b` holds the very objects `a` holds under every key but `"force_pi"`
/// (and the same keys).
fn same_but_force_pi(a: &Bound<'_, PyDict>, b: &Bound<'_, PyDict>) -> PyResult<bool> {
    if a.len() != b.len() {
        return Ok(false);
    }
    for (k, v) in b.iter() {
        if k.eq("force_pi")? {
            continue;
        }
        match a.get_item(&k)? {
            Some(w) if w.is(&v) => {}
            _ => return Ok(false),
        }
    }
    Ok(true)
}

/// The force PI of a configuration dict, as [`cascade_config`] reads it.
fn force_pi_of(py: Python<'_>, d: &Bound<'_, PyDict>) -> PyResult<forcectl::pid::PidConfig> {
    let pi = d.get_item("force_pi")?.ok_or_else(|| pyo3::exceptions::PyKeyError::new_err("force_pi"))?;
    config::extract::<PidDict>(py, "cascade", &pi)?.into_core(py, "force_loop")
}

/// The force-control cascade of a rig, one servo tick per step.
///
/// Built from the configuration dict that :func:`forcectl.sim.cascade_config`
/// makes from a rig file. State carries across calls, so running a
/// reference in chunks equals one call on the whole of it.
///
/// Parameters
/// ----------
/// config : dict
///     The cascade configuration (see ``forcectl.sim.cascade_config``).
///
/// Raises
/// ------
/// forcectl.errors.ConfigError
///     When the configuration is invalid; the message names the field.
#[pyclass(module = "forcectl._native", name = "Cascade")]
pub struct PyCascade {
    cascade: Arc<Cascade>,
    state: CascadeState,
}

#[pymethods]
impl PyCascade {
    #[new]
    fn new(py: Python<'_>, config: &Bound<'_, PyAny>) -> PyResult<Self> {
        let cfg = cascade_config(py, config)?;
        let cascade = Cascade::new(cfg).map_err(|e| core_error(py, "cascade", e, &[]))?;
        let state = cascade.initial_state();
        Ok(Self { cascade: Arc::new(cascade), state })
    }

    /// Run one servo tick.
    ///
    /// Give exactly one drive: ``reference`` closes the force loop,
    /// ``position`` opens it and commands the position loop, ``voltage``
    /// opens both loops and drives the motor through the limiter.
    ///
    /// Parameters
    /// ----------
    /// reference : float, optional
    ///     Force reference, N.
    /// position : float, optional
    ///     Position command, mm.
    /// voltage : float, optional
    ///     Open-loop voltage, V.
    ///
    /// Returns
    /// -------
    /// TickRecord
    ///     The tick's record: the keys of :meth:`step_batch`, scalars
    ///     (``rec["force_n"]`` or ``rec.force_n``).
    #[pyo3(signature = (reference=None, *, position=None, voltage=None))]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        reference: Option<f64>,
        position: Option<f64>,
        voltage: Option<f64>,
    ) -> PyResult<TickRecordPy> {
        let drive = match (reference, position, voltage) {
            (Some(r), None, None) => Drive::Force(r),
            (None, Some(z), None) => Drive::Position(z),
            (None, None, Some(u)) => Drive::Voltage(u),
            _ => return Err(one_drive(py, "Cascade.step")),
        };
        Ok(TickRecordPy(self.cascade.tick_drive(&mut self.state, drive)))
    }

    /// Run one servo tick per drive sample, with the GIL released.
    ///
    /// Give exactly one drive array (see :meth:`step`).
    ///
    /// Parameters
    /// ----------
    /// reference : array_like of float, shape (n,), optional
    ///     Force reference per servo tick, N.
    /// position : array_like of float, shape (n,), optional
    ///     Position command per servo tick, mm.
    /// voltage : array_like of float, shape (n,), optional
    ///     Open-loop voltage per servo tick, V.
    ///
    /// Returns
    /// -------
    /// dict of numpy.ndarray, each shape (n,)
    ///     ``time_s``, ``reference_n``, ``force_n`` (true), ``force_filtered_n``
    ///     (A/D input), ``force_measured_n`` (A/D output), ``adc_code``,
    ///     ``position_mm``, ``velocity_mm_s``, ``position_measured_mm``,
    ///     ``encoder_counts``, ``position_command_mm``, ``voltage_command_v``,
    ///     ``voltage_applied_v``, ``current_a``, ``power_w``, ``limit_flags``,
    ///     ``fault_flags``, ``contact``, ``force_update``.
    #[pyo3(signature = (reference=None, *, position=None, voltage=None))]
    fn step_batch<'py>(
        &mut self,
        py: Python<'py>,
        reference: Option<PyArrayLike1<'py, f64, AllowTypeChange>>,
        position: Option<PyArrayLike1<'py, f64, AllowTypeChange>>,
        voltage: Option<PyArrayLike1<'py, f64, AllowTypeChange>>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let drive: Vec<Drive> = match (&reference, &position, &voltage) {
            (Some(r), None, None) => as_slice(r).iter().map(|&v| Drive::Force(v)).collect(),
            (None, Some(z), None) => as_slice(z).iter().map(|&v| Drive::Position(v)).collect(),
            (None, None, Some(u)) => as_slice(u).iter().map(|&v| Drive::Voltage(v)).collect(),
            _ => return Err(one_drive(py, "Cascade.step_batch")),
        };
        let cascade = Arc::clone(&self.cascade);
        let mut state = self.state;
        let cols = py.detach(move || {
            let mut cols = TickColumns::with_capacity(drive.len());
            cascade.block_with(&mut state, drive, |rec| cols.push(&rec));
            (cols, state)
        });
        self.state = cols.1;
        cols.0.into_dict(py)
    }

    /// Back to the initial state (at rest, noise re-seeded).
    fn reset(&mut self) {
        self.state = self.cascade.initial_state();
    }

    /// Servo ticks run since the last reset.
    #[getter]
    fn ticks(&self) -> u64 {
        self.state.ticks()
    }

    /// Number of plant states (mechanical plus anti-aliasing filter).
    #[getter]
    fn plant_order(&self) -> usize {
        self.cascade.plant().order()
    }
}

fn one_drive(py: Python<'_>, owner: &str) -> PyErr {
    new_config_error(
        py,
        &format!("{owner}: give exactly one of reference (N), position (mm) or voltage (V)"),
        Some("reference"),
        None::<f64>,
    )
}

fn step_spec(t0_s: f64, y0: f64, r0: f64, r1: f64, band: f64, final_window_s: f64) -> StepSpec {
    StepSpec { t0_s, y0, r0, r1, band, final_window_s }
}

/// `names[k]: values[k]` as a dict.
fn named_dict<'py, const N: usize>(py: Python<'py>, names: [&str; N], values: [f64; N]) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (name, v) in names.into_iter().zip(values) {
        d.set_item(name, v)?;
    }
    Ok(d)
}

/// Step-response metrics of a record (definitions in ``forcectl.sim.metrics``).
///
/// Parameters
/// ----------
/// t : array_like of float, shape (n,)
///     Time stamps, s, strictly increasing.
/// y : array_like of float, shape (n,)
///     Response.
/// t0_s : float
///     Time the reference starts to change, s.
/// y0 : float
///     Response before the step.
/// r0, r1 : float
///     Reference before and after the step.
/// band : float, default 0.02
///     Settling band as a fraction of ``|r1 − r0|``.
/// final_window_s : float, default 0.2
///     End of the record whose median is the final value, s.
///
/// Returns
/// -------
/// dict
///     ``rise_time_s`` (0–90 %), ``rise_time_10_90_s``, ``settling_time_s``,
///     ``overshoot_pct``, ``undershoot_pct``, ``peak_value``,
///     ``peak_time_s``, ``final_value``, ``steady_state_error``,
///     ``steady_state_error_pct``, ``final_drift``.
///
/// Raises
/// ------
/// forcectl.errors.ConfigError
///     When the record cannot be judged (lengths, NaN, time not increasing,
///     no step).
#[pyfunction]
#[pyo3(signature = (t, y, *, t0_s, y0, r0, r1, band=0.02, final_window_s=0.2))]
#[allow(clippy::too_many_arguments)]
pub fn step_metrics<'py>(
    py: Python<'py>,
    t: PyArrayLike1<'py, f64, AllowTypeChange>,
    y: PyArrayLike1<'py, f64, AllowTypeChange>,
    t0_s: f64,
    y0: f64,
    r0: f64,
    r1: f64,
    band: f64,
    final_window_s: f64,
) -> PyResult<Bound<'py, PyDict>> {
    let (t, y) = (as_slice(&t), as_slice(&y));
    let mut scratch = vec![0.0; t.len()];
    let m = metrics::step_metrics(&t, &y, &step_spec(t0_s, y0, r0, r1, band, final_window_s), &mut scratch)
        .map_err(|e| core_error(py, "step_metrics", e, &[]))?;
    named_dict(py, metrics::StepMetrics::NAMES, m.values())
}

/// Peak voltage, power and current, and the time the limiter held.
///
/// Parameters
/// ----------
/// t : array_like of float, shape (n,)
///     Time stamps, s.
/// voltage_v, current_a, power_w : array_like of float, shape (n,)
///     Applied voltage (V), winding current (A), winding power (W).
/// limit_flags : array_like of uint8, shape (n,)
///     :class:`forcectl.LimitFlag` bits per sample.
///
/// Returns
/// -------
/// dict
///     ``peak_voltage_v``, ``peak_power_w``, ``peak_current_a``,
///     ``saturation_time_s``.
#[pyfunction]
pub fn actuator_metrics<'py>(
    py: Python<'py>,
    t: PyArrayLike1<'py, f64, AllowTypeChange>,
    voltage_v: PyArrayLike1<'py, f64, AllowTypeChange>,
    current_a: PyArrayLike1<'py, f64, AllowTypeChange>,
    power_w: PyArrayLike1<'py, f64, AllowTypeChange>,
    limit_flags: PyArrayLike1<'py, u8, AllowTypeChange>,
) -> PyResult<Bound<'py, PyDict>> {
    let t = as_slice(&t);
    let (u, i, p, fl) = (as_slice(&voltage_v), as_slice(&current_a), as_slice(&power_w), as_slice(&limit_flags));
    for (name, len) in [("voltage_v", u.len()), ("current_a", i.len()), ("power_w", p.len()), ("limit_flags", fl.len())] {
        check_len(py, "actuator_metrics", name, len, t.len())?;
    }
    let m = metrics::actuator_metrics(&t, &u, &i, &p, &fl);
    named_dict(py, metrics::ActuatorMetrics::NAMES, m.values())
}

struct SweepShared {
    progress: AtomicUsize,
    cancel: AtomicBool,
}

/// Many cascade runs in parallel threads, released from the GIL.
///
/// Parameters
/// ----------
/// configs : list of dict
///     One cascade configuration per run.
/// reference : array_like of float, shape (n,)
///     Force reference per servo tick, N, shared by all runs.
/// t0_s, y0, r0, r1 : float
///     The step, as for :func:`step_metrics`.
/// band : float, default 0.02
///     Settling band, fraction of the step.
/// final_window_s : float, default 0.2
///     Final-value window, s.
/// signal : {"measured", "true"}
///     Take the metrics on the A/D force or the true contact force.
/// threads : int, optional
///     Worker threads; all cores by default.
///
/// Notes
/// -----
/// The job starts at once. Poll :attr:`done` and :attr:`progress`, then
/// call :meth:`result`.
#[pyclass(module = "forcectl._native", name = "SweepJob")]
pub struct PySweepJob {
    shared: Arc<SweepShared>,
    total: usize,
    handle: Mutex<Option<JoinHandle<Vec<SweepPoint>>>>,
    result: Mutex<Option<Vec<SweepPoint>>>,
}

#[pymethods]
impl PySweepJob {
    #[new]
    #[pyo3(signature = (configs, reference, *, t0_s, y0, r0, r1, band=0.02, final_window_s=0.2, signal="measured", threads=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        configs: &Bound<'_, PyList>,
        reference: PyArrayLike1<'_, f64, AllowTypeChange>,
        t0_s: f64,
        y0: f64,
        r0: f64,
        r1: f64,
        band: f64,
        final_window_s: f64,
        signal: &str,
        threads: Option<usize>,
    ) -> PyResult<Self> {
        let signal = crate::errors::parse_named::<Signal>(py, "SweepJob", "signal", signal)?;
        let mut cfgs: Vec<CascadeConfig> = Vec::with_capacity(configs.len());
        let mut prev: Option<Bound<'_, PyDict>> = None;
        for (i, c) in configs.iter().enumerate() {
            let Ok(d) = c.cast::<PyDict>() else {
                return Err(new_config_error(py, &format!("SweepJob: configs[{i}] is not a dict"), Some("configs"), Some(i as f64)));
            };
            // a sweep over the force PI hands over the base configuration's
            // own sub-dicts at every point: only the PI is read again
            let pi_only = match (&prev, cfgs.last()) {
                (Some(p), Some(last)) => same_but_force_pi(p, d)?.then(|| force_pi_of(py, d)).and_then(Result::ok).map(|pi| CascadeConfig { force_pi: pi, ..*last }),
                _ => None,
            };
            cfgs.push(match pi_only {
                Some(cfg) => cfg,
                None => cascade_config(py, &c)?,
            });
            prev = Some(d.clone());
        }
        let reference: Vec<f64> = as_slice(&reference).into_owned();
        let spec = step_spec(t0_s, y0, r0, r1, band, final_window_s);
        let threads = threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
        let shared = Arc::new(SweepShared { progress: AtomicUsize::new(0), cancel: AtomicBool::new(false) });
        let sh = Arc::clone(&shared);
        let total = cfgs.len();
        let handle = std::thread::spawn(move || sweep::sweep(&cfgs, &reference, &spec, signal, threads, &sh.progress, &sh.cancel));
        Ok(Self { shared, total, handle: Mutex::new(Some(handle)), result: Mutex::new(None) })
    }

    /// Runs finished so far.
    #[getter]
    fn progress(&self) -> usize {
        self.shared.progress.load(Ordering::Relaxed)
    }

    /// Number of runs.
    #[getter]
    fn total(&self) -> usize {
        self.total
    }

    /// True when every run has finished.
    #[getter]
    fn done(&self) -> bool {
        self.progress() >= self.total
    }

    /// Stop the runs that have not started; they report an error.
    fn cancel(&self) {
        self.shared.cancel.store(true, Ordering::Relaxed);
    }

    /// Wait for the job and return the metrics of every run.
    ///
    /// Returns
    /// -------
    /// dict of numpy.ndarray, each shape (len(configs),)
    ///     The step metrics (NaN where a run failed), ``peak_voltage_v``,
    ///     ``peak_power_w``, ``peak_current_a``, ``saturation_time_s``,
    ///     ``fault_flags``, and ``error`` (a list: None or the message).
    fn result<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let handle = self.handle.lock().expect("sweep handle").take();
        if let Some(h) = handle {
            let points = py.detach(move || h.join());
            let points = points.map_err(|_| pyo3::exceptions::PyRuntimeError::new_err("a sweep worker thread panicked"))?;
            *self.result.lock().expect("sweep result") = Some(points);
        }
        let guard = self.result.lock().expect("sweep result");
        let points = guard.as_ref().expect("sweep result present");
        let n = points.len();
        let mut cols: [Vec<f64>; 11] = std::array::from_fn(|_| Vec::with_capacity(n));
        let mut act: [Vec<f64>; 4] = std::array::from_fn(|_| Vec::with_capacity(n));
        let mut faults = Vec::with_capacity(n);
        let errors = PyList::empty(py);
        for p in points {
            let m = p.step.unwrap_or(metrics::StepMetrics::NAN);
            for (c, v) in cols.iter_mut().zip(m.values()) {
                c.push(v);
            }
            for (c, v) in act.iter_mut().zip(p.actuator.values()) {
                c.push(v);
            }
            faults.push(p.faults);
            match &p.step {
                Ok(_) => errors.append(py.None())?,
                Err(e) => errors.append(e.to_string())?,
            }
        }
        let d = PyDict::new(py);
        for (name, c) in metrics::StepMetrics::NAMES.into_iter().zip(cols) {
            d.set_item(name, c.into_pyarray(py))?;
        }
        for (name, c) in metrics::ActuatorMetrics::NAMES.into_iter().zip(act) {
            d.set_item(name, c.into_pyarray(py))?;
        }
        d.set_item("fault_flags", faults.into_pyarray(py))?;
        d.set_item("error", errors)?;
        Ok(d)
    }
}

/// The motor of a rig in linear coordinates (the derivation in
/// ``forcectl`` Rust ``plant`` docs: ``Kt = Ke`` for an identified model).
///
/// Parameters
/// ----------
/// actuator : dict
///     ``{"kind": "motor", "model": "identified" | "physical", ...}`` as in a
///     cascade configuration.
///
/// Returns
/// -------
/// dict
///     ``k_mm_per_s2_per_v``, ``a_rad_s``, ``back_emf_v_per_mm_s``,
///     ``load_mm_per_s2_per_n`` (mm/s² per N of contact force),
///     ``reflected_mass_kg`` and ``resistance_ohm``.
#[pyfunction]
pub fn motor_model<'py>(py: Python<'py>, actuator: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyDict>> {
    let m = config::extract::<MotorDict>(py, "motor", actuator)?.into_core(py)?;
    let d = PyDict::new(py);
    d.set_item("k_mm_per_s2_per_v", m.k_mm_per_s2_per_v)?;
    d.set_item("a_rad_s", m.a_rad_s)?;
    d.set_item("back_emf_v_per_mm_s", m.back_emf_v_per_mm_s)?;
    d.set_item("load_mm_per_s2_per_n", m.load_mm_per_s2_per_n)?;
    d.set_item("reflected_mass_kg", m.reflected_mass_kg())?;
    d.set_item("resistance_ohm", m.resistance_ohm)?;
    Ok(d)
}

/// One PMAC motor on the rig, as the virtual PMAC runs it every servo tick.
///
/// Wraps the rig's cascade (position PID built from the PMAC's I-variables,
/// no command smoother) with the motor's mode, commanded trajectory and
/// following-error checks; see the Rust ``pmac_axis`` docs for the modes.
/// Positions are in mm; the virtual PMAC converts counts at its edge.
///
/// Parameters
/// ----------
/// config : dict
///     Cascade configuration with a ``"position"`` inner loop.
/// fatal_following_error_mm : float >= 0
///     Ix11 limit (0 = off): beyond it the motor is killed.
/// warning_following_error_mm : float >= 0
///     Ix12 limit (0 = off).
/// in_position_band_mm : float >= 0
///     Ix28 band.
#[pyclass(module = "forcectl._native", name = "PmacAxis")]
pub struct PyPmacAxis {
    axis: Arc<forcectl::pmac_axis::PmacAxis>,
    state: forcectl::pmac_axis::AxisState,
    last: forcectl::pmac_axis::AxisRecord,
}

fn axis_err(py: Python<'_>, e: forcectl::ConfigError) -> PyErr {
    core_error(py, "PmacAxis", e, &[])
}

#[pymethods]
impl PyPmacAxis {
    #[new]
    #[pyo3(signature = (config, *, fatal_following_error_mm, warning_following_error_mm, in_position_band_mm))]
    fn new(
        py: Python<'_>,
        config: &Bound<'_, PyAny>,
        fatal_following_error_mm: f64,
        warning_following_error_mm: f64,
        in_position_band_mm: f64,
    ) -> PyResult<Self> {
        let cfg = cascade_config(py, config)?;
        let cascade = Cascade::new(cfg).map_err(|e| core_error(py, "cascade", e, &[]))?;
        let limits = forcectl::pmac_axis::AxisLimits { fatal_following_error_mm, warning_following_error_mm, in_position_band_mm };
        let axis = forcectl::pmac_axis::PmacAxis::new(cascade, limits).map_err(|e| axis_err(py, e))?;
        let state = axis.initial_state();
        Ok(Self { axis: Arc::new(axis), state, last: Default::default() })
    }

    /// Run ``n`` servo ticks with the GIL released.
    ///
    /// Parameters
    /// ----------
    /// n : int >= 0
    ///     Ticks to run.
    /// record : bool, default True
    ///     Return every tick's record (for data gathering); with False only
    ///     the last tick is kept (see :attr:`last`).
    ///
    /// Returns
    /// -------
    /// dict of numpy.ndarray or None
    ///     The cascade's columns (see ``Cascade.step_batch``) plus ``mode``,
    ///     ``command_velocity_mm_s``, ``following_error_mm``,
    ///     ``fatal_following_error``, ``warning_following_error``,
    ///     ``in_position``, ``desired_velocity_zero``; None without ``record``.
    #[pyo3(signature = (n, record=true))]
    fn advance<'py>(&mut self, py: Python<'py>, n: usize, record: bool) -> PyResult<Option<Bound<'py, PyDict>>> {
        let axis = Arc::clone(&self.axis);
        let mut state = self.state;
        let (cols, last, state) = py.detach(move || {
            let mut cols = record.then(|| AxisColumns::with_capacity(n));
            let mut last = None;
            axis.block_with(&mut state, std::iter::repeat_n((), n), |r| {
                if let Some(c) = cols.as_mut() {
                    c.push(&r);
                }
                last = Some(r);
            });
            (cols, last, state)
        });
        self.state = state;
        if let Some(l) = last {
            self.last = l;
        }
        cols.map(|c| c.into_dict(py)).transpose()
    }

    /// Kill: amplifier off, loop open.
    fn kill(&mut self) {
        self.axis.set_mode(&mut self.state, forcectl::pmac_axis::AxisMode::Killed);
    }

    /// Open loop at a fixed voltage.
    ///
    /// Parameters
    /// ----------
    /// voltage_v : float
    ///     Voltage before the amplifier limits, V.
    fn open_loop(&mut self, voltage_v: f64) {
        self.axis.set_mode(&mut self.state, forcectl::pmac_axis::AxisMode::OpenLoop(voltage_v));
    }

    /// Close the loop and hold the commanded position (from killed or open
    /// loop: the actual position).
    fn hold(&mut self) {
        self.axis.set_mode(&mut self.state, forcectl::pmac_axis::AxisMode::Hold);
    }

    /// Jog toward a target with a trapezoidal profile.
    ///
    /// Parameters
    /// ----------
    /// target_mm : float
    ///     Target position, mm (``inf`` or ``-inf`` for a continuous jog).
    /// speed_mm_s : float > 0
    ///     Jog speed, mm/s.
    /// accel_mm_s2 : float > 0
    ///     Acceleration, mm/s².
    fn jog(&mut self, py: Python<'_>, target_mm: f64, speed_mm_s: f64, accel_mm_s2: f64) -> PyResult<()> {
        let limits = forcectl::trajectory::MoveLimits::new(speed_mm_s, accel_mm_s2).map_err(|e| axis_err(py, e))?;
        self.axis.set_mode(&mut self.state, forcectl::pmac_axis::AxisMode::Jog { target: target_mm, limits });
        Ok(())
    }

    /// Decelerate to a stop, then hold.
    ///
    /// Parameters
    /// ----------
    /// decel_mm_s2 : float > 0
    ///     Deceleration, mm/s².
    fn stop(&mut self, py: Python<'_>, decel_mm_s2: f64) -> PyResult<()> {
        forcectl::trajectory::MoveLimits::new(1.0, decel_mm_s2).map_err(|e| axis_err(py, e))?;
        self.axis.set_mode(&mut self.state, forcectl::pmac_axis::AxisMode::Stopping { decel: decel_mm_s2 });
        Ok(())
    }

    /// Follow a host target through a first-order smoothing.
    ///
    /// Parameters
    /// ----------
    /// target_mm : float
    ///     Target position, mm.
    /// alpha : float in (0, 1]
    ///     Smoothing per servo tick, ``1 − exp(−T/τ)``.
    fn follow(&mut self, py: Python<'_>, target_mm: f64, alpha: f64) -> PyResult<()> {
        let mode = forcectl::pmac_axis::AxisMode::follow(target_mm, alpha)
            .map_err(|e| core_error(py, "PmacAxis.follow", e, &[("follow.target", "target_mm"), ("follow.alpha", "alpha")]))?;
        self.axis.set_mode(&mut self.state, mode);
        Ok(())
    }

    /// Write the commanded position (a step) and hold there.
    ///
    /// Parameters
    /// ----------
    /// position_mm : float
    ///     Commanded position, mm.
    fn set_command(&mut self, position_mm: f64) {
        self.axis.set_command(&mut self.state, position_mm);
    }

    /// Replace the position PID (new PMAC gains) without a bump.
    ///
    /// Parameters
    /// ----------
    /// pid : dict
    ///     PID options as in a cascade configuration's ``inner.pid``.
    fn set_pid(&mut self, py: Python<'_>, pid: &Bound<'_, PyAny>) -> PyResult<()> {
        let cfg = config::extract::<PidDict>(py, "PmacAxis.set_pid", pid)?.into_core(py, "PmacAxis.set_pid")?;
        let cascade = self
            .axis
            .cascade()
            .with_position_pid(cfg, &mut self.state.cascade)
            .map_err(|e| axis_err(py, e))?;
        self.axis = Arc::new(self.axis.with_cascade(cascade));
        Ok(())
    }

    /// Replace the following-error and in-position limits, mm (0 = off).
    ///
    /// Parameters
    /// ----------
    /// fatal_following_error_mm, warning_following_error_mm, in_position_band_mm : float >= 0
    ///     Ix11, Ix12 and Ix28 in mm.
    #[pyo3(signature = (*, fatal_following_error_mm, warning_following_error_mm, in_position_band_mm))]
    fn set_limits(
        &mut self,
        py: Python<'_>,
        fatal_following_error_mm: f64,
        warning_following_error_mm: f64,
        in_position_band_mm: f64,
    ) -> PyResult<()> {
        let limits = forcectl::pmac_axis::AxisLimits { fatal_following_error_mm, warning_following_error_mm, in_position_band_mm };
        self.axis = Arc::new(self.axis.with_limits(limits).map_err(|e| axis_err(py, e))?);
        Ok(())
    }

    /// Inject faults for reliability tests (the defaults clear them).
    ///
    /// Parameters
    /// ----------
    /// encoder_offset_mm : float, default 0
    ///     Added to the encoder position (a glitch burst is a step), mm.
    /// adc_stuck_code : int, optional
    ///     The force A/D keeps reporting this code.
    /// extra_noise_rms_n : float, default 0
    ///     Extra force-sensor noise, N rms.
    #[pyo3(signature = (*, encoder_offset_mm=0.0, adc_stuck_code=None, extra_noise_rms_n=0.0))]
    fn inject(&mut self, encoder_offset_mm: f64, adc_stuck_code: Option<i64>, extra_noise_rms_n: f64) {
        self.state.cascade.inject(forcectl::cascade::InjectedFaults { encoder_offset_mm, adc_stuck_code, extra_noise_rms_n });
    }

    /// The last tick's record, as scalars (the keys of :meth:`advance`).
    #[getter]
    fn last(&self) -> AxisRecordPy {
        AxisRecordPy(self.last)
    }

    /// Mode: ``"killed"``, ``"open_loop"``, ``"hold"``, ``"jog"``, ``"stopping"``
    /// or ``"follow"``.
    #[getter]
    fn mode(&self) -> &'static str {
        self.axis.mode(&self.state).name()
    }

    /// Commanded position (mm), velocity (mm/s) and acceleration (mm/s²).
    #[getter]
    fn command(&self) -> (f64, f64, f64) {
        let c = self.axis.command(&self.state);
        (c.p, c.v, c.a)
    }

    /// Servo ticks run since start.
    #[getter]
    fn ticks(&self) -> u64 {
        self.state.cascade.ticks()
    }
}
