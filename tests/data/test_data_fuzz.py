"""Fuzz the text readers: damaged input gives DataFormatError (or a valid Motion), nothing else, fast."""

import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mocap_samples import TINY_AMC, TINY_ASF, TINY_BVH, TINY_EXPMAP, tiny_mhad

from posehmm.data import Motion, parse_amc, parse_asf, parse_bvh, parse_expmap, parse_mhad_markers
from posehmm.data.skeleton import AsfSkeleton
from posehmm.errors import DataFormatError

SK = parse_asf(TINY_ASF)
MHAD = tiny_mhad(2, 4)

FUZZ = settings(max_examples=60, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])

GARBAGE = st.sampled_from(["nan", "inf", "-inf", "1e999", "-1e308", "1e308", "0x1F", "--1", "1.2.3", "", " ",
                           "\x00", "\ufffd", "\u0661\u0662", "1_000", "+", "e5", "9" * 400, "(", ")", "{", "}",
                           ",", ":", "#", "\r", "\n", "\t", "end", "begin", "root", "JOINT", "End Site",
                           "CHANNELS 99", "OFFSET", "MOTION", "Frames: 99999999999", "upper"])


@st.composite
def damaged(draw, text: str):
    """Bytes of ``text`` after a few random truncations, byte flips, insertions and token swaps."""
    data = bytearray(text.encode())
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["truncate", "flip", "insert", "delete", "replace_token", "duplicate_line"]))
        n = len(data)
        if op == "truncate":
            data = data[:draw(st.integers(0, n))]
        elif op == "flip" and n:
            i = draw(st.integers(0, n - 1))
            data[i] = draw(st.integers(0, 255))
        elif op == "insert":
            i = draw(st.integers(0, n))
            data[i:i] = draw(GARBAGE).encode()
        elif op == "delete" and n:
            i = draw(st.integers(0, n - 1))
            data[i:i + draw(st.integers(1, 8))] = b""
        elif op == "replace_token":
            tokens = data.split(b" ")
            if len(tokens) > 1:
                k = draw(st.integers(0, len(tokens) - 1))
                tokens[k] = draw(GARBAGE).encode()
                data = bytearray(b" ".join(tokens))
        elif op == "duplicate_line":
            lines = data.split(b"\n")
            k = draw(st.integers(0, len(lines) - 1))
            lines.insert(k, lines[k])
            data = bytearray(b"\n".join(lines))
    return bytes(data)


def only_data_errors(parse, data: bytes):
    start = time.perf_counter()
    try:
        out = parse(data)
    except DataFormatError as exc:
        assert ":" in str(exc)  # names the source (and usually a line)
        out = None
    assert time.perf_counter() - start < 2.0
    if isinstance(out, Motion):
        assert out.channels.dtype == np.float64 and out.channels.shape[1] == len(out.channel_names)
        assert np.isfinite(out.channels).all()
    return out


@FUZZ
@given(damaged(TINY_AMC))
def test_fuzz_amc(data):
    only_data_errors(lambda d: parse_amc(d, SK, "f.amc"), data)


@FUZZ
@given(damaged(TINY_AMC.replace("\n", "\r\n")))
def test_fuzz_amc_crlf(data):
    only_data_errors(lambda d: parse_amc(d, SK, "f.amc"), data)


@FUZZ
@given(damaged(TINY_ASF))
def test_fuzz_asf(data):
    out = only_data_errors(lambda d: parse_asf(d, "f.asf"), data)
    assert out is None or isinstance(out, AsfSkeleton)


@FUZZ
@given(damaged(TINY_BVH))
def test_fuzz_bvh(data):
    only_data_errors(lambda d: parse_bvh(d, "f.bvh"), data)


@FUZZ
@given(damaged(TINY_EXPMAP))
def test_fuzz_expmap(data):
    only_data_errors(lambda d: parse_expmap(d, "f.txt", num_columns=None), data)


@FUZZ
@given(damaged(MHAD))
def test_fuzz_mhad(data):
    only_data_errors(lambda d: parse_mhad_markers(d, "f.txt", num_markers=2), data)


@FUZZ
@given(st.binary(max_size=300))
def test_fuzz_random_bytes_every_reader(data):
    for parse in (lambda d: parse_amc(d, SK, "f.amc"), lambda d: parse_asf(d, "f.asf"),
                  lambda d: parse_bvh(d, "f.bvh"), lambda d: parse_expmap(d, "f.txt"),
                  lambda d: parse_mhad_markers(d, "f.txt")):
        only_data_errors(parse, data)


def test_huge_and_empty_inputs():
    for parse in (lambda d: parse_amc(d, SK, "f.amc"), lambda d: parse_asf(d, "f.asf"),
                  lambda d: parse_bvh(d, "f.bvh"), lambda d: parse_expmap(d, "f.txt"),
                  lambda d: parse_mhad_markers(d, "f.txt")):
        for data in (b"", b"\n\n\n", b"\r\n", b"\x00" * 100):
            only_data_errors(parse, data)
    # Huge but finite numbers are refused, naming the channel and the frame (no capture is that large).
    with pytest.raises(DataFormatError, match=r"channel lower_rx, frame 2: value 1e\+300 is outside"):
        parse_amc(TINY_AMC.replace("lower 45", "lower 1e300"), SK)
    only_data_errors(lambda d: parse_bvh(d), TINY_BVH.replace("Frames: 3", "Frames: 99999999999999").encode())
