"""X-series control tables as data, one per model family (ROBOTIS e-Manual, transcribed).

Each row is one item: address, size in bytes, name, access (``R``/``RW``), initial value, range and unit.
Addresses below 64 are EEPROM (writable only with torque off), 64 and above RAM. A range bound is an
integer or ``"@A"``/``"-@A"``: (minus) the present value of the item at address A (Goal Position lies
within the position limits 52…48, Goal PWM within ±PWM Limit 36, …). A range that is a tuple of more than
two values lists the values allowed (Operating Mode). An initial value of ``None`` is set at power-on
from the motion (Goal Position = Present Position) or measured (Present Temperature).

Writing outside a fixed range answers Data Range Error (0x04), outside a range set by another item Data
Limit Error (0x06); the emulator (:mod:`kinrig.servo.emulator`), the driver's model checks and docs/servo.md
use these tables.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any

Bound = int | str


@dataclass(frozen=True)
class Item:
    address: int
    size: int
    name: str
    access: str  # "R" or "RW"
    initial: int | None
    range: tuple[Bound, ...] | None  # (low, high), allowed values (more than two), or None: any
    unit: str = ""

    @property
    def eeprom(self) -> bool:
        return self.address < 64

    @property
    def writable(self) -> bool:
        return self.access == "RW"

    @property
    def signed(self) -> bool:
        """Two's complement items: positions, velocities, currents, offsets (and Bus Watchdog's −1)."""
        return self.name in _SIGNED


_SIGNED = {
    "Homing Offset",
    "Bus Watchdog",
    "Goal PWM",
    "Goal Current",
    "Goal Velocity",
    "Goal Position",
    "Present PWM",
    "Present Load",
    "Present Current",
    "Present Velocity",
    "Present Position",
    "Velocity Trajectory",
    "Position Trajectory",
}


@dataclass(frozen=True)
class ControlTable:
    family: str
    items: tuple[Item, ...]

    @cached_property
    def by_address(self) -> dict[int, Item]:
        return {item.address: item for item in self.items}

    @cached_property
    def by_name(self) -> dict[str, Item]:
        return {item.name: item for item in self.items}

    @cached_property
    def size(self) -> int:
        """Bytes from address 0 to the end of the last item."""
        last = max(self.items, key=lambda item: item.address)
        return last.address + last.size

    @cached_property
    def owner(self) -> list[Item | None]:
        """The item each byte address belongs to (None: not in the table)."""
        owner: list[Item | None] = [None] * self.size
        for item in self.items:
            for a in range(item.address, item.address + item.size):
                owner[a] = item
        return owner

    def __getitem__(self, name: str) -> Item:
        return self.by_name[name]

    def with_model_number(self, number: int) -> ControlTable:
        """This family's table for a sibling model (same items, its own Model Number)."""
        items = tuple(Item(0, 2, "Model Number", "R", number, None) if i.address == 0 else i for i in self.items)
        return ControlTable(self.family, items)


def _indirect(first_address: int, count: int, first_data: int, number: int, low: int, high: int) -> list[Item]:
    """``count`` Indirect Address items (2 bytes, initially pointing at their Indirect Data) and their data."""
    rows = [
        Item(first_address + 2 * k, 2, f"Indirect Address {number + k}", "RW", first_data + k, (low, high))
        for k in range(count)
    ]
    rows += [Item(first_data + k, 1, f"Indirect Data {number + k}", "RW", 0, (0, 255)) for k in range(count)]
    return rows


def _x_table(family: str, model_number: int, eeprom: dict[str, Any], ram: dict[str, int], **extra: Any) -> ControlTable:
    """An X-series table: the rows every family shares, with per-family (initial, range) values."""
    rpm = "0.229 rev/min"
    rows = [
        Item(0, 2, "Model Number", "R", model_number, None),
        Item(2, 4, "Model Information", "R", 0, None),
        Item(6, 1, "Firmware Version", "R", 52, None),
        Item(7, 1, "ID", "RW", 1, (0, 252)),
        Item(8, 1, "Baud Rate", "RW", 1, eeprom["Baud Rate"]),
        Item(9, 1, "Return Delay Time", "RW", 250, (0, 254), "2 µs"),
        Item(10, 1, "Drive Mode", "RW", 0, eeprom["Drive Mode"]),
        Item(11, 1, "Operating Mode", "RW", 3, eeprom["Operating Mode"]),
        Item(12, 1, "Secondary(Shadow) ID", "RW", 255, (0, 255)),  # 253…255 switch it off
        Item(13, 1, "Protocol Type", "RW", 2, eeprom["Protocol Type"]),
        Item(20, 4, "Homing Offset", "RW", 0, (-1_044_479, 1_044_479), "1 pulse"),
        Item(24, 4, "Moving Threshold", "RW", 10, (0, 1023), rpm),
        Item(31, 1, "Temperature Limit", "RW", eeprom["Temperature Limit"], (0, 100), "1 °C"),
        Item(32, 2, "Max Voltage Limit", "RW", eeprom["Max Voltage Limit"][0], eeprom["Max Voltage Limit"][1], "0.1 V"),
        Item(34, 2, "Min Voltage Limit", "RW", eeprom["Min Voltage Limit"][0], eeprom["Min Voltage Limit"][1], "0.1 V"),
        Item(36, 2, "PWM Limit", "RW", 885, (0, 885), "0.113 %"),
        Item(44, 4, "Velocity Limit", "RW", eeprom["Velocity Limit"][0], eeprom["Velocity Limit"][1], rpm),
        Item(48, 4, "Max Position Limit", "RW", 4095, (0, 4095), "1 pulse"),
        Item(52, 4, "Min Position Limit", "RW", 0, (0, 4095), "1 pulse"),
        Item(63, 1, "Shutdown", "RW", eeprom["Shutdown"], (0, 255)),
        Item(64, 1, "Torque Enable", "RW", 0, (0, 1)),
        Item(65, 1, "LED", "RW", 0, (0, 1)),
        Item(68, 1, "Status Return Level", "RW", 2, (0, 2)),
        Item(69, 1, "Registered Instruction", "R", 0, (0, 1)),
        Item(70, 1, "Hardware Error Status", "R", 0, None),
        Item(76, 2, "Velocity I Gain", "RW", ram["Velocity I Gain"], (0, 16383)),
        Item(78, 2, "Velocity P Gain", "RW", ram["Velocity P Gain"], (0, 16383)),
        Item(80, 2, "Position D Gain", "RW", ram["Position D Gain"], (0, 16383)),
        Item(82, 2, "Position I Gain", "RW", 0, (0, 16383)),
        Item(84, 2, "Position P Gain", "RW", ram["Position P Gain"], (0, 16383)),
        Item(88, 2, "Feedforward 2nd Gain", "RW", 0, (0, 16383)),
        Item(90, 2, "Feedforward 1st Gain", "RW", 0, (0, 16383)),
        Item(98, 1, "Bus Watchdog", "RW", 0, (0, 127), "20 ms"),  # 0 clears, −1 (0xFF) after it tripped
        Item(100, 2, "Goal PWM", "RW", 0, ("-@36", "@36"), "0.113 %"),
        Item(104, 4, "Goal Velocity", "RW", 0, ("-@44", "@44"), rpm),
        Item(108, 4, "Profile Acceleration", "RW", 0, (0, 32767), "214.577 rev/min² or 1 ms"),
        Item(112, 4, "Profile Velocity", "RW", 0, (0, 32767), rpm),
        Item(116, 4, "Goal Position", "RW", None, ("@52", "@48"), "1 pulse"),
        Item(120, 2, "Realtime Tick", "R", 0, (0, 32767), "1 ms"),
        Item(122, 1, "Moving", "R", 0, (0, 1)),
        Item(123, 1, "Moving Status", "R", 0, None),
        Item(124, 2, "Present PWM", "R", 0, None, "0.113 %"),
        Item(126, 2, *extra["load"]),
        Item(128, 4, "Present Velocity", "R", 0, None, rpm),
        Item(132, 4, "Present Position", "R", None, None, "1 pulse"),
        Item(136, 4, "Velocity Trajectory", "R", 0, None, rpm),
        Item(140, 4, "Position Trajectory", "R", None, None, "1 pulse"),
        Item(144, 2, "Present Input Voltage", "R", extra["voltage"][0], None, "0.1 V"),
        Item(146, 1, "Present Temperature", "R", None, None, "1 °C"),
    ]
    for key in ("Startup Configuration", "PWM Slope", "Current Limit", "Goal Current"):
        if key in extra:
            rows.append(Item(*extra[key]))
    if "Backup Ready" in extra:
        rows.append(Item(147, 1, "Backup Ready", "R", 0, (0, 1)))
    rows += extra["indirect"]
    return ControlTable(family, tuple(sorted(rows, key=lambda item: item.address)))


_INDIRECT_430 = _indirect(168, 28, 224, 1, 64, 661) + _indirect(578, 28, 634, 29, 64, 661)
_INDIRECT_330 = _indirect(168, 20, 208, 1, 64, 227)

XL430_W250 = _x_table(
    "XL430-W250",
    1060,
    {
        "Baud Rate": (0, 7),
        "Drive Mode": (0, 13),
        "Operating Mode": (1, 3, 4, 16),
        "Protocol Type": (1, 2),
        "Temperature Limit": 72,
        "Max Voltage Limit": (140, (60, 140)),
        "Min Voltage Limit": (60, (60, 140)),
        "Velocity Limit": (265, (0, 1023)),
        "Shutdown": 52,
    },
    {"Velocity I Gain": 1000, "Velocity P Gain": 100, "Position D Gain": 4000, "Position P Gain": 640},
    load=("Present Load", "R", 0, (-1000, 1000), "0.1 %"),
    voltage=(120,),
    **{"Startup Configuration": (60, 1, "Startup Configuration", "RW", 0, (0, 3)), "Backup Ready": ()},
    indirect=_INDIRECT_430,
)

XM430_W350 = _x_table(
    "XM430-W350",
    1020,
    {
        "Baud Rate": (0, 7),
        "Drive Mode": (0, 1),
        "Operating Mode": (0, 1, 3, 4, 5, 16),
        "Protocol Type": (1, 2),
        "Temperature Limit": 80,
        # the e-Manual prints 110 ~ 300 (an XM540 range) beside initial values 160/95: 9.5 … 16 V here
        "Max Voltage Limit": (160, (95, 160)),
        "Min Voltage Limit": (95, (95, 160)),
        "Velocity Limit": (200, (0, 1023)),
        "Shutdown": 52,
    },
    {"Velocity I Gain": 1920, "Velocity P Gain": 100, "Position D Gain": 0, "Position P Gain": 800},
    load=("Present Current", "R", 0, None, "2.69 mA"),
    voltage=(120,),
    **{
        "Current Limit": (38, 2, "Current Limit", "RW", 1193, (0, 1193), "2.69 mA"),
        "Goal Current": (102, 2, "Goal Current", "RW", 0, ("-@38", "@38"), "2.69 mA"),
    },
    indirect=_INDIRECT_430,
)

XC430_W150 = _x_table(
    "XC430-W150",
    1070,
    {
        "Baud Rate": (0, 7),
        "Drive Mode": (0, 1),
        "Operating Mode": (1, 3, 4, 16),
        "Protocol Type": (1, 2),
        "Temperature Limit": 80,
        "Max Voltage Limit": (160, (60, 160)),
        "Min Voltage Limit": (60, (60, 160)),
        "Velocity Limit": (460, (0, 1023)),
        "Shutdown": 52,
    },
    {"Velocity I Gain": 1920, "Velocity P Gain": 100, "Position D Gain": 0, "Position P Gain": 460},
    load=("Present Load", "R", 0, (-1000, 1000), "0.1 %"),
    voltage=(120,),
    indirect=_INDIRECT_430,
)

XL330_M288 = _x_table(
    "XL330-M288",
    1200,
    {
        "Baud Rate": (0, 6),
        "Drive Mode": (0, 5),
        "Operating Mode": (0, 1, 3, 4, 5, 16),
        "Protocol Type": (2, 22),
        "Temperature Limit": 70,
        "Max Voltage Limit": (70, (31, 70)),
        "Min Voltage Limit": (35, (31, 70)),
        "Velocity Limit": (445, (0, 2047)),
        "Shutdown": 53,
    },
    {"Velocity I Gain": 1600, "Velocity P Gain": 180, "Position D Gain": 0, "Position P Gain": 400},
    load=("Present Current", "R", 0, None, "1 mA"),
    voltage=(50,),
    **{
        "Startup Configuration": (60, 1, "Startup Configuration", "RW", 0, (0, 3)),
        "PWM Slope": (62, 1, "PWM Slope", "RW", 140, (1, 255), "1.977 mV/ms"),
        "Current Limit": (38, 2, "Current Limit", "RW", 1750, (0, 1750), "1 mA"),
        "Goal Current": (102, 2, "Goal Current", "RW", 0, ("-@38", "@38"), "1 mA"),
        "Backup Ready": (),
    },
    indirect=_INDIRECT_330,
)

#: family name → table
TABLES: dict[str, ControlTable] = {t.family: t for t in (XL430_W250, XM430_W350, XC430_W150, XL330_M288)}

# Baud Rate (8) value → bits per second
BAUD_RATES = {0: 9600, 1: 57_600, 2: 115_200, 3: 1_000_000, 4: 2_000_000, 5: 3_000_000, 6: 4_000_000, 7: 4_500_000}
