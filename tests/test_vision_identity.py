"""IdentityGallery: decisions, confidences, input checks and the versioned file (no models needed)."""

from __future__ import annotations

import math
import zipfile

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from gazesel.vision.identity import (
    DEFAULT_CONFIDENCE_SCALE,
    DEFAULT_MATCH_DISTANCE,
    EMBEDDING_SIZE,
    GALLERY_VERSION,
    GalleryFormatError,
    IdentityGallery,
    IdentityMatch,
)


def unit(k: int) -> np.ndarray:
    v = np.zeros(EMBEDDING_SIZE)
    v[k] = 1.0
    return v


def at_distance(center: np.ndarray, d: float, axis: int = 5) -> np.ndarray:
    """A point exactly ``d`` from ``center`` along one coordinate axis."""
    return center + d * unit(axis)


@pytest.fixture
def two_people() -> IdentityGallery:
    g = IdentityGallery()
    g.enroll("ann", np.stack([unit(0), unit(0) + 0.1 * unit(1)]))
    g.enroll("bob", unit(2) * 3.0)
    return g


# -- decisions -------------------------------------------------------------------------------


def test_nearest_sample_decides_and_names_are_columns(two_people: IdentityGallery) -> None:
    assert two_people.names == ("ann", "bob")
    q = np.stack([at_distance(unit(0) + 0.1 * unit(1), 0.2), at_distance(unit(2) * 3.0, 0.3), unit(100) * 10])
    d = two_people.distances(q)
    assert d.shape == (3, 2)
    assert d[0, 0] == pytest.approx(0.2)  # nearest of ann's two samples, not the mean
    assert d[1, 1] == pytest.approx(0.3)
    matches = two_people.identify(q)
    assert [m.identity for m in matches] == ["ann", "bob", None]
    assert matches[2].best_identity == "ann"  # nearest identity is still reported when rejected
    assert not matches[2].known and matches[0].known


def test_confidence_is_one_half_exactly_at_the_threshold() -> None:
    g = IdentityGallery(threshold=0.5, confidence_scale=0.04)
    g.enroll("ann", unit(0))
    c = g.confidences(np.stack([at_distance(unit(0), 0.5), at_distance(unit(0), 0.4), at_distance(unit(0), 0.6)]))
    assert c[0, 0] == pytest.approx(0.5, abs=1e-12)
    assert c[1, 0] == pytest.approx(1 / (1 + math.exp(-0.1 / 0.04)))
    assert c[2, 0] == pytest.approx(1 / (1 + math.exp(0.1 / 0.04)))


def test_accepted_if_and_only_if_confidence_above_one_half() -> None:
    g = IdentityGallery()
    g.enroll("ann", unit(0))
    for d in (0.0, 0.3, DEFAULT_MATCH_DISTANCE - 1e-9, DEFAULT_MATCH_DISTANCE + 1e-9, 0.8, 5.0):
        m = g.identify(at_distance(unit(0), d))[0]
        assert m.known == (d <= DEFAULT_MATCH_DISTANCE)
        assert m.known == (m.best_confidence >= 0.5)
        assert m.distance == pytest.approx(d)
        # confidence is that of the outcome given
        assert m.confidence == pytest.approx(m.best_confidence if m.known else 1 - m.best_confidence)


@given(st.lists(st.floats(0.0, 3.0), min_size=2, max_size=20))
def test_confidence_in_unit_interval_and_decreasing_in_distance(ds: list[float]) -> None:
    g = IdentityGallery()
    g.enroll("ann", unit(0))
    c = g.confidences(np.stack([at_distance(unit(0), d) for d in ds]))[:, 0]
    assert np.all((c >= 0) & (c <= 1))
    order = np.argsort(ds, kind="stable")
    assert np.all(np.diff(c[order]) <= 1e-15)


def test_with_unknown_column(two_people: IdentityGallery) -> None:
    q = np.stack([at_distance(unit(0), 0.1), unit(100) * 10])
    c = two_people.confidences(q, with_unknown=True)
    assert c.shape == (2, 3)
    np.testing.assert_allclose(c[:, 2], 1 - c[:, :2].max(axis=1))
    assert c[0, 2] < 0.5 < c[1, 2]


def test_empty_gallery_says_unknown() -> None:
    g = IdentityGallery()
    q = np.stack([unit(0), unit(1)])
    assert g.distances(q).shape == (2, 0)
    assert g.confidences(q).shape == (2, 0)
    np.testing.assert_array_equal(g.confidences(q, with_unknown=True), np.ones((2, 1)))
    assert g.identify(q) == [IdentityMatch(None, 1.0, math.inf, None, 0.0)] * 2


def test_no_queries_gives_empty_results(two_people: IdentityGallery) -> None:
    q = np.zeros((0, EMBEDDING_SIZE))
    assert two_people.confidences(q).shape == (0, 2)
    assert two_people.identify(q) == []


def test_enroll_adds_samples_copies_input_and_remove(two_people: IdentityGallery) -> None:
    extra = np.stack([unit(7), unit(8)])
    before = extra.copy()
    assert two_people.enroll("bob", extra) == 2
    extra[:] = 99.0  # the gallery holds a copy
    assert two_people.samples("bob").shape == (3, EMBEDDING_SIZE)
    assert np.all(two_people.samples("bob") < 99)
    s = two_people.samples("ann")
    s[:] = 5.0  # samples() returns a copy
    assert np.all(two_people.samples("ann") < 5)
    q = np.stack([unit(0)])
    q0 = q.copy()
    two_people.identify(q)
    np.testing.assert_array_equal(q, q0)
    np.testing.assert_array_equal(before, np.stack([unit(7), unit(8)]))
    two_people.remove("ann")
    assert two_people.names == ("bob",) and "ann" not in two_people and len(two_people) == 1
    with pytest.raises(KeyError, match="'ann' is not enrolled"):
        two_people.remove("ann")
    with pytest.raises(KeyError, match="'zed' is not enrolled"):
        two_people.samples("zed")


@pytest.mark.parametrize(
    ("name", "embeddings", "error", "match"),
    [
        ("", unit(0), ValueError, "name: expected an identity name"),
        ("  ", unit(0), ValueError, "name: expected an identity name"),
        (" ann", unit(0), ValueError, "name: expected an identity name"),
        ("a\nb", unit(0), ValueError, "name: expected an identity name"),
        (3, unit(0), TypeError, "name: expected an identity name .*got int"),
        ("ann", np.zeros(127), ValueError, r"embeddings: expected shape \(n, 128\).*got shape \(127,\)"),
        ("ann", np.zeros((2, 3, 128)), ValueError, r"got shape \(2, 3, 128\)"),
        ("ann", np.zeros((0, 128)), ValueError, "at least one embedding"),
        ("ann", np.full(128, np.nan), ValueError, "embeddings: expected finite numbers, got nan"),
        ("ann", np.full(128, "x"), TypeError, "embeddings: expected real numbers"),
    ],
)
def test_enroll_rejects_bad_input(name, embeddings, error, match) -> None:
    g = IdentityGallery()
    with pytest.raises(error, match=match):
        g.enroll(name, embeddings)
    assert len(g) == 0


@pytest.mark.parametrize("query", [np.zeros(3), np.zeros((2, 129)), np.array([np.inf] * 128)])
def test_queries_are_checked(two_people: IdentityGallery, query) -> None:
    with pytest.raises(ValueError, match="embeddings: expected"):
        two_people.identify(query)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"threshold": 0}, "threshold: expected a positive finite number, got 0"),
     ({"threshold": -0.5}, "threshold"),
     ({"threshold": float("nan")}, "threshold"),
     ({"confidence_scale": 0.0}, "confidence_scale"),
     ({"threshold": "0.5"}, "threshold: expected a number, got str")],
)
def test_gallery_parameters_are_checked(kwargs, match) -> None:
    with pytest.raises((TypeError, ValueError), match=match):
        IdentityGallery(**kwargs)


def test_defaults_are_the_documented_calibration() -> None:
    g = IdentityGallery()
    assert (g.threshold, g.confidence_scale) == (DEFAULT_MATCH_DISTANCE, DEFAULT_CONFIDENCE_SCALE)
    # dlib's LFW threshold is 0.6; the calibrated one is stricter (no stranger accepted)
    assert 0.4 < DEFAULT_MATCH_DISTANCE < 0.6


# -- the file ------------------------------------------------------------------------------


def test_save_load_round_trip(tmp_path, two_people: IdentityGallery) -> None:
    two_people.threshold = 0.45
    path = tmp_path / "people.gallery"  # no .npz suffix: saved exactly where asked
    two_people.save(path)
    assert path.is_file() and not (tmp_path / "people.gallery.npz").exists()
    assert [p.name for p in tmp_path.iterdir()] == ["people.gallery"]  # no temporary left over
    g = IdentityGallery.load(path)
    assert g.names == two_people.names
    assert g.threshold == 0.45 and g.confidence_scale == two_people.confidence_scale
    for n in g.names:
        np.testing.assert_array_equal(g.samples(n), two_people.samples(n))
    q = np.stack([unit(0), unit(2) * 2.9])
    np.testing.assert_array_equal(g.confidences(q), two_people.confidences(q))


def test_save_refuses_empty_gallery_and_missing_directory(tmp_path) -> None:
    with pytest.raises(ValueError, match="nobody is enrolled"):
        IdentityGallery().save(tmp_path / "g.npz")
    g = IdentityGallery()
    g.enroll("ann", unit(0))
    with pytest.raises(FileNotFoundError, match="does not exist"):
        g.save(tmp_path / "nope" / "g.npz")


def _write(path, **fields) -> None:
    with open(path, "wb") as fh:
        np.savez(fh, **fields)


def _fields(**override):
    base = dict(
        format=np.array("gazesel-identity-gallery"), version=np.array(GALLERY_VERSION),
        embedder=np.array("dlib_face_recognition_resnet_model_v1"), names=np.array(["ann", "bob"]),
        labels=np.array([0, 1, 1]), embeddings=np.zeros((3, 128)), threshold=np.array(0.5),
        confidence_scale=np.array(0.04),
    )
    base.update(override)
    return {k: v for k, v in base.items() if v is not None}


def test_handwritten_file_loads(tmp_path) -> None:
    _write(tmp_path / "g.npz", **_fields())
    g = IdentityGallery.load(tmp_path / "g.npz")
    assert g.names == ("ann", "bob") and g.samples("bob").shape == (2, 128)


@pytest.mark.parametrize(
    ("override", "match"),
    [
        ({"format": np.array("something-else")}, "not a gazesel identity gallery"),
        ({"format": None}, "no 'format' field"),
        ({"version": np.array(GALLERY_VERSION + 1)}, f"version {GALLERY_VERSION + 1} is newer"),
        ({"version": np.array(0)}, "bad gallery format version 0"),
        ({"version": np.array(1.5)}, "bad version field"),
        ({"embedder": np.array("facenet")}, "embeddings come from 'facenet'"),
        ({"names": np.array([], dtype=str)}, "'names' must be a non-empty"),
        ({"names": np.array(["ann", "ann"])}, "'names' has duplicates"),
        ({"embeddings": np.zeros((3, 64))}, r"'embeddings' must be float \(m, 128\)"),
        ({"embeddings": np.full((3, 128), np.nan)}, "NaN or inf"),
        ({"labels": np.array([0, 1])}, "'labels' must be 3 integers"),
        ({"labels": np.array([0, 1, 2])}, "'labels' index outside the 2 names"),
        ({"labels": np.array([0, 0, 0])}, "identity 'bob' has no embeddings"),
        ({"threshold": np.array(-1.0)}, "threshold"),
        ({"names": np.array(["ann", " bob"])}, "expected an identity name"),
    ],
)
def test_load_rejects_bad_files_naming_the_problem(tmp_path, override, match) -> None:
    path = tmp_path / "bad.npz"
    _write(path, **_fields(**override))
    with pytest.raises(GalleryFormatError, match=match) as info:
        IdentityGallery.load(path)
    assert str(path) in str(info.value)


def test_load_rejects_non_gallery_files(tmp_path) -> None:
    with pytest.raises(GalleryFormatError, match="no such gallery file"):
        IdentityGallery.load(tmp_path / "missing.npz")
    with pytest.raises(GalleryFormatError, match="is a directory, expected a gallery file"):
        IdentityGallery.load(tmp_path)
    text = tmp_path / "notes.txt"
    text.write_text("hello")
    with pytest.raises(GalleryFormatError, match="not a gazesel identity gallery"):
        IdentityGallery.load(text)
    # pickled object arrays are never loaded
    _write(tmp_path / "obj.npz", **_fields(names=np.array(["ann", "bob"], dtype=object)))
    with pytest.raises(GalleryFormatError, match="not a gazesel identity gallery"):
        IdentityGallery.load(tmp_path / "obj.npz")
    broken = tmp_path / "broken.npz"
    with zipfile.ZipFile(broken, "w") as z:
        z.writestr("format.npy", b"garbage")
    with pytest.raises(GalleryFormatError, match="not a gazesel identity gallery"):
        IdentityGallery.load(broken)


def test_votes_agree_with_identify(two_people: IdentityGallery) -> None:
    q = np.stack([at_distance(unit(0), 0.1), at_distance(unit(2) * 3.0, 0.2), unit(100) * 10,
                  at_distance(unit(0), DEFAULT_MATCH_DISTANCE + 0.01)])
    v = two_people.votes(q)
    assert v.dtype == np.int64
    np.testing.assert_array_equal(v, [0, 1, -1, -1])
    names = two_people.names
    assert [names[i] if i >= 0 else None for i in v] == [m.identity for m in two_people.identify(q)]
    np.testing.assert_array_equal(IdentityGallery().votes(q), [-1, -1, -1, -1])


def test_parameters_stay_checked_after_construction(two_people: IdentityGallery) -> None:
    with pytest.raises(ValueError, match="threshold: expected a positive finite number, got -1.0"):
        two_people.threshold = -1.0
    two_people.threshold = 0.3
    assert two_people.threshold == 0.3
    assert repr(two_people) == "IdentityGallery(2 identities, 3 embeddings, threshold=0.3, confidence_scale=0.04)"


@given(st.integers(0, 2**32 - 1), st.integers(1, 4), st.integers(0, 6))
def test_distances_and_decisions_match_a_brute_force_reference(seed: int, k: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    g = IdentityGallery()
    samples = {}
    for i in range(k):
        samples[f"p{i}"] = rng.normal(size=(int(rng.integers(1, 4)), EMBEDDING_SIZE)) * 0.05
        g.enroll(f"p{i}", samples[f"p{i}"])
    q = rng.normal(size=(n, EMBEDDING_SIZE)) * 0.05
    for r in range(0, n, 2):  # every other query near an enrolled sample (accepted), the rest far
        s = samples[f"p{int(rng.integers(k))}"]
        q[r] = s[int(rng.integers(len(s)))] + rng.normal(size=EMBEDDING_SIZE) * 0.02
    ref = np.array([[min(float(np.linalg.norm(x - s)) for s in samples[name]) for name in g.names] for x in q])
    np.testing.assert_allclose(g.distances(q), ref.reshape(n, k), rtol=1e-12, atol=1e-12)
    for row, m in zip(ref, g.identify(q), strict=True):
        j = int(np.argmin(row))
        assert m.best_identity == f"p{j}"
        assert m.identity == (f"p{j}" if row[j] <= g.threshold else None)
