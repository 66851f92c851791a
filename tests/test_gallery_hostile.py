"""Hostile gallery files (issue 28, row 11): one bounded reader.

Every member a gallery reads is checked against its declared size (the zip central directory's
``file_size``) and its ``.npy`` header (shape, dtype) before any of its data is read; members of
other names are never read; pickles stay refused. Each hostile file is built here by streaming
zlib blocks (a 1.9 GB member costs a 2 MB file and well under a second) and loaded in a forked
child under an address-space limit and a time limit, so a reader that reads it whole fails the
test with a MemoryError or a timeout instead of taking the machine.
"""

from __future__ import annotations

import os
import pickle
import resource
import select
import signal
import struct
import sys
import time
import traceback
import zipfile
import zlib
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from gazesel.vision.identity import (
    EMBEDDING_SIZE,
    GALLERY_FORMAT,
    GALLERY_VERSION,
    MAX_GALLERY_EMBEDDINGS,
    GalleryFormatError,
    IdentityGallery,
)

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="fork, RLIMIT_AS and /proc: Linux only")

HEADROOM = 600 << 20  # bytes of address space a child may add to what the parent has mapped
_CHUNK = 1 << 20


# -- running a load in a bounded child ------------------------------------------------------


def _mapped() -> int:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmSize:"):
                return int(line.split()[1]) * 1024
    raise RuntimeError("no VmSize in /proc/self/status")


def in_child(fn: Callable[[], Any], seconds: float = 20.0, headroom: int = HEADROOM) -> tuple[str, Any, float]:
    """Run ``fn`` in a forked child whose address space may grow by ``headroom`` bytes at most,
    killed after ``seconds``: ``(kind, value, seconds taken)``, with ``("ok", result)``,
    ``("raised", (type name, message, traceback))`` or ``("crashed", description)``."""
    limit = _mapped() + headroom
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: never returns into pytest
        code = 0
        try:
            os.close(r)
            resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
            signal.alarm(int(seconds) + 1)
            try:
                out: tuple[str, Any] = ("ok", fn())
            except BaseException as exc:  # noqa: BLE001  # the outcome under test, whatever it is
                out = ("raised", (type(exc).__name__, str(exc), traceback.format_exc(limit=-4)))
            data = pickle.dumps(out)
            os.write(w, struct.pack("<Q", len(data)))
            view = memoryview(data)
            while view:
                view = view[os.write(w, view):]
        except BaseException:  # noqa: BLE001  # nothing may escape a forked child
            code = 3
        finally:
            os._exit(code)
    os.close(w)
    t0 = time.monotonic()
    buf = b""
    try:
        while True:
            left = seconds + 5.0 - (time.monotonic() - t0)
            if left <= 0:
                os.kill(pid, signal.SIGKILL)
                break
            ready, _, _ = select.select([r], [], [], left)
            if not ready:
                continue
            piece = os.read(r, 1 << 16)
            if not piece:
                break
            buf += piece
    finally:
        os.close(r)
        _, status = os.waitpid(pid, 0)
    took = time.monotonic() - t0
    if len(buf) >= 8 and len(buf) == 8 + struct.unpack("<Q", buf[:8])[0]:
        kind, value = pickle.loads(buf[8:])
        return kind, value, took
    return "crashed", f"child ended with status {status:#x} after {took:.1f} s", took


def load_in_child(path: Path, seconds: float = 20.0) -> tuple[str, Any, float]:
    def load() -> tuple[tuple[str, ...], int]:
        g = IdentityGallery.load(path)
        return g.names, sum(len(g.samples(n)) for n in g.names)

    return in_child(load, seconds)


def assert_clean_error(outcome: tuple[str, Any, float], path: Path, *needles: str) -> str:
    kind, value, took = outcome
    assert kind == "raised", f"expected a clean error, got {kind}: {value}"
    name, message, tb = value
    assert name == "GalleryFormatError", f"expected GalleryFormatError, got {name}: {message}\n{tb}"
    assert "\n" not in message and len(message) < 400, message
    assert str(path) in message
    for needle in needles:
        assert needle in message, message
    return message


# -- writing hostile zips without holding their contents -----------------------------------


def npy_header(descr: str, shape: tuple[int, ...]) -> bytes:
    text = f"{{'descr': {descr!r}, 'fortran_order': False, 'shape': {shape!r}, }}"
    pad = 64 - (10 + len(text) + 1) % 64
    body = (text + " " * pad + "\n").encode("latin1")
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(body)) + body


def npy(array: np.ndarray) -> bytes:
    a = np.array(array, order="C")  # (ascontiguousarray would make a 0-d array 1-d)
    return npy_header(a.dtype.str, a.shape) + a.tobytes()


class Member:
    """One zip member: the raw (stored or deflated) pieces, their sizes and the CRC of the data."""

    def __init__(self, name: str, pieces: list[bytes], size: int, crc: int, method: int) -> None:
        self.name, self.pieces, self.size, self.crc, self.method = name, pieces, size, crc, method
        self.csize = sum(len(p) for p in pieces)


def stored(name: str, data: bytes) -> Member:
    return Member(name, [data], len(data), zlib.crc32(data), zipfile.ZIP_STORED)


def deflated_zeros(name: str, prefix: bytes, zeros: int, declared: int | None = None) -> Member:
    """``prefix`` then ``zeros`` zero bytes, deflated: every full MiB of zeros after a full flush
    compresses to the same block, computed once and repeated (no GB is ever held or compressed)."""
    co = zlib.compressobj(9, zlib.DEFLATED, -15)
    full, rest = divmod(zeros, _CHUNK)
    pieces = [co.compress(prefix) + co.flush(zlib.Z_FULL_FLUSH)]
    if full:  # a full flush resets the compressor: the block it gives a MiB of zeros is always the same
        pieces += [co.compress(bytes(_CHUNK)) + co.flush(zlib.Z_FULL_FLUSH)] * full
    pieces.append(co.compress(bytes(rest)) + co.flush(zlib.Z_FINISH))
    crc = zlib.crc32(prefix)
    zero = bytes(_CHUNK)
    for _ in range(full):
        crc = zlib.crc32(zero, crc)
    crc = zlib.crc32(bytes(rest), crc)
    size = len(prefix) + zeros
    return Member(name, pieces, size if declared is None else declared, crc, zipfile.ZIP_DEFLATED)


def write_zip(path: Path, members: Iterable[Member]) -> int:
    """Write a plain (not zip64) zip of ``members``; returns the file's size."""
    central = []
    with open(path, "wb") as fh:
        for m in members:
            name = m.name.encode()
            offset = fh.tell()
            fh.write(struct.pack("<4s5H3L2H", b"PK\x03\x04", 20, 0, m.method, 0, 0x21, m.crc, m.csize,
                                 m.size, len(name), 0) + name)
            for piece in m.pieces:
                fh.write(piece)
            central.append(struct.pack("<4s6H3L5H2L", b"PK\x01\x02", 20, 20, 0, m.method, 0, 0x21, m.crc,
                                       m.csize, m.size, len(name), 0, 0, 0, 0, 0, offset) + name)
        start = fh.tell()
        for entry in central:
            fh.write(entry)
        fh.write(struct.pack("<4s4H2LH", b"PK\x05\x06", 0, 0, len(central), len(central), fh.tell() - start,
                             start, 0))
        return fh.tell()


def fields(**override: Any) -> dict[str, np.ndarray]:
    base = dict(
        format=np.array(GALLERY_FORMAT), version=np.array(GALLERY_VERSION, np.int64),
        embedder=np.array("dlib_face_recognition_resnet_model_v1"), names=np.array(["ann", "bob"]),
        labels=np.array([0, 1, 1], np.int64), embeddings=np.eye(3, EMBEDDING_SIZE), threshold=np.array(0.5),
        confidence_scale=np.array(0.04),
    )
    base.update(override)
    return {k: v for k, v in base.items() if v is not None}


def small_members(**override: Any) -> list[Member]:
    return [stored(f"{k}.npy", npy(v)) for k, v in fields(**override).items()]


# -- row 11 ---------------------------------------------------------------------------------


def test_the_hostile_zips_are_real_zips_and_the_helpers_agree_with_numpy(tmp_path) -> None:
    path = tmp_path / "small.npz"
    write_zip(path, small_members() + [deflated_zeros("junk.npy", npy_header("|u1", (3 * _CHUNK + 5,)),
                                                      3 * _CHUNK + 5)])
    with zipfile.ZipFile(path) as z:
        assert z.testzip() is None  # every CRC right
    with np.load(path, allow_pickle=False) as z:
        assert z["junk"].shape == (3 * _CHUNK + 5,) and not z["junk"].any()
        np.testing.assert_array_equal(z["embeddings"], np.eye(3, EMBEDDING_SIZE))
    g = IdentityGallery.load(path)
    assert g.names == ("ann", "bob") and g.samples("bob").shape == (2, EMBEDDING_SIZE)


def test_an_unused_member_of_1_9_gb_zeros_is_never_read(tmp_path) -> None:
    # issue 28 row 11: a 2 MB file; every member used to be read whole (2 GB RSS, 11-13 s)
    path = tmp_path / "junk.npz"
    zeros = 1900 * _CHUNK
    size = write_zip(path, small_members() + [deflated_zeros("junk.npy", npy_header("|u1", (zeros,)), zeros)])
    assert size < 3 << 20
    kind, value, took = load_in_child(path)
    assert kind == "ok", f"expected the gallery to load (the unknown member unread), got {kind}: {value}"
    assert value == (("ann", "bob"), 3)
    assert took < 10.0


def test_an_unused_member_is_not_even_opened(tmp_path) -> None:
    path = tmp_path / "garbage.npz"
    # a member of another name that is not a .npy, not a valid deflate stream, with a wrong CRC
    junk = Member("notes.bin", [b"\xff" * 100], 10**9, 0, zipfile.ZIP_DEFLATED)
    write_zip(path, small_members() + [junk])
    assert IdentityGallery.load(path).names == ("ann", "bob")


def test_one_million_zero_embeddings_are_refused_before_reading(tmp_path) -> None:
    # issue 28 row 11: a 1 MB file; 1 GB read, or a MemoryError traceback
    path = tmp_path / "million.npz"
    n = 1_000_000
    members = small_members(embeddings=None, labels=None, names=np.array(["ann"]))
    members.append(deflated_zeros("labels.npy", npy_header("<i8", (n,)), 8 * n))
    members.append(deflated_zeros("embeddings.npy", npy_header("<f8", (n, EMBEDDING_SIZE)), 8 * n * EMBEDDING_SIZE))
    assert write_zip(path, members) < 3 << 20
    outcome = load_in_child(path)
    message = assert_clean_error(outcome, path, "member 'labels': declares 8000128 bytes",
                                 f"({MAX_GALLERY_EMBEDDINGS} items of at most 8 bytes)")
    assert outcome[2] < 10.0, message


@pytest.mark.parametrize("member", ["embeddings", "names", "format"])
def test_a_known_member_declaring_gigabytes_is_refused_by_its_zip_entry(tmp_path, member) -> None:
    path = tmp_path / "huge.npz"
    zeros = 1500 * _CHUNK
    members = small_members(**{member: None})
    members.append(deflated_zeros(f"{member}.npy", npy_header("<f8", (zeros // 8,)), zeros))
    write_zip(path, members)
    assert_clean_error(load_in_child(path), path, f"member {member!r}", "declares", "expected at most")


def test_a_header_that_disagrees_with_the_zip_directory_is_refused(tmp_path) -> None:
    # the directory declares a small member, the .npy header 1 GB of float64: nothing is allocated
    path = tmp_path / "liar.npz"
    members = small_members(embeddings=None)
    members.append(stored("embeddings.npy", npy_header("<f8", (MAX_GALLERY_EMBEDDINGS, EMBEDDING_SIZE))))
    write_zip(path, members)
    assert_clean_error(load_in_child(path), path, "member 'embeddings'", "header gives")
    # and the other way round: a small header, a member that declares more bytes
    path2 = tmp_path / "liar2.npz"
    members = small_members(embeddings=None)
    members.append(stored("embeddings.npy", npy(np.eye(3, EMBEDDING_SIZE)) + bytes(64)))
    write_zip(path2, members)
    assert_clean_error(load_in_child(path2), path2, "member 'embeddings'", "header gives")


def test_a_deflate_stream_longer_than_declared_is_read_no_further(tmp_path) -> None:
    # the directory says 3 embeddings; the stream inflates to 1 GB: only the declared bytes are read
    path = tmp_path / "bomb.npz"
    header = npy_header("<f8", (3, EMBEDDING_SIZE))
    members = small_members(embeddings=None)
    members.append(deflated_zeros("embeddings.npy", header, 1 << 30, declared=len(header) + 3 * 8 * EMBEDDING_SIZE))
    write_zip(path, members)
    kind, value, took = load_in_child(path)
    # the CRC of what was read disagrees with the directory: a clean error, or the 3 zero rows
    assert (kind == "ok" and value == (("ann", "bob"), 3)) or kind == "raised", (kind, value)
    if kind == "raised":
        assert value[0] == "GalleryFormatError", value
    assert took < 10.0


def test_a_huge_header_and_a_huge_central_directory_are_refused_unread(tmp_path) -> None:
    path = tmp_path / "header.npz"
    members = small_members(format=None)
    head = b"\x93NUMPY\x02\x00" + struct.pack("<I", 2**32 - 1)
    members.append(deflated_zeros("format.npy", head, 64))
    write_zip(path, members)
    assert_clean_error(load_in_child(path), path, "member 'format'", ".npy header of 4294967295 bytes")

    many = tmp_path / "many.npz"
    write_zip(many, small_members() + [stored(f"x{k}", b"") for k in range(100)])
    assert_clean_error(load_in_child(many), many, "108 zip members, expected at most 64")


@pytest.mark.parametrize(
    ("descr", "needle"),
    [
        ("|O", "unsupported .npy dtype |O"),  # a pickle: never loaded
        ("[('a', '<f8')]", "unsupported .npy dtype"),
        ("<U999999999999", "unsupported .npy dtype"),
        ("<U300", "over the limit"),  # a name longer than an identity may be
    ],
)
def test_unsafe_or_oversized_dtypes_are_refused_from_the_header(tmp_path, descr, needle) -> None:
    path = tmp_path / "dtype.npz"
    members = small_members(names=None)
    text = f"{{'descr': {descr}, 'fortran_order': False, 'shape': (2,), }}" if descr.startswith("[") else None
    if text is None:
        header = npy_header(descr, (2,))
    else:
        header = b"\x93NUMPY\x01\x00" + struct.pack("<H", len(text) + 1) + text.encode() + b"\n"
    members.append(stored("names.npy", header + bytes(16)))
    write_zip(path, members)
    assert_clean_error(load_in_child(path), path, "member 'names'", needle)


def test_pickled_names_written_by_numpy_stay_refused(tmp_path) -> None:
    path = tmp_path / "pickle.npz"
    with open(path, "wb") as fh:
        np.savez(fh, **fields(names=np.array(["ann", "bob"], dtype=object)))  # type: ignore[arg-type]  # numpy's stub types savez's keywords as its bool option
    with pytest.raises(GalleryFormatError, match=r"member 'names': unsupported .npy dtype \|O"):
        IdentityGallery.load(path)


def test_text_that_is_not_unicode_is_refused_not_a_system_error(tmp_path) -> None:
    path = tmp_path / "unicode.npz"
    members = small_members(names=None)
    members.append(stored("names.npy", npy_header("<U1", (2,)) + b"\xff\xff\xff\xff" + b"b\x00\x00\x00"))
    write_zip(path, members)
    with pytest.raises(GalleryFormatError, match="member 'names': text that is not valid Unicode"):
        IdentityGallery.load(path)


def test_a_gallery_at_the_embedding_limit_loads_in_bounded_memory_and_time(tmp_path) -> None:
    path = tmp_path / "large.npz"
    n = MAX_GALLERY_EMBEDDINGS
    rng = np.random.default_rng(0)
    g = IdentityGallery()
    emb = rng.normal(size=(n, EMBEDDING_SIZE))
    for k, rows in enumerate(np.array_split(emb, 2000)):
        g.enroll(f"p{k}", rows)
    del emb
    g.save(path)
    kind, value, took = load_in_child(path, seconds=30.0)
    assert kind == "ok", value
    assert len(value[0]) == 2000 and value[1] == n
    assert took < 20.0


def test_a_gallery_never_holds_more_than_it_could_load(tmp_path) -> None:
    g = IdentityGallery()
    g.enroll("ann", np.zeros((MAX_GALLERY_EMBEDDINGS - 1, EMBEDDING_SIZE)))
    with pytest.raises(ValueError, match=f"at most {MAX_GALLERY_EMBEDDINGS} embeddings .* would make "
                                         f"{MAX_GALLERY_EMBEDDINGS + 1}"):
        g.enroll("bob", np.zeros((2, EMBEDDING_SIZE)))
    assert g.names == ("ann",)
    g.enroll("bob", np.zeros(EMBEDDING_SIZE))  # exactly at the limit
    g.remove("ann")
    g.enroll("cy", np.zeros((10, EMBEDDING_SIZE)))  # what a removal freed is free again
    assert len(g.samples("cy")) == 10


# -- fuzz: mutated bytes of small valid galleries, in a bounded child ------------------------


def _fuzz_in_child(base: bytes, directory: Path, examples: int) -> str:
    """Run the hypothesis search inside this (already bounded) process; returns "" or a failure."""
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    target = directory / "fuzz.npz"
    failures: list[str] = []
    edits = st.lists(st.tuples(st.integers(0, len(base) - 1), st.integers(0, 255)), min_size=1, max_size=8)

    @settings(max_examples=examples, deadline=None, derandomize=True, database=None,
              suppress_health_check=list(HealthCheck))
    @given(edits, st.one_of(st.none(), st.integers(0, len(base))), st.binary(max_size=16))
    def case(changes: list[tuple[int, int]], cut: int | None, tail: bytes) -> None:
        data = bytearray(base)
        for pos, byte in changes:
            data[pos] = byte
        if cut is not None:
            data = data[:cut] + tail
        target.write_bytes(bytes(data))
        try:
            g = IdentityGallery.load(target)
        except GalleryFormatError as exc:
            message = str(exc)
            assert "\n" not in message and len(message) < 400 and message.startswith(str(target)), message
            return
        # a valid gallery: what load promises
        assert len(g) >= 1
        for name in g.names:
            s = g.samples(name)
            assert s.ndim == 2 and s.shape[1] == EMBEDDING_SIZE and s.shape[0] >= 1
            assert np.isfinite(s).all()
        assert g.threshold > 0 and g.confidence_scale > 0

    try:
        case()
    except BaseException:  # noqa: BLE001  # reported to the parent
        failures.append(traceback.format_exc(limit=-6))
    return "".join(failures)


@pytest.mark.parametrize("compressed", [False, True], ids=["stored", "deflated"])
def test_fuzz_mutated_galleries_give_a_clean_error_or_a_valid_gallery(tmp_path, compressed) -> None:
    g = IdentityGallery()
    g.enroll("ann", np.eye(2, EMBEDDING_SIZE))
    g.enroll("bob", np.eye(1, EMBEDDING_SIZE, 5))
    path = tmp_path / "base.npz"
    g.save(path)
    if compressed:  # the same fields, deflated (np.savez stores)
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
        with open(path, "wb") as fh:
            np.savez_compressed(fh, **data)
    base = path.read_bytes()
    kind, value, took = in_child(lambda: _fuzz_in_child(base, tmp_path, 200), seconds=240.0)
    assert kind == "ok", f"{kind}: {value}"
    assert value == "", value
