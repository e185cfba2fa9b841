"""NAV200 protocol facts as data: modes, telegram lengths, error tables, stall codes.

Compiled from the public Player/Stage ``nav200`` driver and Robotnik's ROS1 ``nav200_laser``, which agree on all
of it; points the drivers leave open are marked *open*. The protocol in words: ``docs/nav200.md``.
"""

from __future__ import annotations

from enum import IntEnum, StrEnum

STX = 0x02
MIN_LENGTH = 5
"""STX, LEN, MODE, FUNC, BCC."""
MAX_LENGTH = 255
BAUDRATE = 19200
PARITY = "E"
BYTESIZE = 8
STOPBITS = 1
ERROR_FUNCTION = "E"
ANGLE_COUNTS = 65536
"""16-bit binary angle: 65536 counts = 360°, counter-clockwise."""
NO_POSITION_CODES = frozenset({0xFE, 0xFF})
"""Quality bytes meaning "no valid position" (*open* which is which)."""
END_OF_LIST = 255
"""Reflector number that ends an upload or a download."""


class Mode(StrEnum):
    STANDBY = "S"
    POSITIONING = "P"
    MAPPING = "M"
    UPLOAD = "U"
    DOWNLOAD = "D"
    RADIUS = "R"


class ErrorGroup(IntEnum):
    """F2 of an error telegram: the part of the sensor that failed."""

    IO = 1
    STANDBY = 2
    REFERENCE_REFLECTORS = 3
    DOWNLOAD = 4
    UPLOAD = 5
    MAPPING = 6
    POSITIONING = 7
    TEST = 8
    NAVIGATION = 9


class ErrorCode(IntEnum):
    """F3 of an error telegram."""

    UNKNOWN_COMMAND = 1
    NOT_IMPLEMENTED = 2
    WRONG_COMMAND = 3
    REFLECTOR_NOT_AVAILABLE = 4
    WRONG_REFLECTOR_NUMBER = 5
    WRONG_DATA_BLOCK = 6
    INPUT_NOT_POSSIBLE = 7
    INVALID_LAYER = 8
    NO_REFLECTORS_IN_LAYER = 9
    ALL_REFLECTORS_TRANSFERRED = 10
    COMMUNICATION_ERROR = 11
    REFERENCE_INIT_ERROR = 12
    WRONG_RADII = 13
    FLASH_EPROM_FAULT = 14
    WRONG_REFLECTOR_RADIUS = 15


ERROR_CLASSES: dict[int, str] = {
    1: "user software",
    2: "transputer",
    3: "link TPU-sensor",
    4: "spurious distance",
    5: "spurious angle",
    6: "reflector memory link",
    7: "RS-232 link",
}
ERROR_GROUPS: dict[int, str] = {
    1: "I/O",
    2: "standby",
    3: "reference reflectors",
    4: "download",
    5: "upload",
    6: "mapping",
    7: "positioning",
    8: "test mode",
    9: "navigation",
}
ERROR_CODES: dict[int, str] = {
    1: "unknown command",
    2: "not implemented",
    3: "wrong command",
    4: "reflector not available",
    5: "wrong reflector number",
    6: "wrong data block",
    7: "input not possible",
    8: "invalid layer",
    9: "no reflectors in layer",
    10: "all reflectors transferred",
    11: "communication error",
    12: "reference-reflector init error",
    13: "wrong radii",
    14: "flash EPROM fault",
    15: "wrong reflector radius",
}
MODE_GROUP: dict[str, ErrorGroup] = {
    Mode.STANDBY: ErrorGroup.STANDBY,
    Mode.POSITIONING: ErrorGroup.POSITIONING,
    Mode.MAPPING: ErrorGroup.MAPPING,
    Mode.UPLOAD: ErrorGroup.UPLOAD,
    Mode.DOWNLOAD: ErrorGroup.DOWNLOAD,
    Mode.RADIUS: ErrorGroup.REFERENCE_REFLECTORS,
}

VARIABLE = None
"""Marks a telegram whose data is free text (the version text)."""

# (mode, function) -> struct format of the data (little-endian), for requests (PC -> NAV200) and replies.
# Layers, reflector numbers, counts, quality: u8; X, Y, radii: i32 mm; angles: u16 binary; speeds: i16.
REQUEST_FORMATS: dict[tuple[str, str], str | None] = {
    ("S", "A"): "",
    ("S", "V"): "",
    ("S", "T"): "",
    ("S", "S"): "",
    ("S", "R"): "<BB",
    ("S", "C"): "<BBii",
    ("S", "I"): "<BBii",
    ("S", "D"): "<BB",
    ("R", "G"): "<B",
    ("R", "S"): "<BB",
    ("P", "A"): "",
    ("P", "N"): "<B",
    ("P", "P"): "",
    ("P", "V"): "<hhh",
    ("P", "w"): "<hhh",
    ("P", "v"): "<hh",
    ("P", "L"): "<B",
    ("P", "M"): "<BiiH",
    ("P", "O"): "<ii",
    ("P", "C"): "<B",
    ("M", "A"): "",
    ("M", "S"): "<BiiHB",
    ("M", "M"): "<BBiiHB",
    ("M", "N"): "<BBiiHB",
    ("M", "R"): "<BB",
    ("U", "A"): "",
    ("U", "R"): "<B",
    ("D", "A"): "",
    ("D", "R"): "<BBii",
}
REPLY_FORMATS: dict[tuple[str, str], str | None] = {
    ("S", "A"): "",
    ("S", "V"): "<3s",
    ("S", "T"): VARIABLE,
    ("S", "S"): "<H",
    ("S", "R"): "<BBii",
    ("S", "C"): "<BBii",
    ("S", "I"): "<BBii",
    ("S", "D"): "<BBii",
    ("R", "G"): "<BB",
    ("P", "A"): "",
    ("P", "P"): "<iiHBB",
    ("P", "L"): "<B",
    ("P", "M"): "<BiiH",
    ("P", "O"): "<ii",
    ("P", "C"): "<B",
    ("M", "A"): "",
    ("M", "S"): "<BB",
    ("M", "R"): "<BBii",
    ("U", "A"): "",
    ("U", "R"): "<BBii",
    ("D", "A"): "",
    ("D", "R"): "<BB",
}
ERROR_DATA_LENGTH = 4
ERROR_FORMAT = "<cBBB"
"""F0 (the failed function letter), F1 class, F2 group, F3 code."""

REQUEST_NAMES: dict[tuple[str, str], str] = {
    ("S", "A"): "enter standby",
    ("S", "V"): "read version",
    ("S", "T"): "read version text",
    ("S", "S"): "read serial number",
    ("S", "R"): "read reflector",
    ("S", "C"): "change reflector",
    ("S", "I"): "insert reflector",
    ("S", "D"): "delete reflector",
    ("R", "G"): "read reflector radius",
    ("R", "S"): "set reflector radius",
    ("P", "A"): "enter positioning",
    ("P", "N"): "enter positioning with sliding mean",
    ("P", "P"): "get position",
    ("P", "V"): "get position, speed in the map frame",
    ("P", "w"): "get position, speed in the vehicle frame",
    ("P", "v"): "get position with speed",
    ("P", "L"): "change layer",
    ("P", "M"): "change layer and seed the pose",
    ("P", "O"): "set action radii",
    ("P", "C"): "use the N nearest reflectors",
    ("M", "A"): "enter mapping",
    ("M", "S"): "start mapping",
    ("M", "M"): "mapping measurement",
    ("M", "N"): "negative mapping measurement",
    ("M", "R"): "read mapped reflector",
    ("U", "A"): "enter upload",
    ("U", "R"): "upload next reflector",
    ("D", "A"): "enter download",
    ("D", "R"): "download reflector",
}
