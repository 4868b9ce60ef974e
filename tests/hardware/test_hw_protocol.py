"""Frame codec and streaming parser of the serial protocol (pure, no port)."""
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hardware import protocol as P
from hardware.errors import CodecError, HardwareError

payloads = st.binary(min_size=0, max_size=P.MAX_PAYLOAD)
bytes8 = st.integers(0, 255)


def test_crc_check_value():
    assert P.crc16(b"123456789") == 0x29B1  # CRC-16/CCITT-FALSE


def test_frame_sizes_match_the_document():
    assert P.frame_size(P.SETPOINT) == 34
    assert P.frame_size(P.FEEDBACK) == 65
    assert P.frame_size(P.HEARTBEAT) == 16
    assert P.frame_size(P.STOP) == 9
    assert len(P.encode_message(P.Setpoint((0.0,) * 6, True), 0)) == 34
    fb = P.FeedbackMsg(1, 2, (0.0,) * 6, (0.0,) * 6, 0, 0)
    assert len(P.encode_message(fb, 0)) == 65
    assert P.wire_rate(32, 115200) == pytest.approx(360.0)


def test_a_byte_takes_ten_bit_times_on_the_wire():
    """8N1: a start bit, eight data bits and a stop bit; what every emulator and the bus wait model use."""
    assert P.wire_seconds(1, 115200) == 10 / 115200  # the emulators' arithmetic, to the bit
    assert P.wire_seconds(92, 1_000_000) == pytest.approx(92e-5)  # a fast sync read's status of six servos
    assert P.wire_seconds(34, 115200) * P.wire_rate(34, 115200) == pytest.approx(1.0)
    assert P.wire_seconds(4, 9600, bits_per_byte=11) == pytest.approx(44 / 9600)  # 8E1 or 8N2


def test_a_host_sleeps_until_just_before_a_reply_is_due_polls_around_it_and_sleeps_once_it_is_late():
    """poll_wait, the wait SerialRobot, the Dynamixel port and bench_serial's echo share."""
    due, before, after = 10.0, 3e-4, 1e-3
    assert P.poll_wait(9.0, due, before, after, 0.05) == 0.05  # far ahead: as long as the caller allows
    assert P.poll_wait(9.99, due, before, after, 0.05) == pytest.approx(0.01 - before)  # until before ahead
    assert P.poll_wait(due - before / 2, due, before, after, 0.05) == 0.0  # around it: a poll
    assert P.poll_wait(due + after / 2, due, before, after, 0.05) == 0.0
    assert P.poll_wait(due + 2 * after, due, before, after, 0.05) == 0.05  # late (lost?): asleep again
    assert P.poll_wait(9.0, due, 0.0, 0.0, 0.05) == 0.05 and P.poll_wait(due, due, 0.0, 0.0, 0.05) == 0.05


def test_the_round_trip_mean_moves_a_quarter_of_the_way_and_a_stall_counts_at_most_four_times_it():
    """rtt_mean, the running mean SerialRobot and bench_serial's echo both keep."""
    assert P.rtt_mean(1e-3, 2e-3) == pytest.approx(1.25e-3)
    assert P.rtt_mean(1e-3, 0.0) == pytest.approx(0.75e-3)
    assert P.rtt_mean(1e-3, 1.0) == pytest.approx(1.75e-3)  # a second-long stall counts as 4 ms


def test_layout_is_little_endian_with_crc_after_sync():
    f = P.encode_frame(P.SETPOINT, 7, b"\x01\x02\x03")
    assert f[:2] == b"\xAA\x55"
    assert f[2:7] == bytes([1, P.SETPOINT, 7, 3, 0])
    assert struct.unpack("<H", f[-2:])[0] == P.crc16(f[2:-2])


@given(st.sampled_from(sorted(P.TYPE_NAMES)), bytes8, payloads)
def test_any_payload_round_trips(t, seq, payload):
    f = P.decode_frame(P.encode_frame(t, seq, payload))
    assert (f.type, f.seq, f.payload, f.version) == (t, seq, payload, P.PROTOCOL_VERSION)


@given(payloads, st.lists(st.integers(1, 50), min_size=1, max_size=20))
def test_parser_reassembles_arbitrary_chunks(payload, cuts):
    data = P.encode_frame(P.SETPOINT, 1, payload) + P.encode_frame(P.FEEDBACK, 2, payload[::-1])
    parser, out, i = P.FrameParser(), [], 0
    for c in cuts * 40:
        out += parser.feed(data[i:i + c])
        i += c
        if i >= len(data):
            break
    out += parser.feed(data[i:])
    assert [(f.type, f.payload) for f in out] == [(P.SETPOINT, payload), (P.FEEDBACK, payload[::-1])]
    assert parser.crc_errors == 0 and parser.gaps == 0


@given(st.binary(max_size=400))
def test_random_bytes_raise_only_the_codec_error(data):
    try:
        P.decode_frame(data)
    except CodecError:
        pass
    parser = P.FrameParser()
    for f in parser.feed(data):  # never raises
        try:
            P.decode_message(f)
        except CodecError as e:
            assert isinstance(e, HardwareError)


@settings(max_examples=300)
@given(st.binary(max_size=300), st.binary(max_size=300), payloads, bytes8)
def test_valid_frame_buried_in_noise_is_found(noise1, noise2, payload, seq):
    frame = P.encode_frame(P.FEEDBACK, seq, payload)
    found = P.FrameParser().feed(noise1 + frame + noise2)
    assert any(f.type == P.FEEDBACK and f.seq == seq and f.payload == payload for f in found)


def test_bad_crc_counts_and_next_frame_survives():
    good1 = P.encode_message(P.Setpoint((0.1,) * 6, False), 0)
    bad = bytearray(P.encode_message(P.Setpoint((0.2,) * 6, False), 1))
    bad[10] ^= 0xFF
    good2 = P.encode_message(P.Setpoint((0.3,) * 6, True), 2)
    parser = P.FrameParser()
    frames = parser.feed(good1 + bytes(bad) + good2)
    assert [f.seq for f in frames] == [0, 2]
    assert parser.crc_errors == 1
    assert parser.gaps == 1 and parser.gap_events == 1


def test_truncated_frame_then_good_frame():
    good = P.encode_message(P.Setpoint((0.3,) * 6, True), 5)
    parser = P.FrameParser()
    assert parser.feed(good[:20]) == []
    frames = parser.feed(good)  # the partial frame is abandoned, the good one delivered at once
    assert [f.seq for f in frames] == [5]


def test_oversize_length_is_rejected():
    f = bytearray(P.encode_frame(P.STOP, 0))
    f[5:7] = struct.pack("<H", P.MAX_PAYLOAD + 1)
    with pytest.raises(CodecError, match="exceeds the maximum payload"):
        P.decode_frame(bytes(f))
    with pytest.raises(CodecError, match="maximum is 240"):
        P.encode_frame(P.SETPOINT, 0, bytes(P.MAX_PAYLOAD + 1))


def test_messages_round_trip_in_fixed_point():
    q = (0.1, -0.2, 1.5, -3.4906585, 2.6, 3.14159265)
    sp = P.decode_message(P.decode_frame(P.encode_message(P.Setpoint(q, True), 3)))
    assert sp.suction and np.allclose(sp.q, q, atol=0.6e-6)
    fb = P.FeedbackMsg(123456, 3, q, tuple(-v for v in q), P.FLAG_SUCTION | P.FLAG_ENABLED, P.FAULT_WATCHDOG)
    back = P.decode_message(P.decode_frame(P.encode_message(fb, 9)))
    assert back.time_us == 123456 and back.ack_seq == 3 and back.suction and back.gripping is None
    assert np.allclose(back.qd, fb.qd, atol=0.6e-6)
    assert P.fault_names(back.faults) == ("watchdog",)
    hr = P.HelloReply(1, 6, 200, 0xDEADBEEF, (-1.0,) * 6, (1.0,) * 6, "fw 1.2")
    assert P.decode_message(P.decode_frame(P.encode_message(hr, 0))) == hr
    for m in (P.Hello(6, 150), P.Ack(P.ENABLE, 4, P.ST_FAULT_LATCHED), P.Heartbeat(5, 1, 8), P.Empty(P.STOP)):
        assert P.decode_message(P.decode_frame(P.encode_message(m, 1))) == m


def test_codec_errors_name_the_field():
    with pytest.raises(CodecError, match="SETPOINT.q: values must be finite"):
        P.encode_message(P.Setpoint((np.nan,) * 6, False), 0)
    with pytest.raises(CodecError, match=r"SETPOINT: payload is 3 bytes, expected 4\*n_joints \+ 1"):
        P.decode_message(P.Frame(1, P.SETPOINT, 0, b"abc"))
    with pytest.raises(CodecError, match="protocol version 2"):
        P.decode_message(P.Frame(2, P.STOP, 0, b""))
    with pytest.raises(CodecError, match="unknown message type 0x7E"):
        P.decode_message(P.Frame(1, 0x7E, 0, b""))
    with pytest.raises(CodecError, match="seq must be an int in 0..255"):
        P.encode_frame(P.STOP, 256)


def test_sequence_gaps_wrap_mod_256():
    parser = P.FrameParser()
    data = b"".join(P.encode_frame(P.STOP, s) for s in (254, 255, 0, 3))
    assert len(parser.feed(data)) == 4
    assert parser.gaps == 2 and parser.gap_events == 1


def test_micro_radians_are_numpys_rounding_on_every_path():
    """The plain-Python conversion gives the bytes np.rint(q / 1e-6) gives, halves (round half to even)
    included, for arrays, tuples of NumPy scalars and lists of ints; out-of-range values still fail."""
    rng = np.random.default_rng(3)
    q = np.concatenate([rng.uniform(-3.2, 3.2, 20000), (np.arange(-3000, 3000) + 0.5) * 1e-6,
                        [2147.483647, -2147.483647, -0.0, 5e-7, -5e-7, 2.5e-6]])
    expected = [int(v) for v in np.rint(q / 1e-6)]
    assert P._rad_to_urad(q, "q") == expected
    assert P._rad_to_urad(tuple(q[:500]), "q") == expected[:500]
    assert P._rad_to_urad([1, -2, True], "q") == [1000000, -2000000, 1000000]
    sp = P.decode_message(P.decode_frame(P.encode_message(P.Setpoint(tuple(q[:6]), True), 0)))
    assert sp.q == tuple(v / 1e6 for v in expected[:6])
    with pytest.raises(CodecError, match="q: values must be finite"):
        P._rad_to_urad([0.0, float("nan")], "q")
    with pytest.raises(CodecError, match="overflows int32"):
        P._rad_to_urad(np.array([2147.4837]), "q")


@given(st.lists(st.floats(-2000.0, 2000.0), min_size=0, max_size=59), st.booleans(), st.integers(0, 1000))
def test_the_setpoint_encoder_gives_the_general_encoders_bytes(q, suction, seq):
    general = P.encode_frame(P.SETPOINT, seq & 0xFF, P.encode_payload(P.Setpoint(tuple(q), suction))[1])
    assert P.encode_setpoint(q, suction, seq) == general
    assert P.encode_setpoint(np.array(q), suction, seq) == general
    assert P.encode_message(P.Setpoint(tuple(q), suction), seq) == general


def test_the_setpoint_encoder_refuses_what_the_general_one_refuses():
    with pytest.raises(CodecError, match="SETPOINT.q: values must be finite"):
        P.encode_setpoint([0.0, float("inf")], False, 0)
    with pytest.raises(CodecError, match="SETPOINT.q: .* overflows int32"):
        P.encode_setpoint([3000.0], False, 0)
    with pytest.raises(CodecError, match=r"payload is 241 bytes, the maximum is 240"):
        P.encode_setpoint([0.0] * 60, False, 0)
    for not_a_sequence in (None, 0.3, (v for v in (0.1, 0.2))):
        with pytest.raises(CodecError, match="SETPOINT.q: expected a sequence of joint angles"):
            P.encode_message(P.Setpoint(not_a_sequence, False), 0)


def _parsed(chunks):
    parser = P.FrameParser()
    frames = [f for c in chunks for f in parser.feed(c)]
    return frames, parser.counters()


@given(st.sampled_from(sorted(P.TYPE_NAMES)), bytes8, payloads, st.sampled_from(["ok", "crc", "length", "cut"]))
def test_a_frame_read_whole_parses_as_the_general_loop_parses_it(t, seq, payload, harm):
    """The parser's shortcut for a chunk that is one whole valid frame finds what its loop finds (the loop
    takes a bytearray), and a chunk that is not one (a bad CRC, a length over the maximum, a cut frame)
    goes to the loop."""
    data = bytearray(P.encode_frame(t, seq, payload))
    if harm == "crc":
        data[-1] ^= 0x10
    elif harm == "length":  # a length over the maximum, the chunk as long as it says, its CRC valid
        data = bytearray(P.SYNC + bytes([1, t, seq]) + struct.pack("<H", P.MAX_PAYLOAD + 1) + bytes(P.MAX_PAYLOAD + 1))
        data += struct.pack("<H", P.crc16(bytes(data[2:])))
    elif harm == "cut":
        data = data[:-1]
    whole = _parsed([bytes(data)])
    assert whole == _parsed([bytearray(data)])
    assert whole == _parsed([bytes(data[i:i + 1]) for i in range(len(data))])
    assert [(f.type, f.seq, f.payload) for f in whole[0]] == ([(t, seq, payload)] if harm == "ok" else [])


@given(st.integers(1, 9), st.integers(0, 2**32 - 1), bytes8, st.data())
def test_feedback_decodes_to_micro_radians_over_1e6_for_any_joint_count(n, t_us, ack, data):
    """Six joints take the decoder's shortcut, other counts its general path: both give ``v / 1e6``."""
    ints = data.draw(st.lists(st.integers(-2**31, 2**31 - 1), min_size=2 * n, max_size=2 * n))
    flags, faults = data.draw(bytes8), data.draw(st.integers(0, 0xFFFF))
    payload = struct.pack(f"<IB{n}i{n}iBH", t_us, ack, *ints, flags, faults)
    msg = P.decode_message(P.Frame(P.PROTOCOL_VERSION, P.FEEDBACK, 0, payload))
    assert msg == P.FeedbackMsg(t_us, ack, tuple(v / 1e6 for v in ints[:n]), tuple(v / 1e6 for v in ints[n:]),
                                flags, faults)


def _feedback_frame(seq, t_us=5, ack=3, ints=tuple(range(-6, 6)), flags=1, faults=0, version=P.PROTOCOL_VERSION):
    payload = struct.pack("<IB6i6iBH", t_us, ack, *ints, flags, faults)
    return P.encode_frame(P.FEEDBACK, seq, payload, version=version)


@given(st.lists(st.integers(0, 255), min_size=1, max_size=6), st.integers(0, 2**32 - 1), bytes8, st.data())
def test_the_whole_feedback_shortcut_decodes_and_counts_as_feed_and_decode_do(seqs, t_us, ack, data):
    """What a host reads every tick, one FEEDBACK of six joints, decoded in one unpack: the message decode_message
    gives and the counters (frames, gaps) feed gives, frame after frame."""
    fast, slow = P.FrameParser(), P.FrameParser()
    for seq in seqs:
        ints = data.draw(st.lists(st.integers(-2**31, 2**31 - 1), min_size=12, max_size=12))
        flags, faults = data.draw(bytes8), data.draw(st.integers(0, 0xFFFF))
        frame = _feedback_frame(seq, t_us, ack, ints, flags, faults)
        got = fast.feedback6(frame)
        assert got == P.decode_message(slow.feed(frame)[0]) and type(got) is P.FeedbackMsg
        assert fast.counters() == slow.counters() and fast.last_seq == slow.last_seq


@pytest.mark.parametrize("harm", ["crc", "version", "type", "length", "short", "long", "buffered", "bytearray",
                                  "joints"])
def test_the_whole_feedback_shortcut_declines_anything_else_and_counts_nothing(harm):
    """Anything but one whole, valid six-joint FEEDBACK of this version, alone, goes to feed (None), untouched."""
    frame = bytearray(_feedback_frame(7))
    parser = P.FrameParser()
    if harm == "crc":
        frame[20] ^= 0x10
    elif harm == "version":
        frame = bytearray(_feedback_frame(7, version=P.PROTOCOL_VERSION + 1))
    elif harm == "type":  # a frame of the same size that is not a FEEDBACK
        frame = bytearray(P.encode_frame(P.HELLO_REPLY, 7, bytes(len(frame) - P.OVERHEAD)))
    elif harm == "length":  # 65 bytes with a valid CRC, but a length field that says otherwise
        frame[5] -= 8
        frame[-2:] = struct.pack("<H", P.crc16(bytes(frame[2:-2])))
    elif harm == "short":
        frame = frame[:-1]
    elif harm == "long":
        frame += P.encode_message(P.Empty(P.STOP), 8)
    elif harm == "buffered":
        assert parser.feed(b"\xAA") == []  # half a sync waits in the buffer
    elif harm == "joints":  # five joints: a valid FEEDBACK of another size
        frame = bytearray(P.encode_frame(P.FEEDBACK, 7, struct.pack("<IB5i5iBH", 1, 2, *range(10), 0, 0)))
    chunk = frame if harm == "bytearray" else bytes(frame)
    before = (parser.counters(), parser.last_seq)
    assert parser.feedback6(chunk) is None
    assert (parser.counters(), parser.last_seq) == before
