"""Recover a run whose host died: read the PMAC's gather back and complete the run folder.

With the force loop on the PMAC the record is the controller's gather, and
it stays in the PMAC's buffer when the host is killed (``kill -9``, a power
cut, a lost cable): :func:`recover_run` reconnects, reads the force PLC's
state (the cause the footer names), disables the PLC and kills the motor,
stops and reads the gather with the setup ``meta.json`` kept
(:func:`forcectl.experiment.setup.gather_meta`), and writes the record,
its footer, ``gather.csv``, ``summary.json`` and the updated ``meta.json``,
as the run itself would have.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
from pathlib import Path
from typing import Any, TextIO

from .._json import strict
from ..config import loads_rig
from ..errors import ConfigError, PmacError
from .context import RunContext, trip_dict
from .judge import force_phase, judge_run
from .preflight import connect
from .record import Recorder, record_columns, write_gather, write_json
from .result import EXIT_TRIPPED, RunResult, message
from .stop import kill

__all__ = ["recover_run"]


def _meta(folder: Path) -> dict[str, Any]:
    path = folder / "meta.json"
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"RUN_DIR = {str(folder)!r}: no meta.json there (not a forcectl run folder)",
                          field="RUN_DIR", value=str(folder)) from None
    except (OSError, ValueError) as e:
        raise ConfigError(f"RUN_DIR = {str(folder)!r}: meta.json cannot be read ({e})",
                          field="RUN_DIR", value=str(folder)) from None
    if not isinstance(meta, dict):
        raise ConfigError(f"RUN_DIR = {str(folder)!r}: meta.json is not an object", field="RUN_DIR", value=str(folder))
    return meta


def recover_run(run_dir: str | os.PathLike[str], *, port: str | None = None, progress: TextIO | None = None) -> RunResult:
    """Complete the folder of a run on the PMAC whose host stopped mid-run.

    Parameters
    ----------
    run_dir : path-like
        The run's folder: its ``meta.json`` says ``status: "running"`` (the
        host died), or the run ended with its gather unread (``gather_error``:
        the link was lost; ``force.csv`` has no rows), whose own trip stays
        the cause.
    port : str, optional
        Where the PMAC is now; default the port the run used.
    progress : file, optional
        Where progress lines go.

    Returns
    -------
    RunResult
        The run as recovered: status ``"tripped"`` (its host was lost), the
        trip naming what the PLC did about it, metrics and specs from the
        gathered record.

    Raises
    ------
    forcectl.errors.ConfigError
        A folder that is not a run, a run that ended (nothing to recover), a
        run of the host's loop (its record is on the host), or a port with
        no PMAC.
    """
    from ..pmac.forceplc import PlcState
    from .plc_loop import force_plc_for_rig, gather_rows
    from .setup import gather_from_meta

    folder = Path(run_dir)
    meta = _meta(folder)
    status = meta.get("status")
    # a run whose host lost the link before the gather was read: it ended,
    # but its record is still in the PMAC (force.csv has no rows)
    lost_gather = status in ("completed", "stopped", "tripped") and bool(meta.get("gather_error"))
    if status != "running" and not lost_gather:
        raise ConfigError(f"RUN_DIR = {str(folder)!r}: the run ended (status {status!r}); nothing to recover",
                          field="RUN_DIR", value=str(folder))
    if meta.get("controller") != "pmac" or not isinstance(meta.get("gather"), dict):
        raise ConfigError(
            f"RUN_DIR = {str(folder)!r}: not a run of the force loop on the PMAC with its gather set up "
            f"(controller {meta.get('controller')!r}); a host-loop record is written by the host only",
            field="RUN_DIR", value=str(folder))
    try:
        rig = loads_rig(str(meta["rig_text"]), str(meta.get("rig_file") or "<meta.json>"),
                        [f"{k}={v}" for k, v in meta.get("overrides", [])])
        setup = gather_from_meta(meta["gather"])
    except ConfigError as e:
        raise ConfigError(f"RUN_DIR = {str(folder)!r}: the rig kept in meta.json does not load ({e})",
                          field="RUN_DIR", value=str(folder)) from None
    except (KeyError, TypeError, ValueError) as e:
        raise ConfigError(f"RUN_DIR = {str(folder)!r}: meta.json lacks the run's rig or gather "
                          f"({type(e).__name__}: {e})", field="RUN_DIR", value=str(folder)) from None
    if not rig.force_loop_on_pmac:
        rig = rig.with_overrides(["force_loop.location=pmac"])
    where = port or str(meta.get("port", ""))
    if where.startswith("virtual"):
        raise ConfigError(
            f"--port: the run was on a virtual PMAC inside its host process ({where}), which died with it; "
            "give the port of the PMAC to read back", field="--port", value=where)
    client = connect(rig, where, "--port", where)
    run = RunContext(rig, folder, progress)
    run.meta = meta
    plc = force_plc_for_rig(rig)
    m = run.motor
    try:
        # first the stage: the PLC stops where it got to (its state and scan
        # stay readable) and the motor is killed, whatever comes after
        client.disable_plc(plc.number)
        client.kill(m)
        state = int(float(client.command(plc.var("state"))[0]))
        scan = int(float(client.command(plc.var("scan"))[0]))
        run.say(f"PMAC reached: force PLC state {state} ({_state_name(state)}), scan {scan}")
        client.stop_gather()
        data = client.read_gather(setup)
    except PmacError as e:
        kill(client, m)
        raise ConfigError(f"--port {where!r}: the PMAC did not give the run back ({type(e).__name__}: {e})",
                          field="--port", value=where) from None
    finally:
        client.close()
    from ..sim.reference import reference_samples
    from .preflight import force_loop_cycles

    n_cycles = force_loop_cycles(rig)
    T = rig.force_loop_period_s
    rows = gather_rows(run, plc, data, lambda t: reference_samples(rig.reference, t), n_cycles, setup.period_servo_cycles)
    if not rows:
        # a PMAC reset since (the gather is gone), or another PMAC: the
        # folder stays as it is, for a recover from the right one
        raise ConfigError(f"--port {where!r}: the PMAC's gather holds no sample of the run's force loop "
                          f"(PLC state {_state_name(state)}, scan {scan}; reset since, or another PMAC?); "
                          "the run folder is left as it was", field="--port", value=where)
    from .. import _native
    from .loop import run_supervisor_limits

    limits = run_supervisor_limits(rig)
    run.describer = lambda: _native.Supervisor(**limits)
    last_cycle = int(rows[-1][2]) if rows else 0
    run.cycle = last_cycle
    what = {
        PlcState.TRIP_HEARTBEAT: "the force PLC saw no heartbeat and killed the motor",
        PlcState.RETRACTING: "the force PLC saw no heartbeat and was retracting",
        PlcState.RETRACTED: "the force PLC had retracted",
    }.get(state, f"the force PLC was in state {_state_name(state)}")  # type: ignore[call-overload]
    end_status, exit_code = "tripped", EXIT_TRIPPED
    if lost_gather and isinstance(meta.get("trip"), dict):
        # the run's own ending (the lost link) is the cause; the record is what was missing
        run.trip = dict(meta["trip"])
        run.trip["description"] = f"{run.trip.get('description', '')}; {what}; recovered from the PMAC's gather"
        end_status, exit_code = str(status), int(meta.get("exit_code", EXIT_TRIPPED))
    else:
        run.trip = trip_dict(run, "communication_lost", 1.0, math.nan, phase="force",
                             description=f"the host stopped mid-run (no end was recorded); {what}; "
                                         "recovered from the PMAC's gather")
        run.trip["time_s"] = last_cycle * T
    run.trip["plc_state"] = state
    run.motor_killed = True
    rec = Recorder(folder / "force.csv",
                   {"rig": rig.rig.name, "rig_sha256": rig.sha256, "source": "forcectl run (recovered)",
                    "started": meta.get("started")},
                   T, rig.experiment.flush_interval_s, max(1, len(rows)), record_columns(rig))
    for row in rows:
        rec.row(row)
    rec.close({"status": end_status, "rows": rec.rows, "trip": run.trip, "motor_killed": True, "recovered": True})
    files = dict(meta.get("files", {}))
    from .plc_loop import gather_time_offset_s

    offset = gather_time_offset_s(rig, plc, data, setup.period_servo_cycles)
    if write_gather(rig, folder, data, setup.period_servo_cycles, offset):
        files["gather"] = "gather.csv"
    res = RunResult(run_dir=folder, status=end_status, trip=run.trip, exit_code=exit_code, timing={},
                    retract=None, motor_killed=True, controller="pmac")
    res.metrics, res.specs = judge_run(rig, force_phase(rec.columns()), end_status)
    res.message = message(res)
    meta.pop("gather_error", None)
    meta.update(status=end_status, trip=run.trip, motor_killed=True, files=files, exit_code=exit_code,
                recovered={"at": _dt.datetime.now(_dt.UTC).isoformat(timespec="milliseconds"), "plc_state": state,
                           "plc_scan": scan, "port": where, "rows": rec.rows})
    write_json(folder / "meta.json", strict(meta))
    write_json(folder / "summary.json", res.to_dict())
    return res


def _state_name(state: int) -> str:
    from ..pmac.forceplc import PlcState

    try:
        return PlcState(state).name
    except ValueError:
        return str(state)
