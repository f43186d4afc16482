"""The force loop on the PMAC: download the force PLC, start it, supervise it, and record from the gather.

Owns the run phase of ``forcectl run --controller pmac``: the generated
force-loop PLC (:mod:`forcectl.pmac.forceplc`) is downloaded and verified
against ``LIST PLC`` (:func:`download_force_plc`), started from the start
position, and supervised at a human rate (:func:`plc_force_loop`): each poll
refreshes the PLC's heartbeat and reads its state, scan count, force and the
motor's position and status in one line; the host's supervisor judges them
as the second safety layer (the first is the PLC's own: force limit, soft
travel limits, heartbeat). The record is made from the PMAC's gather
(:func:`gather_rows`): the controller's time, at the force-loop rate, with
the PLC's scan count in every sample, so a host that dies loses nothing
(``forcectl recover`` reads the gather back).
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from .. import _native
from ..config import Rig
from ..errors import PmacProtocolError, PmacVerifyError
from .context import RunContext, trip_dict
from .record import PHASE_FORCE, Columns
from .stop import why_killed

if TYPE_CHECKING:
    from ..pmac.client import PmacClient
    from ..pmac.forceplc import ForcePlc
    from ..pmac.protocol import Model, MotorStatus
    from ..pmac.virtual import VirtualPmac

__all__ = [
    "PLC_TRIPS",
    "download_force_plc",
    "download_verified",
    "force_plc_for_rig",
    "gather_rows",
    "gather_time_offset_s",
    "plc_force_loop",
]

#: The PLC's trip states and the supervisor reason each is reported as.
PLC_TRIPS = {
    -1: ("force_absolute", "the force PLC killed the motor: force above the absolute limit"),
    -2: ("travel_high", "the force PLC killed the motor: position outside the soft travel limits"),
    -3: ("communication_lost", "the force PLC stopped the loop: the host's heartbeat was not refreshed in time"),
}


def force_plc_for_rig(rig: Rig) -> ForcePlc:
    """The force PLC of a rig (its motor), with :func:`plc_limits`: what ``forcectl run`` downloads."""
    from ..pmac.forceplc import force_plc
    from .plc import plc_limits

    return force_plc(rig, plc_limits(rig), motor=rig.pmac.motor, law=rig.force_loop.law)


def download_force_plc(run: RunContext, client: PmacClient, plc: ForcePlc) -> dict[str, Any]:
    """Write the PLC's M-definitions, I-variables and parameters, download it and verify it.

    The program goes in as ``OPEN PLC n CLEAR`` .. ``CLOSE`` and is read
    back with ``LIST PLC n``; the listing must be what the card lists for
    those lines (:func:`forcectl.pmac.protocol.plc_listing`), or the run is
    refused before anything moves.

    Returns
    -------
    dict
        What was set (for ``meta.json``).

    Raises
    ------
    forcectl.errors.PmacVerifyError
        When ``LIST PLC`` does not show the program sent.
    """
    download_verified(client, plc.number, plc.setup_lines(), plc.lines)
    return {
        "plc": plc.number,
        "law": run.rig.force_loop.law,
        "lines": len(plc.lines),
        "ivars": {f"I{k}": v for k, v in sorted(plc.ivars.items())},
        "m_definitions": {f"M{k}": v for k, v in sorted(plc.m_definitions.items())},
        "parameters": {f"{plc.var(k)} ({k})": v for k, v in plc.parameters.items()},
        "ops_per_scan": dict(plc.ops_per_scan),
        "variables": {k: plc.var(k) for k in ("start", "stop", "heartbeat", "state", "scan", "force_n")},
    }


def download_verified(client: PmacClient, number: int, setup: list[str], lines: list[str]) -> None:
    """Disable PLC ``number``, send its setup lines, download it and check ``LIST PLC`` against what was sent.

    The one download of a generated PLC (the force PLC, the identification
    PLC of ``forcectl excite --run``).

    Raises
    ------
    forcectl.errors.PmacVerifyError
        When ``LIST PLC`` does not show the program sent.
    """
    from ..pmac.protocol import plc_listing

    client.disable_plc(number)
    for line in setup:
        client.command(line)
    client.download_plc(number, lines)
    want = plc_listing(lines)
    listed = client.list_plc(number, expected_chars=sum(len(s) + 1 for s in want))
    if listed != want:
        bad = next((i for i, (a, b) in enumerate(zip(listed, want)) if a != b), min(len(listed), len(want)))
        got = listed[bad] if bad < len(listed) else "<end>"
        exp = want[bad] if bad < len(want) else "<end>"
        raise PmacVerifyError(f"LIST PLC {number}: line {bad + 1} reads {got!r}, sent {exp!r}")


class PlcPoller:
    """The host's side of a PLC it supervises: a poll clock, the poll's reply, the PLC's scan watchdog.

    One owner for the force PLC's loop (:func:`plc_force_loop`) and the
    identification PLC's play (:mod:`forcectl.experiment.identrun`): the
    polls on a fixed-rate clock (the virtual PMAC's in lockstep, so its
    statistics are the run's timing, of the polls), each poll one command
    line whose first four replies are numbers (the PLC's state and scan, an
    A/D code, the position in counts) and whose fifth is the motor's status,
    and a PLC that stops scanning (disabled behind the host's back, a PMAC
    reset) caught by its scan count going back or standing still: it cannot
    check its own heartbeat then.

    Parameters
    ----------
    run : RunContext
        The run (its clock is set to the poll clock).
    client : PmacClient
        The link.
    vp : VirtualPmac or None
        The in-process virtual PMAC (lockstep when its clock is not real time).
    poll_s : float
        Poll period, s.
    scan_s : float
        The PLC's scan period, s: a scan count standing still for
        ``max(2 poll_s, 10 scan_s)`` is a stopped PLC.
    model : forcectl.pmac.memory.Model
        The PMAC model (the status word's layout).
    plc_name, count_name : str
        How trips name the PLC and its count (``"the force PLC"``, ``"scan count"``).
    """

    def __init__(self, run: RunContext, client: PmacClient, vp: VirtualPmac | None, poll_s: float, scan_s: float,
                 model: Model, plc_name: str, count_name: str) -> None:
        from ..pmac.protocol import MotorStatus

        self._status = MotorStatus  # looked up once, not on every poll
        self.run, self.client, self.vp, self.model = run, client, vp, model
        self.poll_s, self.scan_s = poll_s, scan_s
        self.plc_name, self.count_name = plc_name, count_name
        self.clock: _native.SteppedClock | _native.FixedRateClock
        if vp is not None and not vp.clock.realtime:
            self.clock = _native.SteppedClock(poll_s)
            self._t_start = vp.clock.now()
        else:
            self.clock = _native.FixedRateClock(poll_s)
        run.clock = self.clock
        self.last_scan, self.last_advance_t = -1, run.now()

    def wait(self) -> None:
        """Wait for the next poll (in lockstep: advance the virtual PMAC to it)."""
        if isinstance(self.clock, _native.SteppedClock):
            assert self.vp is not None
            now = self.vp.clock.now() - self._t_start
            woke = self.clock.wait(now)[2]
            self.vp.advance(woke - now)
        else:
            self.clock.wait()

    def read(self, line: str) -> tuple[int, int, float, float, MotorStatus]:
        """Send a poll line and parse its reply.

        Returns
        -------
        (int, int, float, float, MotorStatus)
            The PLC's state and scan, the A/D code, the position (counts)
            and the motor's status.

        Raises
        ------
        PmacProtocolError
            A reply out of step or not of the poll's shape.
        """
        lines = self.client.command(line)
        if self.client.out_of_step:
            raise PmacProtocolError("the link lost step (stray bytes between replies) during a poll")
        try:
            state_v, scan_v, code_v, counts_v = (float(x) for x in lines[:4])
            st = self._status.from_hex(lines[4], model=self.model)
        except (ValueError, IndexError) as e:
            raise PmacProtocolError(f"poll {line!r}: unexpected reply {list(lines)!r} ({e})") from None
        return int(state_v), int(scan_v), code_v, counts_v, st

    def scan_trip(self, scan: int, scanning: bool, number: int, phase: str) -> dict[str, Any] | None:
        """The trip of a PLC whose scan count went back or stood still, else ``None``.

        Parameters
        ----------
        scan : int
            The scan count just read.
        scanning : bool
            Whether the PLC's state says it should be counting.
        number : int
            The PLC's number (for the message).
        phase : str
            The run's phase.
        """
        now_t = self.run.now()
        if scan < self.last_scan:
            return trip_dict(self.run, "controller_fault", float(scan), float(self.last_scan), phase=phase,
                             description=f"{self.plc_name}'s {self.count_name} went back from {self.last_scan} to "
                                         f"{scan} (the PMAC was reset?)")
        if scan > self.last_scan:
            self.last_scan, self.last_advance_t = scan, now_t
        elif scanning and now_t - self.last_advance_t > max(2.0 * self.poll_s, 10.0 * self.scan_s):
            return trip_dict(self.run, "controller_fault", float(scan), math.nan, phase=phase,
                             description=f"{self.plc_name} stopped scanning ({self.count_name} {scan} for "
                                         f"{now_t - self.last_advance_t:.3f} s; PLC {number} disabled?)")
        return None


def plc_force_loop(
    run: RunContext,
    client: PmacClient,
    vp: VirtualPmac | None,
    sup: _native.Supervisor,
    ref: NDArray[np.float64],
    plc: ForcePlc,
    model: Model,
    *,
    stop: threading.Event | None,
    on_cycle: Callable[[int, float], None] | None,
) -> None:
    """Start the force PLC and supervise it until the reference ends, a trip or a stop.

    The tool is at the start position with the loop closed; the PLC is
    downloaded and its parameters set (:func:`download_force_plc`). The
    host writes ``start``, then polls at ``experiment.poll_hz``: the poll
    refreshes the heartbeat and reads what the PLC and the motor report. It
    ends when the PLC's scan count covers the reference, with ``run.trip``
    set for a trip (the PLC's own, the supervisor's, a motor the PMAC
    killed) or a stop request; the PLC is disabled by the stop phase
    (:func:`forcectl.experiment.stop.finish`), which retracts and kills.
    """
    from ..pmac.forceplc import PlcState
    from ..pmac.forceplc.variables import poll_line

    rig, m, ex = run.rig, run.motor, run.rig.experiment
    T = rig.force_loop_period_s
    scan_s = plc.scan_period_s
    scans_per_step = max(1, round(T / scan_s))
    n_cycles = len(ref)
    total_scans = n_cycles * scans_per_step
    phase = run.phase
    adc_m = run.meta["pmac_setup"]["adc_m_variable"]
    poll_s = 1.0 / ex.poll_hz
    run.say(f"force loop on the PMAC (PLC {plc.number}): {n_cycles} cycles of {T * 1e3:.3f} ms, polled at {ex.poll_hz:g} Hz")
    heartbeat = 0
    client.set(plc.var("heartbeat"), heartbeat)
    client.enable_plc(plc.number)
    client.set(plc.var("start"), 1)
    poller = PlcPoller(run, client, vp, poll_s, scan_s, model, "the force PLC", "scan count")
    polls = 0
    while True:
        poller.wait()
        polls += 1
        heartbeat = (heartbeat + 1) % 1_000_000
        state, scan, code_v, counts_v, st = poller.read(poll_line(plc.variables, m, heartbeat, adc_m))
        scan_trip = poller.scan_trip(scan, state in (PlcState.IDLE, PlcState.RUNNING), plc.number, phase)
        if scan_trip is not None:
            run.trip = scan_trip
            break
        k = min(n_cycles - 1, max(0, scan // scans_per_step))
        run.cycle = k
        position_mm = counts_v / run.cpm
        force_v = run.adc.force_n(int(code_v))
        if stop is not None and stop.is_set():
            # the supervisor counts its checks (one a poll): the trip is at the PLC's cycle
            run.trip = {**sup.trip("stopped"), "cycle": k, "phase": phase}
            break
        if state in PLC_TRIPS:
            reason, text = PLC_TRIPS[state]
            run.trip = trip_dict(run, reason, force_v if state == -1 else position_mm, math.nan, phase=phase, description=text)
            break
        if state in (PlcState.RETRACTING, PlcState.RETRACTED):
            # the host never asks the PLC to retract: it lost the heartbeat
            run.trip = trip_dict(run, "communication_lost", float(state), math.nan, phase=phase,
                                 description="the force PLC lost the host's heartbeat and retracts on its own")
            break
        if state < 0:
            run.trip = trip_dict(run, "controller_fault", float(state), math.nan, phase=phase,
                                 description=f"the force PLC reports state {state}")
            break
        if not st.amplifier_enabled or st.open_loop:
            run.trip = why_killed(run, client, st, phase=phase)
            break
        trip = sup.check(force_v, float(ref[k]), position_mm, 0.0, code_v, 0)
        if trip is not None:
            run.trip = {**trip, "cycle": k}
            run.trip.setdefault("phase", phase)
            break
        if on_cycle is not None:
            on_cycle(k, k * T)
        if run.progress is not None and polls % max(1, round(ex.poll_hz)) == 0:
            run.say(f"  t = {scan * scan_s:6.3f} s  F = {force_v:7.3f} N  z = {position_mm:7.4f} mm  PLC {PlcState(state).name}")
        if scan >= total_scans or state == PlcState.HOLDING:
            break
    run.meta["plc_polls"] = polls


def gather_time_offset_s(rig: Rig, plc: ForcePlc, data: Columns, period_servo_cycles: int) -> float:
    """When, on the gather's clock, the PLC started its loop, s (0 when it never ran).

    Sample ``i`` of the gather is at ``i · period``; the first sample of the
    running PLC carries its scan count, ``scan · scan_period``: the
    difference puts ``gather.csv`` on the record's clock.
    """
    state = np.asarray(next(v for k, v in data.items() if k.startswith("plc_state")))
    scan = np.asarray(next(v for k, v in data.items() if k.startswith("plc_scan")))
    running = np.flatnonzero(state != 0)
    if not len(running):
        return 0.0
    i = int(running[0])
    return i * period_servo_cycles * rig.servo_period_s - float(scan[i]) * plc.scan_period_s


def gather_rows(
    run: RunContext,
    plc: ForcePlc,
    data: Columns,
    ref_of: Callable[[NDArray[np.float64]], NDArray[np.float64]],
    capacity: int | None = None,
    period_servo_cycles: int | None = None,
) -> list[tuple[Any, ...]]:
    """The record's rows from the gather: one per gathered sample of the running PLC.

    ``time_s`` (and ``host_time_s``, the same: the time is the
    controller's) is the PLC's scan count times its scan period, from the
    scan that started the loop; ``cycle`` the force-loop step it belongs
    to; ``setpoint_n`` the reference the PLC held; ``target_mm`` the
    commanded position it wrote; no host latency (NaN). With the
    displacement sensor gathered (the source
    :data:`forcectl.pmac.memory.GAP_GATHER_SOURCE`) each row ends with
    ``gap_mm``, its code through :attr:`forcectl.config.Rig.gap_scale`
    (:func:`forcectl.experiment.record.record_columns`).

    A gather samples in the servo interrupt, before that cycle's PLC scan:
    when a sample falls on the PLC's first running scan (the gather's phase
    against the start is wherever the two commands landed), it still shows
    the idle state, and the next one, ``period_servo_cycles`` later, is
    already a step on. That sample is the loop's start: the A/D and
    position the first PI step read, so it is cycle 0 (its commanded
    position the one before the step's output).
    """
    from ..pmac.forceplc import PlcState
    from ..pmac.memory import GAP_GATHER_SOURCE

    rig = run.rig
    T = rig.force_loop_period_s
    scan_s = plc.scan_period_s
    scans_per_step = max(1, round(T / scan_s))

    def col(prefix: str) -> NDArray[Any]:
        (key,) = [k for k in data if k.startswith(prefix)]
        return np.asarray(data[key])

    state = col("plc_state").astype(np.int64)
    scan = col("plc_scan").astype(np.int64)
    # the samples of the running loop, each force-loop cycle once: after
    # the PLC stops, trips or retracts its words stay where they were, or
    # count on (the trip itself is in the footer and in gather.csv)
    keep = ((state == PlcState.RUNNING) | (state == PlcState.HOLDING)) & (scan >= 0)
    running = np.flatnonzero(keep)
    if period_servo_cycles and len(running) and running[0] > 0:
        # the first running sample a whole gather period after the start:
        # the sample before it fell on the start's own scan (see above)
        i = int(running[0])
        period_scans = round(period_servo_cycles * rig.servo_period_s / scan_s)
        if scan[i] == period_scans >= scans_per_step and state[i - 1] == PlcState.IDLE:
            scan = scan.copy()
            scan[i - 1] = 0
            keep[i - 1] = True
    cycle_all = scan // scans_per_step
    cand = np.flatnonzero(keep)
    if len(cand):
        c = cycle_all[cand]
        before = np.maximum.accumulate(np.concatenate(([-1], c[:-1])))
        keep[cand[c <= before]] = False
    if capacity is not None:
        keep &= scan // scans_per_step < capacity
    idx = np.flatnonzero(keep)
    if not len(idx):
        return []
    scan = scan[idx]
    t = scan * scan_s
    cycle = scan // scans_per_step
    r = ref_of((cycle * T).astype(np.float64))
    codes = col("adc").astype(np.int64)[idx]
    force = run.adc.force_n_batch(codes)
    position = col("actual_position")[idx] / run.cpm
    target = col("commanded_position")[idx] / run.cpm
    tripped = np.zeros(len(idx), dtype=bool)
    rows: list[tuple[Any, ...]] = [
        (float(t[i]), float(t[i]), int(cycle[i]), float(r[i]), float(force[i]), int(codes[i]), float(position[i]),
         float(target[i]), math.nan, math.nan, 0, PHASE_FORCE, bool(tripped[i]))
        for i in range(len(idx))
    ]
    if GAP_GATHER_SOURCE in data:
        gap = rig.gap_scale.force_n_batch(np.asarray(data[GAP_GATHER_SOURCE])[idx])
        rows = [(*row, float(g)) for row, g in zip(rows, gap)]
    return rows
