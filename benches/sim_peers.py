"""forcectl.sim against python-control on the same loop and the same runs.

1. A 1000-point sweep of 3 s runs of the paper's Figure 5 loop (force PI ->
   G_PC = 19.5/(s + 23.4) -> 233 N/mm spring, unity sensor; the rig's
   linear fidelity with the identified G_PC), a 40 x 25 grid over the PI zero
   (0.5..20 rad/s) and the loop gain (0.5..6): ``forcectl.sim.sweep``
   (Rust, all cores, step and actuator metrics per point) versus
   ``control.forced_response`` of the same closed loop, point by point, on
   the same servo-rate time grid (6777 samples of 442.7 us), the system
   built per point as a user would (and, for reference, the same sweep of
   the rig file as shipped, whose G_PC is its PD loop, 4 states). The peer
   simulates the continuous loop
   (forcectl the sampled one): the same block diagram and the same number
   of output samples. The peer's time is given without and with
   ``control.step_info`` on each response (the sweep's metrics).
2. One physical run of the rig file (``simulate(rig)``, 6 s: motor,
   contact, filter, A/D, encoder, limits) versus one ``forced_response`` of
   the continuous Figure 5 loop over the same 6 s grid.

Wall-clock medians; the machine is shared, so read the ratios, not the
absolute times (the sweep is timed again after every tenth of the peer's
runs, so both sides see the same drifting load). Nothing here is asserted. Run from the repository root:

    .venv/bin/python benches/sim_peers.py [--peer-runs N]

``--peer-runs`` (default 1000) times fewer python-control runs and scales
the time up to 1000 (said so in the output).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
from pathlib import Path

import control as ct
import numpy as np

import forcectl
from _machine import cpu_name
from forcectl.sim import simulate, sweep

RIG = Path(__file__).resolve().parents[1] / "examples" / "paper-rig.toml"
K_SPRING = 233.0


def figure5(loop_gain: float, zero: float) -> ct.TransferFunction:
    kp = loop_gain / K_SPRING
    s = ct.tf("s")
    return ct.feedback((kp + kp * zero / s) * ct.tf([19.5], [1.0, 23.4]) * K_SPRING, 1)




def median_time(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--peer-runs", type=int, default=1000, help="python-control runs to time (scaled to 1000)")
    ap.add_argument("--repeat", type=int, default=3, help="repetitions of the forcectl sweep (median)")
    args = ap.parse_args()

    print(f"machine: {cpu_name()}, {os.cpu_count()} logical CPUs (shared), {platform.system()} {platform.release()}")
    print(
        f"python {platform.python_version()}, numpy {np.__version__}, control {ct.__version__}, forcectl {forcectl.__version__}"
    )

    rig = forcectl.load_rig(RIG).with_overrides(
        {"position_loop.model": "identified", "position_loop.k_per_s": 19.5, "position_loop.a_rad_s": 23.4}
    )
    zs = np.linspace(0.5, 20.0, 40)
    ks = np.linspace(0.5, 6.0, 25)
    grid = {"force_loop.zero": zs, "force_loop.loop_gain": ks}
    duration = 3.0
    dt = rig.servo_period_s
    n = int(round(duration / dt))
    t = np.arange(n) * dt
    points = [(k, z) for z in zs for k in ks]
    assert len(points) == 1000

    # -- 1. the sweep
    sweep(rig, {"force_loop.zero": zs[:2]}, duration_s=duration, fidelity="linear", progress=False)  # warm up
    res = None

    def run_sweep(threads=None):
        nonlocal res
        res = sweep(rig, grid, duration_s=duration, fidelity="linear", progress=False, threads=threads)

    # The load of a shared machine drifts over the peer's minute or two: time
    # the sweep before the peer and again after every tenth of its runs, and
    # take the median of all of those.
    sweep_times = [median_time(run_sweep, args.repeat)]
    sweep_times_1 = [median_time(lambda: run_sweep(threads=1), args.repeat)]
    assert res is not None and res.shape == (40, 25)
    assert all(e is None for e in res.errors.flat)

    m = min(args.peer_runs, len(points))
    picked = np.unique(np.linspace(0, len(points) - 1, m).round().astype(int))  # spread over the grid
    m = picked.size
    u = np.full(n, 5.0)
    t_fr = 0.0
    t_info = 0.0
    rise = []
    every = max(1, m // 10)
    for done, (k, z) in enumerate(points[i] for i in picked):
        if done and done % every == 0:
            sweep_times.append(median_time(run_sweep, 1))
            sweep_times_1.append(median_time(lambda: run_sweep(threads=1), 1))
        t0 = time.perf_counter()
        resp = ct.forced_response(figure5(k, z), T=t, U=u)
        t1 = time.perf_counter()
        try:
            r90 = ct.step_info(np.asarray(resp.outputs), T=t, yfinal=5.0)["RiseTime"]
        except IndexError:  # python-control's step_info cannot say "never reached 90 %"
            r90 = float("nan")
        t2 = time.perf_counter()
        t_fr += t1 - t0
        t_info += t2 - t1
        rise.append(r90)
    t_sweep = statistics.median(sweep_times)
    t_sweep_1 = statistics.median(sweep_times_1)
    scale = len(points) / m
    t_peer = t_fr * scale
    t_peer_info = (t_fr + t_info) * scale
    # the two agree on what they computed (10-90 % rise, sampled vs continuous loop)
    ours = res["rise_time_10_90_s"].ravel()[picked]
    peer = np.asarray(rise)
    # compare where both are judged against the same final value: forcectl's
    # is the record's end (the median of its last 10 %), step_info's the DC
    # gain, 5 N; they agree once the run has settled
    settled = np.isfinite(res["settling_time_s"].ravel()[picked]) & (np.abs(res["final_value"].ravel()[picked] - 5.0) < 5e-3)
    both = settled & np.isfinite(peer)
    worst = float(np.max(np.abs(ours[both] - peer[both]))) if both.any() else float("nan")

    scaled = f" (timed {m} runs, scaled to 1000)" if m < len(points) else ""
    print()
    print(f"1. 1000-point sweep, 3 s runs ({n} servo ticks each), linear Figure 5 loop, 40 zeros x 25 loop gains")
    spread = f"{min(sweep_times):.3f}-{max(sweep_times):.3f}"
    spread_1 = f"{min(sweep_times_1):.3f}-{max(sweep_times_1):.3f}"
    print(
        f"   forcectl.sim.sweep, {os.cpu_count()} threads      {t_sweep:8.3f} s   ({t_sweep / 1000 * 1e3:.3f} ms/run;"
        f" median of {len(sweep_times)}, {spread} s)"
    )
    print(
        f"   forcectl.sim.sweep, 1 thread        {t_sweep_1:8.3f} s   ({t_sweep_1 / 1000 * 1e3:.3f} ms/run;"
        f" median of {len(sweep_times_1)}, {spread_1} s)"
    )
    print(f"   control.forced_response x 1000      {t_peer:8.3f} s{scaled}")
    print(f"   ... plus control.step_info on each  {t_peer_info:8.3f} s")
    print(f"   ratio forced_response / sweep       {t_peer / t_sweep:8.0f} x   (1 thread: {t_peer / t_sweep_1:.0f} x)")
    print(f"   ratio (+ step_info) / sweep         {t_peer_info / t_sweep:8.0f} x")
    print(
        f"   check: largest 10-90 % rise-time difference, sampled (4.43 ms PI) vs continuous loop: {worst * 1e3:.2f} ms"
        f" over the {int(both.sum())} points settled within 0.1 % by 3 s"
    )

    # the rig file as shipped: its linear model's position loop is the PD
    # loop around the motor in contact (a 4-state block), derived once
    shipped = forcectl.load_rig(RIG)
    t_shipped = median_time(
        lambda: sweep(shipped, grid, duration_s=duration, fidelity="linear", progress=False), args.repeat
    )
    print(f"   forcectl.sim.sweep, the rig file's PD position loop (4-state G_PC): {t_shipped:.3f} s")

    # -- 2. one physical run vs one forced_response of the same duration
    phys = forcectl.load_rig(RIG)
    n6 = int(round(phys.simulation.duration_s / phys.servo_period_s))
    t6 = np.arange(n6) * phys.servo_period_s
    u6 = np.full(n6, 5.0)
    simulate(phys)  # warm up
    t_sim = median_time(lambda: simulate(phys), 7)
    t_one = median_time(lambda: ct.forced_response(figure5(3.0, 2.0), T=t6, U=u6), 7)
    print()
    print(f"2. one run of {phys.simulation.duration_s:g} s ({n6} servo ticks)")
    print(f"   forcectl simulate(rig), physical     {t_sim * 1e3:8.2f} ms  ({t_sim / n6 * 1e9:.0f} ns/tick, all columns)")
    print(f"   control.forced_response, Figure 5    {t_one * 1e3:8.2f} ms")
    print(f"   ratio                                {t_one / t_sim:8.1f} x")


if __name__ == "__main__":
    main()
