"""Packet format: round trip, every drop reason, and no bytes can crash the decoder (fuzzed)."""

import math
import os
import stat
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from passivelink.live import packets as pk
from passivelink.live.keys import KeyFileError, read_key_file, write_key_file

KEY = b"k" * 32
CODEC = pk.Codec(KEY)
PAYLOAD = (0.001, -0.02, 0.5, 0.0, 1e-3)


def valid(seq=7, send_t=12.5, payload=PAYLOAD, ptype=pk.TYPE_FORWARD, flags=0, codec=CODEC):
    return codec.encode(ptype, seq, send_t, payload, flags)


def test_packet_round_trips_with_documented_size():
    data = valid(flags=pk.FLAG_HOLD)
    assert len(data) == pk.HEADER_LEN + 8 * len(PAYLOAD) + pk.TAG_LEN == 96
    p = CODEC.decode(data, pk.TYPE_FORWARD, len(PAYLOAD))
    assert p == pk.Packet(pk.TYPE_FORWARD, pk.FLAG_HOLD, 7, 12.5, PAYLOAD)
    assert data[:2] == b"PL" and data[2] == pk.VERSION


def _retag(body, codec_key=KEY):
    import hashlib
    import hmac

    return body + hmac.new(codec_key, body, hashlib.sha256).digest()


@pytest.mark.parametrize("case,reason", [
    ("empty", "truncated"),
    ("short", "truncated"),
    ("cut_payload", "truncated"),
    ("huge", "oversized"),
    ("declares_huge", "oversized"),
    ("magic", "malformed"),
    ("reserved", "malformed"),
    ("flags", "malformed"),
    ("odd_length", "malformed"),
    ("trailing", "malformed"),
    ("wrong_type", "malformed"),
    ("wrong_width", "malformed"),
    ("nan", "malformed"),
    ("version", "version"),
    ("forged", "auth"),
    ("other_key", "auth"),
    ("flipped_payload", "auth"),
    ("huge_seq_forged", "auth"),  # the datagram that stopped the proxy: seq 2**63, no valid tag
    ("huge_seq_signed", "sequence"),  # authenticated, but beyond what float64 receivers hold exactly
    ("max_seq_signed", None),
    ("signed_version", "version"),
])
def test_each_bad_packet_is_dropped_with_its_reason(case, reason):
    good = valid()
    body = good[:-pk.TAG_LEN]
    if case == "empty":
        data = b""
    elif case == "short":
        data = good[:30]
    elif case == "cut_payload":
        data = good[:-8]
    elif case == "huge":
        data = good + bytes(1000)
    elif case == "declares_huge":
        data = body[:6] + struct.pack("<H", 8 * (pk.MAX_PAYLOAD_FLOATS + 1)) + body[8:] + good[-32:]
    elif case == "magic":
        data = b"XX" + good[2:]
    elif case == "reserved":
        data = _retag(body[:5] + b"\x01" + body[6:])
    elif case == "flags":
        data = _retag(body[:4] + b"\x80" + body[5:])
    elif case == "odd_length":
        data = body[:6] + struct.pack("<H", 39) + body[8:] + good[-32:]
    elif case == "trailing":
        data = good + b"\x00"
    elif case == "wrong_type":
        data = valid(ptype=pk.TYPE_BACKWARD)
    elif case == "wrong_width":
        data = valid(payload=PAYLOAD + (1.0,))
    elif case == "nan":
        data = valid(payload=(math.nan,) + PAYLOAD[1:])
    elif case == "version":
        data = body[:2] + bytes([pk.VERSION + 1]) + body[3:] + good[-32:]
    elif case == "forged":
        data = body + bytes(32)
    elif case == "other_key":
        data = valid(codec=pk.Codec(b"x" * 32))
    elif case == "flipped_payload":
        data = bytearray(good)
        data[30] ^= 0x10
        data = bytes(data)
    elif case == "huge_seq_forged":
        data = body[:8] + struct.pack("<Q", 2**63) + body[16:] + good[-32:]
    elif case == "huge_seq_signed":
        data = valid(seq=pk.MAX_SEQ + 1)
    elif case == "max_seq_signed":
        data = valid(seq=pk.MAX_SEQ)
    elif case == "signed_version":
        data = _retag(body[:2] + bytes([pk.VERSION + 1]) + body[3:])
    got = CODEC.decode(data, pk.TYPE_FORWARD, len(PAYLOAD))
    if reason is None:
        assert isinstance(got, pk.Packet)
    else:
        assert got == reason


@settings(max_examples=2000, deadline=None)
@given(st.binary(max_size=400))
def test_decoder_never_raises_on_random_bytes(data):
    r = CODEC.decode(data, pk.TYPE_FORWARD, len(PAYLOAD))
    assert r in pk.DROP_REASONS  # random bytes never authenticate


@settings(max_examples=2000, deadline=None)
@given(st.integers(0, 8 * 96 - 1), st.integers(0, 2**40), st.floats(allow_nan=False, allow_infinity=False))
def test_any_single_bit_flip_of_a_valid_packet_is_rejected(bit, seq, send_t):
    data = bytearray(valid(seq=seq, send_t=send_t))
    data[bit // 8] ^= 1 << (bit % 8)
    r = CODEC.decode(bytes(data), pk.TYPE_FORWARD, len(PAYLOAD))
    assert isinstance(r, str) and r in pk.DROP_REASONS


@settings(max_examples=500, deadline=None)
@given(st.binary(min_size=0, max_size=96), st.integers(0, 96))
def test_splices_and_truncations_of_valid_packets_are_rejected(junk, cut):
    good = valid()
    data = good[:cut] + junk
    if data == good:
        return
    assert CODEC.decode(data, pk.TYPE_FORWARD, len(PAYLOAD)) in pk.DROP_REASONS


def test_short_keys_are_refused():
    with pytest.raises(ValueError):
        pk.Codec(b"short")


def test_key_file_is_private_and_round_trips(tmp_path):
    path = write_key_file(tmp_path / "k")
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
    assert len(read_key_file(path)) == 32
    with pytest.raises(KeyFileError, match="exists"):
        write_key_file(path)
    (tmp_path / "bad").write_text("not hex\n")
    with pytest.raises(KeyFileError, match="hex"):
        read_key_file(tmp_path / "bad")
    (tmp_path / "tiny").write_text("abcd\n")
    with pytest.raises(KeyFileError, match="at least"):
        read_key_file(tmp_path / "tiny")
    with pytest.raises(KeyFileError, match="cannot read"):
        read_key_file(tmp_path / "missing")
