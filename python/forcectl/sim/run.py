"""Closed-loop simulation of a rig and parameter sweeps."""

from __future__ import annotations

import itertools
import json
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, TextIO

import numpy as np
from numpy.typing import NDArray

from .. import _native
from .._progress import Progress
from ..config import MAX_SIMULATED_SAMPLES, MEMORY_CAP_BYTES, SIM_BYTES_PER_SERVO_SAMPLE, Rig
from ..errors import ConfigError
from .build import Fidelity, cascade_config
from .metrics import (
    ACTUATOR_METRIC_KEYS,
    JudgedOn,
    SpecRow,
    actuator_metrics,
    json_metrics,
    judge,
    nan_if_missing,
    not_judged_reasons,
    step_metrics,
)
from .reference import StepWindow, reference_samples, step_window

if TYPE_CHECKING:
    import os

    import pandas
    from matplotlib.figure import Figure

#: Which force a metric is judged on: the sensor's reading or the contact force
#: (:data:`forcectl.sim.metrics.JudgedOn`, the one owner).
Signal = JudgedOn

__all__ = ["PointsResult", "SimResult", "SweepResult", "simulate", "sweep", "sweep_points"]

#: End of the record whose median is the final value: 10 % of the run, at
#: least 0.1 s and at most 0.5 s.
def _final_window(duration_s: float) -> float:
    return min(0.5, max(0.1, 0.1 * duration_s))


def _check_samples(what: str, duration: float, dt: float) -> None:
    """Refuse a run longer than :data:`forcectl.config.MAX_SIMULATED_SAMPLES` servo ticks (the memory cap)."""
    n = duration / dt
    if n > MAX_SIMULATED_SAMPLES:
        raise ConfigError(
            f"{what}: duration_s = {duration!r}: is {n:.4g} servo ticks of {dt * 1e6:.6g} us; a simulation may have "
            f"{MAX_SIMULATED_SAMPLES} ({MAX_SIMULATED_SAMPLES * dt:.6g} s: the {MEMORY_CAP_BYTES >> 30} GiB memory cap "
            f"at {SIM_BYTES_PER_SERVO_SAMPLE} B a tick)",
            field="duration_s",
            value=duration,
        )


@dataclass
class SimResult:
    """A simulated run: every signal per servo tick, and what it means.

    Attributes
    ----------
    rig : forcectl.config.Rig
        The rig simulated.
    fidelity : {"physical", "linear"}
        The model used.
    time_s : numpy.ndarray
        Time of each servo tick, s.
    reference_n : numpy.ndarray
        Force reference, N.
    force_n : numpy.ndarray
        True contact force, N.
    force_filtered_n : numpy.ndarray
        Force at the A/D input (after the anti-aliasing filter), N.
    force_measured_n : numpy.ndarray
        Force the A/D reports (noise, quantization), N.
    position_mm, velocity_mm_s : numpy.ndarray
        True tool position (mm, toward the workpiece) and velocity (mm/s).
    position_measured_mm : numpy.ndarray
        Encoder position, mm.
    position_command_mm : numpy.ndarray
        Position command of the force PI, mm.
    voltage_command_v, voltage_applied_v : numpy.ndarray
        Position-PID output and the voltage on the motor, V (NaN without a
        motor model).
    current_a, power_w : numpy.ndarray
        Winding current (A) and power ``i²R`` (W).
    limit_flags, fault_flags : numpy.ndarray of uint8
        :class:`forcectl.LimitFlag` bits and cascade fault bits per tick.
    contact : numpy.ndarray of bool
        In contact with the workpiece.
    gap_mm, gap_measured_mm, gap_code : numpy.ndarray
        With ``displacement_sensor.enabled`` (physical fidelity): the true
        gap ``surface - z`` (mm, negative when pressed in), the gap its A/D
        reports (filter, offset, noise, quantization; mm) and the A/D code.
    columns : dict of str to numpy.ndarray
        Every column by name (the attributes above and a few more).
    window : forcectl.sim.reference.StepWindow
        Where the reference steps (for the metrics).
    drive : {"reference", "position_command_mm", "voltage_v"}
        What drove the run: the closed force loop, or an open-loop command.
    """

    rig: Rig
    fidelity: Fidelity
    columns: dict[str, NDArray[Any]]
    window: StepWindow
    drive: str = "reference"
    _metrics: dict[str, dict[str, float]] = field(default_factory=dict, repr=False)

    def __getattr__(self, name: str) -> NDArray[Any]:
        cols: dict[str, NDArray[Any]] = self.__dict__.get("columns", {})
        if name in cols:
            return cols[name]
        raise AttributeError(f"SimResult has no signal {name!r}; it has {', '.join(sorted(cols))}")

    @property
    def first_touch_s(self) -> float | None:
        """Get the time of the first contact, s (None if never touched)."""
        contact = self.columns["contact"]
        if not contact.any():
            return None
        return float(self.columns["time_s"][int(np.argmax(contact))])

    @property
    def contact_time_s(self) -> float | None:
        """Get the time of the first contact the gap sensor saw, s.

        ``None`` without a displacement sensor or when it never saw one
        (:func:`forcectl.sim.gap.contact_time_s`).
        """
        if "gap_measured_mm" not in self.columns:
            return None
        from .gap import contact_margin_mm, contact_time_s

        return contact_time_s(self.columns["time_s"], self.columns["gap_measured_mm"], contact_margin_mm(self.rig))

    @property
    def judged_from_s(self) -> float:
        """Get the time the step metrics count from, s.

        The reference's step, or the first touch when the tool reaches the
        surface later (a run from above the surface is judged from contact).
        """
        touch = self.first_touch_s
        return max(self.window.t0_s, touch) if touch is not None else self.window.t0_s

    @property
    def duration_s(self) -> float:
        """Get the simulated time, s."""
        t = self.columns["time_s"]
        return float(t[-1] - t[0] + (t[1] - t[0] if len(t) > 1 else 0.0))

    def metrics(self, signal: Signal = "measured") -> dict[str, float]:
        """Step and actuator metrics of the run.

        Parameters
        ----------
        signal : {"measured", "true"}, default "measured"
            The force to judge: what the A/D reports (what an experiment
            sees, the default) or the true contact force.

        Returns
        -------
        dict of str to float
            See :mod:`forcectl.sim.metrics` for the definitions:
            ``rise_time_s`` (0–90 %), ``rise_time_10_90_s``,
            ``settling_time_s`` (2 % of the step), ``overshoot_pct``,
            ``steady_state_error``, ``final_value``, ``peak_voltage_v``,
            ``peak_power_w``, ``saturation_time_s`` and more; NaN where
            undefined.
        """
        if signal not in ("measured", "true"):
            raise ConfigError(f"metrics: signal = {signal!r}: must be 'measured' or 'true'", field="signal", value=signal)
        if self.drive != "reference":
            raise ConfigError(
                f"metrics: this run was driven by {self.drive}, not a force reference; step metrics need a force step",
                field="drive",
                value=self.drive,
            )
        if signal not in self._metrics:
            c = self.columns
            y = c["force_measured_n"] if signal == "measured" else c["force_n"]
            w = self.window
            # y0, the force before the step: every run starts at rest with no
            # contact force. (The first sample of the measured force is one
            # noisy reading, no estimate of it; sweeps use 0 N as well.)
            m = step_metrics(
                c["time_s"],
                y,
                t0_s=self.judged_from_s,
                y0=0.0,
                r0=w.r0,
                r1=w.r1,
                final_window_s=_final_window(self.duration_s),
            )
            m.update(
                actuator_metrics(c["time_s"], c["voltage_applied_v"], c["current_a"], c["power_w"], c["limit_flags"])
            )
            if nan_if_missing(c["voltage_applied_v"]):
                for k in ACTUATOR_METRIC_KEYS:
                    m[k] = math.nan
            self._metrics[signal] = m
        return dict(self._metrics[signal])

    def check_specs(self, signal: Signal = "measured") -> list[SpecRow]:
        """Judge the run against the rig's ``[specs]``.

        Overshoot, 2 % settling and steady-state error are taken from this
        run; "no saturation" runs the same rig once more with a step of
        ``specs.unsaturated_step_n`` and checks that the amplifier limiter
        never acted; peak power is this run's. Specs the fidelity cannot
        judge (voltage and power in the linear fidelity) are reported as not
        judged rather than passed.

        Parameters
        ----------
        signal : {"measured", "true"}, default "measured"
            The force judged.

        Returns
        -------
        list of SpecRow
            One row per spec, in the order of ``[specs]``.
        """
        sp = self.rig.specs
        m = self.metrics(signal)
        if self.fidelity == "linear" or nan_if_missing(self.columns["voltage_applied_v"]):
            return judge(
                sp, m, not_judged=not_judged_reasons("no amplifier in this model", amplifier_only=True), judged_on=signal
            )
        small = simulate(
            self.rig.with_overrides(
                {"reference.kind": "step", "reference.amplitude_n": sp.unsaturated_step_n, "reference.start_s": 0.0}
            ),
            duration_s=self.duration_s,
            fidelity=self.fidelity,
        )
        ms = small.metrics(signal)
        name = "unsaturated_step_saturation_time_s"
        return judge(
            sp,
            {**m, name: ms["saturation_time_s"]},
            details={
                name: f"{sp.unsaturated_step_n:g} N step: peak {ms['peak_voltage_v']:.3g} V, {ms['peak_power_w']:.3g} W"
            },
            judged_on=signal,
        )

    def to_dict(self, signal: Signal = "measured") -> dict[str, Any]:
        """The machine-readable summary ``forcectl simulate --json`` prints.

        Parameters
        ----------
        signal : {"measured", "true"}, default "measured"
            The force judged.

        Returns
        -------
        dict
            ``rig``, ``fidelity``, ``duration_s``, ``signal`` and
            ``judged_on`` (the force judged, the same), ``metrics``
            (see :meth:`metrics`; NaN as None) and ``specs`` (a list of
            ``{name, limit, value, ok, margin, detail}``).
        """
        return {
            "rig": self.rig.rig.name,
            "rig_file": self.rig.source_path,
            "rig_sha256": self.rig.sha256,
            "overrides": [list(o) for o in self.rig.overrides],
            "fidelity": self.fidelity,
            "duration_s": self.duration_s,
            "signal": signal,
            "judged_on": signal,
            "metrics": json_metrics(self.metrics(signal)),
            "specs": [r.to_dict() for r in self.check_specs(signal)],
        }

    def to_json(self, signal: Signal = "measured") -> str:
        """:meth:`to_dict` as one line of JSON.

        Parameters
        ----------
        signal : {"measured", "true"}, default "measured"
            The force judged.

        Returns
        -------
        str
            The JSON text.
        """
        return json.dumps(self.to_dict(signal), allow_nan=False)

    # -- in a notebook (forcectl._display)
    def _repr_html_(self) -> str:
        from .._display import sim_html

        return sim_html(self)

    def plot(self, path: str | os.PathLike[str] | None = None, *, title: str | None = None) -> Figure:
        """Draw the run (:func:`forcectl.plots.plot_simulation`); a notebook shows it inline.

        Parameters
        ----------
        path : str or path-like, optional
            PNG file to write.
        title : str, optional
            Figure title.

        Returns
        -------
        matplotlib.figure.Figure
            Force, position, voltage and power against time.
        """
        from ..plots import plot_simulation

        return plot_simulation(self, path, title=title)

    def to_dataframe(self) -> pandas.DataFrame:
        """Every signal per servo tick as a :class:`pandas.DataFrame` (the ``forcectl[pandas]`` extra).

        Returns
        -------
        pandas.DataFrame
            One column per signal (units in the names: ``force_n``,
            ``time_s``); ``attrs`` holds the rig, fidelity and drive.

        Raises
        ------
        ImportError
            Without pandas, naming the extra to install.
        """
        from .._display import dataframe

        return dataframe(self.columns, attrs={"rig": self.rig.rig.name, "fidelity": self.fidelity, "drive": self.drive})


def simulate(
    rig: Rig,
    duration_s: float | None = None,
    fidelity: Fidelity | None = None,
    *,
    reference: NDArray[np.float64] | None = None,
    position_command_mm: NDArray[np.float64] | None = None,
    voltage_v: NDArray[np.float64] | None = None,
    seed: int | None = None,
) -> SimResult:
    """Simulate the rig's force loop as it runs: sampled, with its limits.

    Parameters
    ----------
    rig : forcectl.config.Rig
        The rig (see :func:`forcectl.load_rig`).
    duration_s : float > 0, optional
        Simulated time, s; default ``rig.simulation.duration_s``.
    fidelity : {"physical", "linear"}, optional
        ``physical`` (the rig with motor, one-way contact, anti-aliasing
        filter, noisy A/D, encoder, amplifier limits, computation delay) or
        ``linear`` (the paper's Figure 5); default
        ``rig.simulation.fidelity``.
    reference : numpy.ndarray, optional
        Force reference per servo tick, N, instead of the rig's
        ``[reference]``.
    position_command_mm : numpy.ndarray, optional
        Open the force loop and command the position loop with this, mm per
        servo tick (position-loop identification, the paper's Figure 6).
    voltage_v : numpy.ndarray, optional
        Open both loops and drive the motor with this, V per servo tick,
        through the amplifier limits (motor identification, Figure 4).
    seed : int, optional
        Noise seed instead of ``rig.simulation.seed``.

    Returns
    -------
    SimResult
        All signals per servo tick, with :meth:`SimResult.metrics` and
        :meth:`SimResult.check_specs` (for a force-reference run).

    Raises
    ------
    forcectl.errors.ConfigError
        When the duration, fidelity or reference is invalid.

    Examples
    --------
    >>> import forcectl
    >>> rig = forcectl.load_rig("examples/paper-rig.toml")  # doctest: +SKIP
    >>> res = forcectl.sim.simulate(rig, fidelity="linear")  # doctest: +SKIP
    >>> round(res.metrics()["final_value"], 2)  # doctest: +SKIP
    5.0
    """
    fid: Fidelity = fidelity or rig.simulation.fidelity
    if fid not in ("physical", "linear"):
        raise ConfigError(f"simulate: fidelity = {fid!r}: must be 'physical' or 'linear'", field="fidelity", value=fid)
    if seed is not None:
        rig = rig.with_overrides({"simulation.seed": seed})
    drives = {"reference": reference, "position_command_mm": position_command_mm, "voltage_v": voltage_v}
    given = [k for k, v in drives.items() if v is not None]
    if len(given) > 1:
        raise ConfigError(f"simulate: give one drive, not {' and '.join(given)}", field=given[1])
    drive = given[0] if given else "reference"
    dt = rig.servo_period_s
    x = np.asarray(drives[drive], dtype=np.float64) if given else None
    if x is not None and x.ndim != 1:
        raise ConfigError(f"simulate: {drive} must be 1-D, one value per servo tick; got shape {x.shape}", field=drive)
    if duration_s is None and x is not None:
        n = x.size  # the drive's length sets the run
        duration = n * dt
    else:
        duration = rig.simulation.duration_s if duration_s is None else float(duration_s)
        n = int(round(duration / dt)) if math.isfinite(duration) else 0
    if not (math.isfinite(duration) and duration > 0 and n >= 2):
        raise ConfigError(
            f"simulate: duration_s = {duration_s!r}: must be at least two servo periods ({2 * dt:g} s)",
            field="duration_s",
            value=duration_s,
        )
    _check_samples("simulate", duration, dt)
    t = np.arange(n, dtype=np.float64) * dt
    if x is None:
        x = reference_samples(rig.reference, t)
    elif x.shape != (n,):
        raise ConfigError(
            f"simulate: {drive} has {x.size} samples, expected {n}: one per servo tick of {duration:g} s "
            f"(or leave duration_s out and let the drive's length set it)",
            field=drive,
        )
    cfg = cascade_config(rig, fid)
    cascade = _native.Cascade(cfg)
    if drive == "reference":
        cols = dict(cascade.step_batch(x))
        window = step_window(rig.reference, t, x)
    else:
        cols = dict(cascade.step_batch(position=x) if drive == "position_command_mm" else cascade.step_batch(voltage=x))
        window = StepWindow(t0_s=0.0, r0=0.0, r1=0.0)
    if cfg.get("gap") is None:
        # no displacement sensor in this model: no gap columns (the core fills them with 0)
        from .gap import GAP_COLUMNS

        for name in GAP_COLUMNS:
            cols.pop(name, None)
    return SimResult(rig=rig, fidelity=fid, columns=cols, window=window, drive=drive)


@dataclass
class SweepResult:
    """Metrics of a full-factorial sweep, one array per metric.

    Attributes
    ----------
    keys : tuple of str
        The swept dotted keys, in grid order.
    values : tuple of numpy.ndarray
        The values of each key.
    metrics : dict of str to numpy.ndarray
        Each metric with shape ``tuple(len(v) for v in values)``; NaN where
        a point failed.
    errors : numpy.ndarray of object
        None, or why the point failed (same shape).
    fidelity : str
        The model used.
    elapsed_s : float
        Wall time of the native runs, s.
    """

    keys: tuple[str, ...]
    values: tuple[NDArray[Any], ...]
    metrics: dict[str, NDArray[np.float64]]
    errors: NDArray[Any]
    fidelity: str
    elapsed_s: float

    @property
    def shape(self) -> tuple[int, ...]:
        """Get the grid shape."""
        return tuple(len(v) for v in self.values)

    def __getitem__(self, metric: str) -> NDArray[np.float64]:
        return self.metrics[metric]

    def to_dataframe(self) -> pandas.DataFrame:
        """One row per grid point: the swept keys, every metric, the error (the ``forcectl[pandas]`` extra).

        Returns
        -------
        pandas.DataFrame
            Columns: each swept key (its value at the point), each metric
            (NaN where the point failed) and ``error`` (None, or why it
            failed); rows in grid order (C order of :attr:`shape`).

        Raises
        ------
        ImportError
            Without pandas, naming the extra to install.
        """
        from .._display import dataframe

        grid = np.meshgrid(*[np.asarray(v) for v in self.values], indexing="ij") if self.values else []
        cols: dict[str, Any] = {k: g.reshape(-1) for k, g in zip(self.keys, grid)}
        cols.update({m: np.asarray(v).reshape(-1) for m, v in self.metrics.items()})
        cols["error"] = np.asarray(self.errors, dtype=object).reshape(-1)
        return dataframe(cols, attrs={"fidelity": self.fidelity})


def sweep(
    rig: Rig,
    grid: Mapping[str, Sequence[Any] | NDArray[Any]],
    duration_s: float | None = None,
    fidelity: Fidelity | None = None,
    *,
    signal: Signal = "measured",
    threads: int | None = None,
    progress: bool | TextIO | None = None,
    executor: Any = None,
    chunk_size: int | None = None,
) -> SweepResult:
    """Run the rig over a full-factorial grid of parameters, in parallel.

    Every point is the rig with the grid's dotted keys overridden (validated
    as a rig file would be), run in Rust on all cores with the GIL released,
    and reduced to its metrics there.

    Parameters
    ----------
    rig : forcectl.config.Rig
        The base rig.
    grid : mapping of str to sequence
        Dotted rig keys to the values to try, e.g.
        ``{"force_loop.zero": zs, "force_loop.loop_gain": ks}``. The
        reference is shared by all points, so ``reference.*`` and
        ``servo.*`` cannot be swept.
    duration_s : float > 0, optional
        Simulated time per point, s; default ``rig.simulation.duration_s``.
    fidelity : {"physical", "linear"}, optional
        Model; default ``rig.simulation.fidelity``.
    signal : {"measured", "true"}, default "measured"
        The force the step metrics are taken on.
    threads : int, optional
        Worker threads; all cores by default. With an ``executor``: the
        native threads of each chunk, default 1.
    progress : bool or file, optional
        Show a progress bar on stderr (or the file given) once the sweep has
        taken more than a second; default: when stderr is a terminal.
    executor : concurrent.futures.Executor or dask.distributed.Client, optional
        Run the points there instead of in this process: cut into chunks
        of ``chunk_size`` points, each chunk one native sweep job on a
        worker (:mod:`forcectl.sim.chunks`; the job is plain picklable data,
        so a process pool or a Dask cluster can take it). The results come
        back in grid order, identical bit for bit to the in-process sweep;
        progress counts the points of each chunk as it finishes; an
        interrupt cancels the chunks not started.
    chunk_size : int >= 1, optional
        Points per chunk with an ``executor``; default the points in
        :data:`forcectl.sim.chunks.DEFAULT_CHUNKS` chunks.

    Returns
    -------
    SweepResult
        One array per metric, shaped like the grid.

    Raises
    ------
    forcectl.errors.ConfigError
        When the grid is empty, names a key that cannot be swept, or the
        duration or fidelity is invalid. A point whose override is invalid
        is reported in ``errors``, not raised.
    """
    if not grid:
        raise ConfigError("sweep: the grid is empty", field="grid")
    keys = tuple(grid)
    values = tuple(np.asarray(list(grid[k])) for k in keys)
    if any(v.size == 0 for v in values):
        empty = [k for k, v in zip(keys, values) if v.size == 0]
        raise ConfigError(f"sweep: no values for {', '.join(empty)}", field=empty[0])
    shape = tuple(v.size for v in values)
    # each axis's values as plain Python once, then one dict per grid point
    axes = [[_plain(v) for v in vals] for vals in values]
    points = [dict(zip(keys, combo)) for combo in itertools.product(*axes)]
    flat = sweep_points(
        rig, points, duration_s, fidelity, signal=signal, threads=threads, progress=progress, executor=executor,
        chunk_size=chunk_size,
    )
    metrics = {name: col.reshape(shape) for name, col in flat.metrics.items()}
    errors = np.empty(shape, dtype=object)
    errors.reshape(-1)[:] = flat.errors
    return SweepResult(keys=keys, values=values, metrics=metrics, errors=errors, fidelity=flat.fidelity,
                       elapsed_s=flat.elapsed_s)


@dataclass
class PointsResult:
    """Metrics of a list of sweep points, one array per metric.

    Attributes
    ----------
    points : list of dict
        The overrides of each point, in order.
    metrics : dict of str to numpy.ndarray
        Each metric, shape ``(len(points),)``; NaN where a point failed.
    errors : list of str or None
        None, or why the point failed.
    fidelity : str
        The model used.
    elapsed_s : float
        Wall time of the native runs, s.
    """

    points: list[dict[str, Any]]
    metrics: dict[str, NDArray[np.float64]]
    errors: list[str | None]
    fidelity: str
    elapsed_s: float


def sweep_points(
    rig: Rig,
    points: Sequence[Mapping[str, Any]],
    duration_s: float | None = None,
    fidelity: Fidelity | None = None,
    *,
    signal: Signal = "measured",
    threads: int | None = None,
    progress: bool | TextIO | None = None,
    executor: Any = None,
    chunk_size: int | None = None,
) -> PointsResult:
    """Run the rig at a list of points (each a mapping of dotted keys to values).

    :func:`sweep` is this over the points of a full-factorial grid; a
    Monte-Carlo study (:func:`forcectl.sim.robust.robust_study`) is this over
    drawn samples. Parameters as :func:`sweep`'s.

    Parameters
    ----------
    rig : forcectl.config.Rig
        The base rig.
    points : sequence of mapping of str to value
        The overrides of each point (``reference.*`` and ``servo.*`` cannot
        be among them).
    duration_s, fidelity, signal, threads, progress, executor, chunk_size
        As :func:`sweep`.

    Returns
    -------
    PointsResult
        One array per metric, one value per point, in order.

    Raises
    ------
    forcectl.errors.ConfigError
        For a key that cannot be swept, or an invalid duration or fidelity.
    """
    plain = [dict(p) for p in points]
    for k in dict.fromkeys(k for p in plain for k in p):
        if k.split(".")[0] in ("reference", "servo"):
            raise ConfigError(
                f"sweep: {k} cannot be swept: the reference and the servo clock are shared by every point",
                field=k,
            )
    duration = rig.simulation.duration_s if duration_s is None else float(duration_s)
    if not (math.isfinite(duration) and duration > 0):
        raise ConfigError(f"sweep: duration_s = {duration_s!r}: must be > 0", field="duration_s", value=duration_s)
    fid: Fidelity = fidelity or rig.simulation.fidelity
    dt = rig.servo_period_s
    _check_samples("sweep", duration, dt)
    n = max(2, int(round(duration / dt)))
    t = np.arange(n, dtype=np.float64) * dt
    r = reference_samples(rig.reference, t)
    w = step_window(rig.reference, t, r)
    # the final window of the record as simulated, whole ticks, reckoned as
    # SimResult.duration_s does, so that a point equals its single run
    window = _final_window(float(t[-1] - t[0] + (t[1] - t[0])))

    from .chunks import point_configs

    configs, index, errors = point_configs(rig, plain, fid)
    no_amplifier = [i for i, cfg in zip(index, configs) if cfg["inner"]["kind"] != "position"]
    start = time.perf_counter()
    out: dict[str, Any] = {}
    if configs and executor is not None:
        from .chunks import run_chunks

        out = run_chunks(
            executor, configs, r, t0_s=w.t0_s, y0=0.0, r0=w.r0, r1=w.r1, final_window_s=window, signal=signal,
            threads=threads, chunk_size=chunk_size, progress=progress, delay_s=None,
        )
    elif configs:
        job = _native.SweepJob(
            configs, r, t0_s=w.t0_s, y0=0.0, r0=w.r0, r1=w.r1, final_window_s=window, signal=signal, threads=threads
        )
        _wait(job, progress, start)
        out = dict(job.result())
    elapsed = time.perf_counter() - start
    where = np.asarray(index, dtype=np.intp)
    metrics: dict[str, NDArray[np.float64]] = {}
    for name, col in out.items():
        if name == "error":
            continue
        arr = np.full(len(plain), np.nan)
        arr[where] = np.asarray(col, dtype=np.float64)
        metrics[name] = arr
    for i, message in zip(index, out.get("error", [])):
        errors[i] = message
    # a model without an amplifier has no voltage or power to report (NaN, as
    # simulate() says), not 0 V and no saturation
    for name in ACTUATOR_METRIC_KEYS:
        if name in metrics:
            metrics[name][no_amplifier] = np.nan
    return PointsResult(points=plain, metrics=metrics, errors=errors, fidelity=fid, elapsed_s=elapsed)


def _plain(v: Any) -> Any:
    return v.item() if isinstance(v, np.generic) else v


def _wait(job: Any, progress: bool | TextIO | None, start: float) -> None:
    from .. import _progress

    bar = Progress("sweep", total=job.total, out=progress,
                   delay_s=max(0.0, _progress.DELAY_S - (time.perf_counter() - start)))
    if not bar.active:
        return  # no bar: result() joins the workers, with the GIL released
    try:
        with bar:
            while not job.done:
                time.sleep(0.05)
                bar.set(job.progress)
            bar.set(job.total)
    except BaseException:  # an interrupt while waiting: the runs not started are not run
        job.cancel()
        raise
