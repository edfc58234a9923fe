"""Framing: pymavlink's parser inside our codec, with every skipped byte counted."""

from daa_service.link.codec import MavCodec


def hb(codec):
    return codec.encode(codec.mav.heartbeat_encode(2, 3, 0, 4, 4))


def test_good_frames_are_counted_per_system(autopilot_mav):
    other = MavCodec(7, 1)
    rx = MavCodec(1, 191)
    msgs = rx.decode(hb(autopilot_mav) + hb(autopilot_mav) + hb(other))
    assert [m.get_type() for m in msgs] == ["HEARTBEAT"] * 3
    assert rx.counters.frames == 3
    assert rx.counters.per_system == {1: 2, 7: 1}


def test_bad_crc_is_counted_and_skipped_and_the_next_frame_still_decodes(autopilot_mav):
    rx = MavCodec(1, 191)
    bad = bytearray(hb(autopilot_mav))
    bad[-1] ^= 0xFF
    msgs = rx.decode(bytes(bad) + hb(autopilot_mav))
    assert len(msgs) == 1
    assert rx.counters.bad_crc == 1


def test_garbage_and_truncated_frames_are_skipped(autopilot_mav):
    rx = MavCodec(1, 191)
    good = hb(autopilot_mav)
    msgs = rx.decode(b"\x00\x13\x37garbage" + good[:7] + good + good)
    assert len(msgs) >= 1  # the truncated frame costs at most the frame it swallowed
    assert rx.counters.bad_crc + rx.counters.bad_data >= 1
    assert rx.decode(good)[0].get_type() == "HEARTBEAT"


def test_split_frames_are_reassembled(autopilot_mav):
    rx = MavCodec(1, 191)
    data = hb(autopilot_mav)
    assert rx.decode(data[:5]) == []
    assert [m.get_type() for m in rx.decode(data[5:])] == ["HEARTBEAT"]
    assert rx.counters.bad_crc == rx.counters.bad_data == 0


def test_unknown_message_id_is_counted_not_fatal(autopilot_mav):
    rx = MavCodec(1, 191)
    # Another dialect's message: pymavlink cannot check a CRC it has no crc_extra for and hands it over as
    # MAVLink_unknown, which the codec counts and drops.
    frame = bytearray(hb(autopilot_mav))
    frame[7:10] = (60000).to_bytes(3, "little")  # MAVLink 2 message id field
    rx.decode(bytes(frame) + hb(autopilot_mav))
    assert rx.counters.unknown_ids == 1
    assert rx.counters.bad_crc == rx.counters.bad_data == 0
    assert rx.counters.frames == 1


def test_mavlink1_is_accepted_and_answered_in_mavlink1(autopilot_mav):
    rx = MavCodec(1, 191)
    autopilot_mav.peer_mavlink1 = True
    v1 = hb(autopilot_mav)
    assert v1[0] == 0xFE
    assert rx.decode(v1)[0].get_type() == "HEARTBEAT"
    assert rx.counters.mavlink1_frames == 1
    assert rx.encode(rx.mav.heartbeat_encode(18, 8, 0, 0, 4))[0] == 0xFE
    autopilot_mav.peer_mavlink1 = False
    rx.decode(hb(autopilot_mav))
    assert rx.encode(rx.mav.heartbeat_encode(18, 8, 0, 0, 4))[0] == 0xFD


def test_only_the_autopilots_own_mavlink1_frames_switch_our_replies_to_mavlink1(autopilot_mav):
    rx = MavCodec(1, 191, follow=(1, 1))
    stranger = MavCodec(42, 1)
    v1 = bytes(stranger.mav.heartbeat_encode(2, 3, 0, 4, 4).pack(stranger.mav, force_mavlink1=True))
    assert rx.decode(v1) and not rx.peer_mavlink1  # someone else's MAVLink 1 frame: we stay on MAVLink 2
    ap_v1 = bytes(autopilot_mav.mav.heartbeat_encode(2, 3, 0, 4, 4).pack(autopilot_mav.mav, force_mavlink1=True))
    assert rx.decode(ap_v1) and rx.peer_mavlink1  # the autopilot's own: we answer in its version


def test_signed_links_accept_only_frames_signed_with_the_key(tmp_path):
    import os

    import pytest

    from daa_service.config import ConfigError
    from daa_service.link import signing

    path = tmp_path / "key"
    signing.write_key(path, bytes(range(32)))
    key = signing.load_key(str(path), "c.toml")
    ap, us = MavCodec(1, 1, signing_key=key), MavCodec(1, 191, follow=(1, 1), signing_key=key)
    signed = hb(ap)
    assert signed[2] & 0x01 and len(signed) == len(hb(MavCodec(1, 1))) + 13  # MAVLINK_IFLAG_SIGNED, 13-byte block
    assert [m.get_type() for m in us.decode(signed)] == ["HEARTBEAT"]
    unsigned, foreign = hb(MavCodec(1, 1)), hb(MavCodec(1, 1, signing_key=bytes(range(1, 33))))
    assert us.decode(unsigned + foreign) == [] and us.counters.bad_signature == 2
    assert MavCodec(1, 1, signing_key=key).decode(hb(us))  # and what we send is signed with it
    os.chmod(path, 0o644)
    with pytest.raises(ConfigError, match="mavlink.signing_key_file.*readable by others"):
        signing.load_key(str(path), "c.toml")
    short = tmp_path / "short"
    signing.write_key(short, b"x" * 16)
    with pytest.raises(ConfigError, match="32-byte key"):
        signing.load_key(str(short), "c.toml")
