"""PLC programs in the virtual PMAC: the buffers, compiling, and running them.

A line entered into an open PLC buffer is checked when it is entered: a
line the PLC language rejects is answered ``ERR003`` ("data error or
unrecognized command") and not stored; an ``ELSE``/``ENDIF``/``ENDWHILE``
without its ``IF``/``WHILE`` ``ERR009`` ("program structural error (e.g.
ENDIF without IF)"), not stored either. A block never closed is the one
structural error only the whole program shows: ``ERR016`` ("running an
improperly structured program (e.g. missing ENDWHILE)") at ``ENABLE PLC``
(the error list: pmac-protocol.md §5, SRM p.43). The manual pages found do
not say in so many words when the card reports a bad program line; this
follows the error list (ERR009 is an entry error, ERR016 a running one)
and the card's storing of programs as compiled code, and is the model's
documented choice. A program is compiled (:mod:`.plc_lang`) at ``CLOSE``
or at ``ENABLE`` at the latest, and recompiled only when its text or I15
(degrees/radians) changes; ``ENABLE`` starts it at its top. ``LIST PLC n``
gives the canonical listing (:func:`forcectl.pmac.protocol.plc_listing`).

Scheduling (PMAC User Manual p.238, Quick Reference Guide pp.10, 61, 68):

* PLC 0 runs one scan in the real-time interrupt, every I8 + 1 servo
  cycles, after that cycle's servo update, when I5 bit 0 is set (I5 = 1 or
  3) and it is enabled: what it writes the servo uses from the next cycle.
* A background cycle scans ONE background PLC (1..31), the next enabled one
  in turn ("In background, PMAC executes one scan of a single background
  interpreted PLC program ..."), when I5 bit 1 is set (I5 = 2 or 3). The
  card runs background cycles as fast as its spare time allows; this model
  runs one background cycle after each real-time interrupt: deterministic,
  tied to the servo clock, and never faster than the RTI that starves it.
  A true ``WHILE`` ends a background scan at its ``ENDWHILE``; the next
  scan resumes at the ``WHILE``.
* Whether a true ``WHILE`` ends PLC 0's scan too the manual excerpts do not
  say (the background rule is stated for PLCs 1-31; the SRM's ``WHILE``
  page says an empty motion-program loop repeats in the RTI "much like a
  PLC0"): :attr:`Plcs.plc0_while_ends_scan`, default False (PLC 0's loop
  repeats within its scan).
* A scan that does not end within its operation budget starves the
  background: the card's watchdog timer trips (QRG p.68: the watchdog must
  see the background at least every 512 RTIs; "The only recover for this
  failure ... is to hardware reset PMAC"). The model: every amplifier off
  (the motor killed), the PLCs and gathering stopped, and the card answers
  nothing until :meth:`~forcectl.pmac.virtual.VirtualPmac.power_cycle`.

A run-time math fault (division by zero, ``SQRT`` of a negative, ``LN`` of
0: not documented) ends that scan at the faulting statement, is recorded in
:attr:`Plcs.plc_faults` and the next scan starts from the top.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .. import protocol as p
from .faults import VirtualPmacError
from .plc_env import DeviceEnv
from .plc_lang import Compiler, PlcError, PlcWatchdogError, Program, compile_program

if TYPE_CHECKING:
    from ... import _native
    from ..servo import PmacScaling

__all__ = ["Plcs", "is_buffer_control"]


def is_buffer_control(line: str) -> bool:
    s = line.strip().upper().replace(" ", "")
    return (
        s.startswith("CLOSE")
        or s.startswith("OPEN")
        or s == ""
        or s.startswith("CLEAR")
        or s.startswith("LIST")
        or s == "SIZE"
    )


class Plcs:
    """The PLC buffers and the PLC scheduler of a virtual PMAC (a part of it)."""

    #: PLC 0's WHILE rule (not documented, see the module notes): True ends
    #: its scan at a true ENDWHILE, as in PLCs 1-31; False repeats the loop.
    plc0_while_ends_scan: bool = False
    #: Operations one PLC 0 scan may take before the watchdog trips. A
    #: runaway catch, not a timing model: the card's limit is CPU time (one
    #: RTI period), which this model does not count.
    plc0_budget_ops: int = 10_000
    #: The same for a background scan.
    background_budget_ops: int = 100_000
    #: Tolerance of ``~``/``!~`` (not documented; None refuses them, ERR003).
    plc_approx_tolerance: float | None = None

    model: p.Model
    axis: _native.PmacAxis
    ivars: dict[int, float]
    plc: dict[int, list[str]]
    plc_enabled: set[int]
    _open_plc: int | None
    _gathering: bool
    #: Why the watchdog tripped (None: it has not).
    watchdog_tripped: str | None
    #: ``SEND`` messages, ``(plc, text)``, oldest first.
    plc_sent: list[tuple[int, str]]
    #: ``CMD`` lines the interpreter refused, ``(plc, text, ERR code)``.
    plc_command_errors: list[tuple[int, str, int]]
    #: Run-time faults, ``(plc, servo tick, message)``.
    plc_faults: list[tuple[int, int, str]]

    motor: int
    _pending_command: tuple[int, int] | None

    if TYPE_CHECKING:

        def _store_plc_line(self, line: str) -> None: ...

        def _gather_flush(self) -> None: ...

        def _scaling(self) -> PmacScaling: ...

    def _plc_runtime_reset(self) -> None:
        """Forget compiled programs and PLC run state (power-up, ``$$$``)."""
        self._plc_programs: dict[int, tuple[bool, Program]] = {}
        self._plc_envs: dict[int, DeviceEnv] = {}
        self._plc_entry: tuple[int, Compiler] | None = None
        self._plc_bg_next = 1
        self.plc_sent = []
        self.plc_command_errors = []
        self.plc_faults = []

    # ------------------------------------------------------------ compiling

    def _compile(self, lines: list[str], n: int, degrees: bool) -> Program:
        """Compile PLC n's lines (PlcError for what the card rejects)."""
        try:
            return compile_program(
                lines,
                degrees=degrees,
                while_ends_scan=self.plc0_while_ends_scan if n == 0 else True,
                budget=self.plc0_budget_ops if n == 0 else self.background_budget_ops,
                approx_tolerance=self.plc_approx_tolerance,
            )
        except ValueError as e:  # ~ without a documented tolerance
            raise PlcError("ERR003", len(lines) - 1, str(e)) from None

    def _program(self, n: int) -> Program:
        """PLC n compiled, from the cache unless its text or I15 changed."""
        degrees = int(self.ivars.get(15, 0)) == 0
        hit = self._plc_programs.get(n)
        if hit is not None and hit[0] == degrees:
            return hit[1]
        try:
            prog = self._compile(self.plc.get(n, []), n, degrees)
        except PlcError as e:
            raise VirtualPmacError(int(e.code[3:]), f"PLC {n}: {e}") from None
        self._plc_programs[n] = (degrees, prog)
        return prog

    def _enter_plc_line(self, line: str) -> None:
        """A line for the open buffer: checked as the card compiles it, then stored.

        The buffer's lines so far stay compiled in a :class:`Compiler`, so
        each line entered is compiled once (an open block is fine until
        ENABLE: ERR016 is the program's, not the line's).
        """
        n = self._open_plc
        assert n is not None
        stored = self.plc[n]
        entry, tolerance = self._plc_entry, self.plc_approx_tolerance
        try:
            if entry is None or entry[0] != n or entry[1].lines != stored or entry[1].approx_tolerance != tolerance:
                # the stored lines are checked again as the program now compiles:
                # one the tolerance no longer lets through refuses the line (ERR003)
                self._plc_entry = None
                comp = Compiler(degrees=True, approx_tolerance=tolerance)
                for text in stored:
                    comp.add(text)
                entry = self._plc_entry = (n, comp)
            entry[1].add(line)
        except PlcError as e:
            raise VirtualPmacError(int(e.code[3:]), f"PLC {n}: {e}") from None
        except ValueError as e:  # ~ without a documented tolerance
            raise VirtualPmacError(3, f"PLC {n}: {PlcError('ERR003', len(stored), str(e))}") from None
        self._store_plc_line(line)
        self._plc_programs.pop(n, None)

    # ------------------------------------------------------------ running

    def _plcs_running(self) -> bool:
        """Whether any PLC runs now (enabled, let through by I5, no watchdog trip)."""
        en = self.plc_enabled
        if not en or self.watchdog_tripped is not None:
            return False
        gate = int(self.ivars[5])
        return bool(gate & 1 and 0 in en) or bool(gate & 2 and (len(en) > 1 or 0 not in en))

    def _real_time_interrupt(self) -> None:
        """After a servo cycle that is an RTI: PLC 0, then one background cycle."""
        gate, en = int(self.ivars[5]), self.plc_enabled
        if gate & 1 and 0 in en:
            self._scan(0)
        if gate & 2 and self.watchdog_tripped is None:
            bg = sorted(k for k in en if k)
            if bg:
                n = next((k for k in bg if k >= self._plc_bg_next), bg[0])
                self._plc_bg_next = n + 1
                self._scan(n)

    def _scan(self, n: int) -> None:
        prog = self._program(n)
        env = self._plc_envs.get(n)
        if env is None:
            env = self._plc_envs[n] = DeviceEnv(self, n)  # type: ignore[arg-type]
        try:
            prog.scan(env)
        except PlcWatchdogError as e:
            self._watchdog_trip(f"PLC {n}: {e}")
        except (ArithmeticError, ValueError, VirtualPmacError) as e:
            self.plc_faults.append((n, self.axis.ticks, f"{type(e).__name__}: {e}"))
            prog.pc = 0

    def _watchdog_trip(self, why: str) -> None:
        """The watchdog timer trips: amplifiers off, the card stops (QRG p.68)."""
        self.watchdog_tripped = why
        self.axis.kill()
        self._gathering = False

    # ------------------------------------------------------------ the commands

    @property
    def buffer_open(self) -> bool:
        """Get whether a PLC buffer is open for entry (bool)."""
        return self._open_plc is not None

    def open_plc(self, n: int, *, clear: bool = False) -> None:
        """``OPEN PLC n [CLEAR]``: open a PLC buffer for entry."""
        if self._open_plc is not None:
            raise VirtualPmacError(7)
        if n in self.plc_enabled:
            raise VirtualPmacError(1, f"PLC {n} is running; DISABLE it first")
        self._open_plc = n
        self.plc.setdefault(n, [])
        if clear:
            self._gather_flush()  # the open memory's room changes
            self.plc[n] = []
            self._plc_programs.pop(n, None)

    def close_buffer(self) -> None:
        """``CLOSE``: close the buffer open for entry; its program is compiled."""
        n, self._open_plc = self._open_plc, None
        if n is not None and self.plc.get(n):
            try:
                self._program(n)
            except VirtualPmacError:
                pass  # a block left open: reported when it is enabled (ERR016)

    def clear_buffer(self) -> None:
        """``CLEAR``: erase the buffer open for entry (ERR005 if none is)."""
        if self._open_plc is None:
            raise VirtualPmacError(5)
        self._gather_flush()  # the open memory's room changes
        self.plc[self._open_plc] = []
        self._plc_programs.pop(self._open_plc, None)

    def plc_lines(self, n: int | None) -> list[str]:
        """``LIST PLC n``: the stored program as the card lists it (ERR015 for one never written)."""
        if n is None or n not in self.plc:
            raise VirtualPmacError(15, f"no PLC {n}")
        return p.plc_listing(self.plc[n])

    def enable_plcs(self, numbers: set[int]) -> None:
        """``ENABLE PLC n[,m...]``: compiled now at the latest; each starts at its top."""
        for n in numbers:
            if not self.plc.get(n):  # never written, or erased (OPEN PLC n CLEAR CLOSE)
                raise VirtualPmacError(15, f"PLC {n} has no program")
        for n in sorted(numbers):
            self._program(n).pc = 0
        self.plc_enabled |= numbers

    def disable_plcs(self, numbers: set[int]) -> None:
        """``DISABLE PLC n[,m...]``: a command a PLC was moving holds where it was written."""
        self.plc_enabled -= numbers
        if self.axis.mode == "follow" and not self._plcs_running():
            pending = self._pending_command
            if pending is not None and pending[0] == self.axis.ticks:
                self.axis.set_command(self._scaling().position_from_register(pending[1], self.ivars[100 * self.motor + 8]))
            else:
                self.axis.hold()
