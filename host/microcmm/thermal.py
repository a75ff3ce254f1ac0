"""Temperature: leg lengths and workpiece sizes corrected to the reference temperature (20 °C, ISO 1),
and what the correction leaves in the budget.

The machine file's geometry holds at ``reference_C``. A leg is its dead distance (the structure
from the pivot to the laser's zero) plus the laser's reading; the structure expands with the
legs' temperature, so at ``T`` the leg is ``α · d · (T − T_ref)`` longer than the file's
``d + r``: that goes onto the reading (:func:`leg_correction_mm`). What the correction cannot know
— the sensor's own error and the coefficient's — stays as a standard uncertainty on the dead
distances (:func:`leg_sigma_mm`). A workpiece's sizes come back to 20 °C by its own coefficient
(:func:`part_scale`). The lasers' own temperature drift (the ILD 1302's datasheet: 0.03 % FSO/K)
and the frame's expansion are not modelled here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import MicroCMMError

REFERENCE_C = 20.0  # ISO 1: the temperature at which lengths are stated


@dataclass(frozen=True)
class Thermal:
    """The machine file's ``[thermal]``: coefficients (1/K), sensor channels and their uncertainty (K)."""

    leg_cte_per_K: float
    leg_cte_u_per_K: float
    leg_sensor: int  # the controller's temperature channel on the legs
    part_sensor: int  # the channel on the workpiece (the table)
    sensor_u_K: float  # standard uncertainty of one sensor's reading
    reference_C: float = REFERENCE_C


@dataclass(frozen=True)
class Temperatures:
    """What the controller's sensors read (°C; None for a channel without a reading) and when."""

    celsius: tuple
    tick: int

    def channel(self, k: int, what: str) -> float:
        """Channel ``k``'s reading (°C); a ThermalError naming ``what`` it was for if there is none."""
        if k >= len(self.celsius) or self.celsius[k] is None:
            raise ThermalError(f"temperature channel {k} ({what}) has no reading: the controller reports "
                               f"{len(self.celsius)} channel(s) {list(self.celsius)}")
        return float(self.celsius[k])


class ThermalError(MicroCMMError, RuntimeError):
    """A correction needs a temperature the controller does not report."""


def from_message(msg, none_code: int) -> Temperatures:
    """A ``temperature`` message (milli-°C, ``none_code`` for no reading) as :class:`Temperatures`."""
    return Temperatures(tuple(None if v == none_code else v / 1000.0 for v in msg.milli_c), msg.tick)


def leg_correction_mm(machine, leg_C: float) -> np.ndarray:
    """``(3,)`` mm to add to the laser readings: the dead distances' expansion from the reference."""
    th = machine.thermal
    return th.leg_cte_per_K * machine.dead_distance * (leg_C - th.reference_C)


def leg_sigma_mm(machine, leg_C: float) -> float:
    """Standard uncertainty (mm) the correction leaves on a leg: the sensor's and the coefficient's,
    the larger leg's (one value for the budget's per-leg entry)."""
    th = machine.thermal
    d = float(np.max(machine.dead_distance))
    return d * float(np.hypot(th.leg_cte_per_K * th.sensor_u_K, th.leg_cte_u_per_K * (leg_C - th.reference_C)))


def part_scale(part_C: float, cte_per_K: float, reference_C: float = REFERENCE_C) -> float:
    """The factor that brings a workpiece's sizes measured at ``part_C`` back to the reference."""
    return 1.0 / (1.0 + cte_per_K * (part_C - reference_C))
