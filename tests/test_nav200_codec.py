"""NAV200 codec: the telegrams of docs/nav200.md, round trips, split streams, garbage, bad BCCs."""

from __future__ import annotations

import math
import random
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from services.localisation.nav200.codec import (
    OmegaScale,
    StreamDecoder,
    Telegram,
    TelegramError,
    angle_to_counts,
    bcc,
    counts_to_angle,
    decode,
    omega_from_wire,
    omega_to_wire,
    pack,
    unpack,
)
from services.localisation.nav200.tables import REPLY_FORMATS, REQUEST_FORMATS
from services.localisation.nav200.telegrams import (
    describe,
    error_reply,
    parse_error,
    parse_position,
    position_reply,
    position_request,
)

DOC_EXAMPLES = {
    "02 05 53 41 15": ("S", "A", b""),
    "02 05 50 41 16": ("P", "A", b""),
    "02 06 50 4E 04 1E": ("P", "N", b"\x04"),
    "02 05 50 50 07": ("P", "P", b""),
    "02 11 50 50 C7 CF FF FF 85 1A 00 00 00 40 55 04 95": ("P", "P", bytes.fromhex("C7CFFFFF851A000000405504")),
}


@pytest.mark.parametrize(("text", "expected"), DOC_EXAMPLES.items())
def test_the_documented_telegrams_both_ways(text: str, expected: tuple[str, str, bytes]) -> None:
    raw = bytes.fromhex(text)
    result = decode(raw)
    assert result.telegram == Telegram(*expected)
    assert result.consumed == len(raw) and result.skipped == 0
    assert Telegram(*expected).encode() == raw


def test_the_documented_position_in_project_units() -> None:
    telegram = decode(bytes.fromhex("02 11 50 50 C7 CF FF FF 85 1A 00 00 00 40 55 04 95"), REPLY_FORMATS).telegram
    assert telegram is not None
    pos = parse_position(telegram)
    assert (pos.x, pos.y, pos.quality, pos.reflectors) == (-12.345, 6.789, 85, 4)
    assert pos.theta == pytest.approx(math.pi / 2)
    assert position_reply(
        -12.345, 6.789, math.pi / 2, 85, 4
    ).encode().hex() == "021150 50c7cfffff851a00000040550495".replace(" ", "")


def test_request_formats_build_the_documented_requests() -> None:
    assert pack("P", "N", 4).encode() == bytes.fromhex("02 06 50 4E 04 1E")
    assert position_request().encode() == bytes.fromhex("02 05 50 50 07")


def _example_values(fmt: str) -> tuple[object, ...]:
    values: list[object] = []
    for code in fmt.lstrip("<"):
        values.append({"B": 7, "b": -3, "H": 40000, "h": -1234, "i": -123456, "I": 99, "c": b"P"}.get(code, 0))
    if "3s" in fmt:
        return (b"\x01\x02\x03",)
    return tuple(values)


@pytest.mark.parametrize("key", sorted(REQUEST_FORMATS))
def test_every_request_round_trips(key: tuple[str, str]) -> None:
    fmt = REQUEST_FORMATS[key]
    assert fmt is not None
    values = _example_values(fmt)
    telegram = pack(*key, *values)
    result = decode(telegram.encode(), REQUEST_FORMATS)
    assert result.telegram == telegram
    assert unpack(result.telegram, REQUEST_FORMATS) == values


@pytest.mark.parametrize("key", sorted(REPLY_FORMATS))
def test_every_reply_round_trips_and_is_described(key: tuple[str, str]) -> None:
    fmt = REPLY_FORMATS[key]
    values = ("NAV200 v1.5",) if fmt is None else _example_values(fmt)
    telegram = pack(*key, *values, table=REPLY_FORMATS)
    result = decode(telegram.encode(), REPLY_FORMATS)
    assert result.telegram == telegram
    assert unpack(result.telegram) == values
    info = describe(telegram)
    assert info["mode"] == key[0] and info["function"] == key[1] and info["kind"] != "request"


def test_error_telegram_fields_and_text() -> None:
    raw = error_reply("P", "P", 4, 7, 11).encode()
    assert raw[1] == 9 and raw[3] == ord("E")
    err = parse_error(decode(raw, REPLY_FORMATS).telegram)  # type: ignore[arg-type]
    assert (err.failed_function, err.error_class, err.error_group, err.error_code) == ("P", 4, 7, 11)
    info = describe(Telegram("P", "E", raw[4:-1]))
    assert info["kind"] == "error" and info["text"] == "spurious distance / positioning: communication error"


def test_kinds_in_describe() -> None:
    assert describe(pack("U", "R", 0, 255, 0, 0, table=REPLY_FORMATS))["end_of_list"] is True
    assert describe(pack("S", "V", b"\x01\x05\x00", table=REPLY_FORMATS)) == {
        "mode": "S",
        "function": "V",
        "kind": "version",
        "version": "010500",
    }
    speed = describe(position_request((0.5, -0.25, 0.1), "map", OmegaScale.BINARY))
    assert speed["kind"] == "request" and speed["vx"] == 0.5 and speed["vy"] == -0.25
    assert speed["omega"] == pytest.approx(0.1, abs=1e-4)
    with pytest.raises(TelegramError, match="unknown telegram XQ"):
        describe(Telegram("X", "Q"))


@pytest.mark.parametrize("angle", [0.0, math.pi / 2, -math.pi / 2, math.pi, -3.0, 3.1])
def test_binary_angles(angle: float) -> None:
    counts = angle_to_counts(angle)
    assert 0 <= counts < 65536
    assert counts_to_angle(counts) == pytest.approx(math.atan2(math.sin(angle), math.cos(angle)), abs=1e-4)
    assert -math.pi < counts_to_angle(counts) <= math.pi
    signed = struct.unpack("<h", struct.pack("<H", counts))[0]
    assert counts_to_angle(signed) == counts_to_angle(counts)


@pytest.mark.parametrize("scale", list(OmegaScale))
def test_omega_scales(scale: OmegaScale) -> None:
    assert omega_from_wire(omega_to_wire(0.3, scale), scale) == pytest.approx(0.3, abs=0.01)
    assert omega_to_wire(1e9, scale) == 32767


def test_a_bcc_of_0x02_is_legal() -> None:
    for value in range(256):
        telegram = pack("P", "C", value, table=REPLY_FORMATS)
        if telegram.encode()[-1] == 0x02:
            break
    else:
        pytest.fail("no one-byte PC reply has BCC 0x02")
    raw = telegram.encode()
    decoder = StreamDecoder(REPLY_FORMATS)
    assert decoder.feed(raw + raw) == [telegram, telegram]
    assert decoder.stats.bad_bcc == 0


def test_bad_bcc_is_rejected_and_the_stream_resynchronises() -> None:
    good = position_reply(1.0, 2.0, 0.5, 90, 5).encode()
    bad = bytearray(good)
    bad[-1] ^= 0xFF
    decoder = StreamDecoder(REPLY_FORMATS)
    assert decoder.feed(bytes(bad) + good) == [decode(good).telegram]
    assert decoder.stats.bad_bcc == 1 and decoder.stats.skipped_bytes == len(good)


def test_partial_frames_wait_and_give_up_rescans() -> None:
    decoder = StreamDecoder(REPLY_FORMATS)
    good = position_reply(1.0, 2.0, 0.5, 90, 5).encode()
    assert decoder.feed(good[:10]) == [] and decoder.pending == 10
    assert decoder.feed(good[10:]) == [decode(good).telegram]
    # A stray STX with a plausible header promising 17 bytes, then a short real reply the line goes quiet on:
    # the decoder waits for the 17 bytes; after the timeout the driver gives the stray frame up.
    ack = pack("S", "A", table=REPLY_FORMATS)
    junk = bytes([0x02, 17, ord("P"), ord("P")])
    assert decoder.feed(junk + ack.encode()) == []
    assert decoder.give_up_partial() == [ack]
    assert decoder.pending == 0


def test_checksum_helper() -> None:
    raw = bytes.fromhex("02 05 53 41 15")
    assert bcc(raw) == 0 and bcc(raw[:-1]) == 0x15


def test_bad_telegrams_cannot_be_built() -> None:
    with pytest.raises(TelegramError):
        Telegram("PP", "P")
    with pytest.raises(TelegramError):
        Telegram("P", "P", bytes(251))
    with pytest.raises(TelegramError, match="cannot pack"):
        pack("P", "N", 300)
    with pytest.raises(TelegramError, match="expected 12"):
        unpack(Telegram("P", "P", b"\x00"))


replies = st.sampled_from(sorted(k for k, v in REPLY_FORMATS.items() if v is not None)).map(
    lambda key: pack(*key, *_example_values(REPLY_FORMATS[key] or ""), table=REPLY_FORMATS)
)
positions = st.builds(
    position_reply,
    st.floats(-1000, 1000),
    st.floats(-1000, 1000),
    st.floats(-math.pi, math.pi),
    st.integers(0, 255),
    st.integers(0, 255),
)
telegrams = st.lists(st.one_of(replies, positions), min_size=1, max_size=20)


@settings(max_examples=200, deadline=None)
@given(stream=telegrams, cuts=st.lists(st.integers(0, 400), max_size=30))
def test_any_split_of_a_valid_stream_decodes_to_the_same_telegrams(stream: list[Telegram], cuts: list[int]) -> None:
    raw = b"".join(t.encode() for t in stream)
    points = sorted({c % (len(raw) + 1) for c in cuts})
    decoder = StreamDecoder(REPLY_FORMATS)
    found: list[Telegram] = []
    previous = 0
    for point in [*points, len(raw)]:
        found += decoder.feed(raw[previous:point])
        previous = point
    assert found == stream
    assert decoder.stats.skipped_bytes == 0 and decoder.pending == 0


@settings(max_examples=200, deadline=None)
@given(stream=telegrams, garbage=st.lists(st.binary(max_size=40), min_size=21, max_size=21))
def test_telegrams_between_garbage_are_all_recovered_with_no_false_accept(
    stream: list[Telegram], garbage: list[bytes]
) -> None:
    raw = b"".join(g + t.encode() for g, t in zip(garbage, stream, strict=False)) + garbage[-1]
    decoder = StreamDecoder(REPLY_FORMATS)
    found = decoder.feed(raw) + decoder.give_up_partial()
    while decoder.pending:
        found += decoder.give_up_partial()
    assert found == stream


def test_stress_of_garbage_and_telegrams() -> None:
    rng = random.Random(1)
    sent = []
    chunks = []
    for i in range(2000):
        telegram = position_reply(rng.uniform(-50, 50), rng.uniform(-50, 50), rng.uniform(-3, 3), 90, i % 256)
        sent.append(telegram)
        chunks.append(bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 30))))
        chunks.append(telegram.encode())
    decoder = StreamDecoder(REPLY_FORMATS)
    raw = b"".join(chunks)
    found = []
    for start in range(0, len(raw), 97):
        found += decoder.feed(raw[start : start + 97])
    found += decoder.give_up_partial()
    assert found == sent
