"""forcectl's kernels called from Python, against the usual Python peers.

(a) One PID step: ``forcectl.Pid.step`` versus ``simple_pid.PID.__call__``,
    both configured to compute the same law (checked to agree first), ns per
    call as the median of timeit repeats taken alternately; the batch path
    ``Pid.step_batch`` per sample next to it.
(b) Filtering: ``forcectl.sosfilt(sos, x)`` versus ``scipy.signal.sosfilt(sos,
    x)`` on 1e5 and 1e6 samples through Butterworth low-passes of order 2, 4,
    ..., 16 (1 to 8 sections, ``scipy.signal.butter(..., output="sos")``),
    and on 1e7 samples at orders 4 and 8, checked to agree to 1e-12 first,
    ms as the median of alternating repeats; the lowest ratio is printed
    last.

Wall-clock medians on a shared machine: read the ratios, not the absolute
times; the load average is printed at the start and at the end. Nothing is
asserted about time (the agreement checks are about results). Run from the
repository root:

    .venv/bin/python benches/python_peers.py [--quick]
"""

from __future__ import annotations

import argparse
import gc
import importlib.metadata
import os
import platform
import statistics
import subprocess
import time
import timeit
from collections.abc import Callable
from pathlib import Path

import numpy as np
import scipy.signal
import simple_pid

import forcectl
from _machine import cpu_name
from forcectl import _native

ROOT = Path(__file__).resolve().parents[1]
# The paper's position PID (V per mm) at the servo rate, into the ±24 V rails.
KP, KI, KD = 160.0, 20.0, 0.8
DT = 442.7e-6
LIMITS = (-24.0, 24.0)
FS_HZ = 2260.0
CUTOFF_HZ = 500.0


def machine() -> str:
    cpu = cpu_name()
    return f"{cpu}, {os.cpu_count()} logical CPUs (shared), {platform.system()} {platform.release()}"


def commit() -> str:
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True, check=True)
        dirty = subprocess.run(["git", "status", "--porcelain", "rust"], cwd=ROOT, capture_output=True, text=True, check=True)
        return head.stdout.strip() + (" (+ uncommitted changes under rust/)" if dirty.stdout.strip() else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def load() -> str:
    one, five, fifteen = os.getloadavg()
    return f"load average {one:.2f}, {five:.2f}, {fifteen:.2f}"


def versions() -> str:
    so = Path(_native.__file__)
    built = time.strftime("%Y-%m-%d %H:%M", time.localtime(so.stat().st_mtime))
    return (
        f"python {platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}, "
        f"simple-pid {importlib.metadata.version('simple-pid')}, forcectl {forcectl.__version__} "
        f"(native module built {built}), commit {commit()}"
    )


def alternate(fns: dict[str, Callable[[], object]], repeat: int) -> dict[str, list[float]]:
    """Time each callable once per round, round after round, so that all of
    them see the same drifting load; seconds per call of ``fn``."""
    times: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(repeat):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    return times


# -- (a) one PID step ---------------------------------------------------------


def equivalent_pids() -> tuple[forcectl.Pid, simple_pid.PID]:
    """Two PIDs computing the same law.

    simple-pid's law: P on the error, the integral ``I += Ki·e·dt`` clamped to
    the output limits (its anti-windup), an unfiltered derivative on the
    measurement ``-Kd·Δy/dt`` (zero on the first call), the sum clamped to
    the output limits. ``sample_time=None`` makes it compute on every call
    and passing ``dt`` makes it use that step instead of the time between
    calls (it still reads ``time.monotonic()`` on every call; that is part of
    its call). forcectl's equivalent is backward Euler (the current error
    enters the integral at once), derivative on measurement without filter
    (no ``tf``), ``integral_limits`` equal to the output limits and
    ``anti_windup="none"`` (so the integral clamp is the only protection, as
    in simple-pid). The set point is an attribute of simple-pid's PID and an
    argument of ``Pid.step``.
    """
    ours = forcectl.Pid(KP, KI, KD, dt=DT, output_limits=LIMITS, integral_limits=LIMITS, anti_windup="none")
    peer = simple_pid.PID(KP, KI, KD, setpoint=0.5, sample_time=None, output_limits=LIMITS)
    return ours, peer


def check_pids(n: int = 20_000) -> float:
    """Largest output difference over a run that visits both rails and the
    linear range (the two round ``Ki·e·dt`` and ``Kd·Δy/dt`` differently,
    so they agree to rounding, not bit for bit)."""
    ours, peer = equivalent_pids()
    k = np.arange(n)
    y = 0.5 + 0.12 * np.sin(k * 0.013) + 0.04 * np.cos(k * 0.71)
    a = np.array([ours.step(0.5, float(v)) for v in y])
    b = np.array([peer(float(v), dt=DT) for v in y])
    worst = float(np.max(np.abs(a - b)))
    railed = np.mean(np.abs(a) == 24.0)
    if not (worst <= 1e-9 and 0.0 < railed < 1.0):
        raise SystemExit(f"the PIDs do not compute the same law: largest difference {worst:g} V, {railed:.0%} at the rails")
    # the batch path is the same law, bit for bit, state carried across calls
    fresh, _ = equivalent_pids()
    batch = np.concatenate([fresh.step_batch(np.full(m.size, 0.5), m) for m in np.array_split(y, 7)])
    if not np.array_equal(batch, a):
        raise SystemExit("Pid.step_batch in chunks differs from Pid.step sample by sample")
    return worst


def bench_pid(quick: bool) -> None:
    worst = check_pids()
    number = 20_000 if quick else 200_000
    repeat = 5 if quick else 15
    ours, peer = equivalent_pids()
    # a constant measurement 0.01 mm short of the set point: the same path
    # through both every call (the integral reaches its clamp early on in both)
    r, y = 0.5, 0.49

    def noop(setpoint: float, measurement: float) -> float:
        return setpoint

    timers = {
        "forcectl.Pid.step": timeit.Timer("f(r, y)", globals={"f": ours.step, "r": r, "y": y}),
        "simple_pid.PID.__call__": timeit.Timer("f(y, dt=dt)", globals={"f": peer, "y": y, "dt": DT}),
        "a Python function (call floor)": timeit.Timer("f(r, y)", globals={"f": noop, "r": r, "y": y}),
    }
    for t in timers.values():
        t.timeit(number // 10)  # warm up
    per_call: dict[str, list[float]] = {k: [] for k in timers}
    for _ in range(repeat):
        for name, t in timers.items():
            per_call[name].append(t.timeit(number) / number)
    med = {k: statistics.median(v) for k, v in per_call.items()}

    # the batch path: one call over a whole array
    n_batch = 100_000 if quick else 1_000_000
    rs = np.full(n_batch, r)
    k = np.arange(n_batch)
    ys = 0.5 + 0.12 * np.sin(k * 0.013)
    ys_list = ys.tolist()
    batch_pid, _ = equivalent_pids()
    loop_peer = simple_pid.PID(KP, KI, KD, setpoint=r, sample_time=None, output_limits=LIMITS)

    def peer_loop() -> None:
        for v in ys_list:
            loop_peer(v, dt=DT)

    bt = alternate({"batch": lambda: batch_pid.step_batch(rs, ys), "peer": peer_loop}, 3 if quick else 5)
    t_batch = statistics.median(bt["batch"]) / n_batch
    t_loop = statistics.median(bt["peer"]) / n_batch

    print(f"\n(a) one PID step, kp {KP:g} V/mm, ki {KI:g} V/(mm s), kd {KD:g} V s/mm, dt {DT * 1e6:.1f} us, +-24 V")
    print(f"    check: outputs agree to {worst:.1e} V over 20000 steps (both rails and the linear range)")
    print(f"    per call, median of {repeat} x {number} calls (timeit, taken alternately):")
    for name, v in med.items():
        lo, hi = min(per_call[name]) * 1e9, max(per_call[name]) * 1e9
        print(f"      {name:32s} {v * 1e9:8.1f} ns   ({lo:.1f}-{hi:.1f})")
    f, s = med["forcectl.Pid.step"], med["simple_pid.PID.__call__"]
    print(f"      ratio simple-pid / forcectl      {s / f:8.2f} x")
    print(f"    per sample over {n_batch} samples, median of {len(bt['batch'])}:")
    print(f"      forcectl.Pid.step_batch          {t_batch * 1e9:8.2f} ns")
    print(f"      simple-pid in a Python for loop  {t_loop * 1e9:8.1f} ns")
    print(f"      ratio                            {t_loop / t_batch:8.0f} x")


# -- (b) sosfilt ----------------------------------------------------------------


SOS_ORDERS = (2, 4, 6, 8, 10, 12, 14, 16)


def bench_sosfilt(quick: bool) -> None:
    sizes = (100_000, 1_000_000) if quick else (100_000, 1_000_000, 10_000_000)
    repeats = {100_000: 21, 1_000_000: 9, 10_000_000: 5}
    rng = np.random.default_rng(0)
    print(f"\n(b) sosfilt, Butterworth low-pass {CUTOFF_HZ:g} Hz at fs {FS_HZ:g} Hz, float64 white noise in")
    print(f"    {'order':>5} {'samples':>10} {'max |diff|':>11} {'forcectl ms':>12} {'scipy ms':>10} {'scipy/forcectl':>15}")
    ratios: dict[tuple[int, int], float] = {}
    for order in SOS_ORDERS:
        sos = scipy.signal.butter(order, CUTOFF_HZ, fs=FS_HZ, output="sos")
        for n in sizes:
            if n > 1_000_000 and order not in (4, 8):
                continue
            x = rng.standard_normal(n)
            # agree first: the same numbers, within 1e-12 (bit for bit is expected)
            y_ours = forcectl.sosfilt(sos, x)
            y_peer = scipy.signal.sosfilt(sos, x)
            np.subtract(y_ours, y_peer, out=y_ours)
            np.abs(y_ours, out=y_ours)
            diff = float(y_ours.max())
            del y_ours, y_peer
            if not diff <= 1e-12:
                raise SystemExit(f"forcectl.sosfilt and scipy.signal.sosfilt differ by {diff:g} (order {order}, n {n})")
            gc.collect()
            rep = 3 if quick else repeats[n]
            t = alternate({"ours": lambda s=sos, v=x: forcectl.sosfilt(s, v), "peer": lambda s=sos, v=x: scipy.signal.sosfilt(s, v)}, rep)
            t_ours, t_peer = statistics.median(t["ours"]), statistics.median(t["peer"])
            ratios[order, n] = t_peer / t_ours
            print(
                f"    {order:5d} {n:10.0e} {diff:11.1e} {t_ours * 1e3:12.3f} {t_peer * 1e3:10.3f} {t_peer / t_ours:15.2f}"
                f"   ({t_ours / n * 1e9:.2f} vs {t_peer / n * 1e9:.2f} ns/sample, median of {rep})"
            )
            del x
            gc.collect()
    (lo_order, lo_n), lo = min(ratios.items(), key=lambda kv: kv[1])
    print(f"    lowest scipy/forcectl: {lo:.2f} x (order {lo_order}, {lo_n:.0e} samples)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats and no 1e7 run (a smoke test, not a measurement)")
    args = ap.parse_args()
    print(f"machine: {machine()}")
    print(versions())
    print(f"start: {load()}")
    bench_pid(args.quick)
    bench_sosfilt(args.quick)
    print(f"\nend: {load()}")


if __name__ == "__main__":
    main()
