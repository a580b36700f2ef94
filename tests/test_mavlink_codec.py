"""The MAVLink 2 codec against pymavlink's own encoder/decoder, and its bad-input counting."""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as dialect

from drivers import hil
from drivers.mavlink import (
    BAD_CRC,
    BAD_PREFIX,
    BAD_SIGNATURE,
    SPECS,
    TRUNCATED,
    UNKNOWN_ID,
    Encoder,
    Parser,
)
from drivers.mavlink.codec import UNSIGNED
from drivers.mavlink.signing import REPLAYED, Signing
from drivers.samples import ActuatorCommand


def _sample_message(spec):
    """A message of every field type with nonzero values, built through pymavlink's class."""
    cls = spec.msg_class
    args = []
    for i, name in enumerate(cls.fieldnames):
        ftype = cls.fieldtypes[i]
        n = cls.array_lengths[cls.ordered_fieldnames.index(name)]
        if ftype == "char":
            value = b"ab" if n else b"a"
        elif ftype in ("float", "double"):
            value = 1.5
        else:
            value = 3
        args.append([value] * n if n and ftype != "char" else value)
    return cls(*args)


def test_every_dialect_message_parses_as_pymavlink_decodes_it():
    ref = dialect.MAVLink(None, 7, 9)
    ref.robust_parsing = True
    parser = Parser()
    for spec in SPECS.values():
        packet = _sample_message(spec).pack(ref)
        (ours,) = parser.feed(packet)
        theirs = ref.decode(bytearray(packet))
        assert ours.get_type() == theirs.get_type()
        assert ours.to_dict() == theirs.to_dict(), spec.name
        assert (ours.get_srcSystem(), ours.get_srcComponent()) == (7, 9)
        assert bytes(ours.get_msgbuf()) == packet
    assert parser.stats.bad == {}
    assert parser.stats.packets == len(SPECS)


def test_fast_pack_is_byte_identical_to_pymavlink_and_numbers_packets():
    enc = Encoder(3, 4)
    ref = dialect.MAVLink(None, 3, 4)
    cmd = ActuatorCommand(123, 0.4, -0.3, 0.0)
    for seq in range(300):
        ours = hil.encode_actuators(enc, cmd)
        theirs = dialect.MAVLink_hil_actuator_controls_message(
            123, [0.4, -0.3] + [0.0] * 14, 0, 1
        ).pack(ref)
        ref.seq = (ref.seq + 1) % 256
        assert ours == theirs
        assert ours[4] == seq % 256
    heartbeat = dialect.MAVLink_heartbeat_message(11, 3, 129, 4, 4, 3)
    assert enc.encode(heartbeat)[4] == 300 % 256


def test_bad_packets_are_counted_by_reason_and_good_ones_still_come_through():
    enc = Encoder(1, 1)
    good = hil.encode_actuators(enc, ActuatorCommand(1, 0.1, 0.0, 0.0))
    corrupt = bytearray(good)
    corrupt[12] ^= 0xFF
    unknown = bytearray(Encoder(1, 1).pack(SPECS[0], (0, 11, 3, 0, 0, 3)))
    unknown[7:10] = (0x39, 0x30, 0x00)  # message id 12345, not in the dialect
    parser = Parser()
    out = parser.feed(b"junk" + bytes(corrupt) + good + bytes(unknown) + good[:15])
    assert [m.get_type() for m in out] == ["HIL_ACTUATOR_CONTROLS"]
    assert parser.stats.bad == {BAD_PREFIX: 1, BAD_CRC: 1, UNKNOWN_ID: 1, TRUNCATED: 1}
    assert "12345" in parser.stats.last_reason[UNKNOWN_ID]


def test_stream_parser_keeps_a_split_packet_for_the_next_read():
    good = hil.encode_actuators(Encoder(1, 1), ActuatorCommand(1, 0.1, 0.0, 0.0))
    parser = Parser(stream=True)
    assert parser.feed(good[:5]) == []
    assert len(parser.feed(good[5:] + good)) == 2
    assert parser.stats.bad == {}


def test_signed_links_sign_and_drop_unsigned_or_badly_signed_packets():
    key = bytes(range(32))
    enc = Encoder(1, 1)
    enc.sign_with(Signing(key, 1000))
    signed = hil.encode_actuators(enc, ActuatorCommand(1, 0.1, 0.0, 0.0))
    assert signed[2] & 1 and len(signed) > 13
    parser = Parser(signing=Signing(key), require_signed=True)
    assert len(parser.feed(signed)) == 1
    unsigned = hil.encode_actuators(Encoder(1, 1), ActuatorCommand(2, 0.1, 0.0, 0.0))
    forged = bytearray(hil.encode_actuators(enc, ActuatorCommand(3, 0.1, 0.0, 0.0)))
    forged[-1] ^= 1
    assert parser.feed(unsigned + bytes(forged)) == []
    assert parser.stats.bad == {UNSIGNED: 1, BAD_SIGNATURE: 1}
    assert parser.feed(signed) == []  # the same packet again: a replay
    assert parser.stats.bad[REPLAYED] == 1
    # pymavlink accepts what we sign, on both paths (fast and pymavlink's own packing)
    ref = dialect.MAVLink(None)
    ref.signing.secret_key = key
    assert ref.decode(bytearray(signed)).get_type() == "HIL_ACTUATOR_CONTROLS"
    text = dialect.MAVLink_statustext_message(4, b"signed text", 0, 0)
    assert ref.decode(bytearray(enc.encode(text))).text == "signed text"


def test_what_pymavlink_signs_we_accept_and_heartbeats_pass_unsigned():
    key = bytes(range(1, 33))
    ref = dialect.MAVLink(None, 255, 190)
    ref.signing.secret_key = key
    ref.signing.sign_outgoing = True
    ref.signing.timestamp = 5_000_000
    ref.signing.link_id = 3
    command = dialect.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    parser = Parser(signing=Signing(key, 5_000_000), require_signed=True)
    assert [m.get_type() for m in parser.feed(command.pack(ref))] == ["COMMAND_LONG"]
    plain = dialect.MAVLink(None, 255, 190)
    beat = dialect.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(plain)
    assert [m.get_type() for m in parser.feed(beat)] == ["HEARTBEAT"]
    old = Signing(key, 5_000_000 + 61 * 100_000)  # our clock a minute past the stream's start
    assert Parser(signing=old).feed(command.pack(ref)) == []


def test_encode_of_every_message_object_is_byte_identical_to_pymavlink():
    # The fast path covers messages without arrays or strings; the others go through pymavlink.
    enc = Encoder(5, 6)
    ref = dialect.MAVLink(None, 5, 6)
    for spec in SPECS.values():
        msg = _sample_message(spec)
        ours = enc.encode(msg)
        theirs = msg.pack(ref)
        ref.seq = (ref.seq + 1) % 256
        assert ours == theirs, spec.name
    battery = dialect.MAVLink_battery_status_message(0, 0, 0, 2500, [4000] * 10, -1, -1, -1, 80)
    assert bytes(Parser().feed(enc.encode(battery))[0].get_msgbuf())[7:10] == b"\x93\x00\x00"


def test_a_real32_parameter_reads_as_the_decimal_that_was_set() -> None:
    """PARAM_VALUE carries a float32: 0.03 arrives as 0.029999999329..., shown as 0.03."""
    import struct

    from drivers.mavlink import real32_decimal

    for value in (0.03, 4.494, 61.76, 1e-7, 0.0, -2.5, 255.0, 1.0 / 3.0):
        as32 = struct.unpack("<f", struct.pack("<f", value))[0]
        decimal = real32_decimal(as32)
        assert struct.unpack("<f", struct.pack("<f", decimal))[0] == as32
        assert len(repr(decimal)) <= len(repr(value))
    assert real32_decimal(0.029999999329447746) == 0.03
    assert real32_decimal(float("inf")) == float("inf")
    assert real32_decimal(1e39) == 1e39
