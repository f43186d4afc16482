"""``forcectl run`` with the force loop on the PMAC: the generated PLC on the virtual PMAC.

The paper rig's own mode (``force_loop.location = "pmac"``): the host
downloads the force PLC, verifies it with ``LIST PLC``, polls it at
``experiment.poll_hz`` and takes the record from the PMAC's gather. What is
checked: agreement with the simulation of the same rig, the delay-free
response a fast design gets, the record on the controller's clock, every
way a run ends (the PLC's own trips, a lost heartbeat, a corrupted poll, a
stop, a program that does not verify) with the motor killed and the footer
saying why, a 9600-baud run, and ``kill -9`` of the host followed by
``forcectl recover``.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import forcectl
from forcectl.errors import ConfigError
from forcectl.experiment import RunResult, run_experiment
from forcectl.experiment.plc_loop import force_plc_for_rig
from forcectl.experiment.record import read_record
from forcectl.experiment.result import EXIT_TRIPPED
from forcectl.pmac.client import PmacClient
from forcectl.pmac.forceplc import PlcState
from forcectl.pmac.testing import OneShotFaults
from forcectl.pmac.virtual import VirtualPmac
from lockstep import RIG, ROOT, footer, rig

SHORT = ("experiment.duration_s=2",)


def pmac_rig(*overrides: str) -> forcectl.Rig:
    return rig(*overrides, controller="pmac")


def run_pmac(
    r: forcectl.Rig, tmp_path: Path, *, at: int | None = None, fault: Any = None, vp: VirtualPmac | None = None, **kw: Any
) -> tuple[RunResult, VirtualPmac]:
    """A lockstep run on the PMAC; ``fault(vp)`` once, at the first poll at or after cycle ``at``."""
    vp = vp or VirtualPmac(r, realtime=False, faults=OneShotFaults())
    done = {"yes": False}

    def on_cycle(k: int, t: float) -> None:
        if at is not None and k >= at and not done["yes"]:
            done["yes"] = True
            fault(vp)

    kw.setdefault("simulate", False)
    kw.setdefault("plot", False)
    res = run_experiment(r, virtual=vp, run_dir=tmp_path / "run", on_cycle=on_cycle, **kw)
    return res, vp


def meta(d: Path) -> dict[str, Any]:
    return json.loads((d / "meta.json").read_text())


def assert_ended(res: RunResult, vp: VirtualPmac, status: str, reason: str | None) -> dict[str, np.ndarray]:
    d = res.run_dir
    end = footer(d / "force.csv")
    rec = read_record(d / "force.csv")
    assert end["status"] == status and end["rows"] == len(rec["cycle"]), end
    m = meta(d)
    assert m["status"] == status and m["controller"] == "pmac"
    assert m["virtual_pmac"]["motor_mode"] == vp.axis.mode == "killed"
    # and nothing goes on writing the killed motor's command
    assert 0 not in vp.plc_enabled
    if reason is not None:
        assert end["trip"]["reason"] == reason, end
        assert end["trip"]["description"]
    return rec


# ------------------------------------------------------------ the response


@pytest.mark.parametrize(
    "overrides",
    [(), ("pmac.motor=3", "pmac.adc_channel=2", "force_sensor.gain=1.7"), ("force_loop.decimation=5",),
     ("force_loop.discretization=tustin", "force_loop.zero=8")],
    ids=["paper", "motor3-adc2-gain1.7", "decimation5", "tustin"],
)
def test_the_run_on_the_pmac_agrees_with_the_simulation_within_2_percent(tmp_path: Path, overrides: tuple[str, ...]) -> None:
    r = pmac_rig("experiment.duration_s=4", *overrides)
    res, vp = run_pmac(r, tmp_path, simulate=True)
    assert res.status == "completed" and res.exit_code == 0, res.message
    assert res.controller == "pmac"
    c = res.comparison
    assert c["rms_pct_of_step"] <= 2.0 and c["final_value_pct_of_step"] <= 2.0 and c["agrees"], c
    assert vp.axis.mode == "killed"
    m = meta(res.run_dir)
    setup = m["pmac_setup"]["force_plc"]
    assert setup["plc"] == 0 and setup["lines"] > 50
    assert m["gather"]["period_servo_cycles"] == r.force_loop_decimation


def test_a_fast_design_gets_the_delay_free_response(tmp_path: Path) -> None:
    # K = 3, zero 16 rad/s: about 0.3 s on the PMAC; the host's one-period
    # delay makes the same gains settle in 1.77 s (simulated)
    # (no sensor noise: a 0.02 N noise sample outside the 0.1 N band moves a
    # measured settling time by where the samples fall)
    r = pmac_rig("force_loop.zero=16", "experiment.duration_s=3", "force_sensor.noise_rms_n=0", "experiment.stale_cycles=0")
    res, _ = run_pmac(r, tmp_path, simulate=True)
    assert res.status == "completed", res.message
    assert res.metrics["settling_time_s"] == pytest.approx(0.30, abs=0.05), res.metrics
    assert res.comparison["agrees"]
    # the rig as it is (its sensor noise excites the host's lightly damped, delayed loop)
    noisy = pmac_rig("force_loop.zero=16", "experiment.duration_s=3")
    pmac = forcectl.sim.simulate(noisy, duration_s=3.0).metrics(signal="true")
    host = forcectl.sim.simulate(noisy.with_overrides(["force_loop.location=host"]), duration_s=3.0).metrics(signal="true")
    assert pmac["settling_time_s"] == pytest.approx(0.30, abs=0.03)
    assert host["settling_time_s"] == pytest.approx(1.77, abs=0.05)


def test_the_record_is_the_gather_on_the_controllers_clock(tmp_path: Path) -> None:
    r = pmac_rig(*SHORT)
    res, _ = run_pmac(r, tmp_path)
    rec = read_record(res.run_dir / "force.csv")
    n = round(2.0 / r.force_loop_period_s)
    assert len(rec["cycle"]) == n and np.array_equal(rec["cycle"], np.arange(n))
    # the PLC's scan count times its period: whole servo cycles, one force-loop period apart
    scans = rec["time_s"] / r.servo_period_s
    assert np.allclose(scans, np.round(scans), atol=1e-6)
    assert np.allclose(np.diff(rec["time_s"]), r.force_loop_period_s, rtol=1e-9)
    assert np.array_equal(rec["time_s"], rec["host_time_s"])
    assert np.all(np.isnan(rec["latency_s"]))
    # every reading through the one A/D scale
    np.testing.assert_array_equal(rec["force_n"], r.adc_scale.force_n_batch(rec["adc_code"]))
    g = read_record(res.run_dir / "gather.csv")
    assert {"plc_state", "plc_scan", "force_n"} <= set(g)
    running = g["plc_state"] == PlcState.RUNNING
    # gather.csv on the record's clock: the same scan, the same time
    assert np.allclose(g["time_s"][running], g["plc_scan"][running] * r.servo_period_s, atol=1e-9)


def test_lockstep_runs_on_the_pmac_are_bit_for_bit_the_same(tmp_path: Path) -> None:
    r = pmac_rig(*SHORT)
    a, _ = run_pmac(r, tmp_path / "a")
    b, _ = run_pmac(r, tmp_path / "b")

    def body(p: Path) -> list[str]:
        return [x for x in p.read_text().splitlines() if not x.startswith("# started")]

    assert body(a.run_dir / "force.csv") == body(b.run_dir / "force.csv")
    assert body(a.run_dir / "gather.csv") == body(b.run_dir / "gather.csv")


def test_a_run_completes_at_9600_baud_where_the_host_loop_is_refused(tmp_path: Path) -> None:
    r = pmac_rig(*SHORT, "pmac.baud=9600")
    res, _ = run_pmac(r, tmp_path, simulate=True)
    assert res.status == "completed" and res.comparison["agrees"], res.message
    with pytest.raises(ConfigError, match="pmac.baud"):
        run_pmac(rig(*SHORT, "pmac.baud=9600"), tmp_path / "host")
    # and a poll rate the link cannot carry is refused, naming the rate that fits
    with pytest.raises(ConfigError, match=r"experiment.poll_hz to at most \d"):
        run_pmac(pmac_rig(*SHORT, "pmac.baud=9600", "experiment.poll_hz=40"), tmp_path / "fast")


# ------------------------------------------------------------ how a run ends


def test_force_above_the_absolute_limit_is_killed_by_the_plc(tmp_path: Path) -> None:
    r = pmac_rig(*SHORT)
    plc = force_plc_for_rig(r)
    # the PLC's limit lowered under the force it presses, mid-run: the PLC kills on its own
    res, vp = run_pmac(r, tmp_path, at=300, fault=lambda vp: vp.pvars.__setitem__(int(plc.var("force_max_n")[1:]), 1.0))
    assert res.status == "tripped" and res.exit_code == EXIT_TRIPPED, res.message
    assert res.trip is not None and res.trip["reason"] == "force_absolute"
    assert "force PLC killed" in res.trip["description"]
    assert_ended(res, vp, "tripped", "force_absolute")
    assert vp.pvars[int(plc.var("state")[1:])] == PlcState.TRIP_FORCE
    # the record came back from the gather after the kill
    g = read_record(res.run_dir / "gather.csv")
    assert (g["plc_state"] == PlcState.TRIP_FORCE).any()


def test_travel_outside_the_soft_limits_is_killed_by_the_plc(tmp_path: Path) -> None:
    r = pmac_rig(*SHORT)
    plc = force_plc_for_rig(r)
    res, vp = run_pmac(r, tmp_path, at=300, fault=lambda vp: vp.pvars.__setitem__(int(plc.var("travel_max_mm")[1:]), 0.05))
    assert res.trip is not None and res.trip["reason"] == "travel_high", res.message
    assert_ended(res, vp, "tripped", "travel_high")


@pytest.mark.parametrize("action", ["retract", "kill"])
def test_a_host_that_goes_silent_is_caught_by_the_plcs_heartbeat(tmp_path: Path, action: str) -> None:
    r = pmac_rig(*SHORT, f"experiment.heartbeat_action={action}", "experiment.heartbeat_s=0.3", "experiment.jog_speed_mm_s=2")
    plc = force_plc_for_rig(r)
    def silent(vp: VirtualPmac) -> None:
        # the host stops for 1.5 s: no poll, no heartbeat; the PMAC runs on
        vp.advance(1.5)

    res, vp = run_pmac(r, tmp_path, at=200, fault=silent)
    assert res.status == "tripped" and res.trip is not None and res.trip["reason"] == "communication_lost", res.message
    assert "heartbeat" in res.trip["description"]
    assert_ended(res, vp, "tripped", "communication_lost")
    assert vp.pvars[int(plc.var("state")[1:])] == PlcState.TRIP_HEARTBEAT
    g = read_record(res.run_dir / "gather.csv")
    started = int(np.argmax(g["plc_state"] == PlcState.RUNNING))
    first = started + int(np.argmax(g["plc_state"][started:] != PlcState.RUNNING))
    t_lost = float(g["time_s"][first])
    acted = g["plc_state"][first]
    if action == "kill":
        assert acted == PlcState.TRIP_HEARTBEAT
    else:
        assert acted == PlcState.RETRACTING
        # it retracted to the start position, then killed there
        killed = first + int(np.argmax(g["plc_state"][first:] == PlcState.TRIP_HEARTBEAT))
        assert killed > first
        assert g[f"actual_position_{r.pmac.motor}_mm"][killed] == pytest.approx(r.experiment.start_position_mm, abs=0.006)
        assert vp.axis.last["position_mm"] == pytest.approx(r.experiment.start_position_mm, abs=0.01)
    # within the heartbeat limit (and a poll and a gather period) of the last heartbeat
    rec = read_record(res.run_dir / "force.csv")
    last_poll_t = float(rec["time_s"][rec["cycle"] <= 200][-1])
    assert t_lost <= last_poll_t + 0.1 + 0.3 + 2 * r.force_loop_period_s


def test_a_corrupted_poll_reply_trips_kills_and_keeps_the_record(tmp_path: Path) -> None:
    r = pmac_rig(*SHORT, "pmac.motor=2")
    res, vp = run_pmac(r, tmp_path, at=150, fault=lambda vp: vp.faults.corrupt_next())
    assert vp.faults.fired == ["corrupt"]
    assert res.trip is not None and res.trip["reason"] == "communication_lost", res.message
    assert res.motor_killed is True
    rec = assert_ended(res, vp, "tripped", "communication_lost")
    # the record is the gather: it was read after the kill
    assert len(rec["cycle"]) >= 150


def test_a_stop_request_retracts_then_kills(tmp_path: Path) -> None:
    r = pmac_rig(*SHORT)
    stop = threading.Event()
    res, vp = run_pmac(r, tmp_path, at=200, fault=lambda vp: stop.set(), stop=stop)
    assert res.status == "stopped" and res.exit_code == 130, res.message
    assert res.trip is not None and res.trip["reason"] == "stopped" and res.trip.get("retracted")
    assert_ended(res, vp, "stopped", "stopped")
    assert vp.axis.last["position_mm"] == pytest.approx(r.experiment.start_position_mm, abs=0.01)


def test_a_program_the_pmac_does_not_list_back_is_refused_before_anything_moves(tmp_path: Path) -> None:
    r = pmac_rig(*SHORT)

    class Garbled(VirtualPmac):
        def plc_lines(self, n: int | None) -> list[str]:
            lines = super().plc_lines(n)
            return [*lines[:3], "P1=2", *lines[4:]]

    vp = Garbled(r, realtime=False)
    res, vp = run_pmac(r, tmp_path, vp=vp)
    assert res.status == "tripped" and res.trip is not None and res.trip["reason"] == "controller_fault", res.message
    assert "LIST PLC 0: line 4" in res.trip["detail"]
    assert res.trip["phase"] == "configure"
    assert vp.axis.mode == "killed" and abs(float(vp.axis.last["position_mm"])) < 1e-3


# ------------------------------------------------------------ kill -9 and recover


def _forcectl(*args: str) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "MPLBACKEND": "Agg"}
    return subprocess.Popen([sys.executable, "-m", "forcectl", *args], cwd=ROOT, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)


def test_kill_9_of_the_host_loses_nothing_and_recover_completes_the_run(tmp_path: Path) -> None:
    sets = ["--set", "experiment.duration_s=6", "--set", "experiment.heartbeat_s=0.3"]
    server = _forcectl("virtual-pmac", RIG, *sets)
    try:
        assert server.stdout is not None
        first = server.stdout.readline()
        assert first.startswith("/dev/") and len(first.split()) == 1, first
        pty = first.strip()
        d = tmp_path / "run"
        host = _forcectl("run", RIG, "--port", pty, "--no-compare", "--quiet", "--run-dir", str(d), *sets)
        # into the force loop, then kill -9: no handler runs, no footer is written
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            # meta.json gets the gather's setup just before positioning
            m = json.loads((d / "meta.json").read_text()) if (d / "meta.json").exists() else {}
            if "gather" in m:
                break
            time.sleep(0.05)
        else:
            pytest.fail(f"the run never set its gather up: {host.communicate(timeout=10)}")
        time.sleep(2.5)
        assert host.poll() is None, host.communicate()
        os.killpg(host.pid, signal.SIGKILL)
        host.communicate(timeout=10)
        killed_at = time.monotonic()
        assert json.loads((d / "meta.json").read_text())["status"] == "running"
        # the PMAC alone: the PLC sees no heartbeat, retracts and kills within the limit
        r = rig(controller="pmac")
        time.sleep(1.0)
        with PmacClient(pty, baudrate=r.pmac.baud, timeout=r.pmac.timeout_s) as c:
            st = c.status(r.pmac.motor)
            plc = force_plc_for_rig(r.with_overrides(["experiment.heartbeat_s=0.3"]))
            state = int(float(c.get(plc.var("state"))))  # type: ignore[arg-type]
            scan = int(float(c.get(plc.var("scan"))))  # type: ignore[arg-type]
            position = c.position(r.pmac.motor) / r.encoder_counts_per_mm
        assert time.monotonic() - killed_at < 3.0
        assert not st.amplifier_enabled and state == PlcState.TRIP_HEARTBEAT, (st, state)
        assert position == pytest.approx(r.experiment.start_position_mm, abs=0.01)
        assert 0 < scan
        # recover: the gather comes back, the folder is completed
        rec_proc = subprocess.run([sys.executable, "-m", "forcectl", "recover", str(d), "--port", pty, "--json"],
                                  cwd=ROOT, capture_output=True, text=True, timeout=120)
        assert rec_proc.returncode == 0, rec_proc.stderr
        out = json.loads(rec_proc.stdout)
        assert out["status"] == "tripped" and out["faults"][0]["reason"] == "communication_lost"
        end = footer(d / "force.csv")
        assert end["status"] == "tripped" and end["recovered"] and "heartbeat" in end["trip"]["description"]
        rec = read_record(d / "force.csv")
        assert len(rec["cycle"]) > 2.0 / r.force_loop_period_s and end["rows"] == len(rec["cycle"])
        assert np.array_equal(rec["cycle"], np.arange(len(rec["cycle"])))
        m = json.loads((d / "meta.json").read_text())
        assert m["status"] == "tripped" and m["recovered"]["plc_state"] == PlcState.TRIP_HEARTBEAT
        assert (d / "summary.json").exists() and (d / "gather.csv").exists()
        # a second recover has nothing to do: a clear error, exit 2
        again = subprocess.run([sys.executable, "-m", "forcectl", "recover", str(d), "--port", pty],
                               cwd=ROOT, capture_output=True, text=True, timeout=60)
        assert again.returncode == 2 and "nothing to recover" in again.stderr and "Traceback" not in again.stderr
    finally:
        server.terminate()
        server.communicate(timeout=10)


# ------------------------------------------------------------ the spring law


SPRING = ("force_loop.law=spring", "spring_law.k_v_n_per_mm=100", "experiment.start_position_mm=0.18")


def test_the_simulated_spring_law_is_x_start_plus_the_force_error_over_k_v() -> None:
    r = pmac_rig(*SPRING, "force_sensor.gain=1.4")
    c = forcectl.sim.simulate(r, duration_s=1.0).columns
    at = c["force_update"].astype(bool)
    want = 0.18 + (c["reference_n"][at] - c["force_measured_n"][at]) / 100.0
    np.testing.assert_allclose(c["position_command_mm"][at], want, rtol=0, atol=1e-12)


@pytest.mark.parametrize("controller", ["pmac", "host"])
def test_the_spring_law_run_agrees_with_its_simulation(tmp_path: Path, controller: str) -> None:
    r = rig(*SPRING, "experiment.duration_s=2", controller=controller)
    res, vp = run_pmac(r, tmp_path, simulate=True)
    assert res.status == "completed", res.message
    c = res.comparison
    assert c["rms_pct_of_step"] <= 2.0 and c["final_value_pct_of_step"] <= 2.0, c
    # a P law keeps an error: it settles between the spring's and the contact's pull
    assert 1.5 < res.metrics["final_value"] < 2.5
    if controller == "pmac":
        assert meta(res.run_dir)["pmac_setup"]["force_plc"]["law"] == "spring"


@pytest.mark.parametrize(("k_v", "stable"), [(100.0, True), (30.0, True), (20.0, False)])
def test_design_checks_the_spring_laws_loop_gain_against_the_sampled_limit(k_v: float, stable: bool) -> None:
    from forcectl.design.spring import spring_law_check

    r = pmac_rig(*SPRING[:1], f"spring_law.k_v_n_per_mm={k_v}", "experiment.start_position_mm=0.18")
    c = spring_law_check(r)
    assert c is not None
    assert c["loop_gain"] == pytest.approx(233.0 / k_v)
    assert c["stable"] is stable
    # independently of the limit search: the sampled P loop's poles at K, with the PLC's delay
    from forcectl.design import force_loop_model

    poles = force_loop_model(r, output_delay=True).closed_loop_poles(c["loop_gain"], 0.0, "backward_euler")
    # (a PI of zero 0 keeps its integrator's pole at z = 1, cancelled by its zero there: not the P law's)
    poles = poles[np.abs(poles - 1.0) > 1e-6]
    assert (float(np.max(np.abs(poles))) < 1.0) is stable
    # the limit is the P loop's (zero 0) with the PLC's delay: between the host's and none
    host = spring_law_check(r.with_overrides(["force_loop.location=host"]))
    assert host is not None and host["stability_limit_loop_gain"] < c["stability_limit_loop_gain"] < 11.7


def test_the_record_starts_at_cycle_0_whatever_the_gathers_phase_against_the_start(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # in real time the gather's start and the PLC's land on servo cycles the
    # link decides: hold the gather's first sample 0..9 cycles before the
    # loop's start (the gather period is one force-loop step, 10 cycles)
    from forcectl.data import read_data
    from forcectl.experiment.preflight import force_loop_cycles

    r = pmac_rig(*SHORT, "pmac.motor=2", "force_sensor.gain=1.6")
    first_scans = set()
    start = PmacClient.start_gather
    for shift in range(10):
        vp = VirtualPmac(r, realtime=False, faults=OneShotFaults())

        def start_then_wait(self: PmacClient, _shift: int = shift, _vp: VirtualPmac = vp) -> None:
            start(self)
            _vp.advance(_shift * r.servo_period_s)

        monkeypatch.setattr(PmacClient, "start_gather", start_then_wait)
        res, _ = run_pmac(r, tmp_path / str(shift), vp=vp)
        assert res.status == "completed", res.message
        rec = read_record(res.run_dir / "force.csv")
        assert np.array_equal(rec["cycle"], np.arange(force_loop_cycles(r))), (shift, rec["cycle"][:3])
        g = read_data(res.run_dir / "gather.csv")
        running = np.flatnonzero(np.asarray(g["plc_state"]) != 0)
        first_scans.add(int(np.asarray(g["plc_scan"])[running[0]]))
    # every phase was seen, the one where a sample falls on the start's own scan too
    assert first_scans == set(range(1, 11)), first_scans
