"""The virtual PMAC's device: its state, clock, servo, link bytes and motors.

:class:`VirtualPmac` puts the parts together: the registers and buffer
storage (:mod:`.registers`), the variables (:mod:`.variables`), gathering
(:mod:`.gathering`) and the PLCs (:mod:`.plcs`), and it takes the host's
bytes: the line buffer, control characters, and each complete line to the
:class:`~forcectl.pmac.virtual.interpreter.Interpreter`, which acts through
the device's command methods (its :class:`~.interpreter.Device` interface).
"""

from __future__ import annotations

import collections
import copy
import logging
import math
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from ... import _native
from ...config import Rig
from ...sim.build import PidOptions, cascade_config
from .. import protocol as p
from ..servo import MOTOR_DEFAULTS, PmacScaling, pid_from_ivars
from .faults import ERR_INTERNAL, FaultPlan, VirtualPmacError
from .gathering import Gathering
from .interpreter import Interpreter
from .plcs import Plcs, is_buffer_control
from .registers import Registers
from .variables import GLOBAL_DEFAULTS, MOTOR_ADDRESS_IVARS, Variables, default_address, framing

__all__ = ["LINE_BUFFER_CHARS", "TRAFFIC_KEPT", "VirtualPmac"]

log = logging.getLogger("forcectl.pmac.virtual")

_ACK_ONLY_I3 = 2

#: Characters the command-line-receive buffer holds (the line without its <CR>).
#:
#: The manuals give no figure (reference section 2.1: "no manual statement
#: found"); 255 is tpmac's command buffer (``pmacApp/src/pmacSerial.c``) and
#: the most dls-pmaclib's Ethernet header can carry. A line that does not fit
#: is not executed in part: it is rejected whole at its <CR> with ERR003 (the
#: line the PMAC holds is not the line the host sent: a data error). Our
#: choice, documented here, since the manual gives no behaviour.
LINE_BUFFER_CHARS = 255

#: How many traffic records a virtual PMAC keeps (:attr:`VirtualPmac.traffic`).
TRAFFIC_KEPT = 100_000

#: Advances kept for gathering before they are sampled. They are sampled
#: when something they are sampled with changes (an I-variable, the gather
#: set-up, the open memory's room, a reset) or before ``LIST GATHER``; this
#: bounds what is kept in between (a PLC's run keeps one a servo cycle).
_GATHER_KEEP = 4096


class _Clock:
    """Virtual-PMAC time: the wall clock, or advanced by the link (lockstep)."""

    def __init__(self, realtime: bool) -> None:
        self.realtime = realtime
        self._t0 = time.monotonic()
        self._virtual = 0.0

    def now(self) -> float:
        return time.monotonic() - self._t0 if self.realtime else self._virtual

    def advance(self, seconds: float) -> None:
        if self.realtime:
            raise RuntimeError("advance() is for lockstep mode; in real time the wall clock runs the servo")
        self._virtual += max(0.0, seconds)


class VirtualPmac(Registers, Variables, Gathering, Plcs):
    """A PMAC(1)-style controller running the rig, bytes in, bytes out.

    Parameters
    ----------
    rig : forcectl.config.Rig
        The rig; its ``[pmac]`` section gives the model, motor number, baud
        rate and amplifier scaling.
    realtime : bool, default True
        Servo on the wall clock (real time). With False (lockstep) time
        advances only with the link, by the time the bytes take at the baud
        rate, and by :meth:`advance`: as fast as possible, for tests.
    baudrate : int, optional
        Overrides ``rig.pmac.baud`` for the link-time accounting and pacing.
    factory_defaults : bool, default False
        Start with the manual's factory communication settings (I3 = 1,
        I6 = 3) instead of the host preset a lab PMAC is saved with (I3 = 2,
        I6 = 1).
    faults : FaultPlan, optional
        Link faults (dropped, corrupted, delayed bytes).

    Notes
    -----
    Thread-safe: the servers and an in-process caller may use it at once.
    """

    def __init__(
        self,
        rig: Rig,
        *,
        realtime: bool = True,
        baudrate: int | None = None,
        factory_defaults: bool = False,
        faults: FaultPlan | None = None,
    ) -> None:
        self.rig = rig
        self.model = p.Model(rig.pmac.model)
        if self.model.is_turbo:
            raise VirtualPmacError(3, "the virtual PMAC is a PMAC1/PMAC2; set pmac.model accordingly")
        self.motor = rig.pmac.motor
        self.baudrate = baudrate or rig.pmac.baud
        self.dt = rig.servo_period_s
        self._units = PmacScaling(
            servo_period_s=self.dt,
            counts_per_mm=rig.encoder_counts_per_mm,
            amplifier_gain_v_per_v=rig.pmac.amplifier_gain_v_per_v,
            dac_full_scale_v=rig.pmac.dac_full_scale_v,
        )
        self.clock = _Clock(realtime)
        self.faults = faults or FaultPlan()
        self._rng = np.random.default_rng(self.faults.seed)
        self._lock = threading.RLock()
        self._factory = factory_defaults
        self._line = bytearray()
        self._line_overflow = False  # more than LINE_BUFFER_CHARS arrived since the last <CR>
        self._last_line: bytes | None = b""  # for Ctrl-I; None: it overflowed
        self.watchdog_tripped: str | None = None
        #: Internal failures answered with ERR003 instead of dying (each is
        #: logged with its traceback on ``forcectl.pmac.virtual``).
        self.internal_failures = 0
        #: ``"ExceptionType: message"`` of the last internal failure, if any.
        self.last_internal_failure: str | None = None
        self.addressed_motor = 1
        self.addressed_cs = 1
        # the last bytes in and out, (virtual time, "in"/"out", bytes); a
        # server that runs for hours keeps only the most recent
        self.traffic: collections.deque[tuple[float, str, bytes]] = collections.deque(maxlen=TRAFFIC_KEPT)
        self.disconnected = False
        self._load_defaults()
        self._saved = self._snapshot()
        self._build_axis()

    # ------------------------------------------------------------ state

    def _load_defaults(self) -> None:
        self.ivars: dict[int, float] = dict(GLOBAL_DEFAULTS)
        self.ivars[10] = float(self.rig.servo_i10)
        if not self._factory:
            self.ivars.update({3: 2, 4: 0, 6: 1, 9: 2})
        for m in range(1, 9):
            for n, v in MOTOR_DEFAULTS.items():
                self.ivars[100 * m + n] = float(v)
            self.ivars[100 * m + 0] = 1.0 if m == self.motor else 0.0
            for k in MOTOR_ADDRESS_IVARS:
                self.ivars[100 * m + k] = default_address(m, k)
        self.pvars: dict[int, float] = {}
        self.qvars: dict[int, float] = {}
        self.mvars_def: dict[int, p.MDefinition] = {}
        self.memory: dict[tuple[str, int], int] = {}
        self.plc: dict[int, list[str]] = {}
        self.plc_enabled: set[int] = set()
        self._open_plc: int | None = None
        self._maccess = {}
        self._plc_runtime_reset()
        self.feedrate = 100.0
        self._gather_words: int | None = None
        self._gathering = False
        self._gather_sources: list[p.GatherSource] = []
        self._gather_raw: dict[str, list[np.ndarray]] = {}
        self._gather_samples = 0
        self._gather_phase = 0
        self._gather_pending: list[tuple[Any, tuple[int, ...]]] = []
        self._gather_keys: list[tuple[str, int]] = []
        self._pre_jog: dict[int, float] = {}

    def _snapshot(self) -> dict[str, Any]:
        return copy.deepcopy(
            {"ivars": self.ivars, "mvars_def": self.mvars_def, "plc": self.plc, "pvars": self.pvars, "qvars": self.qvars}
        )

    def _restore(self, snap: dict[str, Any]) -> None:
        self._gather_flush()  # the ticks run before the reset were gathered
        for k, v in copy.deepcopy(snap).items():
            setattr(self, k, v)
        self.plc_enabled = set()
        # a reset closes the buffer open for entry (its text may not even be
        # in the saved set) and stops gathering
        self._open_plc = None
        self._gathering = False
        self._gather_pending = []
        self._plc_runtime_reset()

    # ------------------------------------------------------------ the servo

    def _scaling(self) -> PmacScaling:
        """The rig's unit conversions (the servo period, encoder and DAC are the rig's)."""
        return self._units

    def _motor_ivars(self, m: int | None = None) -> dict[int, float]:
        m = m or self.motor
        return {n: self.ivars[100 * m + n] for n in MOTOR_DEFAULTS}

    def _pid(self) -> PidOptions:
        return pid_from_ivars(self._motor_ivars(), self._scaling())

    def _limits(self) -> dict[str, float]:
        iv, sc = self._motor_ivars(), self._scaling()
        return {
            "fatal_following_error_mm": sc.following_error_mm(iv[11]),
            "warning_following_error_mm": sc.following_error_mm(iv[12]),
            "in_position_band_mm": sc.in_position_band_mm(iv[28]),
        }

    def _build_axis(self) -> None:
        cfg = cascade_config(self.rig, "physical")
        if cfg["inner"]["kind"] != "position":
            raise VirtualPmacError(
                3, "the virtual PMAC needs a motor with a position PID (position_loop.model = 'pid')"
            )
        # The PMAC's own PID closes the loop; the command smoothing, when the
        # force experiment wants it, is the follower PLC.
        cfg["inner"]["pid"] = self._pid()
        cfg["inner"]["command_filter_s"] = 0.0
        # the stage powers up where the rig puts the tool, z = 0; the run
        # jogs it to its start position (the simulator starts there)
        cfg["z0_mm"] = 0.0
        self.axis = _native.PmacAxis(cfg, **self._limits())
        self._aborting = False
        self._last_cache: tuple[int, _native.AxisRecord] = (-1, self.axis.last)
        self._build_register_map()

    def _last_tick(self) -> _native.AxisRecord:
        """The servo's last tick record (built once per tick, read often)."""
        t = self.axis.ticks
        if self._last_cache[0] != t:
            self._last_cache = (t, self.axis.last)
        return self._last_cache[1]

    def _sync(self) -> None:
        """Run the servo up to the present virtual time, and the PLCs with it.

        While a PLC runs, the servo runs in chunks that end on a real-time
        interrupt (every I8 + 1 servo cycles, :mod:`.plcs`): the PLCs scan
        after that cycle's servo update, so what they write the servo uses
        from the next cycle on, and gathering sees it from then.
        """
        target = int(self.clock.now() / self.dt)
        try:
            while self.axis.ticks < target:
                t = self.axis.ticks
                if not self._plcs_running():
                    self._advance(target - t)
                    return
                period = max(1, int(self.ivars[8]) + 1)
                rti = (t // period + 1) * period
                if rti > target:
                    self._advance(target - t)
                    return
                self._advance(rti - t)
                axis = self.axis
                self._real_time_interrupt()
                if self.axis is not axis:
                    return  # a PLC's CMD reset the card
        finally:
            if len(self._gather_pending) >= _GATHER_KEEP:
                self._gather_flush()

    def _advance(self, n: int) -> None:
        if n <= 0:
            return
        if self._gathering:
            if n == 1:  # one real-time interrupt: its record, not a dict of columns
                self.axis.advance(1, False)
                self._gather_keep(self._last_tick())
            else:
                cols = self.axis.advance(n, True)
                assert cols is not None
                self._gather_keep(cols)  # sampled at the flush (Gathering)
        else:
            self.axis.advance(n, False)

    def run_servo(self) -> None:
        """Run the servo and the PLCs up to the present (real time: the wall clock).

        A real PMAC's servo and PLCs run whether or not the host talks; the
        virtual one runs them when a line arrives, for the time since the
        last. A server calls this between lines
        (:class:`~forcectl.pmac.serve.VirtualPmacServer`'s ``ticker_s``) so
        that a PLC acts on time while the host is silent (a heartbeat that
        stops, a host killed).
        """
        with self._lock:
            self._sync()

    def advance(self, seconds: float) -> None:
        """Let ``seconds`` of servo time pass (lockstep mode).

        Parameters
        ----------
        seconds : float >= 0
            Time to run, s.
        """
        with self._lock:
            self.clock.advance(seconds)
            self._sync()

    @property
    def time_s(self) -> float:
        """Get the servo time, s (servo ticks run × the servo period)."""
        return self.axis.ticks * self.dt

    def inject(self, *, encoder_glitch_counts: float = 0.0, adc_stuck: bool = False, sensor_noise_rms_n: float = 0.0) -> None:
        """Inject sensor faults (the defaults clear them).

        Parameters
        ----------
        encoder_glitch_counts : float, default 0
            Offset added to the encoder from now on, counts (a glitch burst).
        adc_stuck : bool, default False
            Freeze the force A/D at its present reading.
        sensor_noise_rms_n : float, default 0
            Extra force-sensor noise, N rms.
        """
        with self._lock:
            self._sync()
            stuck = int(self._last_tick()["adc_code"]) if adc_stuck else None
            self.axis.inject(
                encoder_offset_mm=self._scaling().mm(encoder_glitch_counts),
                adc_stuck_code=stuck,
                extra_noise_rms_n=sensor_noise_rms_n,
            )

    def disconnect(self) -> None:
        """Simulate a lost link: the servers close the connection."""
        self.disconnected = True

    # ------------------------------------------------------------ bytes

    def handle(self, data: bytes) -> bytes:
        """Take bytes from the host; return the bytes the PMAC sends back.

        Parameters
        ----------
        data : bytes
            Bytes received, in any split.

        Returns
        -------
        bytes
            Replies to every complete command line and control character;
            nothing once the watchdog has tripped (:meth:`power_cycle`).
        """
        with self._lock:
            self.traffic.append((self.clock.now(), "in", bytes(data)))
            if not self.clock.realtime:
                self.clock.advance(10.0 * len(data) / self.baudrate)
            if self.watchdog_tripped is not None:
                self._sync()  # the plant goes on, amplifier off; the card is stopped
                return b""
            out = bytearray()
            for b in data:
                out += self._byte(b)
            reply = bytes(out)
            if not self.clock.realtime and reply:
                self.clock.advance(self.faults.delay_s + 10.0 * len(reply) / self.baudrate)
            reply = self.faults.apply(reply, self._rng)
            if reply:
                self.traffic.append((self.clock.now(), "out", reply))
            return reply

    def _byte(self, b: int) -> bytes:
        if b == 0x0D:
            line = bytes(self._line)
            overflow = self._line_overflow and 0 not in line  # an illegal character is ERR004 first
            self._line.clear()
            self._line_overflow = False
            self._last_line = None if overflow else line
            return self._execute_line(None if overflow else line)
        if b == 0x0A:
            return b""
        if b < 0x20 or b == 0x7F:
            return self._guarded(lambda: self._control(b), f"control character 0x{b:02X}")
        # a value above 127 is parity/framing garbage: the line is rejected at
        # CR (ERR004); it takes its place in the buffer like any character
        if len(self._line) < LINE_BUFFER_CHARS:
            self._line.append(0 if b > 0x7F else b)
        else:
            self._line_overflow = True
            if b > 0x7F:
                self._line[-1] = 0  # the line is lost anyway; it had an illegal character
        return b""

    def _execute_line(self, line: bytes | None) -> bytes:
        """Execute a received line; None is a line that overflowed the buffer."""
        if line is None:
            # never run part of a line and acknowledge it (LINE_BUFFER_CHARS)
            return self._guarded(lambda: self._reject(3), "an over-long line")
        return self._execute(line.decode("ascii", "replace"))

    def _reject(self, code: int) -> bytes:
        self._sync()
        return p.format_error(code, i3=int(self.ivars[3]), i6=int(self.ivars[6]))

    def _guarded(self, act: Callable[[], bytes], what: str) -> bytes:
        """Run ``act``; an unexpected failure in it answers ERR003, the link stays."""
        try:
            return act()
        except Exception as exc:  # noqa: BLE001 - any bug of the model, answered and logged
            return self._internal_failure(exc, what, [])

    def _internal_failure(self, exc: Exception, what: str, data: list[str]) -> bytes:
        """Answer an internal failure as the card answers a command it cannot run.

        The failure is a bug of the virtual PMAC, not of the host: it is logged
        with its traceback and counted (:attr:`internal_failures`), and the
        host gets ``ERR003`` (after the data of the commands before it on the
        line), so the link and the server go on.
        """
        self.internal_failures += 1
        self.last_internal_failure = f"{type(exc).__name__}: {exc}"
        log.error("virtual PMAC: internal failure on %s; answered ERR%03d, serving on", what, ERR_INTERNAL,
                  exc_info=exc)
        i3, i6 = framing(self.ivars)
        try:
            return p.format_error(ERR_INTERNAL, i3=i3, i6=i6, data_lines=data)
        except Exception:  # noqa: BLE001 - data that cannot be framed: the error alone
            return p.format_error(ERR_INTERNAL, i3=i3, i6=i6)

    def _control(self, b: int) -> bytes:
        self._sync()
        if b == 0x18:  # Ctrl-X: flush
            self._line.clear()
            self._line_overflow = False
            return b""
        if b == 0x1A:  # Ctrl-Z: serial port is the response port
            return b""
        if b == 0x0B:  # Ctrl-K: kill all
            self.axis.kill()
            return b""
        if b == 0x01:  # Ctrl-A: abort all
            self.abort(self.motor)
            return b""
        if b == 0x04:  # Ctrl-D: disable PLCs
            self.disable_plcs(set(self.plc_enabled))
            return b""
        if b == 0x08:  # backspace
            if self._line:
                self._line.pop()
            return b""
        if b == 0x09:  # Ctrl-I: repeat the last line
            return self._execute_line(self._last_line)
        if b == 0x0E:  # Ctrl-N: checksum of the partial line
            return p.format_report([f"{sum(self._line) & 0xFF}"])
        reports: dict[int, Callable[[int], str]] = {
            0x02: lambda m: self.motor_status(m),
            0x06: lambda m: p.format_number(round(self.following_error_counts(m), 1)),
            0x10: lambda m: p.format_number(round(self.position_counts(m), 1)),
            0x16: lambda m: p.format_number(round(self.velocity_counts(m), 1)),
        }
        if b in reports:
            return p.format_report(reports[b](m) for m in range(1, 9))
        if b == 0x03:  # Ctrl-C: coordinate-system status words
            return p.format_report(p.CoordinateSystemStatus(model=self.model).to_hex() for _ in range(1, 9))
        return b""  # other control characters act on programs we do not run

    # ------------------------------------------------------------ lines

    def _execute(self, line: str) -> bytes:
        """Run one command line and frame its reply.

        The one place every host line goes through: a :class:`VirtualPmacError`
        answers its ``ERRnnn``; any other exception is a failure of the model
        and answers ERR003 too (:meth:`_internal_failure`), so no command can
        drop the link or stop the server.
        """
        i3, i6 = framing(self.ivars)
        data: list[str] = []
        try:
            self._sync()
            if "\x00" in line:
                raise VirtualPmacError(4)
            if self._open_plc is not None and not is_buffer_control(line):
                self._enter_plc_line(line.strip())
                return p.format_reply([], i3=i3, i6=i6)
            Interpreter(self, line, data).run()
            i3, i6 = framing(self.ivars)  # a line may change them
            return p.format_reply(data, i3=i3, i6=i6)
        except VirtualPmacError as e:
            return p.format_error(e.code, i3=i3, i6=i6, data_lines=data)
        except Exception as exc:  # noqa: BLE001 - answered, logged, counted
            return self._internal_failure(exc, f"line {line[:80]!r}", data)

    # ------------------------------------------------------------ motors

    def _active(self, m: int) -> bool:
        return m == self.motor and self.ivars[100 * m] == 1

    def _position_counts(self, m: int) -> float:
        if not self._active(m):
            return 0.0
        return float(self._last_tick()["encoder_counts"]) if self.axis.ticks else 0.0

    def _velocity_counts(self, m: int) -> float:
        # counts per servo cycle, as Ctrl-V and V report it
        if not self._active(m) or not self.axis.ticks:
            return 0.0
        return self._scaling().counts_per_cycle(float(self._last_tick()["velocity_mm_s"]))

    def _fe_counts(self, m: int) -> float:
        if not self._active(m) or not self.axis.ticks:
            return 0.0
        return self._scaling().counts(float(self._last_tick()["following_error_mm"]))

    def _status(self, m: int) -> str:
        def iv(n: int) -> float:
            return self.ivars[100 * m + n]

        if not self._active(m):
            return p.MotorStatus(model=self.model, activated=bool(iv(0)), desired_velocity_zero=True).to_hex()
        mode = self.axis.mode
        last: _native.AxisRecord | dict[str, Any] = self._last_tick() if self.axis.ticks else {}
        closed = mode not in ("killed", "open_loop")
        return p.MotorStatus(
            model=self.model,
            activated=True,
            open_loop=not closed,
            integration_mode=iv(34) == 1,
            # SRM bit 13: 1 only in closed loop with zero commanded velocity
            desired_velocity_zero=closed and self.axis.command[1] == 0.0,
            abort_deceleration=mode == "stopping" and self._aborting,
            amplifier_enabled=mode != "killed",
            fatal_following_error=bool(last.get("fatal_following_error", False)),
            warning_following_error=bool(last.get("warning_following_error", False)),
            in_position=bool(last.get("in_position", False)) and closed,
            home_complete=False,
        ).to_hex()

    def _jog_limits(self, m: int) -> tuple[float, float]:
        """Jog speed (mm/s) and acceleration (mm/s²) from Ix19..Ix22."""
        def iv(n: int) -> float:
            return self.ivars[100 * m + n]

        speed, accel = self._scaling().jog_profile(iv(19), iv(20), iv(21), iv(22))
        if not (speed > 0 and accel > 0):
            raise VirtualPmacError(3, f"motor {m}: jog speed Ix22 and acceleration (Ix19..Ix21) must be > 0")
        return speed, accel

    def _jog(self, m: int, target_counts: float) -> None:
        if not self._active(m):
            return
        if self.axis.mode in ("killed", "open_loop"):
            self.axis.hold()
        self._pre_jog[m] = self.axis.command[0]
        speed, accel = self._jog_limits(m)
        self.axis.jog(self._scaling().mm(target_counts), speed, accel)

    def abort(self, m: int) -> None:
        """``A``: abort motor m's move, decelerating at Ix15."""
        if not self._active(m):
            return
        if self.axis.mode in ("killed", "open_loop"):
            return
        decel = self._scaling().jog_accel_mm_s2(self.ivars[100 * m + 15])
        self._aborting = True
        self.axis.stop(decel if decel > 0 else 1e9)

    # the interpreter's queries (each through the method a test may replace)
    def position_counts(self, m: int) -> float:
        """Get motor m's actual position, counts (``P``, Ctrl-P)."""
        return self._position_counts(m)

    def velocity_counts(self, m: int) -> float:
        """Get motor m's actual velocity, counts per servo cycle (``V``, Ctrl-V)."""
        return self._velocity_counts(m)

    def following_error_counts(self, m: int) -> float:
        """Get motor m's following error, counts (``F``, Ctrl-F)."""
        return self._fe_counts(m)

    def motor_status(self, m: int) -> str:
        """Get motor m's status word as ``?`` prints it (12 hex digits)."""
        return self._status(m)

    def jog_forever(self, m: int, direction: int) -> None:
        """``J+`` (direction 1) or ``J-`` (-1): jog until told to stop."""
        self._jog(m, math.inf if direction > 0 else -math.inf)

    def jog_stop(self, m: int) -> None:
        """``J/``: stop a jog (or close an open or killed loop where it is)."""
        if not self._active(m):
            return
        if self.axis.mode in ("killed", "open_loop"):
            self.axis.hold()
        else:
            _, accel = self._jog_limits(m)
            self._aborting = False
            self.axis.stop(accel)

    def jog_to(self, m: int, position_counts: float | None) -> None:
        """``J={c}``: jog to a position, counts; ``J=`` (None): back to where the last jog started."""
        if not self._active(m):
            return
        if position_counts is None:
            self._jog(m, self._scaling().counts(self._pre_jog.get(m, self.axis.command[0])))
            return
        self._jog(m, position_counts)

    def jog_by(self, m: int, distance_counts: float) -> None:
        """``J:{c}``: jog a distance from the commanded position, counts."""
        if not self._active(m):
            return
        self._jog(m, self._scaling().counts(self.axis.command[0]) + distance_counts)

    def jog_by_actual(self, m: int, distance_counts: float) -> None:
        """``J^{c}``: jog a distance from the actual position, counts."""
        if not self._active(m):
            return
        self._jog(m, self.position_counts(m) + distance_counts)

    def kill_motor(self, m: int) -> None:
        """``K``: kill motor m (open loop, amplifier off)."""
        if self._active(m):
            self.axis.kill()

    def open_loop(self, m: int, percent: float) -> None:
        """``O{c}``: open loop at ``percent`` of Ix69 (clipped to ±100)."""
        if self._active(m):
            pct = max(-100.0, min(100.0, percent))
            self.axis.open_loop(pct / 100.0 * self.ivars[100 * m + 69] * self._scaling().volts_per_bit)

    # ------------------------------------------------------------ the controller

    def reset(self, *, factory: bool) -> None:
        """``$$$`` (reload the saved values) or ``$$$***`` (factory defaults)."""
        if factory:
            self._factory = True
            self._load_defaults()
        else:
            self._restore(self._saved)
        self._build_axis()

    def power_cycle(self) -> None:
        """Hardware reset (power off and on): the only recovery from a watchdog trip.

        The card restarts from its saved values, as at ``$$$``, PLCs
        disabled; :attr:`watchdog_tripped` is cleared.
        """
        with self._lock:
            self._sync()
            self.watchdog_tripped = None
            self.reset(factory=False)

    def save(self) -> None:
        """``SAVE``: keep the variables, definitions and PLCs for ``$$$``."""
        self._saved = self._snapshot()

    def size(self) -> int:
        """``SIZE``: free words of open memory, negative while a buffer is open (SRM printed p.286)."""
        free = self._open_memory_free()
        return -free if self._open_plc is not None else free

    def _retune(self) -> None:
        try:
            self.axis.set_pid(self._pid())
            self.axis.set_limits(**self._limits())
        except ValueError as e:  # ConfigError is a ValueError
            raise VirtualPmacError(3, str(e)) from None
