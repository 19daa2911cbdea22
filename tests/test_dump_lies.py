"""Dumps that lie: crafted files whose headers promise what the bytes cannot hold, cut
gzip streams, files that are no dumps at all, and a seeded fuzz over all three formats.

Every public reader must answer each with a one-line DumpError (file, frame, line or byte,
rule) or read it, and no reading of a small file may allocate much: the atom count of a
header is checked against what the rest of the file can hold before any buffer is sized
by it. Memory is measured with tracemalloc (numpy reports its arrays to it).
"""

from __future__ import annotations

import gzip
import json
import os
import re
import shutil
import struct
import subprocess
import sys
import tracemalloc
import zlib
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pytest

from granflow.postproc import dump as dump_mod
from granflow.postproc import dump_kernel
from granflow.postproc.dump import (DumpError, dump_info, frame_offsets,
                                    iter_frames, map_frames, read_frames, truncate_frames)

COLS = "id type x y z vx vy vz omegax omegay omegaz radius".split()
PARSERS = dump_mod.available_parsers()  # the compiled kernel, polars, pyarrow, numpy
MB = 1 << 20


# --------------------------------------------------------------------------------------
# crafted dumps
# --------------------------------------------------------------------------------------


def table(n: int, step: int) -> np.ndarray:
    """n atoms x 12 values: shuffled ids, two types, random positions and velocities."""
    rng = np.random.default_rng(step)
    t = np.zeros((n, len(COLS)))
    t[:, 0] = rng.permutation(n) + 1
    t[:, 1] = 1 + t[:, 0] % 2
    t[:, 2:11] = rng.normal(size=(n, 9))
    t[:, 11] = 0.004
    return t


def text_frame(step: int, t: np.ndarray, count: str | None = None, style: str = "lammps") -> str:
    """One text frame as LAMMPS (or LIGGGHTS 3.8, trailing spaces) writes it; ``count``
    replaces the atom count."""
    end = " " if style == "liggghts" else ""
    lines = ["ITEM: TIMESTEP", str(step), "ITEM: NUMBER OF ATOMS",
             str(len(t)) if count is None else count, "ITEM: BOX BOUNDS pp pp fm",
             "0 0.1", "0 0.1", "0 0.2", "ITEM: ATOMS " + " ".join(COLS) + end]
    lines += [" ".join(f"{v:g}" for v in row) + end for row in t]
    return "\n".join(lines) + "\n"


def text_dump(nframes: int = 3, n: int = 5, *, lie: dict[int, str] | None = None,
              style: str = "lammps") -> str:
    """``nframes`` frames of ``n`` atoms; ``lie`` maps a frame index to its atom count."""
    lie = lie or {}
    return "".join(text_frame(50 * k, table(n, k), lie.get(k), style) for k in range(nframes))


def count_line(frame: int, n: int = 5) -> int:
    """1-based line of the atom count of ``frame`` in :func:`text_dump`."""
    return frame * (9 + n) + 4


def binary_frame(step: int, t: np.ndarray, *, legacy: bool = False, first: bool = True,
                 chunks: int = 2) -> bytes:
    """One LAMMPS binary frame (revision 2: magic, units, time, column names), or the
    LIGGGHTS 3.8 layout (no magic, no names); the atoms in ``chunks`` chunks."""
    n, ncol = t.shape
    out = b"" if legacy else struct.pack("<q", -10) + b"DUMPCUSTOM" + struct.pack("<ii", 1, 2)
    out += struct.pack("<qqi", step, n, 0) + struct.pack("<6i", 0, 0, 0, 0, 1, 3)
    out += struct.pack("<6d", 0, 0.1, 0, 0.1, 0, 0.2) + struct.pack("<i", ncol)
    if not legacy:
        units = b"si" if first else b""
        names = " ".join(COLS).encode()
        out += struct.pack("<i", len(units)) + units + struct.pack("<bd", 1, step * 1e-4)
        out += struct.pack("<i", len(names)) + names
    parts = np.array_split(np.ascontiguousarray(t), chunks)
    out += struct.pack("<i", len(parts))
    for p in parts:
        out += struct.pack("<i", p.size) + p.astype("<f8").tobytes()
    return out


def binary_dump(nframes: int = 3, n: int = 5, legacy: bool = False) -> bytes:
    return b"".join(binary_frame(50 * k, table(n, k), legacy=legacy, first=k == 0)
                    for k in range(nframes))


# Byte offsets of the header fields of a frame written by binary_frame.
REV2 = {"natoms": 34, "boundary": 46, "size_one": 118, "ulen": 122}
LEGACY = {"natoms": 8, "boundary": 20, "size_one": 92, "nchunk": 96, "chunk": 100}


def rev2_offsets(frame: bytes) -> dict[str, int]:
    """Offsets of the variable-position fields of a revision-2 frame."""
    ulen = struct.unpack_from("<i", frame, 122)[0]
    clen_at = 122 + 4 + ulen + 1 + 8
    clen = struct.unpack_from("<i", frame, clen_at)[0]
    nchunk_at = clen_at + 4 + clen
    return {**REV2, "clen": clen_at, "nchunk": nchunk_at, "chunk": nchunk_at + 4}


# --------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------


def peak_bytes(fn: Callable[[], Any]) -> tuple[Any, int]:
    """(what ``fn`` returns or raises, the peak of the memory it allocated)."""
    tracemalloc.start()
    try:
        tracemalloc.reset_peak()
        try:
            result: Any = fn()
        except Exception as exc:  # noqa: BLE001 - the caller checks the type
            result = exc
        return result, tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def assert_dump_error(result: Any, path: Path, frame: int | None = None,
                      match: str | None = None) -> DumpError:
    """``result`` is a one-line DumpError naming ``path`` (and ``frame``, ``match``)."""
    assert isinstance(result, DumpError), f"{type(result).__name__}: {result}"
    msg = str(result)
    assert "\n" not in msg and msg.startswith(f"{path}: frame ")
    assert re.match(rf"{re.escape(str(path))}: frame \d+, (line|byte) \d+: \S", msg), msg
    if frame is not None:
        assert result.frame == frame and f"frame {frame}," in msg, msg
    if match is not None:
        assert re.search(match, msg), msg
    return result


def readers(path: Path) -> dict[str, Callable[[], Any]]:
    """Every public way to read ``path`` (truncate_frames works on a copy)."""
    def truncate() -> Any:
        copy = path.with_name(path.name + ".copy")
        shutil.copyfile(path, copy)
        return truncate_frames(copy, 10 ** 9)

    return {"read_frames": lambda: read_frames(path),
            "iter_frames": lambda: [f.timestep for f in iter_frames(path)],
            "dump_info": lambda: dump_info(path),
            "frame_offsets": lambda: frame_offsets(path),
            "truncate_frames": truncate}


@pytest.fixture(params=PARSERS)
def parser(request, monkeypatch) -> str:
    """Each atom-block parser in turn, imported up front (an import is no read's memory)."""
    monkeypatch.setenv("GRANFLOW_DUMP_PARSER", request.param)
    dump_mod._PARSERS[request.param](b"1 2\n", 1, ["a", "b"], False)
    return request.param


@pytest.fixture(params=["pipe", "module"])
def gunzip(request, monkeypatch, tmp_path) -> str:
    """gzip -dc in a second process, or zlib in this one (no gzip on PATH)."""
    if request.param == "module":
        (tmp_path / "nobin").mkdir()
        monkeypatch.setenv("PATH", str(tmp_path / "nobin"))
    elif shutil.which("gzip") is None:
        pytest.skip("no gzip executable")
    return request.param


# --------------------------------------------------------------------------------------
# 1. an atom count the file cannot hold
# --------------------------------------------------------------------------------------

HUGE_COUNTS = [10 ** 7, 10 ** 8, 10 ** 13, 10 ** 20, 2 ** 63, 2 ** 64]


@pytest.mark.parametrize("count", HUGE_COUNTS)
def test_text_lying_count_refused_before_allocation(tmp_path, parser, count):
    """An 18-atom-line text dump claiming ``count`` atoms in frame 1: every reader names
    frame 1, the count's line and the rule, and allocates next to nothing (before: 820 MB
    at 10^7, 8 GB at 10^8, MemoryError or OverflowError above)."""
    path = tmp_path / "lie.dump"
    path.write_text(text_dump(lie={1: str(count)}))
    rule = "exceeds 2\\^63 - 1" if count > 2 ** 63 - 1 else "cannot fit in the rest of the file"
    for name, read in readers(path).items():
        result, peak = peak_bytes(read)
        assert peak < 16 * MB, (name, peak)
        if name == "truncate_frames":  # the unreadable frame is cut with the rest
            assert result == len(text_frame(0, table(5, 0)))
            continue
        err = assert_dump_error(result, path, 1, rule)
        assert err.line == count_line(1), (name, str(err))
    assert next(iter_frames(path)).timestep == 0  # the frame before the lie is read


def test_text_lying_count_names_the_rule(tmp_path):
    path = tmp_path / "lie.dump"
    text = text_dump(lie={0: "10000000"})
    path.write_text(text)
    with pytest.raises(DumpError) as e:
        read_frames(path)
    left = len(text) - len("".join(text.splitlines(keepends=True)[:9]))
    assert str(e.value) == (
        f"{path}: frame 0, line 4: atom count 10000000 cannot fit in the rest of the file "
        "(cut short, or a wrong count): 10000000 atom lines of 12 values take at least "
        f"240000000 bytes, {left} bytes remain")


def test_lying_count_refused_by_map_frames(tmp_path):
    path = tmp_path / "lie.dump"
    path.write_text(text_dump(lie={2: str(10 ** 9)}))
    result, peak = peak_bytes(lambda: map_frames(len, path, processes=2))
    assert_dump_error(result, path, 2, "cannot fit")
    assert peak < 16 * MB


@pytest.mark.parametrize("count", ["1_000", "+5", "\u0665", "\uff15", "5 5", "0x10", "1e3",
                                   "5.0", "", "five"])
def test_text_count_must_be_decimal_digits(tmp_path, count):
    """Python's int() takes '1_000', '+5' and non-ASCII digits; neither engine writes them."""
    path = tmp_path / "odd.dump"
    path.write_text(text_dump(lie={1: count}), encoding="utf-8")
    for name, read in readers(path).items():
        if name != "truncate_frames":
            err = assert_dump_error(peak_bytes(read)[0], path, 1, "expected an integer atom count")
            assert err.line == count_line(1)


def test_text_negative_count(tmp_path):
    path = tmp_path / "neg.dump"
    path.write_text(text_dump(lie={1: "-5"}))
    assert_dump_error(peak_bytes(lambda: read_frames(path))[0], path, 1, "negative atom count -5")


def test_gzip_lying_count_within_the_deflate_bound(tmp_path, parser, gunzip):
    """A gzip stream's length is unknown up front; a count that a 1032-fold expansion
    could hold is read into, but the buffer grows only with the bytes that come (before:
    a buffer of count x 80 bytes and a count x 12 array, ~1 GB here)."""
    text = text_dump(8, 300, lie={2: "0"})
    raw = gzip.compress(text.encode(), 6)
    count = len(raw) * 1000 // (2 * len(COLS)) // 2  # half of what the bound lets through
    assert count > 10 ** 6
    path = tmp_path / "lie.dump.gz"
    path.write_bytes(gzip.compress(text_dump(8, 300, lie={2: str(count)}).encode(), 6))
    for name in ("read_frames", "dump_info"):
        result, peak = peak_bytes(readers(path)[name])
        assert_dump_error(result, path, 2, f"ends inside the frame after \\d+ of {count} atom")
        assert peak < 48 * MB, (name, peak)


def test_gzip_lying_count_beyond_the_deflate_bound(tmp_path, gunzip):
    path = tmp_path / "lie.dump.gz"
    path.write_bytes(gzip.compress(text_dump(lie={1: str(10 ** 12)}).encode()))
    for name in ("read_frames", "iter_frames", "dump_info", "frame_offsets"):
        result, peak = peak_bytes(readers(path)[name])
        err = assert_dump_error(result, path, 1, "cannot fit .* at most remain .*1032-fold")
        assert err.line == count_line(1) and peak < 16 * MB, (name, peak)


@pytest.mark.skipif("c" not in PARSERS, reason="no C compiler: the kernel is not built")
def test_kernel_refuses_a_count_its_bytes_cannot_hold():
    """dump_kernel.parse sizes its output by the count: it checks the bytes first (before:
    MemoryError/ValueError for the (2, 10^12) array)."""
    for natoms in (2, 10 ** 6, 10 ** 12, 2 ** 62):
        result, peak = peak_bytes(lambda: dump_kernel.parse(b"1 2\n", natoms, 2))
        assert result is None and peak < MB, (natoms, result, peak)
    assert dump_kernel.parse(b"1 2\n", 1, 2).tolist() == [[1.0], [2.0]]


def put(raw: bytes, at: int, fmt: str, value: int) -> bytes:
    return raw[:at] + struct.pack("<" + fmt, value) + raw[at + struct.calcsize("<" + fmt):]


def binary_cases() -> dict[str, tuple[bool, str, str, int, str]]:
    """name: (legacy, field, struct format, value, the rule the error names) for frame 1."""
    huge = "file ends inside the frame, or the atom count is wrong"
    return {
        "natoms 10^12": (False, "natoms", "q", 10 ** 12, huge),
        "natoms 2^62": (False, "natoms", "q", 2 ** 62, huge),
        "natoms 2^63-1": (False, "natoms", "q", 2 ** 63 - 1, huge),
        "natoms -1": (False, "natoms", "q", -1, "negative atom count"),
        "legacy natoms 2^61": (True, "natoms", "q", 2 ** 61, huge),
        "legacy size_one 2^31-1": (True, "size_one", "i", 2 ** 31 - 1, "column count"),
        "boundary -1": (False, "boundary", "i", -1, "unknown boundary flags"),
        "units length 2^31-1": (False, "ulen", "i", 2 ** 31 - 1, "reading the units: "),
        "units length -5": (False, "ulen", "i", -5, "negative length -5 of the units"),
        "names length 2^31-1": (False, "clen", "i", 2 ** 31 - 1, "reading the column names"),
        "names length -1": (False, "clen", "i", -1, "negative length"),
        "chunk count 2^31-1": (False, "nchunk", "i", 2 ** 31 - 1, huge),
        "legacy chunk count 2^31-1": (True, "nchunk", "i", 2 ** 31 - 1, huge),
        "chunk size 2^31-1": (False, "chunk", "i", 2 ** 31 - 1, "chunk 1 of 2 holds"),
    }


@pytest.mark.parametrize("case", sorted(binary_cases()))
def test_binary_lying_header_field(tmp_path, case):
    """A binary frame 1 whose header field promises more than the file holds: DumpError
    at frame 1 naming the byte and the rule, frame 0 read first, little memory (before:
    MemoryError, ValueError 'array is too big', a 2 GB read, a silently wrong boundary)."""
    legacy, field, fmt, value, rule = binary_cases()[case]
    frames = [binary_frame(50 * k, table(5, k), legacy=legacy, first=k == 0) for k in range(3)]
    where = LEGACY if legacy else rev2_offsets(frames[1])
    frames[1] = put(frames[1], where[field], fmt, value)
    path = tmp_path / "lie.bin"
    path.write_bytes(b"".join(frames))
    cols = COLS if legacy else None
    for name, read in readers(path).items():
        if legacy and name == "read_frames":
            read = lambda: read_frames(path, columns=cols)  # noqa: E731
        result, peak = peak_bytes(read)
        assert peak < 16 * MB, (name, peak)
        if name == "truncate_frames":
            assert result == len(frames[0])
            continue
        err = assert_dump_error(result, path, 1, re.escape(rule))
        assert err.line is None and len(frames[0]) <= err.offset <= len(frames[0]) + 200
    assert next(iter_frames(path, columns=cols)).timestep == 0


def test_binary_lie_in_the_first_frame_of_a_real_size(tmp_path):
    """The same lie in frame 0 of a 400-atom dump: the header rule, not a 10^12-atom read."""
    raw = binary_dump(2, 400)
    path = tmp_path / "lie0.bin"
    path.write_bytes(put(raw, REV2["natoms"], "q", 10 ** 12))
    err = assert_dump_error(peak_bytes(lambda: read_frames(path))[0], path, 0,
                            "1000000000000 atoms x 12 values x 8 bytes")
    assert err.offset == rev2_offsets(raw)["chunk"]


# --------------------------------------------------------------------------------------
# 2. a gzip dump cut short
# --------------------------------------------------------------------------------------


def gz_prefix_for(raw: bytes, at: int) -> int:
    """The shortest prefix of the gzip stream ``raw`` that decodes to ``at`` bytes or more."""
    def decoded(k: int) -> int:
        return len(zlib.decompressobj(31).decompress(raw[:k]))

    lo, hi = 0, len(raw)
    while lo < hi:
        mid = (lo + hi) // 2
        lo, hi = (mid + 1, hi) if decoded(mid) < at else (lo, mid)
    return lo


@pytest.mark.parametrize("k", [1, 3])
def test_truncated_gzip_yields_the_frames_before_the_cut(tmp_path, gunzip, parser, k):
    """A 6-frame dump gzipped and cut in the middle of frame k: frames 0..k-1 come intact
    (the values of the uncut file), then a DumpError naming frame k (before: no frame, and
    'frame 0, line 1')."""
    frames = [text_frame(50 * j, table(300 + j, j)) for j in range(6)]
    text = "".join(frames).encode()
    full = tmp_path / "full.dump"
    full.write_bytes(text)
    want = read_frames(full)
    raw = gzip.compress(text, 6)
    start = len("".join(frames[:k]))
    middle = start + len(frames[k]) // 2
    cut = gz_prefix_for(raw, middle)
    decoded = len(zlib.decompressobj(31).decompress(raw[:cut]))
    assert start < decoded < start + len(frames[k])  # the cut is inside frame k
    path = tmp_path / "cut.dump.gz"
    path.write_bytes(raw[:cut])
    got = []
    with pytest.raises(DumpError) as e:
        for frame in iter_frames(path):
            got.append(frame)
    assert len(got) == k
    for a, b in zip(got, want):
        assert (a.timestep, a.natoms, a.names) == (b.timestep, b.natoms, b.names)
        for name in COLS:
            np.testing.assert_array_equal(a[name], b[name])
    assert_dump_error(e.value, path, k)
    assert_dump_error(peak_bytes(lambda: dump_info(path))[0], path, k)


def test_gzip_cut_in_its_trailer(tmp_path, gunzip):
    """Every frame is whole, only the CRC and size are missing: all six frames, then a
    DumpError at frame 6 (the stream is damaged)."""
    text = text_dump(6, 40)
    raw = gzip.compress(text.encode())
    path = tmp_path / "trailer.dump.gz"
    path.write_bytes(raw[:-5])
    got = []
    with pytest.raises(DumpError) as e:
        for frame in iter_frames(path):
            got.append(frame.timestep)
    assert got == [0, 50, 100, 150, 200, 250]
    assert_dump_error(e.value, path, 6)


def test_gzip_decoder_hands_over_every_byte_before_the_error(tmp_path):
    """The in-process decoder (no gzip program) gives what zlib decodes, then EOFError;
    a multi-member stream is read whole."""
    data = np.random.default_rng(3).bytes(1000).hex().encode() * 50
    raw = gzip.compress(data)
    path = tmp_path / "d.gz"
    path.write_bytes(raw[: len(raw) // 2])
    out, buf = bytearray(), bytearray(7000)
    with dump_mod._Inflate(str(path)) as fh:
        with pytest.raises(EOFError):
            while n := fh.readinto(buf):
                out += buf[:n]
    assert bytes(out) == zlib.decompressobj(31).decompress(raw[: len(raw) // 2])
    path.write_bytes(raw + gzip.compress(b"second member") + bytes(100))  # zero padding
    out = bytearray()
    with dump_mod._Inflate(str(path)) as fh:
        while n := fh.readinto(buf):
            out += buf[:n]
    assert bytes(out) == data + b"second member"


def test_gzip_of_no_text_is_named_so(tmp_path, gunzip):
    """A gzipped binary dump (or anything not text): before, 'cannot read past this line:
    'utf-8' codec can't decode byte 0xf6'."""
    path = tmp_path / "bin.gz"
    path.write_bytes(gzip.compress(binary_dump()))
    for name in ("read_frames", "dump_info"):
        err = assert_dump_error(peak_bytes(readers(path)[name])[0], path, 0,
                                r"not a LAMMPS/LIGGGHTS dump \(bad magic b'\\xf6")
        assert err.line == 1 and "codec" not in str(err)


def test_a_stream_without_newlines_is_not_read_whole(tmp_path, gunzip):
    """50 MB of digits after 'ITEM: TIMESTEP', gzipped to 50 KB: refused after 1 MiB
    (before: the whole 50 MB line was read, copied and decoded)."""
    path = tmp_path / "noline.gz"
    path.write_bytes(gzip.compress(b"ITEM: TIMESTEP\n" + b"9" * (50 * MB), 9))
    assert path.stat().st_size < 100_000
    result, peak = peak_bytes(lambda: read_frames(path))
    assert_dump_error(result, path, 0, "a line of more than 1048576 bytes where a header")
    assert result.line == 2 and peak < 24 * MB, peak


@pytest.fixture(scope="module")
def real_dumps(tmp_path_factory) -> Path:
    """dump.txt and dump.bin of one LAMMPS run (5 frames of 30 grains, units and time)."""
    from test_dump_reader import BINARY_DECK, LAMMPS, run_engine

    if LAMMPS is None:
        pytest.skip("LAMMPS wheel (lammps + mpich) not installed")
    where = tmp_path_factory.mktemp("real")
    run_engine(LAMMPS[0] + ["-screen", "none"], BINARY_DECK, where, LAMMPS[1])
    return where


@pytest.mark.engine
def test_real_lammps_dumps_that_lie(real_dumps, tmp_path, gunzip):
    """The engine's own files: a lying count in frame 2 of the text and of the binary
    dump, and the gzipped text cut in the middle of frame 3."""
    txt, binp = real_dumps / "dump.txt", real_dumps / "dump.bin"
    want = read_frames(txt)
    text = txt.read_text()
    at = [m.end() for m in re.finditer("ITEM: NUMBER OF ATOMS\n", text)][2]
    lie = tmp_path / "lie.txt"
    lie.write_text(text[:at] + "100000000" + text[text.index("\n", at):])
    result, peak = peak_bytes(lambda: read_frames(lie))
    err = assert_dump_error(result, lie, 2, "atom count 100000000 cannot fit")
    assert err.line == text[:at].count("\n") + 1 and peak < 16 * MB

    raw = binp.read_bytes()
    start = frame_offsets(binp)[2].offset
    lie_bin = tmp_path / "lie.bin"
    lie_bin.write_bytes(put(raw, start + REV2["natoms"], "q", 10 ** 12))
    result, peak = peak_bytes(lambda: read_frames(lie_bin))
    assert_dump_error(result, lie_bin, 2, "1000000000000 atoms x 12 values")
    assert peak < 16 * MB

    gz = gzip.compress(text.encode())
    starts = [m.start() for m in re.finditer("ITEM: TIME\n", text)]  # frames 1.. start there
    assert len(starts) == len(want) == 5
    cut = gz_prefix_for(gz, (starts[3] + starts[4]) // 2)
    assert starts[3] < len(zlib.decompressobj(31).decompress(gz[:cut])) < starts[4]
    path = tmp_path / "cut.txt.gz"
    path.write_bytes(gz[:cut])
    got = []
    with pytest.raises(DumpError) as e:
        for frame in iter_frames(path):
            got.append(frame)
    assert [f.timestep for f in got] == [f.timestep for f in want[:3]]
    for a, b in zip(got, want):
        assert all(np.array_equal(a[n], b[n]) for n in b.names) and a.units == b.units == "si"
    assert_dump_error(e.value, path, 3)


# --------------------------------------------------------------------------------------
# 3. files that are no dumps
# --------------------------------------------------------------------------------------


ALL_READERS = ("dump_format", "dump_info", "read_frames", "frame_offsets", "truncate_frames",
               "map_frames")

# Runs in a child with a 2 GB address-space limit: an unbounded read of /dev/zero would
# die there, not here.
CHILD = """
import json, resource, sys
resource.setrlimit(resource.RLIMIT_AS, (2 << 30, 2 << 30))
from granflow.postproc import dump
out = {}
for name in %r:
    try:
        f = getattr(dump, name)
        r = f(sys.argv[1], 0) if name == "truncate_frames" else (
            f(len, sys.argv[1], processes=1) if name == "map_frames" else f(sys.argv[1]))
        out[name] = ["ok", repr(r)[:200]]
    except BaseException as exc:
        out[name] = [type(exc).__name__, str(exc)]
print(json.dumps(out))
""" % (ALL_READERS,)


def read_in_child(path: str) -> dict[str, list[str]]:
    proc = subprocess.run([sys.executable, "-c", CHILD, path], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout)


@pytest.mark.parametrize("device", ["/dev/null", "/dev/zero"])
def test_devices_are_not_dumps(device):
    """Before: /dev/zero read without end (a MemoryError here), /dev/null 'no frames'."""
    if not os.path.exists(device):
        pytest.skip(f"no {device}")
    for name, (kind, msg) in read_in_child(device).items():
        assert kind == "DumpError", (name, kind, msg)
        assert msg == f"{device}: frame 0, byte 0: is not a regular file (a character device)"


def test_a_directory_is_not_a_dump(tmp_path):
    """Before: IsADirectoryError (an OSError) from open()."""
    for name in ALL_READERS:
        f = getattr(dump_mod, name)
        args = (len, tmp_path) if name == "map_frames" else (tmp_path, 0) \
            if name == "truncate_frames" else (tmp_path,)
        result, _ = peak_bytes(lambda: f(*args))
        assert_dump_error(result, tmp_path, 0, "is a directory, not a dump file$")


def not_dumps(tmp_path: Path) -> dict[str, Path]:
    """Files that are neither text, gzip nor binary dumps."""
    rng = np.random.default_rng(7)
    good = binary_dump()
    files = {
        "random bytes": rng.integers(0, 256, 4096, dtype=np.uint8).tobytes(),
        "wrong magic": good.replace(b"DUMPCUSTOM", b"DUMPCUSTOX", 1),
        "wrong magic length": put(good, 0, "q", -11),
        "NUL bytes": b"\0" * 300,
        "PNG": b"\x89PNG\r\n\x1a\n" + bytes(200),
        "UTF-16 text": text_dump().encode("utf-16"),
    }
    for name, data in files.items():
        (tmp_path / name.replace(" ", "_")).write_bytes(data)
    return {name: tmp_path / name.replace(" ", "_") for name in files}


def test_not_a_dump_is_named_so(tmp_path):
    """Before: 'cannot read past this line: 'utf-8' codec can't decode byte ...'."""
    for what, path in not_dumps(tmp_path).items():
        for name in ALL_READERS:
            f = getattr(dump_mod, name)
            args = (len, path) if name == "map_frames" else (path, 0) \
                if name == "truncate_frames" else (path,)
            result, _ = peak_bytes(lambda: f(*args))
            err = assert_dump_error(result, path, 0, r"not a LAMMPS/LIGGGHTS dump \(bad magic")
            assert err.offset == 0 and "codec" not in str(err), (what, name)


def test_empty_and_missing_files(tmp_path):
    empty = tmp_path / "empty.dump"
    empty.write_bytes(b"")
    gz = tmp_path / "empty.dump.gz"
    gz.write_bytes(gzip.compress(b""))
    for path in (empty, gz):
        for name, read in readers(path).items():
            if name == "truncate_frames":
                continue
            assert_dump_error(peak_bytes(read)[0], path, 0, "no frames")
    missing = tmp_path / "missing.dump"
    calls = {**readers(missing), "truncate_frames": lambda: truncate_frames(missing, 0)}
    for name, read in calls.items():
        result = peak_bytes(read)[0]
        assert isinstance(result, FileNotFoundError) and "\n" not in str(result), name
        assert str(missing) in str(result)


def test_truncate_frames_refuses_gzip_with_a_dump_error(tmp_path):
    path = tmp_path / "d.gz"
    path.write_bytes(gzip.compress(text_dump().encode()))
    with pytest.raises(DumpError, match="a gzip dump cannot be cut in place"):
        truncate_frames(path, 0)


def granflow_exe() -> str:
    beside = Path(sys.executable).with_name("granflow")
    return str(beside) if beside.is_file() else (shutil.which("granflow") or "granflow")


def test_cli_dump_info_one_line_errors(tmp_path):
    """``granflow dump-info``: exit 2 and one line naming the file and the rule."""
    lie = tmp_path / "lie.dump"
    lie.write_text(text_dump(lie={0: str(10 ** 8)}))
    cases = {str(tmp_path): "is a directory", "/dev/zero": "is not a regular file",
             str(not_dumps(tmp_path)["random bytes"]): "not a LAMMPS/LIGGGHTS dump",
             str(lie): "atom count 100000000 cannot fit"}
    for path, what in cases.items():
        proc = subprocess.run([granflow_exe(), "dump-info", path], capture_output=True,
                              text=True, timeout=60)
        lines = proc.stderr.splitlines()
        assert proc.returncode == 2 and len(lines) == 1, (path, proc.stderr[-500:])
        assert lines[0].startswith(f"granflow: error: {path}: frame 0, ") and what in lines[0]


# --------------------------------------------------------------------------------------
# 4. fuzz: mutated dumps read or raise DumpError, with bounded memory
# --------------------------------------------------------------------------------------

LIES = ["10000000", "99999999999999999999999", "-1", "-9223372036854775808",
        "9223372036854775807", "9223372036854775808", "1e9", "nan", "abc", "", "0", "6", "4",
        "\u0663", "1_0", "+5", "5\0"]


def mutate_text(text: str, rng: np.random.Generator) -> str:
    """The text with one frame's atom count replaced by a lie."""
    counts = [m.start(1) for m in re.finditer(r"NUMBER OF ATOMS\n(.*)\n", text)]
    at = counts[rng.integers(len(counts))]
    end = text.index("\n", at)
    return text[:at] + LIES[rng.integers(len(LIES))] + text[end:]


def mutate_bytes(raw: bytes, rng: np.random.Generator, starts: list[int] | None = None) -> bytes:
    """Cut, flip bytes, insert NULs, or (binary: ``starts`` of the frames) put an extreme
    value in a header field."""
    kind = rng.integers(5 if starts else 4)
    at = int(rng.integers(len(raw)))
    if kind == 0:
        return raw[:at]
    if kind == 1:
        out = bytearray(raw)
        for _ in range(rng.integers(1, 5)):
            out[rng.integers(len(out))] ^= int(rng.integers(1, 256))
        return bytes(out)
    if kind == 2:
        return raw[:at] + b"\0" * int(rng.integers(1, 17)) + raw[at:]
    if kind == 3:  # garbage digits where a number may be
        return raw[:at] + str(rng.choice(LIES)).encode() + raw[at:]
    frame = starts[rng.integers(len(starts))]
    field = ["natoms", "size_one", "ulen", "boundary", "clen", "nchunk", "chunk"]
    where = rev2_offsets(raw[frame:]) if raw[8:18] == b"DUMPCUSTOM" else LEGACY
    name = field[rng.integers(len(field))]
    if name not in where:
        name = "natoms"
    fmt = "q" if name == "natoms" else "i"
    value = int(rng.choice([-1, 0, 1, 7, 2 ** 31 - 1, -2 ** 31] + (
        [2 ** 62, 2 ** 63 - 1, -2 ** 63, 10 ** 12] if fmt == "q" else [])))
    return put(raw, frame + where[name], fmt, value)


def fuzz_files(kind: str, count: int, seed: int) -> list[bytes]:
    rng = np.random.default_rng(seed)
    if kind in ("text", "liggghts"):
        text = text_dump(3, 20, style="lammps" if kind == "text" else "liggghts")
        return [mutate_text(text, rng).encode() if rng.random() < 0.3 else
                mutate_bytes(text.encode(), rng) for _ in range(count)]
    if kind.startswith("gzip"):
        text = text_dump(3, 20)
        raw = gzip.compress(text.encode())
        return [gzip.compress(mutate_text(text, rng).encode()) if rng.random() < 0.4 else
                mutate_bytes(raw, rng) for _ in range(count)]
    frames = [binary_frame(50 * k, table(20, k), legacy=kind == "legacy", first=k == 0)
              for k in range(3)]
    starts = [0, len(frames[0]), len(frames[0]) + len(frames[1])]
    return [mutate_bytes(b"".join(frames), rng, starts) for _ in range(count)]


@pytest.mark.parametrize("kind,count", [("text", 200), ("liggghts", 100), ("gzip", 150),
                                        ("gzip-zlib", 60), ("binary", 200), ("legacy", 150)])
def test_fuzz_mutated_dumps(tmp_path, monkeypatch, kind, count):
    """Seeded mutations of small valid dumps (cut, flipped bytes, NULs, lying counts and
    header fields): each reads, or raises a one-line DumpError naming the file, and no
    reading of these < 100 KB files allocates more than 200 MB. ``gzip-zlib``: decoded in
    this process (no gzip on PATH)."""
    if kind == "gzip-zlib":
        monkeypatch.setenv("PATH", str(tmp_path))
    path = tmp_path / f"fuzz.{kind}"
    outcomes: dict[str, int] = {}
    tracemalloc.start()
    try:
        for k, data in enumerate(fuzz_files(kind, count, seed=2024)):
            assert len(data) < 100_000
            path.write_bytes(data)
            calls = [("read_frames", lambda: read_frames(
                         path, columns=COLS if kind == "legacy" else None)),
                     ("dump_info", lambda: dump_info(path))]
            if not kind.startswith("gzip") and k % 4 == 0:
                calls.append(("truncate_frames", lambda: truncate_frames(path, 100)))
            for name, call in calls:
                tracemalloc.reset_peak()
                try:
                    call()
                    outcomes["read"] = outcomes.get("read", 0) + 1
                except DumpError as exc:
                    msg = str(exc)
                    assert "\n" not in msg and msg.startswith(f"{path}: frame "), msg
                    outcomes["DumpError"] = outcomes.get("DumpError", 0) + 1
                except Exception as exc:  # noqa: BLE001
                    pytest.fail(f"mutation {k} ({name}): {type(exc).__name__}: {exc}")
                peak = tracemalloc.get_traced_memory()[1]
                assert peak < 200 * MB, (k, name, peak)
    finally:
        tracemalloc.stop()
    assert outcomes.get("DumpError", 0) > count // 2  # the mutations do break the files


@pytest.mark.parametrize("parser_name", [p for p in PARSERS if p != "c"])
def test_fuzz_fallback_parsers(tmp_path, monkeypatch, parser_name):
    """The CSV-library and numpy paths on a share of the text mutations."""
    monkeypatch.setenv("GRANFLOW_DUMP_PARSER", parser_name)
    path = tmp_path / "fuzz.dump"
    for k, data in enumerate(fuzz_files("text", 60, seed=7)):
        path.write_bytes(data)
        result, peak = peak_bytes(lambda: read_frames(path))
        assert peak < 200 * MB, (k, peak)
        if isinstance(result, BaseException):
            assert_dump_error(result, path)
