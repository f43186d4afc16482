"""Cycle timing of the host loop: ``forcectl._native.FixedRateClock`` against
the usual naive loop, same workload, same statistics (issue 5).

For each period (the paper's force loop, 10 servo cycles = 4.45 ms, and the
PMAC servo rate, 2.26 kHz = 442.5 us) the script runs ``--cycles`` cycles of
each loop with a small per-cycle workload representative of the host loop
(one ``Pid.step`` of the force PI and one ``Supervisor.check``), in
``--chunks`` alternating chunks (clock, naive, clock, ...), so that both
see the same drifting load of a shared machine, and reports for each:
period p50/p99/max, latency (wake-up minus deadline) p50/p99/max, missed
deadlines, and the CPU time the process used per second of wall time.

* ``FixedRateClock(period_s)``: absolute deadlines ``t0 + k·T`` on the
  monotonic clock; it sleeps until ``spin_s`` (default 0.3 ms) before the
  deadline, then spins.
* The naive peer: ``time.sleep(deadline - time.monotonic())`` to the same
  absolute deadlines ``t0 + k·T`` on ``time.monotonic()``.
* For reference, ``FixedRateClock(period_s, spin_s=0)``: the same clock
  sleeping all the way to the deadline (what spinning buys, and costs).

The number of runnable tasks on the machine (``procs_running`` in
``/proc/stat``, this process included) is sampled every 50 cycles and its
mean reported with each loop: a one-minute load average lags the bursts of
the other jobs on a shared machine, and the tails follow them.

Both are accounted by the rule of ``rust/src/clock.rs`` (``Schedule``),
mirrored here for the peer: when a wait starts more than one period past a
deadline, that deadline is skipped and counted as missed, up to the first
deadline still within a period; the deadline served is missed too when it is
served more than half a period late; latency is ``max(woke - deadline, 0)``,
the period the time since the previous wake-up (the first: since the start);
percentiles by the nearest rank. The same Python code computes the
statistics of both from the per-cycle histories (and is checked against the
clock's own ``stats()``).

Nothing is asserted about time. Run from the repository root:

    .venv/bin/python benches/clock_timing.py [--cycles 2000] [--chunks 4]
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import forcectl
from _machine import cpu_name
from forcectl import _native

ROOT = Path(__file__).resolve().parents[1]
PERIODS = (("force loop, 10 servo cycles", 4.45e-3), ("servo rate, 2.26 kHz", 1.0 / 2260.0))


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


def percentile(v: np.ndarray, q: float) -> float:
    """Nearest rank, as ``clock.rs``: the ``ceil(q·n)``-th smallest."""
    if v.size == 0:
        return math.nan
    s = np.sort(v)
    rank = math.ceil(q * v.size)
    return float(s[min(max(rank, 1), v.size) - 1])


@dataclass
class Run:
    periods: list[float] = field(default_factory=list)
    latencies: list[float] = field(default_factory=list)
    misses: int = 0
    cpu_s: float = 0.0
    wall_s: float = 0.0
    runnable: list[int] = field(default_factory=list)

    def stats(self) -> dict[str, float]:
        p, lat = np.asarray(self.periods), np.asarray(self.latencies)
        return {
            "cycles": p.size,
            "misses": self.misses,
            "period_p50_s": percentile(p, 0.50),
            "period_p99_s": percentile(p, 0.99),
            "period_max_s": percentile(p, 1.0),
            "latency_p50_s": percentile(lat, 0.50),
            "latency_p99_s": percentile(lat, 0.99),
            "latency_max_s": percentile(lat, 1.0),
            "cpu": self.cpu_s / self.wall_s,
            "runnable": float(np.mean(self.runnable)) if self.runnable else math.nan,
        }


def runnable() -> int:
    """Tasks running or ready to run right now, this one included."""
    try:
        with open("/proc/stat") as f:
            for line in f:
                if line.startswith("procs_running"):
                    return int(line.split()[1])
    except OSError:
        pass
    return -1


class Workload:
    """One host-loop cycle's computation: the force PI (paper: Kp = 3/233
    mm/N, zero 2 rad/s) on a force reading near its 5 N set point, and the
    supervisor's checks. The deadline-miss trip is off, so that a late loop
    keeps doing the same work (a tripped supervisor returns at once)."""

    def __init__(self, period_s: float) -> None:
        kp = 3.0 / 233.0
        self.pid = forcectl.Pid(kp, 2.0 * kp, dt=period_s, output_limits=(-2.0, 2.0))
        self.sup = _native.Supervisor(
            force_max_n=15.0,
            force_margin_n=2.0,
            force_margin_pct=20.0,
            position_min_mm=-1.0,
            position_max_mm=5.0,
            following_error_max_mm=math.inf,
            stale_samples=20,
            max_consecutive_misses=0,
        )
        self.k = 0

    def __call__(self, consecutive_misses: int) -> None:
        self.k += 1
        raw = float(16384 + (self.k * 7) % 13)  # an A/D code that moves
        force = raw * (50.0 / 32768.0) - 20.0
        position = 1.0 + self.pid.step(5.0, force)  # mm, from a start 1 mm in
        if self.sup.check(force, 5.0, position, 0.0, raw, consecutive_misses) is not None:
            raise RuntimeError(f"the supervisor tripped on the benchmark's workload: {self.sup.tripped}")


def run_clock(period_s: float, cycles: int, run: Run, spin_s: float | None = None) -> None:
    work = Workload(period_s)
    c0, w0 = time.process_time(), time.perf_counter()
    clock = _native.FixedRateClock(period_s) if spin_s is None else _native.FixedRateClock(period_s, spin_s)
    missed_sum = 0
    for i in range(cycles):
        _k, _deadline, _woke, _latency, _period, missed = clock.wait()
        missed_sum += missed
        work(clock.consecutive_misses)
        if i % 50 == 0:
            run.runnable.append(runnable())
    run.cpu_s += time.process_time() - c0
    run.wall_s += time.perf_counter() - w0
    periods, latencies = clock.history()
    run.periods.extend(periods.tolist())
    run.latencies.extend(latencies.tolist())
    # the statistics computed here are the clock's own
    own = clock.stats()
    mine = Run(periods.tolist(), latencies.tolist(), missed_sum, 1.0, 1.0).stats()
    for key in ("cycles", "misses", "period_p50_s", "period_p99_s", "period_max_s", "latency_p50_s", "latency_p99_s", "latency_max_s"):
        if own[key] != mine[key]:
            raise SystemExit(f"the statistics here differ from FixedRateClock.stats(): {key} {mine[key]} != {own[key]}")
    run.misses += int(own["misses"])


def run_naive(period_s: float, cycles: int, run: Run) -> None:
    """``time.sleep`` to absolute deadlines on ``time.monotonic()``, with the
    skip and miss accounting of ``clock.rs`` (``Schedule.next``/``woke``)."""
    work = Workload(period_s)
    c0, w0 = time.process_time(), time.perf_counter()
    mono = time.monotonic
    sleep = time.sleep
    t0 = mono()
    k = 0
    last_wake = 0.0
    run_len = 0
    for i in range(cycles):
        now = mono() - t0
        k += 1
        skipped = 0
        while now > period_s * k + period_s:
            k += 1
            skipped += 1
        deadline = period_s * k
        ahead = deadline - now
        if ahead > 0.0:
            sleep(ahead)
        woke = mono() - t0
        latency = max(woke - deadline, 0.0)
        missed = skipped + (latency > 0.5 * period_s)
        run.periods.append(woke - last_wake)
        run.latencies.append(latency)
        last_wake = woke
        run.misses += missed
        run_len = run_len + 1 if missed else 0
        work(run_len)
        if i % 50 == 0:
            run.runnable.append(runnable())
    run.cpu_s += time.process_time() - c0
    run.wall_s += time.perf_counter() - w0


def us(s: float) -> str:
    return f"{s * 1e6:9.1f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=2000, help="cycles of each loop per period")
    ap.add_argument("--chunks", type=int, default=4, help="alternating chunks the cycles are split into")
    args = ap.parse_args()
    print(f"machine: {machine()}")
    print(f"python {platform.python_version()}, numpy {np.__version__}, forcectl {forcectl.__version__}, commit {commit()}")
    print(f"start: {load()}")
    per_chunk = max(1, args.cycles // args.chunks)
    for label, period in PERIODS:
        clock, naive, no_spin = Run(), Run(), Run()
        for _ in range(args.chunks):
            run_clock(period, per_chunk, clock)
            run_naive(period, per_chunk, naive)
            run_clock(period, per_chunk, no_spin, spin_s=0.0)
        a, b, c = clock.stats(), naive.stats(), no_spin.stats()
        print(f"\n{label}: period {period * 1e3:.4f} ms, {a['cycles']} cycles each in {args.chunks} alternating chunks ({load()})")
        print(
            f"    {'':37s} {'period p50':>10} {'p99':>9} {'max':>9} {'latency p50':>12} {'p99':>9} {'max':>9}"
            f" {'misses':>7} {'CPU':>5} {'runnable':>8}"
        )
        rows = (
            ("FixedRateClock (sleep + 0.3 ms spin)", a),
            ("time.sleep to monotonic deadlines", b),
            ("FixedRateClock(spin_s=0), sleep only", c),
        )
        for name, s in rows:
            print(
                f"    {name:37s} {us(s['period_p50_s']):>10} {us(s['period_p99_s'])} {us(s['period_max_s'])}"
                f" {us(s['latency_p50_s']):>12} {us(s['latency_p99_s'])} {us(s['latency_max_s'])}"
                f" {s['misses']:7d} {s['cpu'] * 100:4.0f}% {s['runnable']:8.2f}"
            )
        ratio = b["latency_p99_s"] / a["latency_p99_s"] if a["latency_p99_s"] > 0 else math.inf
        print(f"    times in us; ratio of p99 latency, naive / FixedRateClock: {ratio:.1f} x")
    print(f"\nend: {load()}")


if __name__ == "__main__":
    main()
