"""The run: :func:`run_experiment` puts the phases together.

Preflight (:mod:`.preflight`), PMAC setup (:mod:`.setup`), positioning and
the force loop (:mod:`.loop`), stop (:mod:`.stop`), the record
(:mod:`.record`), judge and compare (:mod:`.judge`, Figure 10 in
:mod:`.figure`) and the result (:mod:`.result`), in that order.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import gc
import os
import platform
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, TextIO, cast

import numpy as np

from .. import __version__
from .._json import strict
from ..config import Rig
from ..errors import ConfigError, ForcectlError, PmacError
from ..sim.reference import reference_samples
from .context import RunContext
from .judge import compare, force_phase, judge_run
from .preflight import check_record_folder, check_runnable, check_start_gap, connect, link_budget, new_run_dir
from .record import Columns, Recorder, gap_note, gathered_gap, record_columns, write_gather, write_json
from .result import EXIT_OK, RunResult, message
from .setup import configure, gather_meta, setup_gather
from .stop import finish, jog, kill, trip_for_exception

if TYPE_CHECKING:
    from ..pmac.client import GatherSetup, PmacClient
    from ..pmac.forceplc import ForcePlc
    from ..pmac.virtual import VirtualPmac

__all__ = ["pmac_link", "run_experiment"]


def run_experiment(
    rig: Rig,
    *,
    port: str | None = None,
    run_dir: str | os.PathLike[str] | None = None,
    progress: TextIO | None = None,
    virtual: VirtualPmac | None = None,
    stop: threading.Event | None = None,
    on_cycle: Callable[[int, float], None] | None = None,
    on_jog: Callable[[str, float], None] | None = None,
    simulate: bool = True,
    plot: bool = True,
    lockstep: bool = False,
    fidelity: str | None = None,
    allow_no_watchdog: bool = False,
    controller: Literal["pmac", "host"] | None = None,
) -> RunResult:
    """Run the constant-force experiment and record it.

    Parameters
    ----------
    rig : forcectl.config.Rig
        The rig; ``[experiment]`` gives the limits, ``[pmac]`` the link.
    port : str, optional
        Serial device or pyserial URL; default ``rig.pmac.port``.
        ``"virtual"`` starts the virtual PMAC on a pseudo-terminal.
    run_dir : path-like, optional
        The folder to record into; default a new
        ``<experiment.record_dir>/<timestamp>``.
    progress : file, optional
        Where the live status line goes (None: quiet).
    virtual : forcectl.pmac.virtual.VirtualPmac, optional
        Run on this virtual PMAC (for fault-injection tests); it is served
        on a pty like the default one. A lockstep one (``realtime=False``)
        runs the host loop in its virtual time (see ``lockstep``).
    lockstep : bool, default False
        With ``port="virtual"``: run the virtual PMAC in virtual time, as
        fast as the host can, the same on any machine: the loop's deadlines
        are served on the virtual PMAC's clock, and the link's byte times
        (at the baud rate) and reply delays are counted in it.
    stop : threading.Event, optional
        Set it (e.g. from a Ctrl-C handler) for a controlled stop: during
        the force loop the tool retracts to the start position, then the
        motor is killed; during a jog the jog ends and the motor is killed.
    on_cycle : callable, optional
        Called as ``on_cycle(cycle, time_s)`` after each force-loop cycle
        (tests use it to inject faults at a given time).
    on_jog : callable, optional
        Called as ``on_jog(phase, elapsed_s)`` at each poll of a jog
        (``phase`` is ``"positioning"``, ``"retract"`` or ``"retract after
        stop"``).
    simulate : bool, default True
        Simulate the same rig and reference and compare.
    plot : bool, default True
        Draw the experiment against the simulation.
    fidelity : {"physical", "linear"}, optional
        The simulation the run is compared with (default physical: the
        plant the virtual PMAC runs, for which
        :data:`COMPARISON_TOLERANCE` holds).
    allow_no_watchdog : bool, default False
        Let ``experiment.watchdog_s = 0`` (no follower watchdog on the PMAC)
        run on a real port (``forcectl run --no-watchdog``).
    controller : {"pmac", "host"}, optional
        Where the force loop runs (default the rig's
        ``force_loop.location``): ``"pmac"``, the generated force PLC on the
        controller (:mod:`forcectl.experiment.plc_loop`), the host polling
        it; ``"host"``, the PI in this process, one exchange per period
        (the research mode for controllers written in Python). The
        comparison simulates the loop where it ran.

    Returns
    -------
    RunResult
        How the run ended, its metrics, specs, timing and comparison.

    Raises
    ------
    forcectl.errors.ConfigError
        Before anything moves: a rig the PMAC cannot run, a link too slow
        for the force loop, a record folder that cannot be made, no
        watchdog on a real port without ``allow_no_watchdog``, or a port
        that does not open or does not answer as a PMAC (nothing is left
        behind).
    """
    if controller not in (None, "pmac", "host"):
        raise ConfigError(f"controller = {controller!r}: 'pmac' or 'host'", field="--controller", value=controller)
    if controller is not None and controller != rig.force_loop.location:
        # the loop runs where asked, and is simulated there
        rig = rig.with_overrides([f"force_loop.location={controller}"])
    check_runnable(rig)
    budget = link_budget(rig)
    if not budget.ok:
        raise ConfigError(f"link budget: {budget.message()}", field="pmac.baud", value=rig.pmac.baud)
    if fidelity not in (None, "physical", "linear"):
        raise ConfigError(f"fidelity = {fidelity!r}: 'physical' or 'linear'", field="--fidelity", value=fidelity)
    port_key = "--port" if port is not None else "pmac.port"
    port = port or rig.pmac.port
    is_virtual = virtual is not None or port == "virtual"
    if lockstep and not is_virtual:
        raise ForcectlError(f"lockstep is for the virtual PMAC, not port {port!r}; use port 'virtual'")
    ex = rig.experiment
    warnings: list[str] = []
    if not ex.watchdog_s:
        if not is_virtual and not allow_no_watchdog:
            raise ConfigError(
                f"experiment.watchdog_s = {ex.watchdog_s:g}: no follower watchdog on the PMAC, so a host that "
                "stops (a hang, a lost port) leaves the stage holding its last target; give a watchdog or pass "
                "--no-watchdog",
                field="experiment.watchdog_s",
                value=ex.watchdog_s,
            )
        warnings.append(
            "WARNING: experiment.watchdog_s = 0: the PMAC's follower watchdog is off; if this host stops, "
            "nothing kills the motor"
        )
    folder_key = "--run-dir" if run_dir is not None else "experiment.record_dir"
    if run_dir is not None:
        folder = Path(run_dir)
        check_record_folder(folder, folder_key)
    else:
        check_record_folder(Path(ex.record_dir), folder_key)
        folder = new_run_dir(ex.record_dir)
    vp, server, transport, port_name = pmac_link(rig, port, virtual, lockstep)
    try:
        client = connect(rig, port_name, port_key, port, transport=transport)
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            client.close()
            raise ConfigError(f"{folder_key} = {str(folder)!r}: {e.strerror}", field=folder_key, value=str(folder)) from None
        run = RunContext(rig, folder, progress)
        if vp is not None:
            run.say(f"virtual PMAC on {port_name}")
        for w in warnings:
            (progress or sys.stderr).write(w + "\n")
        run.meta = {
            "forcectl_version": __version__,
            "python": sys.version.split()[0],
            "numpy": np.__version__,
            "platform": platform.platform(),
            "rig_name": rig.rig.name,
            "rig_file": rig.source_path,
            "rig_sha256": rig.sha256,
            "rig_text": rig.source_text,
            "overrides": [list(o) for o in rig.overrides],
            "port": port if port != "virtual" else f"virtual ({port_name})",
            "baud": rig.pmac.baud,
            "link_budget": {**budget.__dict__, "message": budget.message()},
            "force_pi": {
                "kp_mm_per_n": rig.force_loop_kp_mm_per_n,
                "ki_mm_per_n_s": rig.force_loop_ki_mm_per_n_s,
                "loop_gain": rig.force_loop_gain,
                "zero_rad_s": rig.force_loop_zero_rad_s,
                "period_s": rig.force_loop_period_s,
                "discretization": rig.force_loop.discretization,
            },
            "position_pid": {
                "kp_v_per_mm": rig.position_loop.kp_v_per_mm,
                "ki_v_per_mm_s": rig.position_loop.ki_v_per_mm_s,
                "kd_v_s_per_mm": rig.position_loop.kd_v_s_per_mm,
                "command_filter_s": rig.position_loop.command_filter_s,
            },
            "warnings": warnings,
            "status": "running",
            "started": _dt.datetime.now(_dt.UTC).isoformat(timespec="milliseconds"),
            "files": {"record": "force.csv"},
        }
        write_json(folder / "meta.json", strict(run.meta))
        try:
            result = _run_on(run, client, vp, stop, on_cycle, on_jog)
        except ConfigError:
            # refused before anything moved: nothing is left behind
            (folder / "meta.json").unlink(missing_ok=True)
            with contextlib.suppress(OSError):
                folder.rmdir()
            raise
    finally:
        if server is not None:
            server.close()
    if vp is not None:
        # the controller's own word on how it was left (a subprocess run on
        # the virtual PMAC cannot be asked afterwards)
        run.meta["virtual_pmac"] = {
            "motor_mode": str(vp.axis.mode),
            "position_mm": float(vp.axis.last["position_mm"]),
            "time_s": float(vp.time_s),
        }
    if simulate and result.status in ("completed", "stopped", "tripped"):
        rows = _force_rows(run)
        sim = compare(
            rig, rows, result, cast(Literal["physical", "linear"], fidelity or "physical"), contact=run.gap_trace is not None
        )
        if plot and sim is not None and rows is not None:
            from .figure import figure10

            figure10(rows, sim, run.run_dir / "figure10.png", gap=run.gap_trace)
            run.meta["files"]["figure"] = "figure10.png"
    result.message = message(result)
    run.meta.update(
        status=result.status,
        trip=result.trip,
        retract=result.retract,
        motor_killed=result.motor_killed,
        stopped=_dt.datetime.now(_dt.UTC).isoformat(timespec="milliseconds"),
        timing=result.timing,
        comparison=result.comparison,
        exit_code=result.exit_code,
        contact_time_s=result.contact_time_s,
    )
    write_json(folder / "meta.json", strict(run.meta))
    write_json(folder / "summary.json", result.to_dict())
    return result


def pmac_link(
    rig: Rig, port: str, virtual: VirtualPmac | None, lockstep: bool
) -> tuple[VirtualPmac | None, Any, Any, str]:
    """The PMAC a run talks to: ``(virtual PMAC or None, its pty server or None, transport or None, port name)``.

    ``port == "virtual"`` (or a given ``virtual``) is the virtual PMAC: on
    a pty, paced like the wire, in real time; in process through
    :class:`~forcectl.pmac.virtual.VirtualTransport` on its own clock in
    lockstep. Any other port is a real one (no transport: the client opens
    it). The caller closes the server.

    Raises
    ------
    forcectl.errors.ConfigError
        When the virtual PMAC cannot be the rig's ``pmac.model``.
    """
    if virtual is None and port != "virtual":
        return None, None, None, port
    from ..pmac.serve import VirtualPmacServer
    from ..pmac.virtual import VirtualPmac, VirtualPmacError

    try:
        vp = virtual if virtual is not None else VirtualPmac(rig, realtime=not lockstep)
    except VirtualPmacError as e:
        raise ConfigError(f"pmac.model = {rig.pmac.model!r}: {e}", field="pmac.model", value=rig.pmac.model) from None
    if vp.clock.realtime:
        # real time: the virtual PMAC on a pty, paced like the wire
        server = VirtualPmacServer(vp)
        assert server.pty_path is not None, "the server opened its pty"
        return vp, server, None, server.pty_path
    # lockstep: in process, on the virtual PMAC's clock (no pty, no
    # thread; the same replies at the same virtual times)
    from ..pmac.virtual import VirtualTransport

    return vp, None, VirtualTransport(vp), "in-process"


def _run_on(
    run: RunContext,
    client: PmacClient,
    vp: VirtualPmac | None,
    stop: threading.Event | None,
    on_cycle: Callable[[int, float], None] | None,
    on_jog: Callable[[str, float], None] | None,
) -> RunResult:
    """Configure, position, run the force loop and stop, on a connected PMAC; record and judge."""
    import time

    from .. import _native
    from .loop import force_loop, run_reference, run_supervisor_limits

    rig, m, ex = run.rig, run.motor, run.rig.experiment
    T = rig.force_loop_period_s
    duration = ex.duration_s if ex.duration_s is not None else rig.simulation.duration_s
    ref = run_reference(rig)
    n_cycles = len(ref)
    travel_max = run.travel_max_mm
    limits = run_supervisor_limits(rig, ref)
    sup = _native.Supervisor(**limits)
    run.describer = lambda: _native.Supervisor(**limits)
    run.meta["supervisor"] = {
        "force_max_n": limits["force_max_n"],
        "force_margin_n": ex.force_margin_n,
        "force_margin_pct": ex.force_margin_pct,
        "travel_min_mm": ex.travel_min_mm,
        "travel_max_mm": travel_max,
        "following_error_max_mm": ex.following_error_max_mm,
        "stale_cycles": ex.stale_cycles,
        "max_consecutive_misses": ex.max_consecutive_misses,
    }
    if vp is not None and not vp.clock.realtime:
        # the loop's time is the virtual PMAC's: jogs and the record's
        # host_time_s are then as reproducible as the rest
        run.now = vp.clock.now
        run.pump = vp.advance
    else:
        run.now = time.monotonic
        run.pump = time.sleep

    status, exit_code = "completed", EXIT_OK
    run.phase = "configure"
    gc_was_on = gc.isenabled()
    rec: Recorder | None = None
    plc: ForcePlc | None = None
    gather: GatherSetup | None = None
    gather_data: dict[str, np.ndarray] | None = None
    try:
        model = client.model
        assert model is not None, "PmacClient identifies the controller when it connects"
        run.meta["pmac_type"] = client.type_text or model.value
        run.meta["pmac_version"] = client.version
        on_pmac = rig.force_loop_on_pmac
        run.meta["controller"] = "pmac" if on_pmac else "host"
        run.meta["pmac_setup"] = configure(run, client, follower=not on_pmac)
        gap_m = run.meta["pmac_setup"].get("gap_m_variable")
        if gap_m is not None:
            # the gap at rest: a tool that would touch the work at the start is refused here
            run.meta["gap_at_rest"] = check_start_gap(rig, client, gap_m)
            run.meta["gap"] = gap_note(rig)
        plc = None
        if on_pmac:
            from .plc_loop import download_force_plc, force_plc_for_rig

            plc = force_plc_for_rig(rig)
            run.meta["pmac_setup"]["force_plc"] = download_force_plc(run, client, plc)
        write_json(run.run_dir / "meta.json", strict(run.meta))
        # the gather buffer is reserved before anything moves: a PMAC without
        # the room for it refuses the run here, not after positioning; on the
        # PMAC it is the record (the force-loop rate, the PLC's state and scan)
        if plc is not None:
            gather = setup_gather(run, client, model, duration, plc=plc)
            run.meta["gather"] = gather_meta(gather)
            write_json(run.run_dir / "meta.json", strict(run.meta))
        elif ex.gather_period_cycles > 0:
            gather = setup_gather(run, client, model, duration)
        # the record exists, with its footer, for every run that moves
        header: dict[str, Any] = {
            "rig": rig.rig.name, "rig_sha256": rig.sha256, "source": "forcectl run", "started": run.meta["started"]
        }
        if gap_m is not None:
            header["gap"] = gap_note(rig)
        rec = run.recorder = Recorder(run.run_dir / "force.csv", header, T, ex.flush_interval_s, n_cycles,
                                      record_columns(rig))
        # close the loop where the tool is and go to the start position
        run.phase = "positioning"
        run.say("positioning")
        client.jog_stop(m)
        run.trip = jog(run, client, ex.start_position_mm, run.phase, stop=stop, on_jog=on_jog)
        if run.trip is None:
            run.phase = "force"
            if plc is not None:
                from .plc_loop import plc_force_loop

                assert gather is not None
                client.start_gather()
                plc_force_loop(run, client, vp, sup, ref, plc, model, stop=stop, on_cycle=on_cycle)
            else:
                force_loop(run, client, vp, sup, ref, rec, gather, model, stop=stop, on_cycle=on_cycle, gc_was_on=gc_was_on)
        status, exit_code = finish(run, client, status, exit_code, stop=stop, on_jog=on_jog)
        if gather is not None:
            gather_data = _read_gather(run, client, gather)
    except (Exception, KeyboardInterrupt) as e:
        if isinstance(e, ConfigError) and rec is None:
            # refused before anything moved or was recorded (the PMAC has no
            # room for the gather): the motor stays killed, a usage error
            run.motor_killed = kill(client, m)
            raise
        # anything later, a bad value found mid-run included, is a trip
        status, exit_code = trip_for_exception(run, client, e)
        if plc is not None and gather is not None and gather_data is None:
            # the loop on the PMAC: its record is the gather, read after
            # the kill if the link still carries it (if not, it stays in
            # the PMAC for forcectl recover)
            gather_data = _read_gather(run, client, gather)
    finally:
        if gc_was_on:
            gc.enable()
        if run.trip is not None:
            run.trip["time_s"] = run.trip.get("cycle", 0) * T
        offset = run.gather_time_offset_s
        if rec is not None and plc is not None and gather_data is not None:
            # on the PMAC the record is the gather: the controller's time
            from .plc_loop import gather_rows, gather_time_offset_s

            try:
                gathered = gather_rows(run, plc, gather_data, lambda t: reference_samples(rig.reference, t), n_cycles,
                                       gather.period_servo_cycles if gather else None)
                for row in gathered:
                    rec.row(row)
                offset = gather_time_offset_s(rig, plc, gather_data, gather.period_servo_cycles if gather else 0)
            except Exception as ge:  # noqa: BLE001 - the footer must still be written, with the cause
                run.meta["gather_error"] = f"{type(ge).__name__}: {ge}"
                gather_data = None
        if rec is not None:
            end: dict[str, Any] = {"status": status, "rows": rec.rows, "trip": run.trip}
            if "gather_error" in run.meta:
                end["gather_error"] = run.meta["gather_error"]
            if run.retract is not None:
                end["retract"] = run.retract
            if run.trip is not None or run.retract is not None:
                end["motor_killed"] = run.motor_killed
            rec.close(end)
        try:
            client.close()
        except Exception:
            pass
    gather_period = gather.period_servo_cycles if gather is not None else 0
    if gather_data is not None and write_gather(run.rig, run.run_dir, gather_data, gather_period, offset):
        run.meta["files"]["gather"] = "gather.csv"
    timing: dict[str, Any] = {}
    if run.clock is not None:
        # the force loop's cycles, or on the PMAC the host's polls
        timing = {**run.clock.stats(), "nominal_period_s": run.clock.period_s}

    res = RunResult(
        run_dir=run.run_dir,
        status=status,
        trip=run.trip,
        exit_code=exit_code,
        timing=timing,
        retract=run.retract,
        motor_killed=run.motor_killed,
        controller="pmac" if plc is not None else "host",
    )
    rows = _force_rows(run)
    res.metrics, res.specs = judge_run(rig, rows, status)
    run.gap_trace = _gap_trace(run, rows, gather_data, gather_period, offset)
    if run.gap_trace is not None:
        from ..sim.gap import contact_margin_mm, contact_time_s

        res.contact_time_s = contact_time_s(*run.gap_trace, contact_margin_mm(rig))
    return res


def _gap_trace(
    run: RunContext, rows: Columns | None, gather_data: Columns | None, period: int, offset: float
) -> tuple[np.ndarray, np.ndarray] | None:
    """The gathered gap on the record's clock: the record's ``gap_mm`` (the loop on the PMAC), else ``gather.csv``'s."""
    if not run.rig.displacement_sensor.enabled:
        return None
    if rows is not None and "gap_mm" in rows and len(rows["gap_mm"]):
        from .record import loop_time_s

        return loop_time_s(rows), rows["gap_mm"]
    if gather_data is None:
        return None
    return gathered_gap(run.rig, gather_data, period, offset)


def _read_gather(run: RunContext, client: PmacClient, gather: GatherSetup) -> Columns | None:
    """Stop and read the PMAC's gather; a link that cannot carry it leaves the cause in ``meta.json``.

    With the loop on the PMAC the gather stays in its buffer for
    ``forcectl recover``.
    """
    try:
        client.stop_gather()
        return client.read_gather(gather)
    except (PmacError, OSError) as e:
        run.meta["gather_error"] = f"{type(e).__name__}: {e}"
        return None


def _force_rows(run: RunContext) -> dict[str, np.ndarray] | None:
    """The force-loop rows the recorder kept (None: the run recorded nothing)."""
    return force_phase(run.recorder.columns()) if run.recorder is not None else None
