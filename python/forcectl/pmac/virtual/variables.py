"""I, P, Q and M variables of the virtual PMAC: defaults, writes, reads, formats.

The I-variables start at the PMAC(1) factory defaults of the implemented
subset; integer ones roll over on out-of-range writes as on the card; a
write to the rig motor's servo I-variables retunes its PID and limits.
A PLC's writes (:mod:`.plc_env`) take the same path as the host's; M-variables
read and write through their definitions (:mod:`.registers`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

from .. import memory as mem
from .. import protocol as p
from ..servo import MOTOR_DEFAULTS
from .faults import VirtualPmacError

if TYPE_CHECKING:
    from ... import _native
    from ...config import Rig

__all__ = ["GLOBAL_DEFAULTS", "Variables", "framing"]

# global I-variables with defaults (PMAC(1); reference 2.2-2.4, 4.5, 4.6)
GLOBAL_DEFAULTS: dict[int, float] = {1: 0, 3: 1, 4: 0, 5: 0, 6: 3, 7: 0, 8: 2, 9: 2, 19: 1, 20: 0, 45: 0}
GLOBAL_DEFAULTS.update({n: 0 for n in range(21, 45)})
# integer I-variables that roll over modulo their range (value range 0..m-1)
_ROLL = {1: 4, 3: 4, 4: 4, 5: 4, 6: 4, 9: 4, 45: 4}
_MOTOR_ROLL = {0: 2, 34: 2}
# motor I-variables shown in hex with I9 bit 1 (addresses)
_MOTOR_HEX = {2, 3, 4, 5, 10, 25, 81, 83}
_HEX_GLOBAL = set(range(21, 45))

# motor I-variables that hold an address, with their defaults by motor
MOTOR_ADDRESS_IVARS: dict[int, Callable[[int], int]] = {
    2: mem.dac_address,
    3: mem.conversion_table_address,
    4: mem.conversion_table_address,
    25: mem.flag_address,
}


def default_address(m: int, k: int) -> float:
    """Get the default of motor ``m``'s address I-variable Ix``k`` (Ix02, Ix03, Ix04, Ix25)."""
    return float(MOTOR_ADDRESS_IVARS[k](m))


def framing(ivars: dict[int, float]) -> tuple[int, int]:
    """Get I3 and I6 as the reply framing uses them."""
    return int(ivars[3]) % 4, int(ivars[6]) % 4


def _wrap24(v: int) -> int:
    v &= 0xFFFFFF
    return v - (1 << 24) if v & 0x800000 else v


class Variables:
    """The variables of a virtual PMAC (a part of it)."""

    rig: Rig
    model: p.Model
    motor: int
    axis: _native.PmacAxis
    ivars: dict[int, float]
    pvars: dict[int, float]
    qvars: dict[int, float]
    mvars_def: dict[int, p.MDefinition]

    if TYPE_CHECKING:

        def _m_read(self, n: int) -> float: ...

        def _m_write(self, n: int, value: float) -> None: ...

        def _retune(self) -> None: ...

        def _gather_flush(self) -> None: ...

    def default_ivar(self, n: int) -> float:
        """Get the factory default of In (``In=*``)."""
        if n < 100:
            if n == 10:
                return float(self.rig.servo_i10)
            return float(GLOBAL_DEFAULTS.get(n, 0))
        m, k = divmod(n, 100)
        if k == 0:
            return 1.0 if m == self.motor else 0.0
        if m <= 8 and k in MOTOR_ADDRESS_IVARS:  # per-motor addresses, as _load_defaults sets them
            return default_address(m, k)
        return float(MOTOR_DEFAULTS.get(k, 0))

    def m_definition(self, n: int) -> p.MDefinition | None:
        """Get Mn's definition (None: not defined)."""
        return self.mvars_def.get(n)

    def define_m(self, first: int, last: int, d: p.MDefinition) -> None:
        """``Mfirst..last->definition`` (``*`` removes the definitions)."""
        for n in range(first, last + 1):
            if d.kind == "*":
                self.mvars_def.pop(n, None)
            else:
                self.mvars_def[n] = d

    def get_variable(self, letter: str, n: int) -> float:
        """Get In, Pn, Qn or Mn."""
        if letter == "I":
            return self.ivars.get(n, 0.0)
        if letter == "P":
            return self.pvars.get(n, 0.0)
        if letter == "Q":
            return self.qvars.get(n, 0.0)
        return self._m_read(n)

    def set_variable(self, letter: str, n: int, value: float) -> None:
        """Set In, Pn, Qn or Mn, as the card does (roll-over, retuning, the follower)."""
        if not math.isfinite(value):
            raise VirtualPmacError(3, f"{letter}{n}: not a number")
        if letter == "P":
            self.pvars[n] = value
            return
        if letter == "Q":
            self.qvars[n] = value
            return
        if letter == "M":
            self._m_write(n, value)
            return
        # I-variables: integer ones roll over, motor servo ones retune; the
        # ticks kept for gathering are sampled first with the values they ran with
        self._gather_flush()
        if n < 100:
            if n in _ROLL:
                value = float(int(value) % _ROLL[n])
            if n == 10:
                self.ivars[10] = value  # reported; the servo keeps the rig's period
                return
            self.ivars[n] = value
            return
        m, k = divmod(n, 100)
        if m > 8:
            self.ivars[n] = value
            return
        if k in _MOTOR_ROLL:
            value = float(int(value) % _MOTOR_ROLL[k])
        elif k in (8, 9):
            # Ix08/Ix09 range 0..8 388 607 (SRM printed p.62-63); out-of-range
            # writes roll over like the card's other integer variables
            value = float(int(round(value)) & 0x7FFFFF)
        elif k in (30, 31, 32, 33, 35, 63):
            value = float(_wrap24(int(round(value))))
        elif k == 69:
            value = float(int(round(value)) & 0x7FFF)
        old = self.ivars.get(n)
        self.ivars[n] = value
        if m == self.motor and k in (8, 9, 11, 12, 28, 29, 30, 31, 32, 33, 34, 35, 60, 63, 64, 65, 69):
            try:
                self._retune()
            except VirtualPmacError:
                self.ivars[n] = old if old is not None else value
                raise

    def format_variable(self, letter: str, n: int) -> str:
        """Get a variable as the card prints it (I9: long form, addresses in hex)."""
        v = self.get_variable(letter, n)
        long_form = int(self.ivars[9]) & 1
        hex_addr = int(self.ivars[9]) & 2
        if letter == "I" and hex_addr and ((n >= 100 and n % 100 in _MOTOR_HEX) or n in _HEX_GLOBAL):
            text = f"${int(v):X}"
        else:
            text = p.format_number(int(v) if float(v).is_integer() else v)
        return f"{letter}{n}={text}" if long_form else text
