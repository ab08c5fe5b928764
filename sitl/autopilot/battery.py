"""The emulated autopilot's battery: a charge that drains while the vehicle is armed, and the
pack voltage that goes with it, as SYS_STATUS and BATTERY_STATUS report them.

The voltage is PX4's own linear estimate read backwards: a cell at `CELL_EMPTY_V` is 0 %, at
`CELL_FULL_V` 100 % (PX4's BAT_V_EMPTY and BAT_V_CHARGED defaults). The drain is a fixed rate
while armed, not a model of the motors' current: enough to put a flight through the companion's
battery checks at a chosen moment.
"""

from __future__ import annotations

import dataclasses

CELLS = 4
CELL_EMPTY_V, CELL_FULL_V = 3.5, 4.05


@dataclasses.dataclass
class Battery:
    """Charge (%) from `start_pct`, less `drain_pct_per_min` for every minute armed."""

    start_pct: float = 90.0
    drain_pct_per_min: float = 0.0
    charge_pct: float = dataclasses.field(init=False)

    def __post_init__(self) -> None:
        self.charge_pct = self.start_pct

    def advance(self, dt_s: float, armed: bool) -> None:
        if armed:
            self.charge_pct = max(0.0, self.charge_pct - self.drain_pct_per_min * dt_s / 60.0)

    @property
    def remaining_pct(self) -> int:
        """As battery_remaining carries it: whole percent, rounded down (never more left than
        there is)."""
        return int(self.charge_pct)

    @property
    def cell_mv(self) -> int:
        return int(1000.0 * (CELL_EMPTY_V + (CELL_FULL_V - CELL_EMPTY_V) * self.charge_pct / 100.0))

    @property
    def voltage_mv(self) -> int:
        return CELLS * self.cell_mv
