"""The sweep's fast paths give today's numbers and today's errors (issue 14).

A sweep of the linear loop runs its points on the native LTI kernel, others
with a direct position-loop block on the stripped per-tick lanes, and motor
rigs on the full cascade; its Python side builds the points of a force-PI
grid from one base configuration. Each is held here to the per-tick
simulation of the same point (``simulate``: ``Cascade.step_batch`` and the
metrics of its record) and to the full rig validation, over rigs that differ
where the paper leaves a 1 or a 0; and the linear loop to an independent
reference, the same sampled loop run by ``scipy.signal.dlsim``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import forcectl
from forcectl.errors import ConfigError
from forcectl.sim import simulate, sweep
from forcectl.sim.build import cascade_config
from forcectl.sim.chunks import point_configs
from forcectl.sim.metrics import ACTUATOR_METRIC_KEYS, STEP_METRIC_KEYS

RIG = Path(__file__).resolve().parents[1] / "examples" / "paper-rig.toml"
IDENTIFIED = {"position_loop.model": "identified", "position_loop.k_per_s": 19.5, "position_loop.a_rad_s": 23.4}
METRICS = STEP_METRIC_KEYS + ACTUATOR_METRIC_KEYS


@pytest.fixture(scope="module")
def paper() -> forcectl.Rig:
    return forcectl.load_rig(RIG)


def bits(v: float) -> str:
    """The value to the bit (NaN as NaN)."""
    return "nan" if math.isnan(v) else float(v).hex()


def full_path(rig, points, fidelity):
    """What sweep_points did before issue 14: every point validated and built in full."""
    configs, index, errors = [], [], [None] * len(points)
    for i, p in enumerate(points):
        try:
            configs.append(cascade_config(rig.with_overrides(p), fidelity))
            index.append(i)
        except (ConfigError, ValueError) as e:
            errors[i] = str(e)
    return configs, index, errors


@pytest.mark.parametrize("fidelity", ["linear", "physical"])
def test_grid_points_are_the_full_validation_with_its_errors(paper, fidelity):
    period = paper.force_loop_period_s
    zeros = [0.0, 0.5, 3, 2.5, -1.0, math.nan, math.inf, 2.0 / period, 0.999 * 2.0 / period, True, "3"]
    gains = [0.5, 4, 6.0, 0.0, -2.0, 2.0**16, 65535.0, math.nan, None]
    points = [{"force_loop.zero": z, "force_loop.loop_gain": k} for z in zeros for k in gains]
    points += [{"force_loop.zero": 1.5}, {"force_loop.loop_gain": 2.0}, {}, {"force_loop.loop_gain": -1}]
    got = point_configs(paper, points, fidelity)
    want = full_path(paper, points, fidelity)
    assert got == want
    errors = got[2]
    assert sum(e is None for e in errors) > 20 and sum(e is not None for e in errors) > 40
    # a refused value is refused in one line naming the key and the value
    bad = errors[points.index({"force_loop.zero": -1.0, "force_loop.loop_gain": 0.5})]
    assert bad is not None and "force_loop.zero" in bad and "-1" in bad and "\n" not in bad


def test_other_keys_and_other_pi_forms_are_built_in_full(paper):
    # another key among the points, and a rig whose PI is given as Kp and Ki
    # (an override of the zero then replaces Ki: the file's alternatives)
    mixed = [{"force_loop.zero": 2.0, "contact.stiffness_n_per_mm": s} for s in (150.0, -3.0)]
    mixed += [{"force_loop.zero": 4.0}]
    assert point_configs(paper, mixed, "linear") == full_path(paper, mixed, "linear")
    kpki = paper.with_overrides({"force_loop.kp_mm_per_n": 0.01, "force_loop.ki_mm_per_n_s": 0.03})
    points = [{"force_loop.zero": z, "force_loop.loop_gain": k} for z in (1.0, 3.0, -1.0) for k in (2.0, 5.0)]
    got = point_configs(kpki, points, "linear")
    assert got == full_path(kpki, points, "linear")


def varied_rigs(paper):
    """Rigs off the paper's ones and zeros, with the fidelity each is swept at."""
    lin = paper.with_overrides(IDENTIFIED)
    return [
        # the linear loop (the LTI kernel): the identified G_PC, the rig's
        # 4-state PD loop, another servo period and divisor, stiffness, start
        (lin, "linear"),
        (paper, "linear"),
        (lin.with_overrides({"servo.i10": 2000000, "force_loop.decimation": 7, "contact.stiffness_n_per_mm": 150.0}),
         "linear"),
        (lin.with_overrides({"experiment.start_position_mm": 0.05}), "linear"),
        # an identified loop in the physical fidelity (the generic lanes):
        # one-way contact, filter, noise, A/D, sensor gain and offset, the
        # loop on the host (one period of output delay) and on the PMAC
        (lin.with_overrides({"force_sensor.gain": 2.5, "force_sensor.offset_n": 0.05, "force_loop.location": "host"}),
         "physical"),
        (lin.with_overrides({"force_sensor.adc_bits": 10, "force_sensor.adc_range_n": 6.0, "antialias.enabled": False}),
         "physical"),
        # the motor (the full cascade): limits acting at a large loop gain
        (paper.with_overrides({"amplifier.voltage_limit_v": 1.0}), "physical"),
    ]


def test_every_point_of_a_sweep_is_its_single_run_bit_for_bit(paper):
    grid = {"force_loop.zero": [1.0, 6.0], "force_loop.loop_gain": [2.0, 5.5]}
    saturated = False
    for rig, fidelity in varied_rigs(paper):
        res = sweep(rig, grid, duration_s=1.5, fidelity=fidelity, progress=False)
        assert all(e is None for e in res.errors.flat)
        for i, z in enumerate(grid["force_loop.zero"]):
            for j, k in enumerate(grid["force_loop.loop_gain"]):
                one = simulate(
                    rig.with_overrides({"force_loop.zero": z, "force_loop.loop_gain": k}), duration_s=1.5,
                    fidelity=fidelity,
                ).metrics()
                for key in METRICS:
                    assert bits(res[key][i, j]) == bits(one[key]), (rig.overrides, fidelity, z, k, key)
                saturated |= one["saturation_time_s"] > 0
    assert saturated  # the limits did act somewhere


def test_the_linear_sweep_is_the_sampled_loop_of_scipy(paper):
    # independent of the cascade: Figure 5 sampled by hand. The block
    # 19.5/(s + 23.4) under ZOH over the servo period T, F = k x, and the
    # backward-Euler PI u[n] = u[n-1] + Kp (e[n] - e[n-1]) + Ki Tf e[n] every
    # D ticks, as one discrete state-space system driven by the reference
    # (states x, u, e[n-1]) run by scipy.signal.dlsim at the force-loop rate
    # with the block's D-tick ZOH step; the servo ticks in between follow
    # from x by the one-tick step.
    signal = pytest.importorskip("scipy.signal")
    rig = paper.with_overrides(IDENTIFIED)
    duration = 3.0
    zero, gain = 8.0, 5.0
    res = sweep(rig, {"force_loop.zero": [zero], "force_loop.loop_gain": [gain]}, duration_s=duration,
                fidelity="linear", progress=False)
    t_servo = rig.servo_period_s
    d = rig.force_loop_decimation
    tf = d * t_servo
    k_spring = rig.contact.stiffness_n_per_mm
    kp = gain / k_spring
    ki = kp * zero
    a, b = 23.4, 19.5
    phi1 = math.exp(-a * t_servo)
    phid = phi1**d
    gamd = b / a * (1.0 - phid)
    # x[n+1] = phid x + gamd u[n];  u[n] = u[n-1] + Kp (e[n] - e[n-1]) + Ki Tf e[n],  e[n] = r - k x[n]
    # state s = (x, u[n-1], e[n-1]), input r
    c1 = kp + ki * tf
    a_d = np.array(
        [
            [phid - gamd * c1 * k_spring, gamd, -gamd * kp],
            [-c1 * k_spring, 1.0, -kp],
            [-k_spring, 0.0, 0.0],
        ]
    )
    b_d = np.array([[gamd * c1], [c1], [1.0]])
    c_d = np.array([[1.0, 0.0, 0.0], [-c1 * k_spring, 1.0, -kp]])  # x and u[n]
    n = int(round(duration / t_servo))
    periods = -(-n // d)
    _, out, _ = signal.dlsim((a_d, b_d, c_d, np.array([[0.0], [c1]]), tf), np.full(periods, 5.0))
    x_n, u_n = out[:, 0], out[:, 1]
    x = np.empty(periods * d)
    for j in range(d):
        x[j::d] = x_n * phi1**j + u_n * b / a * (1.0 - phi1**j)
    force = k_spring * x[:n]
    t = np.arange(n) * t_servo
    want = forcectl.sim.metrics.step_metrics(t, force, t0_s=0.0, y0=0.0, r0=0.0, r1=5.0,
                                              final_window_s=min(0.5, max(0.1, 0.1 * n * t_servo)))
    for key in ("rise_time_s", "rise_time_10_90_s", "settling_time_s", "overshoot_pct", "peak_value", "final_value"):
        assert float(res[key][0, 0]) == pytest.approx(want[key], rel=1e-9, abs=1e-12), key
    assert 0.02 < want["rise_time_s"] < 1.0 and math.isfinite(want["settling_time_s"])
