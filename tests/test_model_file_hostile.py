"""Model files are untrusted input: hostile archives give one ModelFileError, in bounded memory.

Tiny valid files are built without fitting (``from_params`` / ``from_hyper`` / ``from_arrays``);
each hostile case is then planted by writing the zip directly (:mod:`zipfile`, or raw zip records
where the sizes have to lie). Memory is measured with :mod:`tracemalloc` (NumPy reports its
buffers to it) and the process's peak RSS.
"""

from __future__ import annotations

import io
import json
import resource
import struct
import tracemalloc
import zipfile
import zlib
from contextlib import contextmanager

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from posehmm.errors import ModelFileError
from posehmm.models import HHMM, GaussianHMM, load
from posehmm.models.io import MAX_INFLATED_BYTES, MAX_JSON_DEPTH, json_depth, read_model_file
from posehmm.params import HHMMHyper, HMMParams

Q, D = 2, 3
MEMORY_LIMIT = 200 << 20        # bytes a refused file may make the reader allocate (it is ~KB in fact)


# --------------------------------------------------------------------------- building files


def _hmm() -> GaussianHMM:
    params = HMMParams(np.array([0.25, 0.75]), np.array([[0.9, 0.1], [0.2, 0.8]]),
                       np.arange(Q * D, dtype=np.float64).reshape(Q, D) / 7, np.full((Q, D), -0.5))
    return GaussianHMM.from_params(params, seed=4)


def _hhmm(kind: str = "hhmm-m", tied: bool = False) -> HHMM:
    hyper = HHMMHyper(np.array([0.5, 0.5]), np.full((Q, D), -0.25), np.array([[3.0, 1.0], [1.0, 3.0]]),
                      np.arange(Q * D, dtype=np.float64).reshape(Q, D) / 3, np.full((Q, D), -1.0))
    tied_means = np.ones((Q, D)) / 9 if tied else None
    return HHMM.from_hyper(hyper, kind=kind, tied_means=tied_means, tie_means=tied,
                           extra={"d_loss": np.array([0.7, 0.6, 0.5]), "d_skipped": np.array([False, True])})


def _crbm():
    from posehmm.baselines import CRBM
    from posehmm.configs.baselines import CRBMConfig

    rng = np.random.default_rng(0)
    h, order = 2, 1
    arrays = {"param_weights": rng.normal(size=(D, h)), "param_visible_bias": rng.normal(size=D),
              "param_hidden_bias": rng.normal(size=h), "param_past_visible": rng.normal(size=(order * D, D)),
              "param_past_hidden": rng.normal(size=(order * D, h)), "seed_windows": rng.normal(size=(2, order, D)),
              "frame_mean": rng.normal(size=D)}
    config = {"method": "crbm", "class": "CRBM", "state": {},
              "params": CRBMConfig(num_hidden=h, order=order, num_seed_windows=2).to_dict()}
    return CRBM.from_arrays(arrays, config)


MODELS = {"hmm": _hmm, "hhmm-m": _hhmm, "hhmm-a": lambda: _hhmm("hhmm-a"), "tied": lambda: _hhmm(tied=True),
          "crbm": _crbm}


def npy(a, *, allow_pickle: bool = False) -> bytes:
    """The ``.npy`` bytes of array ``a``."""
    bio = io.BytesIO()
    np.lib.format.write_array(bio, np.asarray(a), allow_pickle=allow_pickle)
    return bio.getvalue()


def npy_header(shape, descr: str = "<f8", version: int = 1) -> bytes:
    """A ``.npy`` header declaring ``shape`` and ``descr`` (no data)."""
    bio = io.BytesIO()
    write = np.lib.format.write_array_header_1_0 if version == 1 else np.lib.format.write_array_header_2_0
    write(bio, {"descr": descr, "fortran_order": False, "shape": tuple(shape)})
    return bio.getvalue()


def members(path) -> dict[str, bytes]:
    """``name -> decompressed bytes`` of a (trusted, test-made) zip."""
    with zipfile.ZipFile(path) as zf:
        return {i.filename: zf.read(i) for i in zf.infolist()}


def write_zip(path, entries: dict[str, bytes], *, compress: bool = False) -> None:
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED) as zf:
        for name, data in entries.items():
            zf.writestr(name, data)


def raw_zip(path, entries) -> None:
    """A zip from raw records: ``entries`` is ``(name, method, data, crc, file_size)`` tuples, the
    sizes written as given (so they may lie); ``data`` is the member's (compressed) bytes."""
    local, central = b"", b""
    for name, method, data, crc, size in entries:
        n = name.encode()
        offset = len(local)
        local += struct.pack("<4s5H3I2H", b"PK\x03\x04", 20, 0, method, 0, 0x21, crc, len(data), size, len(n), 0)
        local += n + data
        central += struct.pack("<4s6H3I5H2I", b"PK\x01\x02", 20, 20, 0, method, 0, 0x21, crc, len(data), size,
                               len(n), 0, 0, 0, 0, 0, offset) + n
    end = struct.pack("<4s4H2IH", b"PK\x05\x06", 0, 0, len(entries), len(entries), len(central), len(local), 0)
    with open(path, "wb") as f:
        f.write(local + central + end)


def deflated_zeros(prefix: bytes, mib: int) -> bytes:
    """A raw deflate stream of ``prefix`` then ``mib`` MiB of zeros, made in milliseconds: after a
    full flush each 1 MiB block of zeros compresses to the same ~1 KB, so the block is repeated."""
    c = zlib.compressobj(9, zlib.DEFLATED, -15)
    head = c.compress(prefix) + c.flush(zlib.Z_FULL_FLUSH)
    block = c.compress(bytes(1 << 20)) + c.flush(zlib.Z_FULL_FLUSH)
    return head + block * mib + c.flush()


def metadata_text(path) -> str:
    return str(np.load(io.BytesIO(members(path)["__metadata__.npy"]), allow_pickle=False)[()])


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """``name -> path`` of one valid saved model per kind (see MODELS)."""
    folder = tmp_path_factory.mktemp("valid")
    out = {}
    for name, make in MODELS.items():
        out[name] = folder / f"{name}.npz"
        make().save(out[name])
    return out


def _maxrss() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024      # Linux: KiB


@contextmanager
def bounded_memory(limit: int = MEMORY_LIMIT):
    """Assert that the block allocates (tracemalloc peak) and grows the peak RSS by under ``limit``."""
    rss = _maxrss()
    tracemalloc.start()
    try:
        yield
    finally:
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    assert peak < limit, f"allocated {peak / 2**20:.0f} MiB"
    assert _maxrss() - rss < limit, f"peak RSS grew by {(_maxrss() - rss) / 2**20:.0f} MiB"


def refused(path, match: str):
    """``load(path)`` raises one one-line ModelFileError naming the file and matching ``match``."""
    with bounded_memory(), pytest.raises(ModelFileError, match=match) as info:
        load(path)
    msg = str(info.value)
    assert str(path) in msg and "\n" not in msg
    return msg


# --------------------------------------------------------------------------- valid files still load


@pytest.mark.parametrize("name", list(MODELS))
@pytest.mark.parametrize("compress", [False, True])
def test_valid_files_round_trip_bit_exactly(files, tmp_path, name, compress):
    path = files[name]
    if compress:                                        # a user re-saved it with np.savez_compressed
        path = tmp_path / "re-saved.npz"
        write_zip(path, members(files[name]), compress=True)
    with bounded_memory():
        kind, arrays, meta = read_model_file(path)
    with np.load(files[name], allow_pickle=False) as z:
        expected = {k: z[k] for k in z.files if k != "__metadata__"}
    assert set(arrays) == set(expected)
    for key, a in arrays.items():
        assert a.flags.writeable
        np.testing.assert_array_equal(a, expected[key], strict=True)       # values, shape and dtype
    model = load(path)
    assert model.kind == kind == meta["kind"]
    if name in ("hhmm-m", "tied"):
        np.testing.assert_array_equal(model.extra["d_loss"], [0.7, 0.6, 0.5], strict=True)


def test_fortran_order_members_keep_their_values(files, tmp_path):
    entries = members(files["hmm"])
    means = np.asfortranarray(np.arange(Q * D, dtype=np.float64).reshape(Q, D))
    entries["means.npy"] = npy(means)
    path = tmp_path / "fortran.npz"
    write_zip(path, entries)
    np.testing.assert_array_equal(read_model_file(path)[1]["means"], means, strict=True)


# --------------------------------------------------------------------------- decompression bombs


@pytest.mark.parametrize("kind", ["hhmm-m", "crbm"])
def test_a_3_gib_deflated_extra_member_is_refused_before_decompression(files, tmp_path, kind):
    """The issue's probe: a ~3 MB file holding 3 GiB of zeros in an ``extra.*`` member."""
    mib = 3 << 10
    header = npy_header(((mib << 20) // 8,))
    entries = [(n, 0, b, zlib.crc32(b), len(b)) for n, b in members(files[kind]).items()]
    raw_zip(tmp_path / "bomb.npz", entries + [("extra.x.npy", 8, deflated_zeros(header, mib), 0,
                                               len(header) + (mib << 20))])
    assert (tmp_path / "bomb.npz").stat().st_size < 4 << 20
    msg = refused(tmp_path / "bomb.npz", "model file refused .*extra.x.*compressed members would expand")
    assert f"{MAX_INFLATED_BYTES >> 30} GiB" in msg


def test_a_lying_header_or_directory_cannot_balloon(files, tmp_path):
    """The header declares 10 floats but the stream holds 1 GiB of zeros: refused whether the zip
    directory tells the truth (sizes disagree) or repeats the header's lie (zipfile stops there)."""
    header = npy_header((10,))
    stream = deflated_zeros(header + bytes(80), 1 << 10)
    good = [(n, 0, b, zlib.crc32(b), len(b)) for n, b in members(files["hmm"]).items()]
    raw_zip(tmp_path / "a.npz", good + [("extra.x.npy", 8, stream, 0, len(header) + 80 + (1 << 30))])
    refused(tmp_path / "a.npz", "corrupt or truncated .*extra.x.*declares 208 bytes in its .npy header")
    raw_zip(tmp_path / "b.npz", good + [("extra.x.npy", 8, stream, 0, len(header) + 80)])
    refused(tmp_path / "b.npz", "corrupt or truncated .*(CRC|more than)")


@pytest.mark.parametrize("method", [0, 8])
def test_a_member_declaring_1e14_floats_is_refused(files, tmp_path, method):
    entries = members(files["hhmm-m"])
    entries["extra.huge.npy"] = npy_header((10 ** 14,)) + bytes(64)
    write_zip(tmp_path / "huge.npz", entries, compress=bool(method))
    refused(tmp_path / "huge.npz", "extra.huge.*declares 800000000000\\d+ bytes")
    entries = members(files["crbm"])                   # a baseline's own array, too
    entries["param_weights.npy"] = npy_header((10 ** 7, 10 ** 7))
    write_zip(tmp_path / "huge2.npz", entries, compress=bool(method))
    refused(tmp_path / "huge2.npz", "param_weights.*declares")


def test_a_4_gib_npy_header_length_is_refused_unread(files, tmp_path):
    entries = members(files["hmm"])
    entries["extra.h.npy"] = b"\x93NUMPY\x02\x00" + struct.pack("<I", 0xFFFFFFF0) + b"{" * 64
    write_zip(tmp_path / "h.npz", entries, compress=True)
    refused(tmp_path / "h.npz", "model file refused .*extra.h.*header longer than")


def test_overlapping_stored_entries_cannot_multiply_the_data(files, tmp_path):
    """A stored member whose data region contains another whole member (header and data): the
    directory's sizes add up to more than the file holds -> refused before the second is read."""
    inner_npy = npy(np.zeros(1 << 17))                 # 1 MiB
    name_b = b"extra.b.npy"
    inner = struct.pack("<4s5H3I2H", b"PK\x03\x04", 20, 0, 0, 0, 0x21, zlib.crc32(inner_npy), len(inner_npy),
                        len(inner_npy), len(name_b), 0) + name_b + inner_npy
    outer = npy_header((len(inner),), "|u1") + inner    # extra.a: a uint8 array whose bytes are extra.b
    good = [(n, 0, b, zlib.crc32(b), len(b)) for n, b in members(files["hmm"]).items()]
    raw_zip(tmp_path / "o.npz", good + [("extra.a.npy", 0, outer, zlib.crc32(outer), len(outer))])
    data = (tmp_path / "o.npz").read_bytes()
    cd_size, cd_offset = struct.unpack("<2I", data[-10:-2])
    b_offset = data.rfind(inner, 0, cd_offset)
    entry_b = struct.pack("<4s6H3I5H2I", b"PK\x01\x02", 20, 20, 0, 0, 0, 0x21, zlib.crc32(inner_npy),
                          len(inner_npy), len(inner_npy), len(name_b), 0, 0, 0, 0, 0, b_offset) + name_b
    central = data[cd_offset:cd_offset + cd_size] + entry_b
    n = len(good) + 2
    end = struct.pack("<4s4H2IH", b"PK\x05\x06", 0, 0, n, n, len(central), cd_offset, 0)
    (tmp_path / "o.npz").write_bytes(data[:cd_offset] + central + end)
    assert zipfile.ZipFile(tmp_path / "o.npz").read("extra.b.npy") == inner_npy
    refused(tmp_path / "o.npz", "corrupt or truncated .*(more bytes|[Oo]verlap)")


def test_other_compression_methods_and_encryption_are_refused(files, tmp_path):
    entries = members(files["hmm"])
    with zipfile.ZipFile(tmp_path / "bz.npz", "w") as zf:
        for name, data in entries.items():
            zf.writestr(name, data, zipfile.ZIP_BZIP2 if name.startswith("means") else zipfile.ZIP_STORED)
    refused(tmp_path / "bz.npz", "'means' uses zip compression method 12")
    good = [(n, 0, b, zlib.crc32(b), len(b)) for n, b in entries.items()]
    raw_zip(tmp_path / "enc.npz", good)
    data = bytearray((tmp_path / "enc.npz").read_bytes())
    for sig in (b"PK\x03\x04", b"PK\x01\x02"):         # set the encryption bit of the first member
        i = data.find(sig)
        flag = i + (6 if sig == b"PK\x03\x04" else 8)
        data[flag] |= 1
    (tmp_path / "enc.npz").write_bytes(bytes(data))
    refused(tmp_path / "enc.npz", "encrypted")


# --------------------------------------------------------------------------- metadata


def _with_metadata(src, dst, text: str) -> None:
    entries = members(src)
    entries["__metadata__.npy"] = npy(np.array(text))
    write_zip(dst, entries)


def test_metadata_nested_200000_deep_is_refused_without_recursion(files, tmp_path):
    text = metadata_text(files["hmm"])[:-1] + ', "junk": ' + "[" * 200_000 + "]" * 200_000 + "}"
    _with_metadata(files["hmm"], tmp_path / "deep.npz", text)
    refused(tmp_path / "deep.npz", f"corrupt metadata record .*nested 200001 deep.*at most {MAX_JSON_DEPTH}")
    text = metadata_text(files["hmm"])[:-1] + ', "junk": ' + "{\"a\": " * 70 + "1" + "}" * 70 + "}"
    _with_metadata(files["hmm"], tmp_path / "deep2.npz", text)
    refused(tmp_path / "deep2.npz", "nested 71 deep")


def test_json_depth_skips_strings_and_is_linear():
    assert json_depth('{"a": "[[[[", "b": [1, {"c": "\\"]]]"}]}') == 3
    assert json_depth("[]") == 1 and json_depth('"x"') == 0 and json_depth("") == 0
    assert json_depth('"unterminated [[[[') == 0           # invalid JSON: the parser fails first
    import time

    t = time.perf_counter()
    assert json_depth('"\\"' * 1_000_000) == 0               # no backtracking on an open string
    assert time.perf_counter() - t < 5


def test_metadata_over_the_size_cap_is_refused_before_decompression(files, tmp_path):
    meta = json.loads(metadata_text(files["hmm"]))
    meta["junk"] = "x" * (5 << 20)                          # 5 M characters: 20 MiB as UTF-32
    entries = members(files["hmm"])
    entries["__metadata__.npy"] = npy(np.array(json.dumps(meta)))
    write_zip(tmp_path / "big.npz", entries, compress=True)
    refused(tmp_path / "big.npz", "model file refused .*__metadata__.*over the 16 MiB")


@pytest.mark.parametrize("record, match", [
    (np.array(["{}"]), "'__metadata__' has shape \\(1,\\), expected \\(\\)"),
    (np.array(3.0), "'__metadata__' has dtype float64; expected a unicode string"),
    (np.array("[1, 2]"), "not a posehmm model file"),
    (np.array("{not json"), "corrupt metadata record"),
    (np.array('{"format": "posehmm.model", "format_version": 1, "kind": "hmm", "x": ' + "1" * 5000 + "}"),
     "corrupt metadata record .*digits"),
])
def test_malformed_metadata_records(files, tmp_path, record, match):
    entries = members(files["hmm"])
    entries["__metadata__.npy"] = npy(record)
    write_zip(tmp_path / "m.npz", entries)
    refused(tmp_path / "m.npz", match)


@pytest.mark.parametrize("field, value, match", [
    ("num_states", 10 ** 9, "num_states must be an integer in \\[1, 1000\\], got 1000000000"),
    ("num_states", 3, "'initial_probs' has shape \\(2,\\), expected \\(3,\\)"),
    ("num_states", "2", "num_states must be an integer"),
    ("num_states", True, "num_states must be an integer"),
    ("emission_dim", 10 ** 12, "emission_dim must be an integer in \\[1, 100000\\]"),
    ("emission_dim", 4, "'means' has shape \\(2, 3\\), expected \\(2, 4\\)"),
    ("emission_dim", None, "emission_dim must be an integer"),
])
@pytest.mark.parametrize("kind", ["hmm", "hhmm-m"])
def test_shapes_must_match_num_states_and_emission_dim(files, tmp_path, kind, field, value, match):
    meta = json.loads(metadata_text(files[kind]))
    meta[field] = value
    _with_metadata(files[kind], tmp_path / "s.npz", json.dumps(meta))
    refused(tmp_path / "s.npz", match.replace("'means'", "'log_sigma'") if kind == "hhmm-m" else match)


def test_a_missing_size_field_is_named(files, tmp_path):
    meta = json.loads(metadata_text(files["hmm"]))
    del meta["num_states"]
    _with_metadata(files["hmm"], tmp_path / "s.npz", json.dumps(meta))
    refused(tmp_path / "s.npz", "metadata lacks num_states/emission_dim")


# --------------------------------------------------------------------------- members and containers


@pytest.mark.parametrize("member, data, match", [
    ("extra.obj.npy", npy(np.array([{"a": 1}], dtype=object), allow_pickle=True), "holds Python objects"),
    ("param_obj.npy", npy(np.array([None], dtype=object), allow_pickle=True), "holds Python objects"),
    ("extra.s.npy", npy(np.array(["abc"])), "'extra.s' has dtype <U3; expected a numeric"),
    ("extra.c.npy", npy(np.array([1j])), "has dtype complex128"),
    ("extra.r.npy", npy(np.zeros(2, dtype=[("a", "<f8")])), "expected a numeric"),
    ("extra.be.npy", npy(np.zeros(2, ">f8")), "big-endian"),
    ("extra.v3.npy", b"\x93NUMPY\x03\x00" + npy(np.zeros(1))[8:], "format version 3.0"),
    ("extra.neg.npy", npy_header((-5,)), "negative shape"),
    ("extra.bad.npy", b"not an npy file at all", "corrupt or truncated .*magic"),
    ("extra.short.npy", npy(np.zeros(8))[:-16], "declares 192 bytes in its .npy header but 176"),
])
@pytest.mark.parametrize("kind", ["hhmm-m", "crbm"])
def test_bad_members(files, tmp_path, kind, member, data, match):
    entries = members(files[kind])
    entries[member] = data
    write_zip(tmp_path / "m.npz", entries)
    msg = refused(tmp_path / "m.npz", match)
    assert "allow_pickle" not in msg


def test_a_non_zip_file_says_so(tmp_path):
    for name, data in (("text.npz", b"hello, I am a text file\n"), ("empty.npz", b""),
                       ("pickle.npz", b"\x80\x04\x95...")):
        path = tmp_path / name
        path.write_bytes(data)
        msg = refused(path, "not a posehmm model file \\(not a zip archive / .npz\\)")
        assert "Python objects" not in msg and "pickle" not in msg.replace(str(path), "")


def test_truncated_files_and_missing_files(files, tmp_path):
    data = files["hhmm-m"].read_bytes()
    for cut in (len(data) // 2, len(data) - 30, 40):
        (tmp_path / "t.npz").write_bytes(data[:cut])
        refused(tmp_path / "t.npz", "corrupt or truncated model file")
    with pytest.raises(FileNotFoundError):
        load(tmp_path / "missing.npz")


def test_a_plain_npz_and_duplicate_members(files, tmp_path):
    write_zip(tmp_path / "plain.npz", {"a.npy": npy(np.zeros(3))})
    refused(tmp_path / "plain.npz", "no __metadata__ record")
    entries = members(files["hmm"])
    with zipfile.ZipFile(tmp_path / "dup.npz", "w") as zf:
        for name, data in entries.items():
            zf.writestr(name, data)
        with pytest.warns(UserWarning, match="Duplicate name"):
            zf.writestr("means.npy", entries["means.npy"])
    refused(tmp_path / "dup.npz", "holds member 'means' twice")


def test_too_many_members(files, tmp_path):
    from posehmm.models.io import MAX_MEMBERS

    entries = members(files["hmm"])
    small = npy(np.zeros(0))
    entries.update({f"extra.{i}.npy": small for i in range(MAX_MEMBERS)})
    write_zip(tmp_path / "many.npz", entries)
    refused(tmp_path / "many.npz", f"lists {MAX_MEMBERS + 5} entries; a model file holds at most {MAX_MEMBERS}")


def test_unused_members_of_an_hmm_file_are_not_read(files, tmp_path):
    """Only the kind's arrays and extra.* are read: a junk member with a bad dtype is ignored."""
    entries = members(files["hmm"])
    entries["notes.npy"] = npy(np.array(["hello"]))
    entries["readme.txt"] = b"not an array"
    write_zip(tmp_path / "j.npz", entries)
    _, arrays, _ = read_model_file(tmp_path / "j.npz")
    assert "notes" not in arrays and load(tmp_path / "j.npz").kind == "hmm"


# --------------------------------------------------------------------------- the command line


def test_cli_score_reports_a_bomb_as_one_line(files, tmp_path, capsys):
    from posehmm.cli.main import main

    mib = 3 << 10
    header = npy_header(((mib << 20) // 8,))
    entries = [(n, 0, b, zlib.crc32(b), len(b)) for n, b in members(files["hhmm-m"]).items()]
    raw_zip(tmp_path / "bomb.npz", entries + [("extra.x.npy", 8, deflated_zeros(header, mib), 0,
                                               len(header) + (mib << 20))])
    with bounded_memory():
        rc = main(["score", "--model", str(tmp_path / "bomb.npz"), "demo"])
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith("error: ") and "bomb.npz" in err[0]
    assert "Traceback" not in captured.err + captured.out and "internal error" not in err[0]


# --------------------------------------------------------------------------- fuzzing

JSON_LEAVES = st.one_of(st.none(), st.booleans(), st.integers(-(2 ** 70), 2 ** 70),
                        st.sampled_from([0, 1, 2, 3, -1, 1000, 1001, 10 ** 9, 10 ** 18]),
                        st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=4))
JSON_VALUES = st.recursive(JSON_LEAVES, lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(max_size=3), c,
                                                                                            max_size=3),
                           max_leaves=8)
DTYPES = ["<f8", "<f4", "<f2", "<i8", "|u1", "|b1", "<c16", "<U3", ">f8", "|O"]
SHAPES = st.lists(st.integers(0, 4), max_size=3).map(tuple)
MEMBER_EDITS = st.tuples(st.integers(0, 99), st.sampled_from(["drop", "shape", "dtype", "lie", "truncate",
                                                              "cut_header", "nan"]), SHAPES, st.sampled_from(DTYPES))


def _maybe(strategy, empty):
    """``strategy`` or, as often, no edit at all (so single edits and valid files are common)."""
    return st.one_of(st.just(empty), strategy)


def _array(shape, descr: str):
    if descr == "|O":
        return np.full(shape, None, dtype=object)
    return np.ones(shape, dtype=np.dtype(descr))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                  HealthCheck.too_slow])
@given(name=st.sampled_from(["hmm", "hhmm-m", "hhmm-a", "tied", "crbm"]),
       kind=st.one_of(st.none(), st.sampled_from(["hmm", "hhmm-m", "crbm", "erd", "nonsense"])),
       meta_edits=_maybe(st.dictionaries(st.sampled_from(["num_states", "emission_dim", "config", "training", "seed",
                                                          "preprocessing", "data", "format_version", "arrays"]),
                                         JSON_VALUES, max_size=2), {}),
       config_edits=_maybe(st.lists(st.tuples(st.integers(0, 99), JSON_VALUES), max_size=3), []),
       depth=st.integers(0, 80),
       member_edits=_maybe(st.lists(MEMBER_EDITS, max_size=3), []),
       extras=st.lists(st.tuples(st.text("abcxyz", min_size=1, max_size=3), SHAPES,
                                 st.sampled_from(DTYPES[:6])), max_size=2),
       training=_maybe(st.dictionaries(st.sampled_from(["method", "objective_trace", "iterations", "converged",
                                                        "seconds"]), JSON_VALUES, max_size=3), {}),
       compress=st.booleans())
def test_fuzz_load_returns_a_model_or_raises_model_file_error(files, tmp_path, name, kind, meta_edits,
                                                              config_edits, depth, member_edits, extras,
                                                              training, compress):
    entries = members(files[name])
    meta = json.loads(str(np.load(io.BytesIO(entries.pop("__metadata__.npy")), allow_pickle=False)[()]))
    if kind is not None:
        meta["kind"] = kind
    meta.update(meta_edits)
    if training:
        meta["training"] = {**(meta["training"] if isinstance(meta.get("training"), dict) else {}), **training}
    config = meta.get("config")
    target = config.get("params") if isinstance(config, dict) and isinstance(config.get("params"), dict) else config
    if isinstance(target, dict) and target:
        keys = sorted(target)
        for i, value in config_edits:
            target[keys[i % len(keys)]] = value
    text = json.dumps(meta)[:-1] + ', "nest": ' + "[" * depth + "0" + "]" * depth + "}"
    names = sorted(entries)
    for i, action, shape, descr in member_edits:
        member = names[i % len(names)]
        if member not in entries:
            continue
        try:
            old = np.load(io.BytesIO(entries[member]), allow_pickle=False)
        except ValueError:                                # already edited into something unreadable
            continue
        if action == "drop":
            del entries[member]
        elif action in ("shape", "dtype"):
            entries[member] = npy(_array(shape if action == "shape" else old.shape, descr), allow_pickle=True)
        elif action == "lie":                             # the header declares another shape than the data
            entries[member] = npy_header(shape) + entries[member][128:]
        elif action == "truncate":                        # data cut short
            entries[member] = entries[member][:-8]
        elif action == "cut_header":
            entries[member] = entries[member][:60]
        else:
            entries[member] = npy(np.full(old.shape, np.nan, old.dtype) if old.dtype.kind == "f" else old)
    for label, shape, descr in extras:
        entries[f"extra.{label}.npy"] = npy(_array(shape, descr), allow_pickle=True)
    entries["__metadata__.npy"] = npy(np.array(text))
    path = tmp_path / "fuzz.npz"
    write_zip(path, entries, compress=compress)
    with bounded_memory():
        try:
            model = load(path)
        except ModelFileError as exc:
            assert str(path) in str(exc) and "\n" not in str(exc)
        else:
            assert model.is_fitted


@pytest.mark.slow
def test_a_baseline_config_asking_for_a_huge_network_allocates_nothing(tmp_path):
    """An ERD file of a few kB whose stored config asks for 20 000 LSTM units (within the config's
    bounds) used to build that network (GBs) before comparing shapes; now the shapes are compared first."""
    from posehmm.baselines import ERD
    from posehmm.models.io import load, save

    rng = np.random.default_rng(0)
    m = ERD(num_hidden=4, num_layers=1, num_steps=2, encoder_sizes=(4,), decoder_sizes=(4,), window=5,
            seed_length=3, batch_size=2)
    m.fit([rng.normal(size=(30, 3)) for _ in range(3)], progress=False)
    good, bad = tmp_path / "erd.npz", tmp_path / "erd_bad.npz"
    save(m, good)
    with np.load(good) as z:
        meta = json.loads(str(z["__metadata__"]))
    meta["config"]["params"]["num_hidden"] = 20_000
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(bad, "w") as out:
        for info in src.infolist():
            data = src.read(info.filename)
            if info.filename == "__metadata__.npy":
                buf = io.BytesIO()
                np.save(buf, np.array(json.dumps(meta)))
                data = buf.getvalue()
            out.writestr(info.filename, data)
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    with pytest.raises(ModelFileError, match="the config implies"):
        load(bad)
    assert (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) * 1024 < 200e6


# --------------------------------------------------------------------------- the zip directory


def many_entries(path, n: int, *, zip64: bool, count: int | None = None, cd_size: int | None = None) -> None:
    """A zip whose central directory lists ``n`` minimal entries (all naming one empty member), in
    milliseconds; the end record claims ``count`` entries (default ``n``) and ``cd_size`` bytes, in
    a ZIP64 record when ``zip64``."""
    name = b"a.npy"
    local = struct.pack("<4s5H3I2H", b"PK\x03\x04", 20, 0, 0, 0, 0x21, 0, 0, 0, len(name), 0) + name
    entry = struct.pack("<4s6H3I5H2I", b"PK\x01\x02", 20, 20, 0, 0, 0, 0x21, 0, 0, 0, len(name), 0, 0, 0, 0, 0,
                        0) + name
    central = entry * n
    count = n if count is None else count
    size = len(central) if cd_size is None else cd_size
    tail = b""
    if zip64:
        tail = struct.pack("<4sQ2H2L4Q", b"PK\x06\x06", 44, 45, 45, 0, 0, count, count, size, len(local))
        tail += struct.pack("<4sLQL", b"PK\x06\x07", 0, len(local) + len(central), 1)
        end = struct.pack("<4s4H2IH", b"PK\x05\x06", 0, 0, 0xFFFF, 0xFFFF, 0xFFFFFFFF, 0xFFFFFFFF, 0)
    else:
        end = struct.pack("<4s4H2IH", b"PK\x05\x06", 0, 0, min(count, 0xFFFF), min(count, 0xFFFF), size, len(local), 0)
    with open(path, "wb") as f:
        f.write(local + central + tail + end)


def test_a_directory_of_a_million_entries_is_refused_before_zipfile_parses_it(tmp_path):
    """The review's probe: a 51 MB zip listing 1 000 000 entries took 10 s and 648 MB in
    ``zipfile.ZipFile`` before the entry cap saw it; the end record is now read first."""
    import time

    from posehmm.models.io import MAX_MEMBERS

    path = tmp_path / "many.npz"
    many_entries(path, 1_000_000, zip64=True)
    t = time.perf_counter()
    msg = refused(path, f"model file refused .*lists 1000000 entries; a model file holds at most {MAX_MEMBERS}")
    assert time.perf_counter() - t < 1.0, msg
    # the end record lies (5 entries): walking the entries' fixed headers stops at the cap
    for zip64 in (True, False):
        many_entries(path, 1_000_000, zip64=zip64, count=5)
        t = time.perf_counter()
        refused(path, f"model file refused .*lists more than {MAX_MEMBERS} entries")
        assert time.perf_counter() - t < 1.0


@pytest.mark.parametrize("cd_size, match", [(1 << 40, "corrupt or truncated .*zip directory declares 1099511627776 "
                                                      "bytes; the file holds"),
                                            (2 ** 64 - 1, "corrupt or truncated .*zip directory declares")])
def test_a_directory_size_larger_than_the_file_is_refused_unread(tmp_path, cd_size, match):
    many_entries(tmp_path / "d.npz", 3, zip64=True, cd_size=cd_size)
    refused(tmp_path / "d.npz", match)


def test_a_directory_over_its_cap_is_refused(files):
    from posehmm._npz import ArchiveError, NpzArchive, read_directory_end

    with open(files["hmm"], "rb") as f:
        end = read_directory_end(f, files["hmm"].stat().st_size)
        assert end.entries == 5 and not end.zip64 and end.start + end.size == files["hmm"].stat().st_size - 22
        with pytest.raises(ArchiveError, match="model file refused .*zip directory declares \\d+ bytes, over the 64 "):
            NpzArchive(f, max_inflated_bytes=0, max_members=10, max_directory_bytes=64)
        with pytest.raises(ArchiveError, match="lists 5 entries; a checkpoint holds at most 4") as info:
            NpzArchive(f, max_inflated_bytes=0, max_members=4, noun="checkpoint")
    assert info.value.category == "refused" and info.value.describe("checkpoint").startswith("checkpoint refused (the")


def test_zip64_records_and_archive_comments_are_read_as_zipfile_reads_them(files, tmp_path):
    """A valid model file whose end record defers to a ZIP64 record, or is followed by a comment, loads."""
    data = files["hmm"].read_bytes()
    end = data[-22:]
    _, _, _, _, n, size, offset, _ = struct.unpack("<4s4H2IH", end)
    z64 = struct.pack("<4sQ2H2L4Q", b"PK\x06\x06", 44, 45, 45, 0, 0, n, n, size, offset)
    loc = struct.pack("<4sLQL", b"PK\x06\x07", 0, len(data) - 22, 1)
    new_end = struct.pack("<4s4H2IH", b"PK\x05\x06", 0, 0, 0xFFFF, 0xFFFF, 0xFFFFFFFF, 0xFFFFFFFF, 0)
    (tmp_path / "z64.npz").write_bytes(data[:-22] + z64 + loc + new_end)
    assert len(zipfile.ZipFile(tmp_path / "z64.npz").infolist()) == n
    assert load(tmp_path / "z64.npz").kind == "hmm"
    commented = data[:-2] + struct.pack("<H", 300) + b"c" * 300
    (tmp_path / "c.npz").write_bytes(commented)
    assert zipfile.ZipFile(tmp_path / "c.npz").comment == b"c" * 300
    assert load(tmp_path / "c.npz").kind == "hmm"


# --------------------------------------------------------------------------- the HHMM-A resume checkpoint


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    """``(path, template, meta)``: a valid checkpoint of a tiny configuration (no training)."""
    import jax.numpy as jnp

    from posehmm.learn import adversarial as adv
    from posehmm.learn.adversarial import checkpoint as C
    from posehmm.learn.adversarial.state import HISTORY_FIELDS
    from posehmm.learn.generator import to_unconstrained

    hyper = HHMMHyper(jnp.array([0.5, 0.5]), jnp.full((Q, D), -0.25), jnp.array([[3.0, 1.0], [1.0, 3.0]]),
                      jnp.arange(Q * D, dtype=jnp.float64).reshape(Q, D) / 3, jnp.full((Q, D), -1.0))
    gen = to_unconstrained(hyper)
    cfg = adv.AdversarialConfig(discriminator="hmm", discriminator_states=2, em_iters=1, epochs=3, batch_size=2)
    template = C.template_state(cfg, gen, D, 2)
    meta = {"format": C.CHECKPOINT_FORMAT, "version": C.CHECKPOINT_VERSION, "config": cfg.resume_key(), "seed": 0,
            "data": "0" * 64, "dtype": "float64", "num_states": Q, "emission_dim": D}
    history = {k: [0.5, 0.25] for k in HISTORY_FIELDS}
    history["spectrum_generated"] = [np.zeros(4), np.ones(4)]
    path = tmp_path_factory.mktemp("ckpt") / C.CHECKPOINT_NAME
    C.save_checkpoint(path, template, history, {**meta, "epoch": 2}, gen)
    return path, template, meta


def _ckpt_refused(path, template, meta, match: str):
    """``load_checkpoint`` (and ``checkpoint_meta``) refuse ``path`` with one line naming it, in bounded memory."""
    from posehmm.learn.adversarial.checkpoint import checkpoint_meta, load_checkpoint

    with bounded_memory(), pytest.raises(ModelFileError, match=match) as info:
        load_checkpoint(path, template, meta)
    msg = str(info.value)
    assert msg.startswith(f"{path}: ") and "\n" not in msg and len(msg) < 400 + len(str(path))
    with bounded_memory():
        checkpoint_meta(path)
    return msg


def test_a_valid_checkpoint_round_trips(checkpoint):
    import jax

    from posehmm.learn.adversarial.checkpoint import checkpoint_meta, load_checkpoint

    path, template, meta = checkpoint
    assert checkpoint_meta(path) == {**meta, "epoch": 2}
    with bounded_memory():
        state, history, epochs, start = load_checkpoint(path, template, meta)
    assert epochs == 2 and history["d_loss"] == [0.5, 0.25] and len(history["spectrum_generated"]) == 2
    for a, b in zip(jax.tree_util.tree_leaves(state), jax.tree_util.tree_leaves(template)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b), strict=True)
    for a, b in zip(start, template.generator):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b), strict=True)


@pytest.mark.parametrize("member, descr, shape, match", [
    ("meta", "<U", None, "adversarial checkpoint refused .*'meta' declares 400(\\.0)? MiB, over the 1 MiB"),
    ("leaf_0000", "<f8", None, "'leaf_0000' has shape \\(402653184,\\), expected \\(2,\\)"),
    ("leaf_0000", "|V", "own", "corrupt or truncated adversarial checkpoint .*'leaf_0000' has dtype \\|V"),
    ("history_d_loss", "<f8", None, "history_d_loss has shape \\(402653184,\\).*2 epochs imply"),
    ("start_prior_means", "<f8", None, "'start_prior_means' has shape \\(402653184,\\), expected \\(2, 3\\)"),
])
def test_a_checkpoint_bomb_is_refused_before_decompression(checkpoint, tmp_path, member, descr, shape, match):
    """The review's probe: a few-MB checkpoint holding 3 GiB of zeros in one member made the
    resume's ``np.load`` take 4.6 GB; every member is now checked from its header first."""
    path, template, meta = checkpoint
    mib = 3 << 10
    if member == "meta":                                # NumPy's dtypes stop at 2 GiB an item
        mib = 400
        header = npy_header((), f"<U{(mib << 20) // 4}")
    elif shape == "own":             # the template's shape, padded out by a huge dtype itemsize
        header = npy_header((2,), f"|V{(mib << 20) // 2}")
    else:
        header = npy_header(((mib << 20) // 8,), descr)
    entries = [(n, 0, b, zlib.crc32(b), len(b)) for n, b in members(path).items() if n != f"{member}.npy"]
    bomb = tmp_path / "adversarial_checkpoint.npz"
    raw_zip(bomb, entries + [(f"{member}.npy", 8, deflated_zeros(header, mib), 0, len(header) + (mib << 20))])
    assert bomb.stat().st_size < 4 << 20
    _ckpt_refused(bomb, template, meta, match)


def test_a_checkpoint_with_a_wrong_leaf_is_refused_before_any_data_is_decompressed(checkpoint, tmp_path, monkeypatch):
    from posehmm import _npz

    path, template, meta = checkpoint
    entries = members(path)
    entries["leaf_0007.npy"] = npy(np.zeros((5, 5)))             # leaf 7 of the template is (2, 3)
    entries["leaf_0001.npy"] = npy(np.zeros((2, 3), np.float32))  # and leaf 1 has the wrong dtype
    write_zip(tmp_path / "c.npz", entries)
    reads, read_data = [], _npz._read_data

    def spy(raw, key, header):
        reads.append(key)
        return read_data(raw, key, header)

    monkeypatch.setattr(_npz, "_read_data", spy)
    msg = _ckpt_refused(tmp_path / "c.npz", template, meta, "'leaf_0001' has dtype float32, expected float64")
    assert set(reads) == {"meta"} and "allow_pickle" not in msg         # only the (capped) meta record was read
    reads.clear()
    entries["leaf_0001.npy"] = members(path)["leaf_0001.npy"]
    write_zip(tmp_path / "c.npz", entries)
    _ckpt_refused(tmp_path / "c.npz", template, meta, "'leaf_0007' has shape \\(5, 5\\), expected \\(2, 3\\)")
    assert set(reads) == {"meta"}


@pytest.mark.parametrize("edit, match", [
    ("drop:leaf_0003", "checkpoint array 3 is missing"),
    ("add:leaf_9999", None),
    ("drop:history_g_loss", "checkpoint lacks history_g_loss"),
    ("drop:meta", "checkpoint has no readable metadata"),
    ("pickle:extra", "holds Python objects"),
    ("meta:[[[", "checkpoint has no readable metadata"),
    ("meta:deep", "checkpoint has no readable metadata"),
    ("meta:epoch", "epoch must be an integer >= 0, got 'two'"),
    ("meta:version", "not a posehmm.adversarial-checkpoint v2 file"),
    ("text", "corrupt or truncated adversarial checkpoint \\(.*not a zip|not a posehmm adversarial checkpoint"),
    ("truncate", "corrupt or truncated adversarial checkpoint|cannot read the adversarial checkpoint"),
    ("many", "adversarial checkpoint refused .*lists 1000000 entries"),
])
def test_damaged_checkpoints_give_one_model_file_error(checkpoint, tmp_path, edit, match):
    path, template, meta = checkpoint
    entries = members(path)
    out = tmp_path / "adversarial_checkpoint.npz"
    what, _, arg = edit.partition(":")
    if what == "drop":
        del entries[f"{arg}.npy"]
    elif what == "add":
        n = len([k for k in entries if k.startswith("leaf_")])
        entries[f"leaf_{n:04d}.npy"] = npy(np.zeros(2))
        match = "more arrays than this configuration expects"
    elif what == "pickle":
        entries["extra.npy"] = npy(np.array([None], dtype=object), allow_pickle=True)
    elif what == "meta":
        saved = {**meta, "epoch": 2}
        text = {"[[[": "[[[", "deep": "[" * 100_000 + "]" * 100_000,
                "epoch": json.dumps({**saved, "epoch": "two"}),
                "version": json.dumps({**saved, "version": 99})}[arg]
        entries["meta.npy"] = npy(np.array(text))
    if what == "text":
        out.write_bytes(b"hello")
    elif what == "truncate":
        out.write_bytes(path.read_bytes()[:-100])
    elif what == "many":
        many_entries(out, 1_000_000, zip64=True)
    else:
        write_zip(out, entries)
    _ckpt_refused(out, template, meta, match)


def test_checkpoint_meta_refuses_values_a_resume_would_size_arrays_from(checkpoint, tmp_path):
    from posehmm.learn.adversarial.checkpoint import checkpoint_meta

    path, _, meta = checkpoint
    for edit in ({"num_states": 10 ** 12}, {"num_states": True}, {"dtype": "object"}, {"dtype": ["float64"]},
                 {"dtype": "<U3"}, {"format": "other"}):
        entries = members(path)
        entries["meta.npy"] = npy(np.array(json.dumps({**meta, "epoch": 2, **edit})))
        write_zip(tmp_path / "m.npz", entries)
        assert checkpoint_meta(tmp_path / "m.npz") is None, edit
    assert checkpoint_meta(tmp_path / "missing.npz") is None


def test_a_resumed_cli_fit_reports_a_checkpoint_bomb_as_one_line(tmp_path, capsys, monkeypatch):
    """The review's command: ``posehmm fit demo --method hhmm-a --resume`` over a bomb checkpoint."""
    from posehmm.cli.main import main

    mib = 3 << 10
    header = npy_header(((mib << 20) // 8,))
    folder = tmp_path / "a.npz.checkpoint"
    folder.mkdir()
    raw_zip(folder / "adversarial_checkpoint.npz", [("leaf_0000.npy", 8, deflated_zeros(header, mib), 0,
                                                    len(header) + (mib << 20))])
    monkeypatch.chdir(tmp_path)
    from posehmm.learn.adversarial import loop

    monkeypatch.setattr(loop, "_init_from_hhmm_m",
                        lambda x, m, q, seed, dtype, *_: loop._placeholder_hyper(q, x.shape[2], dtype))
    with bounded_memory():
        rc = main(["fit", "demo", "--method", "hhmm-a", "--states", "3", "--epochs", "2", "--resume", "--quiet",
                   "--out", "a.npz"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith("error: ") and "adversarial_checkpoint.npz" in err[0]
    assert "checkpoint has no readable metadata" in err[0]


# --------------------------------------------------------------------------- TSBN's bound


def _tsbn(h: int = 2, d: int = D, num_bound_samples: int = 64):
    from posehmm.baselines import TSBN
    from posehmm.configs.baselines import TSBNConfig

    rng = np.random.default_rng(1)
    shapes = {"W1": (h, h), "W3": (d, h), "b": (h,), "W2": (h, d), "W4": (d, d), "c": (d,), "log_var": (d,),
              "U1": (h, h), "U2": (d, h), "U3": (d, h), "d": (h,)}
    arrays = {f"param_{k}": 0.3 * rng.normal(size=s) for k, s in shapes.items()}
    arrays["frame_mean"] = np.zeros(d)
    config = {"method": "tsbn", "class": "TSBN", "state": {},
              "params": TSBNConfig(num_hidden=h, num_bound_samples=num_bound_samples).to_dict()}
    return TSBN.from_arrays(arrays, config)


def test_a_tsbn_file_asking_for_100000_bound_samples_is_refused_at_load(tmp_path):
    """The review's file: the in-bounds ``num_bound_samples=100000`` made ``posehmm score`` ask JAX
    for 9.2 GB; the cap is now MAX_BOUND_SAMPLES (and the bound is drawn in blocks below it)."""
    from posehmm.configs.baselines import MAX_BOUND_SAMPLES

    good, bad = tmp_path / "t.npz", tmp_path / "t_bad.npz"
    _tsbn().save(good)
    meta = json.loads(metadata_text(good))
    meta["config"]["params"]["num_bound_samples"] = 100_000
    _with_metadata(good, bad, json.dumps(meta))
    refused(bad, f"num_bound_samples must be an int in \\[1, {MAX_BOUND_SAMPLES}\\]")
    meta["config"]["params"]["num_bound_samples"] = MAX_BOUND_SAMPLES
    _with_metadata(good, bad, json.dumps(meta))
    assert load(bad).num_bound_samples == MAX_BOUND_SAMPLES


def _tsbn_batch():
    import jax
    import jax.numpy as jnp

    m = _tsbn()
    rng = np.random.default_rng(2)
    seqs = [rng.normal(size=(7, D)), rng.normal(size=(4, D))]
    x = jnp.asarray(np.stack([seqs[0], np.pad(seqs[1], ((0, 3), (0, 0)))]))
    mask = jnp.arange(7)[None] < jnp.array([[7], [4]])
    return m, seqs, x, mask, jax.random.PRNGKey(m.seed + 1)


def test_tsbn_bound_up_to_one_block_is_the_one_block_draw_of_before():
    import jax
    import jax.numpy as jnp

    from posehmm.baselines import tsbn as T
    from posehmm.errors import InvalidValueError

    m, seqs, x, mask, key = _tsbn_batch()
    u = jax.random.uniform(key, (2, T.BOUND_CHUNK, 7, 2), jnp.float64)      # the default: 64 paths
    np.testing.assert_array_equal(m.score(seqs).log_likelihood, np.asarray(T._iw_bound(m.params, x, mask, u)))
    with pytest.raises(InvalidValueError, match="num_samples must be an int >= 1"):
        m.score(seqs, num_samples=-3)


def test_tsbn_bound_past_one_block_sums_blocks_drawn_from_fold_in():
    """``K = 2 * 64 + 5`` paths: blocks ``uniform(fold_in(key, c), (N, 64, T, H))``, the last cut to 5."""
    import jax
    import jax.numpy as jnp
    from jax.scipy.special import logsumexp

    from posehmm.baselines import tsbn as T

    m, seqs, x, mask, key = _tsbn_batch()
    c = T.BOUND_CHUNK
    blocks = [jax.random.uniform(jax.random.fold_in(key, i), (2, c, 7, 2), jnp.float64) for i in range(3)]
    blocks[2] = blocks[2][:, :5]
    # _iw_bound of a block is its log-mean weight: log-sum = that + log(size)
    sums = np.stack([np.asarray(T._iw_bound(m.params, x, mask, u)) + np.log(u.shape[1]) for u in blocks], axis=1)
    expected = np.asarray(logsumexp(sums, axis=1)) - np.log(2 * c + 5)
    np.testing.assert_allclose(m.score(seqs, num_samples=2 * c + 5).log_likelihood, expected, rtol=1e-12)


def test_tsbn_bound_with_many_samples_stays_in_bounded_memory():
    """1024 paths of H = 64 units over 2 x 100 frames: drawn in one block (as before) they hold
    2 x 1024 x 100 x 64 float64 uniforms (105 MB) and the process peaked 310 MB higher; drawn 64
    at a time the peak stays small."""
    m = _tsbn(h=64, num_bound_samples=1024)
    rng = np.random.default_rng(3)
    seqs = [rng.normal(size=(100, D)) for _ in range(2)]
    m.score(seqs, num_samples=2 * 64 + 1)     # compiles what 1024 runs (the count is traced); not the bound's memory
    with bounded_memory():
        s = m.score(seqs)
    assert np.all(np.isfinite(s.log_likelihood))
