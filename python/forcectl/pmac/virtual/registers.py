"""The virtual PMAC's memory: its registers, M-variables and buffer storage.

The registers the rig drives (encoder counter, DAC, A/D, the motor's
commanded, actual position, velocity and following error) are read from the
servo's tick record at the addresses :mod:`forcectl.pmac.memory` gives,
scaled by :class:`~forcectl.pmac.servo.PmacScaling`; every other address is
plain memory. Two paths read them, written side by side and tested to agree
(``tests/test_virtual_plc.py``): per tick in columns (numpy, for gathering)
and one word now (plain Python, for the host's ``M`` reads and the PLC
scans that run every servo cycle). M-variables read and write through their definitions. The
buffer storage (:data:`OPEN_MEMORY_WORDS`) is shared by the PLC programs and
the gather buffer.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from .. import memory as mem
from .. import protocol as p
from .faults import ERR_NO_ROOM, VirtualPmacError

if TYPE_CHECKING:
    from ... import _native
    from ...config import Rig
    from ..servo import PmacScaling

__all__ = ["OPEN_MEMORY_WORDS", "REGISTER_COLUMNS", "Registers", "memory_column"]

#: The servo's tick columns the register map reads (:meth:`Registers._register`).
REGISTER_COLUMNS = (
    "time_s",
    "encoder_counts",
    "voltage_command_v",
    "mode",
    "adc_code",
    "gap_code",
    "position_command_mm",
    "velocity_mm_s",
    "following_error_mm",
)

def memory_column(kind: str, address: int) -> str:
    """The name of a plain memory word's column in a gather flush (its value at each tick)."""
    return f"memory {kind}:{address:X}"


#: Long words of buffer storage, shared by the PLC programs and the gather buffer.
#:
#: PMAC(1) memory map (PMAC/PMAC2 Software Reference, "PMAC I/O and Memory
#: Map", printed p.417): buffer storage runs from $1800 (start of buffer
#: storage) to $9FFF (end of buffer storage), 34 816 words on the standard
#: memory. ``DEFINE GATHER`` with no size takes all of it and ``SIZE`` then
#: reports 0 (SRM ``SIZE``, printed p.286, whose example card had 41 301 words
#: free: the exact figure depends on the memory option fitted).
OPEN_MEMORY_WORDS = 0x9FFF - 0x1800 + 1


def _plc_line_words(line: str) -> int:
    """Words of buffer storage one stored PLC line takes.

    The card stores compiled code, whose size the virtual PMAC does not model
    (it keeps the text); a line is charged one word plus one per three
    characters (three 8-bit characters fit a 24-bit word).
    """
    return 1 + len(line) // 3


class Registers:
    """The register map and the buffer storage of a virtual PMAC (a part of it)."""

    rig: Rig
    model: p.Model
    motor: int
    axis: _native.PmacAxis
    ivars: dict[int, float]
    memory: dict[tuple[str, int], int]
    mvars_def: dict[int, p.MDefinition]
    _maccess: dict[int, tuple[p.MDefinition | None, Callable[[], float], Callable[[float, bool], None]]]
    plc: dict[int, list[str]]
    _open_plc: int | None
    _gather_words: int | None

    if TYPE_CHECKING:

        def _scaling(self) -> PmacScaling: ...

        def _last_tick(self) -> _native.AxisRecord: ...

        def _gather_flush(self) -> None: ...

    def _register(self, kind: str, address: int, cols: dict[str, Any] | None = None) -> Any:
        """Raw register contents: from the last tick, or per tick from ``cols``.

        X and Y words are unsigned 24-bit; D words are signed 48-bit.
        """
        if cols is None:
            return self._register_now(kind, address)
        c: Any = cols
        n = len(cols["time_s"])
        m = self.motor
        ix08, ix09 = self.ivars[100 * m + 8], self.ivars[100 * m + 9]
        sc = self._scaling()
        regs = mem.motor_registers(m, self.model)
        adc_shift, _ = mem.adc_field(self.rig.force_sensor.adc_bits)
        key = (kind, address)
        if key == ("X", mem.encoder_address(m)):
            v = np.asarray(c["encoder_counts"], dtype=np.int64)
        elif key in (("Y", mem.dac_address(m)), ("X", mem.filter_output_address(m))):
            g = sc.volts_per_bit
            dac = np.clip(np.rint(np.nan_to_num(np.asarray(c["voltage_command_v"], float)) / g), -32768, 32767)
            v = np.where(np.asarray(c["mode"]) == 0, 0, dac).astype(np.int64) << mem.DAC_BIT_OFFSET
        elif key == ("Y", mem.adc_address(self.rig.pmac.adc_channel)):
            v = np.asarray(c["adc_code"], dtype=np.int64) << adc_shift
        elif self._gap_address() == key:
            v = np.asarray(c["gap_code"], dtype=np.int64) << mem.adc_field(self.rig.displacement_sensor.adc_bits)[0]
        elif key == ("D", regs.commanded_position):
            v = np.rint(sc.position_register(np.asarray(c["position_command_mm"]), ix08)).astype(np.int64)
        elif key == ("D", regs.actual_position):
            v = np.asarray(c["encoder_counts"], dtype=np.int64) * int(ix08 * mem.REGISTER_FRACTION)
        elif key == ("X", regs.actual_velocity):
            # the plant's velocity in 1/(Ix09·32) count per servo cycle (the
            # card differences its encoder; the model reads the motor itself)
            v = np.rint(sc.velocity_register(np.asarray(c["velocity_mm_s"]), ix09)).astype(np.int64)
        elif key == ("D", mem.virtual_following_error_address(m)):
            v = np.rint(sc.position_register(np.asarray(c["following_error_mm"]), ix08)).astype(np.int64)
        else:
            # plain memory: as it was at each tick (kept with the ticks), else as it is
            kept = c.get(memory_column(kind, address))
            v = kept if kept is not None else np.full(n, self.memory.get(key, 0), dtype=np.int64)
        return v & 0xFFFFFF if kind in ("X", "Y") else v

    def _gap_address(self) -> tuple[str, int] | None:
        """The Y word of the displacement sensor's A/D channel (None when it is not fitted)."""
        ds = self.rig.displacement_sensor
        return ("Y", mem.adc_address(ds.adc_channel)) if ds.enabled else None

    def _build_register_map(self) -> None:
        """The servo-owned registers, one word each from the last tick (plain Python).

        The same registers and formats as :meth:`_register`'s columns: the
        encoder counter, the DAC (16 bits at bit 8, 0 while killed), the A/D
        code MSB-aligned, and the position registers in 1/(Ix08·32) count
        (velocity 1/(Ix09·32) count per servo cycle).
        """
        m, sc, iv = self.motor, self._scaling(), self.ivars
        regs = mem.motor_registers(m, self.model)
        adc_shift, _ = mem.adc_field(self.rig.force_sensor.adc_bits)
        g = sc.volts_per_bit
        last = self._last_tick
        x08, x09 = 100 * m + 8, 100 * m + 9

        def dac() -> int:
            r = last()
            if r["mode"] == 0:
                return 0
            v = float(r["voltage_command_v"])
            v = 0.0 if math.isnan(v) else v
            return int(round(min(32767.0, max(-32768.0, v / g)))) << mem.DAC_BIT_OFFSET

        def commanded() -> int:
            pending = self._pending_command
            if pending is not None and pending[0] == self.axis.ticks:
                return pending[1]  # written since the last tick: the servo uses it next
            return int(round(sc.position_register(float(last()["position_command_mm"]), iv[x08])))

        self._now: dict[tuple[str, int], Callable[[], int]] = {
            ("X", mem.encoder_address(m)): lambda: int(last()["encoder_counts"]),
            ("Y", mem.dac_address(m)): dac,
            # the filter result: the servo's output, what the DAC gets (no commutation)
            ("X", mem.filter_output_address(m)): dac,
            ("Y", mem.adc_address(self.rig.pmac.adc_channel)): lambda: int(last()["adc_code"]) << adc_shift,
            ("D", regs.commanded_position): commanded,
            ("D", regs.actual_position): lambda: int(last()["encoder_counts"]) * int(iv[x08] * mem.REGISTER_FRACTION),
            ("X", regs.actual_velocity): lambda: int(round(sc.velocity_register(float(last()["velocity_mm_s"]), iv[x09]))),
            ("D", mem.virtual_following_error_address(m)): lambda: int(
                round(sc.position_register(float(last()["following_error_mm"]), iv[x08]))
            ),
        }
        gap = self._gap_address()
        if gap is not None:
            gap_shift, _ = mem.adc_field(self.rig.displacement_sensor.adc_bits)
            self._now[gap] = lambda: int(last()["gap_code"]) << gap_shift
        self._maccess = {}  # readers and writers over the new map
        self._commanded_key = ("D", regs.commanded_position)
        self._filter_output_key = ("X", mem.filter_output_address(m))
        self._pending_command: tuple[int, int] | None = None

    def _register_now(self, kind: str, address: int) -> int:
        """One register's contents now (X/Y unsigned 24-bit, D signed 48-bit)."""
        f = self._now.get((kind, address))
        v = f() if f is not None else self.memory.get((kind, address), 0)
        return v & 0xFFFFFF if kind in ("X", "Y") else v

    def _write_register(self, kind: str, address: int, raw: int, *, servo_cycle: bool = False) -> None:
        """Write a register; ``servo_cycle``: a PLC's write in the real-time interrupt.

        A write to the commanded position from the host steps the command
        (and holds there); from a PLC (``servo_cycle``) the servo takes it at
        its next cycle as the commanded trajectory, its velocity and
        acceleration the differences of the commanded positions (what the
        PID's feed-forward Ix32/Ix35 see).
        """
        m = self.motor
        if (kind, address) == self._filter_output_key:
            # the User Manual's variable O-command: in open loop (after O0)
            # the value written is the output, the DAC's from the next
            # servo cycle; closed or killed, the servo writes it itself
            if self.axis.mode == "open_loop":
                bits = (raw >> mem.DAC_BIT_OFFSET) & 0xFFFF
                bits = bits - 0x10000 if bits & 0x8000 else bits
                self._gather_flush()  # the ticks run so far had the old output
                self.axis.open_loop(bits * self._scaling().volts_per_bit)
            return
        if (kind, address) == self._commanded_key:
            if self.axis.mode in ("killed", "open_loop"):
                return  # writing the register of an open loop does not close it
            ix08 = self.ivars[100 * m + 8]
            if ix08 == 0:
                # Ix08 = 0 is in its range (0..8 388 607, SRM printed p.62):
                # the card multiplies every source count by Ix08 into the
                # extended position registers (TSRM Ixx08), so they all hold
                # 0 and a value written there stands for no count; the PID's
                # every term carries Ix08 (UM p.128), so the loop has no gain.
                # The command stays where it is; the register reads 0.
                return
            position = self._scaling().position_from_register(raw, ix08)
            if servo_cycle:
                self._pending_command = (self.axis.ticks, raw)
                self.axis.follow(position, 1.0)
            else:
                self.axis.set_command(position)
            return
        self._memory_write(kind, address, raw)

    def _memory_write(self, kind: str, address: int, raw: int) -> None:
        # the ticks kept for gathering carry the words they sample as they were
        self.memory[(kind, address)] = raw

    def _m_access(self, n: int) -> tuple[p.MDefinition | None, Callable[[], float], Callable[[float, bool], None]]:
        """Mn's reader and writer for its present definition (built once per definition).

        An X/Y definition reads its bit field of the 24-bit word and writes
        it into the word; a D definition reads the 48-bit word and writes the
        value rounded to an integer; another kind is a plain word; no
        definition (or ``*``) is the M-variable's own word. The registers the
        servo owns read from the last tick and write through
        :meth:`_write_register` (the commanded position, the filter output);
        every other address is plain memory.
        """
        d = self.mvars_def.get(n)
        hit = self._maccess.get(n)
        if hit is not None and hit[0] is d:
            return hit
        norm = None if d is None or d.kind == "*" or d.address is None else d.normalized()
        reader: Callable[[], float]
        writer: Callable[[float, bool], None]
        if norm is None:
            own = ("M", n)

            def reader() -> float:
                return float(self.memory.get(own, 0))

            def writer(value: float, servo_cycle: bool) -> None:
                self.memory[own] = int(round(value))

        else:
            assert norm.address is not None
            kind, address = norm.kind, norm.address
            key = (kind, address)
            now = self._now.get(key)
            servo_written = key in (self._commanded_key, self._filter_output_key)
            if kind in ("X", "Y"):
                field_of, with_field = norm.field_of, norm.with_field
                if now is not None:

                    def reader() -> float:
                        return float(field_of(now() & 0xFFFFFF))

                else:

                    def reader() -> float:
                        return float(field_of(self.memory.get(key, 0) & 0xFFFFFF))

                def word(value: float) -> int:
                    return with_field(self.memory.get(key, 0), value)

            else:
                if kind == "D" and now is not None:

                    def reader() -> float:
                        return float(now())

                else:

                    def reader() -> float:
                        return float(self.memory.get(key, 0))

                def word(value: float) -> int:
                    return int(round(value))

            if servo_written:

                def writer(value: float, servo_cycle: bool) -> None:
                    self._write_register(kind, address, word(value), servo_cycle=servo_cycle)

            elif kind in ("X", "Y"):

                def writer(value: float, servo_cycle: bool) -> None:
                    memory = self.memory  # a plain word: _memory_write's, its field set in place
                    memory[key] = with_field(memory.get(key, 0), value)

            else:

                def writer(value: float, servo_cycle: bool) -> None:
                    self._memory_write(kind, address, word(value))

        got = (d, reader, writer)
        self._maccess[n] = got
        return got

    def _m_read(self, n: int) -> float:
        hit = self._maccess.get(n)
        if hit is not None and hit[0] is self.mvars_def.get(n):
            return hit[1]()  # the common case (a PLC's reads every scan): one look-up
        return self._m_access(n)[1]()

    def _m_write(self, n: int, value: float, *, servo_cycle: bool = False) -> None:
        hit = self._maccess.get(n)
        if hit is None or hit[0] is not self.mvars_def.get(n):
            hit = self._m_access(n)
        hit[2](value, servo_cycle)

    # ------------------------------------------------------------ buffer memory

    def _plc_words(self) -> int:
        """Words of buffer storage the stored PLC programs take."""
        return sum(_plc_line_words(line) for lines in self.plc.values() for line in lines)

    def _open_memory_free(self) -> int:
        """Words of buffer storage free (``SIZE``): OPEN_MEMORY_WORDS less the
        PLC programs and the gather buffer reserved by ``DEFINE GATHER``."""
        return max(0, OPEN_MEMORY_WORDS - self._plc_words() - (self._gather_words or 0))

    def _store_plc_line(self, line: str) -> None:
        """Enter a line into the open PLC buffer, if open memory has room (ERR006)."""
        assert self._open_plc is not None
        if _plc_line_words(line) > self._open_memory_free():
            raise VirtualPmacError(ERR_NO_ROOM, f"no room in open memory for PLC {self._open_plc}")
        self._gather_flush()  # the open memory's room changes
        self.plc[self._open_plc].append(line)

