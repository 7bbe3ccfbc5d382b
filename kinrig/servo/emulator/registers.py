"""One servo's control table: its bytes, and the e-Manual's rules for reading and writing them.

The items and their addresses, sizes, access, initial values and ranges are data
(:mod:`kinrig.servo.control_table`); this module applies them. Items are little-endian at their addresses,
signed ones in two's complement.

**Writes.** A write must start at an item of the table and cover whole items (Data Length Error 0x05
otherwise; bytes in the gaps between items are ignored). Read-only items, EEPROM items (address < 64)
while torque is on, and the goals (Goal PWM, Current, Velocity, Position) after a Bus Watchdog trip answer
Access Error 0x07, as does any Bus Watchdog value but 0 while it reads −1 (tripped). A value outside its
fixed range answers Data Range Error 0x04, outside a range set by another item (Goal Position within the
position limits, Goal PWM within ±PWM Limit, …) Data Limit Error 0x06; in Extended Position (4) and
Current-based Position (5) modes Goal Position lies within ±1,048,575 and the position limits are not used.
Torque Enable written 1 while Hardware Error Status is set answers Result Fail 0x01: torque stays off
until a reboot. Nothing of a refused write lands. RAM items, the goals among them, are written whatever
Torque Enable is (only EEPROM is locked by torque).

**Reads** must lie inside the table (Access Error otherwise). Indirect Data N reads and writes the byte at
the address Indirect Address N holds.

**Reg Write** checks a write by these rules and keeps it (Registered Instruction reads 1) for Action.
**Control Table Backup** stores the whole table; a restore brings back its EEPROM area.
"""

from __future__ import annotations

from kinrig.servo import control_table as ct
from kinrig.servo import models as m
from kinrig.servo import protocol as p

EEPROM_END = m.TORQUE_ENABLE.address  # addresses below it are EEPROM
TORQUE = m.TORQUE_ENABLE.address
BUS_WATCHDOG = m.BUS_WATCHDOG.address
OPERATING_MODE = m.OPERATING_MODE.address
GOAL_POSITION = m.GOAL_POSITION.address
EXTENDED_LIMIT = 1_048_575  # |Goal Position| in the multi-turn modes
#: the goals a tripped Bus Watchdog locks: Goal PWM, Goal Current, Goal Velocity, Goal Position
GOALS = tuple(item.address for item in (m.GOAL_PWM, m.GOAL_CURRENT, m.GOAL_VELOCITY, m.GOAL_POSITION))
MULTI_TURN = (m.EXTENDED_POSITION_MODE, m.CURRENT_POSITION_MODE)


class Registers:
    """The control table of one servo of ``model``: ``table`` holds the bytes.

    :meth:`get` and :meth:`put` read and write an item without rules (the servo's own updates);
    :meth:`read_table`, :meth:`check` and :meth:`apply` are the bus's accesses, by the module docstring's rules.
    """

    def __init__(self, model: m.ServoModel) -> None:
        self.model = model
        self.spec = model.table
        self.table = bytearray(self.spec.size)
        #: address → (end, signed) of every item: the hot lookups of get() and put()
        self._fields = {item.address: (item.address + item.size, item.signed) for item in self.spec.items}
        #: the Indirect Address item of every Indirect Data item, by the data item's address
        self._pointers = {
            item.address: self.spec[item.name.replace("Data", "Address")].address
            for item in self.spec.items
            if item.name.startswith("Indirect Data")
        }
        self.registered: tuple[int, bytes] | None = None  # a Reg Write waiting for Action
        self.backup: bytes | None = None  # the table as Control Table Backup stored it

    # -- items, without rules -----------------------------------------------------------------------------
    def get(self, item: m.Field | int) -> int:
        address = item if isinstance(item, int) else item.address
        end, signed = self._fields[address]
        return int.from_bytes(self.table[address:end], "little", signed=signed)

    def put(self, address: int, value: int) -> None:
        end = self._fields[address][0]
        self.table[address:end] = p.encode(int(value), end - address)

    @property
    def id(self) -> int:
        return self.table[m.ID.address]

    @property
    def torque(self) -> bool:
        return bool(self.table[TORQUE])

    @property
    def hardware_error(self) -> int:
        return self.table[m.HARDWARE_ERROR_STATUS.address]

    @property
    def error_byte(self) -> int:
        """The status error byte's alert bit: set while Hardware Error Status is."""
        return p.ERR_ALERT if self.hardware_error else 0

    @property
    def status_return_level(self) -> int:
        return self.table[m.STATUS_RETURN_LEVEL.address]

    @property
    def return_delay_s(self) -> float:
        return self.table[m.RETURN_DELAY_TIME.address] * 2e-6

    @property
    def baudrate(self) -> int:
        return ct.BAUD_RATES.get(self.table[m.BAUD_RATE.address], 0)

    @property
    def watchdog_tripped(self) -> bool:
        return self.table[BUS_WATCHDOG] == m.BUS_WATCHDOG_TRIPPED

    def reset(self, keep: tuple[int, ...] = (), ram_only: bool = False) -> None:
        """Items (all, or the RAM ones) back to their initial values, but those at ``keep``."""
        for item in self.spec.items:
            if item.address in keep or (ram_only and item.eeprom) or item.initial is None:
                continue
            self.put(item.address, item.initial)

    def factory_reset(self, option: int) -> None:
        """0xFF: every item; 0x01: all but ID; 0x02: all but ID and Baud Rate (then a reboot)."""
        keep = {0xFF: (), 0x01: (m.ID.address,), 0x02: (m.ID.address, m.BAUD_RATE.address)}[option]
        self.reset(keep)

    # -- the bus's accesses -------------------------------------------------------------------------------
    def read_table(self, address: int, size: int) -> tuple[int, bytes]:
        """(error number, bytes) of a read of ``size`` bytes at ``address``, Indirect Data resolved."""
        if size < 1 or address + size > len(self.table):
            return p.ERR_ACCESS, b""
        data = bytearray(self.table[address : address + size])
        owner = self.spec.owner
        for k in range(size):
            item = owner[address + k]
            if item is not None and item.address in self._pointers:
                pointer = self.get(self._pointers[item.address])
                data[k] = self.table[pointer] if pointer < len(self.table) else 0
        return 0, bytes(data)

    def check(self, address: int, data: bytes) -> int:
        """The error number a write of ``data`` at ``address`` would get (0: it would land)."""
        end = address + len(data)
        owner = self.spec.owner
        if not data or end > len(self.table) or owner[address] is None:
            return p.ERR_ACCESS
        staged = bytearray(self.table)
        staged[address:end] = data
        covered: list[ct.Item] = []
        for a in range(address, end):
            item = owner[a]
            if item is None or (covered and covered[-1] is item):
                continue
            if item.address < address or item.address + item.size > end:
                return p.ERR_DATA_LENGTH
            covered.append(item)
        for item in covered:
            if not item.writable or (item.eeprom and self.torque):
                return p.ERR_ACCESS
            if self.watchdog_tripped and (
                item.address in GOALS or (item.address == BUS_WATCHDOG and staged[BUS_WATCHDOG] != 0)
            ):
                return p.ERR_ACCESS
        for item in covered:
            value = int.from_bytes(staged[item.address : item.address + item.size], "little", signed=item.signed)
            error = self._range_error(item, value, staged)
            if error:
                return error
        return 0

    def _range_error(self, item: ct.Item, value: int, staged: bytearray) -> int:
        allowed = item.range
        if item.address == GOAL_POSITION and staged[OPERATING_MODE] in MULTI_TURN:
            allowed = (-EXTENDED_LIMIT, EXTENDED_LIMIT)
        if allowed is None:
            return 0
        if len(allowed) > 2:
            return 0 if value in allowed else p.ERR_DATA_RANGE
        bounds = []
        for bound in allowed:
            if isinstance(bound, str):  # "@A" / "-@A": (minus) the value of the item at A, as written
                ref = self.spec.by_address[int(bound.lstrip("-@"))]
                ref_value = int.from_bytes(staged[ref.address : ref.address + ref.size], "little", signed=ref.signed)
                bounds.append(-ref_value if bound.startswith("-") else ref_value)
            else:
                bounds.append(bound)
        if bounds[0] <= value <= bounds[1]:
            return 0
        return p.ERR_DATA_LIMIT if any(isinstance(b, str) for b in allowed) else p.ERR_DATA_RANGE

    def apply(self, address: int, data: bytes) -> int:
        """Write ``data`` at ``address`` if the rules let it land; the error number (0: written)."""
        error = self.check(address, data)
        if error:
            return error
        end = address + len(data)
        table = self.table
        owner = self.spec.owner
        staged = bytearray(table)
        staged[address:end] = data
        if address <= TORQUE < end and staged[TORQUE] and self.hardware_error:
            return p.ERR_RESULT_FAIL  # torque stays off until a reboot clears the alert
        for a in range(address, end):
            item = owner[a]
            if item is None:
                staged[a] = table[a]  # gaps between items keep their zeros
            elif item.address in self._pointers:
                pointer = self.get(self._pointers[item.address])
                target = owner[pointer] if pointer < len(table) else None
                if target is not None and target.writable:
                    staged[pointer] = data[a - address]
        table[:] = staged
        return 0

    def register(self, address: int, data: bytes) -> int:
        """Reg Write: check the write and keep it for Action (Registered Instruction := 1)."""
        error = self.check(address, data)
        if not error:
            self.registered = (address, bytes(data))
            self.table[m.REGISTERED_INSTRUCTION.address] = 1
        return error

    def take_registered(self) -> tuple[int, bytes] | None:
        """Action: the write Reg Write kept (None: none), no longer registered."""
        registered, self.registered = self.registered, None
        if registered is not None:
            self.table[m.REGISTERED_INSTRUCTION.address] = 0
        return registered

    def store_backup(self) -> None:
        self.backup = bytes(self.table)
        if m.BACKUP_READY.address in self.spec.by_address:
            self.table[m.BACKUP_READY.address] = 1

    def restore_backup(self) -> None:
        """The EEPROM area as stored (a reboot brings RAM back)."""
        assert self.backup is not None
        self.table[:EEPROM_END] = self.backup[:EEPROM_END]
