"""The line protocol: checksum, encoding and parsing, the board side, the link time model, the firmware."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from lightscan._core.errors import InputError
from lightscan.correct.protocol import (
    MAX_LINE,
    PROTOCOL_VERSION,
    BoardFirmware,
    GarbledLine,
    Hello,
    LinkTiming,
    Reply,
    Request,
    crc8,
    decode_line,
    encode_line,
    parse_reply,
    parse_request,
)

FIRMWARE = Path(__file__).resolve().parents[2] / "firmware"


def test_crc8_check_value_and_detects_every_single_character_change():
    assert crc8(b"123456789") == 0xF4  # CRC-8, polynomial 0x07, init 0: the standard check value
    line = Reply(3, 17, (812, 807, 799, 815)).line()
    body = line.rstrip("\n")
    for i in range(len(body)):
        for c in map(chr, range(32, 127)):
            if c == body[i]:
                continue
            with pytest.raises(GarbledLine):
                decode_line(body[:i] + c + body[i + 1 :])


def test_requests_and_replies_round_trip():
    for req in (
        Request("HELLO", None, 0),
        Request("ID", 4, 65535, "W"),
        Request("ID", None, 9, "B"),
        Request("CD", 200, 12, "17"),
    ):
        assert parse_request(req.line()) == req
        assert req.line().endswith("\n") and len(req.line()) <= MAX_LINE + 1
    reply = Reply(254, 300, (0, 1023, 65535, 7, 8, 9, 10, 11))
    assert parse_reply(reply.line()) == reply
    hello = Hello(5, 1, PROTOCOL_VERSION, 4)
    assert parse_reply(hello.line().encode("ascii")) == hello


@pytest.mark.parametrize(
    "payload",
    ["XX * 1", "ID * 1 Q", "ID 300 1 W", "ID * 70000 W", "CD * 1", "CD * 1 x", "HELLO * 1 2", "ID - 1 W"],
)
def test_bad_requests_are_garbled(payload):
    with pytest.raises(GarbledLine):
        parse_request(encode_line(payload))


@pytest.mark.parametrize("payload", ["R 1 2", "R 1 2 -5", "R x 2 5", "H 1 2 1", "Z 1 2 3", "R 1 2 70000"])
def test_bad_replies_are_garbled(payload):
    with pytest.raises(GarbledLine):
        parse_reply(encode_line(payload))


def test_lines_without_checksum_or_too_long_are_garbled():
    for bad in (
        "R 1 2 3",
        "R 1 2 3 *",
        "R 1 2 3 *ZZ",
        b"R 1 2 \xff *00",
        "R 1 2 \ufffd *00",
        "R 1 2 " + "9" * 200 + " *00",
    ):
        with pytest.raises(GarbledLine):
            decode_line(bad)
    with pytest.raises(InputError, match="at most"):
        encode_line("R 1 2 " + " ".join(["1023"] * 40))


def test_board_firmware_answers_its_own_requests_only():
    readings = iter([np.array([1, 2, 3, 4]), np.array([5, 6, 7, 8])])
    fw = BoardFirmware(3, 4, lambda: next(readings))
    assert fw.handle(Request("HELLO", None, 1).line()) == [Hello(3, 1, PROTOCOL_VERSION, 4).line()]
    assert fw.handle(Request("ID", 2, 2, "W").line()) == []  # another board's
    assert fw.handle(Request("ID", 3, 3, "W").line()) == [Reply(3, 3, (1, 2, 3, 4)).line()]
    assert fw.handle("CD * 4 2 *00\n") == []  # bad checksum: ignored, nothing sampled
    assert fw.handle(Request("CD", None, 5, "2").line()) == [Reply(3, 5, (5, 6, 7, 8)).line()]


def test_link_timing_adds_frames_lines_and_timeouts():
    t = LinkTiming(baud=115200, request_latency_s=0.002, reply_timeout_s=0.05)
    line = Reply(3, 17, (812, 807, 799, 815)).line()
    assert t.line_s(line) == pytest.approx(len(line) * 10 / 115200)
    d = t.duration_s(n_frames=18, request_bytes=180, reply_bytes=540, n_requests=19, n_replies=20, n_timeouts=2)
    assert d == pytest.approx(18 / 60 + 19 * 0.002 + 20 * 0.001 + 720 * 10 / 115200 + 2 * 0.05)


def test_reference_firmware_speaks_this_protocol():
    board = (FIRMWARE / "sensor_board" / "sensor_board.ino").read_text()
    base = (FIRMWARE / "base_station" / "base_station.ino").read_text()
    assert re.search(rf"#define\s+PROTOCOL_VERSION\s+{PROTOCOL_VERSION}\b", board)
    assert re.search(r"0x07", board) and "crc8" in board  # the same CRC-8 polynomial
    assert re.search(rf"#define\s+MAX_LINE\s+{MAX_LINE}\b", board) and re.search(
        rf"#define\s+MAX_LINE\s+{MAX_LINE}\b", base
    )
    for token in ('"HELLO"', '"ID"', '"CD"', '"R %d %s"', '"H %d %s %d %d"', '" *%02X\\n"'):
        assert token in board
    assert re.search(r"#define\s+BAUD\s+115200\b", base) and LinkTiming().baud == 115200
