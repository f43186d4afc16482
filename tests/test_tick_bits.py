"""The simulation bit for bit: every column of runs over varied rigs hashes to
the digests stored in ``tests/data/tick_bits.json``.

The digests were computed from the native module of main before issue 14's
work on the physical tick's speed (``python tests/test_tick_bits.py --write``
writes them again: do that only for a change that is meant to alter the
simulation). A faster tick that changes one bit of one column, a NaN's
position included, fails here.
"""

from __future__ import annotations

import hashlib
import json
import sys
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import forcectl
from forcectl import _native
from forcectl.sim import build

ROOT = Path(__file__).resolve().parents[1]
DIGESTS = Path(__file__).resolve().parent / "data" / "tick_bits.json"
RIG = forcectl.load_rig(ROOT / "examples" / "paper-rig.toml")

# rig overrides for forcectl.sim.simulate: the paper's rig and what it leaves at 1 or 0
RIGS: dict[str, dict[str, Any]] = {
    "paper": {},
    "sensor_gain_offset": {"force_sensor.gain": 1.7, "force_sensor.offset_n": 0.3},
    "motor_3": {"pmac.motor": 3},
    "host_loop": {"force_loop.location": "host"},
    "saturating_step": {"reference.amplitude_n": 40.0},
    "no_displacement_sensor": {"displacement_sensor.enabled": False},
    "gap_gain_offset": {"displacement_sensor.gain": 2.5, "displacement_sensor.offset_mm": 0.05},
    "seed_7": {"simulation.seed": 7},
    "servo_i10": {"servo.i10": 5000000},
    "no_delay": {"servo.computation_delay_samples": 0},
    "current_and_slew": {"amplifier.current_limit_a": 4.0, "amplifier.slew_v_per_s": 20000.0,
                         "reference.amplitude_n": 20.0},
    "pid_filtered_integral": {"position_loop.derivative_filter_s": 0.0005, "position_loop.ki_v_per_mm_s": 50.0},
    "tustin_force_pi": {"force_loop.discretization": "tustin"},
    "identified_position_loop": {"position_loop.model": "identified", "position_loop.k_per_s": 19.5,
                                 "position_loop.a_rad_s": 23.4},
    "no_antialias_noise": {"antialias.enabled": False, "force_sensor.noise_rms_n": 0.0},
}


def _digest(cols: Mapping[str, Any]) -> dict[str, str]:
    """sha256 of each column's dtype, shape and bytes (NaN payloads and positions included)."""
    out = {}
    for k in sorted(cols):
        a = np.ascontiguousarray(np.asarray(cols[k]))
        h = hashlib.sha256(f"{a.dtype.str}{a.shape}".encode())
        h.update(a.tobytes())
        out[k] = h.hexdigest()
    return out


def _simulate(overrides: dict[str, Any], fidelity: str = "physical", **kw: Any) -> dict[str, str]:
    rig = RIG.with_overrides(overrides) if overrides else RIG
    res = forcectl.sim.simulate(rig, fidelity=fidelity, **kw)  # type: ignore[arg-type]
    return _digest(res.columns)


def _step_batch() -> dict[str, str]:
    # one cascade through the three drives and back, so the hand-overs run too
    c = _native.Cascade(build.cascade_config(RIG, "physical"))
    n = 1500
    ref = np.where(np.arange(n) < 300, 0.0, 8.0)
    parts = [c.step_batch(ref), c.step_batch(voltage=np.full(n, 0.4)), c.step_batch(position=np.full(n, 0.25)),
             c.step_batch(np.full(n, 3.0))]
    return _digest({k: np.concatenate([p[k] for p in parts]) for k in parts[0]})


def _pmac_axis() -> dict[str, str]:
    kw = {"fatal_following_error_mm": 0.0, "warning_following_error_mm": 0.01, "in_position_band_mm": 0.001}
    ax = _native.PmacAxis(build.cascade_config(RIG, "physical"), **kw)
    parts = []
    ax.hold()
    ax.jog(0.3, 2.0, 50.0)
    parts.append(ax.advance(1500))
    ax.follow(0.21, 0.05)
    parts.append(ax.advance(1500))
    ax.inject(encoder_offset_mm=0.002, extra_noise_rms_n=0.1)
    parts.append(ax.advance(500))
    ax.inject()
    ax.open_loop(0.5)
    parts.append(ax.advance(300))
    ax.set_command(0.1)
    parts.append(ax.advance(700))
    ax.stop(100.0)
    parts.append(ax.advance(500))
    assert all(p is not None for p in parts)
    return _digest({k: np.concatenate([p[k] for p in parts if p is not None]) for k in parts[0] or {}})


CASES: dict[str, Callable[[], dict[str, str]]] = {
    **{f"simulate/{name}": (lambda o=o: _simulate(o)) for name, o in RIGS.items()},
    "simulate/linear": lambda: _simulate({}, "linear"),
    "simulate/linear_gains": lambda: _simulate({"force_loop.loop_gain": 2.0, "force_loop.zero": 5.0}, "linear"),
    "simulate/voltage_drive": lambda: _simulate({}, voltage_v=np.where(np.arange(4000) < 2000, 1.0, -0.5)),
    "simulate/position_drive": lambda: _simulate({}, position_command_mm=np.full(4000, 0.23)),
    "cascade/step_batch": _step_batch,
    "pmac_axis/advance": _pmac_axis,
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_every_column_is_the_reference_bit_for_bit(case: str) -> None:
    want = json.loads(DIGESTS.read_text())[case]
    got = CASES[case]()
    assert got.keys() == want.keys()
    changed = [k for k in want if got[k] != want[k]]
    assert not changed, f"{case}: columns changed: {changed}"


def test_the_cases_differ_from_each_other() -> None:
    # each varied rig really varies the run: no two cases hash alike, but the
    # motor number, which is a PMAC address and not physics
    stored = json.loads(DIGESTS.read_text())
    assert stored.keys() == CASES.keys()
    same = {(a, b) for a in stored for b in stored if a < b and stored[a] == stored[b]}
    assert same == {("simulate/motor_3", "simulate/paper")}


if __name__ == "__main__" and sys.argv[1:] == ["--write"]:
    DIGESTS.parent.mkdir(exist_ok=True)
    DIGESTS.write_text(json.dumps({k: f() for k, f in CASES.items()}, indent=1, sort_keys=True) + "\n")
    print(f"wrote {DIGESTS}")
