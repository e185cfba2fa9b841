"""NAV200 emulator: the sensor's modes, commands, reflector memory and faults, driven by a pose source.

It speaks the codec of ``services.localisation.nav200`` (the driver's own), but its answers come from its own
state and the plant, never from mocks. Transports live in ``sim.serial_link``.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from services.localisation.nav200.codec import (
    Telegram,
    angle_to_counts,
    counts_to_angle,
    omega_from_wire,
    pack,
    unpack,
)
from services.localisation.nav200.tables import (
    END_OF_LIST,
    MODE_GROUP,
    REPLY_FORMATS,
    REQUEST_FORMATS,
    ErrorCode,
    ErrorGroup,
    Mode,
)
from services.localisation.nav200.telegrams import error_reply
from sim.nav200.config import EmulatorConfig, EmulatorCounters, default_world

PoseSource = Callable[[], tuple[float, float, float]]
LAYERS = range(8)
FIXED_RULES: dict[str, set[str]] = {
    # function letters accepted outside their own mode: SA anywhere; PA/PN/MA/UA/DA from standby.
    "SA": {"S", "P", "M", "U", "D"},
    "PA": {"S", "P"},
    "PN": {"S", "P"},
    "MA": {"S"},
    "UA": {"S"},
    "DA": {"S"},
}


@dataclass
class Nav200Emulator:
    config: EmulatorConfig = field(default_factory=EmulatorConfig)
    pose_source: PoseSource = lambda: (0.0, 0.0, 0.0)
    world: list[tuple[float, float]] = field(default_factory=default_world)
    clock: Callable[[], float] = time.monotonic
    counters: EmulatorCounters = field(default_factory=EmulatorCounters)

    def __post_init__(self) -> None:
        self.mode: str = self.config.power_up_mode
        self.rng = np.random.default_rng(self.config.seed)
        # Reflector memory in mm, layer 0 holding the world as surveyed.
        self.layers: dict[int, dict[int, tuple[int, int]]] = {layer: {} for layer in LAYERS}
        self.layers[0] = {i: (round(x * 1000), round(y * 1000)) for i, (x, y) in enumerate(self.world)}
        self.radius = dict.fromkeys(LAYERS, 40)
        self.layer = 0
        self.action_radii = (500, 30_000)
        self.nearest = 0
        self.sliding_mean = 1
        self.scans: deque[tuple[float, float, float]] = deque(maxlen=1)
        self.last_scan_time = -math.inf
        self.last_speed: tuple[float, float, float] | None = None
        self.upload_cursor: dict[int, int] = {}
        self.downloaded: set[int] = set()
        self.silent_until = -math.inf
        self.low_quality_until = -math.inf
        self._last_request_time: float | None = None
        self._lock = threading.Lock()

    # -- fault controls --------------------------------------------------------------------------------------
    def silence(self, duration: float) -> None:
        """Answer nothing for ``duration`` seconds."""
        self.silent_until = self.clock() + duration

    def low_quality(self, duration: float) -> None:
        self.low_quality_until = self.clock() + duration

    # -- the request path ------------------------------------------------------------------------------------
    def respond(self, request: Telegram) -> bytes | None:
        """The bytes to send back for one request (``None``: stay silent)."""
        with self._lock:
            self.counters.requests += 1
            now = self.clock()
            if now < self.silent_until or self.rng.random() < self.config.dropout:
                self.counters.dropped += 1
                return None
            reply = self._handle(request, now)
            if reply.function == "E":
                self.counters.errors += 1
            wire = bytearray(reply.encode())
            if self.rng.random() < self.config.bad_bcc:
                wire[-1] ^= 0x5A
                self.counters.corrupted += 1
            self.counters.replies += 1
            return bytes(wire)

    def _error(self, request: Telegram, code: ErrorCode, error_class: int = 1, group: int | None = None) -> Telegram:
        mode = request.mode if self.config.error_mode_byte == "request" else self.mode
        return error_reply(mode, request.function, error_class, group or MODE_GROUP[self.mode], code)

    def _allowed(self, request: Telegram) -> bool:
        name = request.mode + request.function
        if name in FIXED_RULES:
            return self.mode in FIXED_RULES[name]
        if request.mode == "R":
            return self.mode == Mode.STANDBY
        return request.mode == self.mode

    def _handle(self, request: Telegram, now: float) -> Telegram:
        fmt = REQUEST_FORMATS.get(request.key, "?")
        if fmt == "?":
            return self._error(request, ErrorCode.UNKNOWN_COMMAND)
        if not self._allowed(request):
            return self._error(request, ErrorCode.WRONG_COMMAND)
        try:
            values = unpack(request, REQUEST_FORMATS)
        except ValueError:
            return self._error(request, ErrorCode.WRONG_DATA_BLOCK)
        handler = getattr(self, f"_do_{request.mode}{request.function}")
        reply: Telegram = handler(request, values, now)
        return reply

    @staticmethod
    def _reply(mode: str, function: str, *values: object) -> Telegram:
        return pack(mode, function, *values, table=REPLY_FORMATS)

    # -- standby and reflector memory ------------------------------------------------------------------------
    def _do_SA(self, request: Telegram, values: tuple[int, ...], now: float) -> Telegram:
        self.mode = Mode.STANDBY
        return self._reply("S", "A")

    def _do_SV(self, request: Telegram, values: tuple[int, ...], now: float) -> Telegram:
        return self._reply("S", "V", self.config.version)

    def _do_ST(self, request: Telegram, values: tuple[int, ...], now: float) -> Telegram:
        return self._reply("S", "T", self.config.version_text)

    def _do_SS(self, request: Telegram, values: tuple[int, ...], now: float) -> Telegram:
        return self._reply("S", "S", self.config.serial_number)

    def _reflector_op(self, request: Telegram, layer: int, number: int) -> Telegram | None:
        if layer not in self.layers:
            return self._error(request, ErrorCode.INVALID_LAYER, group=ErrorGroup.REFERENCE_REFLECTORS)
        if number >= END_OF_LIST:
            return self._error(request, ErrorCode.WRONG_REFLECTOR_NUMBER, group=ErrorGroup.REFERENCE_REFLECTORS)
        return None

    def _do_SR(self, request: Telegram, values: tuple[int, ...], now: float) -> Telegram:
        layer, number = values
        if (bad := self._reflector_op(request, layer, number)) is not None:
            return bad
        if number not in self.layers[layer]:
            return self._error(request, ErrorCode.REFLECTOR_NOT_AVAILABLE, group=ErrorGroup.REFERENCE_REFLECTORS)
        return self._reply("S", request.function, layer, number, *self.layers[layer][number])

    def _do_SC(self, request: Telegram, values: tuple[int, ...], now: float) -> Telegram:
        layer, number, x, y = values
        if (bad := self._reflector_op(request, layer, number)) is not None:
            return bad
        exists = number in self.layers[layer]
        if request.function == "C" and not exists:
            return self._error(request, ErrorCode.REFLECTOR_NOT_AVAILABLE, group=ErrorGroup.REFERENCE_REFLECTORS)
        if request.function == "I" and exists:
            return self._error(request, ErrorCode.WRONG_REFLECTOR_NUMBER, group=ErrorGroup.REFERENCE_REFLECTORS)
        self.layers[layer][number] = (x, y)
        return self._reply("S", request.function, layer, number, x, y)

    _do_SI = _do_SC

    def _do_SD(self, request: Telegram, values: tuple[int, ...], now: float) -> Telegram:
        reply = self._do_SR(request, values, now)
        if reply.function != "E":
            del self.layers[values[0]][values[1]]
        return reply

    def _do_RG(self, request: Telegram, values: tuple[int, ...], now: float) -> Telegram:
        (layer,) = values
        if layer not in self.layers:
            return self._error(request, ErrorCode.INVALID_LAYER, group=ErrorGroup.REFERENCE_REFLECTORS)
        return self._reply("R", "G", layer, self.radius[layer])

    def _do_RS(self, request: Telegram, values: tuple[int, ...], now: float) -> Telegram:
        layer, radius = values
        if layer not in self.layers:
            return self._error(request, ErrorCode.INVALID_LAYER, group=ErrorGroup.REFERENCE_REFLECTORS)
        if radius == 0:
            return self._error(request, ErrorCode.WRONG_REFLECTOR_RADIUS, group=ErrorGroup.REFERENCE_REFLECTORS)
        self.radius[layer] = radius
        return self._reply("R", "G", layer, radius)

    # -- positioning -------------------------------------------------------------------------------------------
    def _do_PA(self, request: Telegram, values: tuple[int, ...], now: float) -> Telegram:
        self.mode = Mode.POSITIONING
        self.sliding_mean = max(1, values[0]) if request.function == "N" else 1
        self.scans = deque(maxlen=self.sliding_mean)
        self.last_scan_time = -math.inf
        return self._reply("P", "A")

    _do_PN = _do_PA

    def _visible(self, x: float, y: float, layer: int) -> int:
        """Reflectors of the layer's memory that stand where the world has one, within the action radii."""
        r_min, r_max = self.action_radii[0] / 1000.0, self.action_radii[1] / 1000.0
        world = np.asarray(self.world, dtype=float).reshape(-1, 2)
        stored = np.asarray(list(self.layers[layer].values()), dtype=float).reshape(-1, 2) / 1000.0
        if world.size == 0 or stored.size == 0:
            return 0
        distance = np.hypot(world[:, 0] - x, world[:, 1] - y)
        in_range = (distance >= r_min) & (distance <= r_max)
        known = (
            np.min(np.hypot(world[:, None, 0] - stored[None, :, 0], world[:, None, 1] - stored[None, :, 1]), axis=1)
            < 0.1
        )
        count = int(np.sum(in_range & known))
        return min(count, self.nearest) if self.nearest else count

    def _scan(self, now: float) -> tuple[float, float, float]:
        if now - self.last_scan_time >= self.config.scan_period:
            x, y, theta = self.pose_source()
            noise = self.rng.standard_normal(3) * [
                self.config.noise_position,
                self.config.noise_position,
                self.config.noise_heading,
            ]
            self.scans.append((x + noise[0], y + noise[1], theta + noise[2]))
            self.last_scan_time = now
        xs, ys, ths = zip(*self.scans, strict=True)
        mean_theta = math.atan2(sum(math.sin(t) for t in ths), sum(math.cos(t) for t in ths))
        return sum(xs) / len(xs), sum(ys) / len(ys), mean_theta

    def _do_PP(self, request: Telegram, values: tuple[int, ...], now: float) -> Telegram:
        if self.rng.random() < self.config.error_rate:
            self.counters.injected_errors += 1
            return self._error(request, ErrorCode.COMMUNICATION_ERROR, error_class=4, group=ErrorGroup.POSITIONING)
        if self.config.low_quality_rate > 0 and self._last_request_time is not None:
            elapsed = max(0.0, now - self._last_request_time)
            if self.rng.random() < 1.0 - math.exp(-self.config.low_quality_rate * elapsed):
                self.low_quality_until = now + self.config.low_quality_duration
        self._last_request_time = now
        truth_x, truth_y, _ = self.pose_source()
        count = self._visible(truth_x, truth_y, self.layer)
        if count < 3:
            return self._reply("P", "P", 0, 0, 0, self.config.stall_code, count)
        x, y, theta = self._scan(now)
        if request.function in {"V", "w", "v"}:
            x, y, theta = self._extrapolate(request, values, x, y, theta, now)
        quality = self.config.low_quality_value if now < self.low_quality_until else min(100, 60 + 5 * count)
        return self._reply("P", "P", round(x * 1000), round(y * 1000), angle_to_counts(theta), quality, count)

    _do_PV = _do_PP
    _do_Pw = _do_PP
    _do_Pv = _do_PP

    def _extrapolate(
        self, request: Telegram, values: tuple[int, ...], x: float, y: float, theta: float, now: float
    ) -> tuple[float, float, float]:
        vx, vy = values[0] / 1000.0, values[1] / 1000.0
        omega = omega_from_wire(values[2], self.config.omega_scale) if len(values) == 3 else 0.0
        if request.function == "w":
            vx, vy = vx * math.cos(theta) - vy * math.sin(theta), vx * math.sin(theta) + vy * math.cos(theta)
        self.last_speed = (vx, vy, omega)
        age = max(0.0, now - self.last_scan_time)
        return x + vx * age, y + vy * age, theta + omega * age

    def _do_PL(self, request: Telegram, values: tuple[int, ...], now: float) -> Telegram:
        (layer,) = values
        if layer not in self.layers:
            return self._error(request, ErrorCode.INVALID_LAYER)
        self.layer = layer
        return self._reply("P", "L", layer)

    def _do_PM(self, request: Telegram, values: tuple[int, ...], now: float) -> Telegram:
        reply = self._do_PL(request, values[:1], now)
        return reply if reply.function == "E" else self._reply("P", "M", *values)

    def _do_PO(self, request: Telegram, values: tuple[int, ...], now: float) -> Telegram:
        r_min, r_max = values
        if not 0 <= r_min < r_max:
            return self._error(request, ErrorCode.WRONG_RADII)
        self.action_radii = (r_min, r_max)
        return self._reply("P", "O", r_min, r_max)

    def _do_PC(self, request: Telegram, values: tuple[int, ...], now: float) -> Telegram:
        self.nearest = values[0]
        return self._reply("P", "C", values[0])

    # -- mapping, upload, download ---------------------------------------------------------------------------
    def _do_MA(self, request: Telegram, values: tuple[int, ...], now: float) -> Telegram:
        self.mode = Mode.MAPPING
        return self._reply("M", "A")

    def _do_MS(self, request: Telegram, values: tuple[int, ...], now: float) -> Telegram:
        """Map the world's reflectors in range of the given pose into the layer; reply with the count."""
        layer, x_mm, y_mm = values[0], values[-5], values[-4]
        if layer not in self.layers:
            return self._error(request, ErrorCode.INVALID_LAYER)
        x, y = x_mm / 1000.0, y_mm / 1000.0
        r_max = self.action_radii[1] / 1000.0
        found = [(wx, wy) for wx, wy in self.world if math.hypot(wx - x, wy - y) <= r_max]
        if request.function == "N":  # negative mapping: forget what is in range
            kept = {n: p for n, p in self.layers[layer].items() if math.hypot(p[0] / 1e3 - x, p[1] / 1e3 - y) > r_max}
            self.layers[layer] = kept
        else:
            self.layers[layer] = {i: (round(wx * 1000), round(wy * 1000)) for i, (wx, wy) in enumerate(found)}
        _ = counts_to_angle(values[-3])  # orientation is not needed to find reflectors by range
        return self._reply("M", "S", layer, len(self.layers[layer]) if request.function != "N" else len(found))

    _do_MM = _do_MS
    _do_MN = _do_MS

    def _do_MR(self, request: Telegram, values: tuple[int, ...], now: float) -> Telegram:
        layer, number = values
        if layer not in self.layers:
            return self._error(request, ErrorCode.INVALID_LAYER)
        if number not in self.layers[layer]:
            return self._error(request, ErrorCode.REFLECTOR_NOT_AVAILABLE)
        return self._reply("M", "R", layer, number, *self.layers[layer][number])

    def _do_UA(self, request: Telegram, values: tuple[int, ...], now: float) -> Telegram:
        self.mode = Mode.UPLOAD
        self.upload_cursor = {}
        return self._reply("U", "A")

    def _do_UR(self, request: Telegram, values: tuple[int, ...], now: float) -> Telegram:
        (layer,) = values
        if layer not in self.layers:
            return self._error(request, ErrorCode.INVALID_LAYER)
        numbers = sorted(self.layers[layer])
        index = self.upload_cursor.get(layer, 0)
        if index >= len(numbers):
            return self._reply("U", "R", layer, END_OF_LIST, 0, 0)
        self.upload_cursor[layer] = index + 1
        number = numbers[index]
        return self._reply("U", "R", layer, number, *self.layers[layer][number])

    def _do_DA(self, request: Telegram, values: tuple[int, ...], now: float) -> Telegram:
        self.mode = Mode.DOWNLOAD
        self.downloaded = set()
        return self._reply("D", "A")

    def _do_DR(self, request: Telegram, values: tuple[int, ...], now: float) -> Telegram:
        layer, number, x, y = values
        if layer not in self.layers:
            return self._error(request, ErrorCode.INVALID_LAYER)
        if number != END_OF_LIST:
            if layer not in self.downloaded:
                self.layers[layer] = {}
                self.downloaded.add(layer)
            self.layers[layer][number] = (x, y)
        return self._reply("D", "R", layer, number)
