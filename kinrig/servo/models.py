"""The servo models a puppet may use, and the X-series control table addresses kinrig touches.

All supported models are ROBOTIS X-series (Protocol 2.0); each belongs to a control-table family of
:mod:`kinrig.servo.control_table` (the addresses below are common to all of them); a new model is one more
row of :data:`MODELS`. Positions are ``resolution`` ticks a turn (0 … resolution−1 in position mode);
Profile Velocity is in units of ``velocity_unit_rpm`` (0 means "as fast as possible"). ``stall_current_ma``
and ``no_load_rpm`` are the e-Manual's specifications at the recommended voltage (the emulator's physics
and the driver's stall guard use them). The emulator's motor model (:mod:`kinrig.servo.emulator.physics`) adds
three constants per model, shares of the stall current: ``friction_share`` (what turning at all takes),
``viscous_share`` (what more the no-load speed takes) and ``stall_accel_rev_s2`` (the acceleration the
stall current gives the bare shaft); and ``heat_rise_c``, the steady temperature rise at the stall current.
"""

from __future__ import annotations

from dataclasses import dataclass

from kinrig.core.errors import KinrigError
from kinrig.servo import control_table as ct


@dataclass(frozen=True)
class Field:
    """One control table item: address, size in bytes, EEPROM (writable only with torque off)."""

    address: int
    size: int

    @property
    def eeprom(self) -> bool:
        return self.address < TORQUE_ENABLE.address


def _item(*names: str) -> Field:
    """The address and size of the item called ``names`` (one name, or one per family) in every family's table.

    The X-series families share their addresses; a table that disagrees is a transcription error, caught here.
    """
    found = {
        (table.by_name[name].address, table.by_name[name].size)
        for table in ct.TABLES.values()
        for name in names
        if name in table.by_name
    }
    if len(found) != 1:
        raise AssertionError(f"control tables disagree on {names}: {sorted(found)}")
    ((address, size),) = found
    return Field(address, size)


# The X-series items kinrig and its emulator use by name (from the tables in kinrig.servo.control_table)
MODEL_NUMBER = _item("Model Number")
FIRMWARE_VERSION = _item("Firmware Version")
ID = _item("ID")
BAUD_RATE = _item("Baud Rate")
RETURN_DELAY_TIME = _item("Return Delay Time")  # units of 2 µs
DRIVE_MODE = _item("Drive Mode")
OPERATING_MODE = _item("Operating Mode")
HOMING_OFFSET = _item("Homing Offset")
VELOCITY_LIMIT = _item("Velocity Limit")
MAX_POSITION_LIMIT = _item("Max Position Limit")
MIN_POSITION_LIMIT = _item("Min Position Limit")
SECONDARY_ID = _item("Secondary(Shadow) ID")
TEMPERATURE_LIMIT = _item("Temperature Limit")
CURRENT_LIMIT = _item("Current Limit")  # current-sensing models only (XM430, XL330)
SHUTDOWN = _item("Shutdown")
TORQUE_ENABLE = _item("Torque Enable")
LED = _item("LED")
STATUS_RETURN_LEVEL = _item("Status Return Level")
REGISTERED_INSTRUCTION = _item("Registered Instruction")
HARDWARE_ERROR_STATUS = _item("Hardware Error Status")
BUS_WATCHDOG = _item("Bus Watchdog")  # units of 20 ms; 0 off (and clears a trip), reads −1 (0xFF) once tripped
POSITION_P_GAIN = _item("Position P Gain")
PWM_LIMIT = _item("PWM Limit")
GOAL_PWM = _item("Goal PWM")
GOAL_CURRENT = _item("Goal Current")  # current-sensing models only (XM430, XL330)
GOAL_VELOCITY = _item("Goal Velocity")
PROFILE_ACCELERATION = _item("Profile Acceleration")
PROFILE_VELOCITY = _item("Profile Velocity")
GOAL_POSITION = _item("Goal Position")
REALTIME_TICK = _item("Realtime Tick")
MOVING = _item("Moving")
MOVING_STATUS = _item("Moving Status")
PRESENT_PWM = _item("Present PWM")
PRESENT_CURRENT = _item(
    "Present Current", "Present Load"
)  # Present Load (0.1 % units) on models without current sensing
PRESENT_VELOCITY = _item("Present Velocity")
PRESENT_POSITION = _item("Present Position")
VELOCITY_TRAJECTORY = _item("Velocity Trajectory")
POSITION_TRAJECTORY = _item("Position Trajectory")
PRESENT_INPUT_VOLTAGE = _item("Present Input Voltage")
PRESENT_TEMPERATURE = _item("Present Temperature")
BACKUP_READY = _item("Backup Ready")
BUS_WATCHDOG_TRIPPED = 0xFF  # Bus Watchdog's byte after a trip (−1)

CURRENT_MODE = 0  # Operating Mode values (current-sensing models only: 0 and 5)
VELOCITY_MODE = 1
POSITION_MODE = 3  # position control within one turn
EXTENDED_POSITION_MODE = 4  # multi-turn, ±1,048,575 ticks, no position limits
CURRENT_POSITION_MODE = 5  # current-based position control (multi-turn, like mode 4)
PWM_MODE = 16  # Goal PWM drives the motor directly (voltage control)

# Hardware Error Status bits (address 70)
HW_INPUT_VOLTAGE = 0x01
HW_OVERHEATING = 0x04
HW_ENCODER = 0x08
HW_ELECTRICAL_SHOCK = 0x10
HW_OVERLOAD = 0x20
HW_ERROR_NAMES = {
    HW_INPUT_VOLTAGE: "input voltage",
    HW_OVERHEATING: "overheating",
    HW_ENCODER: "motor encoder",
    HW_ELECTRICAL_SHOCK: "electrical shock",
    HW_OVERLOAD: "overload",
}


def describe_hardware_error(bits: int) -> str:
    names = [name for bit, name in HW_ERROR_NAMES.items() if bits & bit]
    return ", ".join(names) if names else f"0x{bits:02x}"


@dataclass(frozen=True)
class ServoModel:
    name: str
    model_number: int
    family: str  # control table family (kinrig.servo.control_table.TABLES)
    stall_current_ma: float
    no_load_rpm: float
    resolution: int = 4096  # ticks a turn
    velocity_unit_rpm: float = 0.229  # one Profile Velocity unit
    friction_share: float = 0.1  # of the stall current: to turn at all (Coulomb friction)
    viscous_share: float = 0.2  # … and this much more at the no-load speed (viscous drag, back-EMF)
    stall_accel_rev_s2: float = 20.0  # the bare shaft's acceleration at the stall current
    heat_rise_c: float = 80.0  # steady temperature rise at the stall current

    @property
    def max_position(self) -> int:
        return self.resolution - 1

    @property
    def table(self) -> ct.ControlTable:
        """This model's control table (its family's, with its own Model Number)."""
        return ct.TABLES[self.family].with_model_number(self.model_number)

    @property
    def current_unit_ma(self) -> float | None:
        """mA of one Present Current unit (2.69 on XM430, 1 on XL330), None for Present Load models."""
        unit = ct.TABLES[self.family].by_address[126].unit
        return float(unit.split()[0]) if unit.endswith("mA") else None

    def load_share(self, raw: int) -> float:
        """|Present Current| (or |Present Load|) ``raw`` as a share of the stall current: 1.0 = stalled."""
        unit = self.current_unit_ma
        return abs(raw) * unit / self.stall_current_ma if unit is not None else abs(raw) / 1000.0

    def raw_load(self, share: float) -> int:
        """The Present Current (or Load) value of a signed ``share`` of the stall current (inverse of
        :meth:`load_share`)."""
        unit = self.current_unit_ma
        return round(share * self.stall_current_ma / unit) if unit is not None else round(share * 1000.0)


MODELS: dict[str, ServoModel] = {
    m.name: m
    for m in (
        # the four families transcribed from the e-Manual, then siblings on the closest family's table
        ServoModel("XL430-W250", 1060, "XL430-W250", 1400, 61),
        ServoModel("XM430-W350", 1020, "XM430-W350", 2300, 46),
        ServoModel("XC430-W150", 1070, "XC430-W150", 1400, 106),
        ServoModel("XL330-M288", 1200, "XL330-M288", 1470, 103),
        ServoModel("XM430-W210", 1030, "XM430-W350", 2300, 77),
        ServoModel("XC430-W240", 1080, "XC430-W150", 1400, 70),
        ServoModel("XC330-M181", 1230, "XL330-M288", 1800, 129),
        ServoModel("XC330-M288", 1240, "XL330-M288", 1800, 81),
        ServoModel("XL330-M077", 1190, "XL330-M288", 1470, 383),
    )
}
BY_NUMBER: dict[int, ServoModel] = {m.model_number: m for m in MODELS.values()}


def model_by_name(name: str) -> ServoModel:
    """The model called ``name`` (case-insensitive); KinrigError listing the known ones otherwise."""
    for key, model in MODELS.items():
        if key.lower() == name.lower():
            return model
    raise KinrigError(f"unknown servo model {name!r} (known: {', '.join(MODELS)})")


def model_name(number: int) -> str:
    """The name of model number ``number``, or ``"model <number>"`` if it is not in the table."""
    model = BY_NUMBER.get(number)
    return model.name if model else f"model {number}"
