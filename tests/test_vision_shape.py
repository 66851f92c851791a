"""gazesel's compiled shape predictor (gazesel.vision._shape) against dlib's own.

The reference is ``dlib.shape_predictor`` itself: on dlib's 68-point model with real faces and
boxes perturbed around them, and on small random models written in dlib's serialization (which
dlib loads too). The claim under test is that the compiled predictor gives dlib's points exactly.
Malformed model files must give a ValueError naming the file, never a crash.
"""

from __future__ import annotations

import math
import struct
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

_shape = pytest.importorskip(
    "gazesel.vision._shape", reason="gazesel's compiled shape predictor is not built (optional extension)"
)
dlib = pytest.importorskip("dlib", reason="dlib (the reference) is not installed")

from gazesel.vision._models import model_path  # noqa: E402  (after the skips: needs the vision extra)
from gazesel.vision.landmarks import LandmarkDetector  # noqa: E402

# ------------------------------------------------------------------------------------------
# dlib's serialization (dlib/serialize.h, dlib/float_details.h), written independently here


def _int(v: int) -> bytes:
    mag = abs(v)
    body = mag.to_bytes(max(1, (mag.bit_length() + 7) // 8), "little")
    return bytes([len(body) | (0x80 if v < 0 else 0)]) + body


def _float(v: float) -> bytes:
    v = float(np.float32(v))
    m, e = math.frexp(v)
    return _int(int(m * 2**24)) + _int(e - 24)


def _column(values: Any) -> bytes:
    values = np.asarray(values, np.float32).ravel()
    return _int(-len(values)) + _int(-1) + b"".join(_float(x) for x in values)


def _model_bytes(model: dict[str, Any]) -> bytes:
    out = [_int(model["version"]), _column(model["initial"])]
    out.append(_int(len(model["forests"])))
    for forest in model["forests"]:
        out.append(_int(len(forest)))
        for splits, leaves in forest:
            out.append(_int(len(splits)))
            for i1, i2, th in splits:
                out += [_int(i1), _int(i2), _float(th)]
            out.append(_int(len(leaves)))
            out += [_column(leaf) for leaf in leaves]
    out.append(_int(len(model["anchors"])))
    for anchors in model["anchors"]:
        out.append(_int(len(anchors)) + b"".join(_int(a) for a in anchors))
    out.append(_int(len(model["deltas"])))
    for deltas in model["deltas"]:
        out.append(_int(len(deltas)) + b"".join(_float(d[0]) + _float(d[1]) for d in deltas))
    return b"".join(out)


def _random_model(seed: int, parts: int = 7, cascades: int = 3, trees: int = 6, depth: int = 3,
                  features: int = 20) -> dict[str, Any]:
    rng = np.random.default_rng(seed)
    d = 2 * parts
    nsplit = 2**depth - 1
    return {
        "version": 1,
        "initial": rng.uniform(0.1, 0.9, d),
        "forests": [[([(int(rng.integers(features)), int(rng.integers(features)), float(rng.uniform(-60, 60)))
                       for _ in range(nsplit)],
                      [rng.normal(0, 0.03, d) for _ in range(nsplit + 1)])
                     for _ in range(trees)] for _ in range(cascades)],
        "anchors": [[int(a) for a in rng.integers(parts, size=features)] for _ in range(cascades)],
        "deltas": [[tuple(rng.normal(0, 0.1, 2)) for _ in range(features)] for _ in range(cascades)],
    }


def _dlib_points(predictor: Any, rgb: np.ndarray, rects: np.ndarray) -> np.ndarray:
    return np.array([[(p.x, p.y) for p in predictor(rgb, dlib.rectangle(*map(int, r))).parts()] for r in rects],
                    dtype=np.float64).reshape(len(rects), -1, 2)


# ------------------------------------------------------------------------------------------
# dlib's 68-point model on real faces


@pytest.fixture(scope="module")
def predictors() -> tuple[Any, Any]:
    path = str(model_path("shape_predictor_68"))
    return _shape.ShapePredictor(path), dlib.shape_predictor(path)


@pytest.fixture(scope="module")
def faces(shared_data: Path) -> list[tuple[np.ndarray, np.ndarray]]:
    """(RGB image, its dlib HOG boxes as (n, 4) left, top, right, bottom) of real photos with faces."""
    cv2 = pytest.importorskip("cv2")
    files = sorted((shared_data / "face_recognition" / "examples").glob("*.jpg"))
    files += sorted((shared_data / "face_recognition" / "examples" / "knn_examples" / "test").glob("*.jpg"))
    files += sorted((shared_data / "aflw2000_subset" / "data" / "JPEG").glob("*.jpg"))[:12]
    files += sorted((shared_data / "dlib" / "examples" / "faces").glob("2*.jpg"))[:4]
    detector = dlib.get_frontal_face_detector()
    out = []
    for f in files:
        bgr = cv2.imread(str(f))
        if bgr is None or max(bgr.shape[:2]) > 1600:
            continue
        rgb = np.ascontiguousarray(bgr[:, :, ::-1])
        found = detector(rgb, 1)
        if len(found):
            out.append((rgb, np.array([[r.left(), r.top(), r.right(), r.bottom()] for r in found], np.int64)))
    if sum(len(b) for _, b in out) < 20:
        pytest.skip(f"fewer than 20 faces found in {len(files)} photos of {shared_data}")
    return out


@pytest.mark.data
def test_dlib_points_exactly_on_every_detected_face(predictors, faces):
    native, reference = predictors
    same = total = 0
    worst = 0.0
    for rgb, boxes in faces:
        got = native.predict(rgb, boxes)
        want = _dlib_points(reference, rgb, boxes)
        assert got.shape == want.shape == (len(boxes), 68, 2) and got.dtype == np.float64
        same += int((got == want).all(axis=-1).sum())
        total += got.shape[0] * 68
        worst = max(worst, float(np.abs(got - want).max()))
    assert total >= 20 * 68
    # measured: every point identical (2652 of 2652 on the 39 faces of these 22 photos); no tolerance
    assert (same, worst) == (total, 0.0)


@pytest.mark.data
@settings(max_examples=150, derandomize=True)
@given(data=st.data())
def test_dlib_points_exactly_on_perturbed_boxes(predictors, faces, data):
    """Shifted and scaled boxes, boxes partly outside the image and tiny boxes: still dlib's points."""
    native, reference = predictors
    rgb, boxes = faces[data.draw(st.integers(0, len(faces) - 1), label="image")]
    left, top, right, bottom = boxes[data.draw(st.integers(0, len(boxes) - 1), label="face")]
    h, w = rgb.shape[:2]
    kind = data.draw(st.sampled_from(["moved", "outside", "tiny"]), label="kind")
    size = right - left
    if kind == "moved":
        scale = data.draw(st.floats(0.6, 1.6), label="scale")
        dx, dy = (data.draw(st.integers(-size // 3, size // 3), label=n) for n in ("dx", "dy"))
        half_w, half_h = round(scale * size / 2), round(scale * (bottom - top) / 2)
        cx, cy = (left + right) // 2 + dx, (top + bottom) // 2 + dy
        rect = (cx - half_w, cy - half_h, cx + half_w, cy + half_h)
    elif kind == "outside":  # a face-sized box hanging over an edge of the image (or two)
        x0 = data.draw(st.integers(-size + 1, w - 1), label="x0")
        y0 = data.draw(st.integers(-size + 1, h - 1), label="y0")
        rect = (x0, y0, x0 + size, y0 + size)
    else:
        x0, y0 = data.draw(st.integers(0, w - 1), label="x0"), data.draw(st.integers(0, h - 1), label="y0")
        rect = (x0, y0, x0 + data.draw(st.integers(0, 6), label="w"), y0 + data.draw(st.integers(0, 6), label="h"))
    rects = np.array([rect], np.int64)
    np.testing.assert_array_equal(native.predict(rgb, rects), _dlib_points(reference, rgb, rects))


@pytest.mark.data
def test_boxes_in_one_call_equal_boxes_one_by_one_and_threads_agree(predictors, faces):
    native, _ = predictors
    rgb, boxes = max(faces, key=lambda f: len(f[1]))
    many = np.concatenate([boxes, boxes + 3, boxes - 2])
    alone = np.concatenate([native.predict(rgb, many[i:i + 1]) for i in range(len(many))])
    np.testing.assert_array_equal(native.predict(rgb, many), alone)
    results: list[np.ndarray] = []
    threads = [threading.Thread(target=lambda: results.append(native.predict(rgb, many))) for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60)
    assert len(results) == 3 and all(np.array_equal(r, alone) for r in results)
    assert native.predict(rgb, np.zeros((0, 4), np.int64)).shape == (0, 68, 2)


def test_prediction_releases_the_gil(predictors):
    """Another Python thread runs while predict works: main-thread ticks land in the middle third
    of the predict call (with the GIL held, none could: only before the call, in one switch
    interval at most). Not a timing target: whether the thread runs at all."""
    native, _ = predictors
    rgb = np.random.default_rng(0).integers(0, 256, (200, 200, 3), dtype=np.uint8)
    rects = np.tile([[20, 20, 120, 120]], (1500, 1))
    window: list[float] = []

    def work() -> None:
        window.append(time.perf_counter())
        native.predict(rgb, rects)
        window.append(time.perf_counter())

    ticks = []
    t = threading.Thread(target=work)
    t.start()
    while t.is_alive():
        ticks.append(time.perf_counter())
    t.join()
    start, end = window
    third = (end - start) / 3
    assert end - start > 0.1  # long enough to tell (about 1 s)
    assert any(start + third < x < end - third for x in ticks)


@pytest.mark.data
def test_landmark_detector_backends_agree(shared_data, faces):
    native, plain = LandmarkDetector(), LandmarkDetector(backend="dlib")
    assert native.backend == "native" and plain.backend == "dlib"
    assert native._predictor is None  # dlib's predictor (its 99 MB model) is not loaded beside it
    rgb, boxes = max(faces, key=lambda f: len(f[1]))
    xyxy = boxes.astype(float) + [0.0, 0.0, 1.0, 1.0]
    bgr = np.ascontiguousarray(rgb[:, :, ::-1])
    np.testing.assert_array_equal(native.locate(bgr, xyxy), plain.locate(bgr, xyxy))
    np.testing.assert_array_equal(native.locate_rgb(rgb[:, :], xyxy), plain.locate_rgb(rgb, xyxy))
    flip_n, flip_d = LandmarkDetector(flip_average=True), LandmarkDetector(flip_average=True, backend="dlib")
    np.testing.assert_array_equal(flip_n.locate(bgr, xyxy), flip_d.locate(bgr, xyxy))
    for a, b in zip(native.locate_with_spread(bgr, xyxy), plain.locate_with_spread(bgr, xyxy), strict=False):
        np.testing.assert_array_equal(a, b)
    # a strided (non-contiguous) RGB view works too (copied for the compiled predictor)
    wide = np.zeros((rgb.shape[0], rgb.shape[1] * 2, 3), np.uint8)
    wide[:, ::2] = rgb
    np.testing.assert_array_equal(native.locate_rgb(wide[:, ::2], xyxy), plain.locate_rgb(rgb, xyxy))


# ------------------------------------------------------------------------------------------
# Random models in dlib's format: dlib loads them too, and predicts the same points


@settings(max_examples=40, derandomize=True)
@given(seed=st.integers(0, 2**32 - 1), parts=st.integers(2, 12), depth=st.integers(0, 4),
       features=st.integers(1, 40), data=st.data())
def test_random_models_give_dlib_points(tmp_path_factory, seed, parts, depth, features, data):
    path = tmp_path_factory.mktemp("model") / "random.dat"
    path.write_bytes(_model_bytes(_random_model(seed, parts=parts, depth=depth, features=features)))
    native, reference = _shape.ShapePredictor(path), dlib.shape_predictor(str(path))
    assert (native.num_parts, native.num_cascades, native.num_trees) == (parts, 3, 18)
    assert native.num_leaves == 18 * 2**depth
    rng = np.random.default_rng(seed)
    h, w = data.draw(st.integers(1, 60), label="h"), data.draw(st.integers(1, 60), label="w")
    rgb = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    x0, y0 = rng.integers(-20, 50, 2)
    rects = np.array([[x0, y0, x0 + rng.integers(0, 50), y0 + rng.integers(0, 50)], [0, 0, w - 1, h - 1]])
    np.testing.assert_array_equal(native.predict(rgb, rects), _dlib_points(reference, rgb, rects))


def test_pixel_intensity_is_dlibs_integer_mean_of_rgb(tmp_path):
    """One feature, one split on it: which leaf is taken shows the feature value dlib computes."""
    model = _random_model(0, parts=2, cascades=1, trees=1, depth=1, features=2)
    model["anchors"] = [[0, 0]]
    model["deltas"] = [[(0.0, 0.0), (0.4, 0.4)]]  # feature 0 at landmark 0, feature 1 (a black pixel) off it
    model["initial"] = [0.5, 0.5, 0.0, 0.0]  # landmark 0 at the centre of the box
    model["forests"] = [[([(0, 1, 99.5)], [np.zeros(4), np.ones(4)])]]  # f0 - f1 = f0 > 99.5: leaf 0, else 1
    path = tmp_path / "one.dat"
    path.write_bytes(_model_bytes(model))
    native, reference = _shape.ShapePredictor(str(path)), dlib.shape_predictor(str(path))
    rects = np.array([[0, 0, 10, 10]])
    for rgb_value, leaf in [((100, 100, 100), 0), ((100, 100, 99), 1), ((255, 44, 1), 0), ((254, 44, 1), 1)]:
        img = np.zeros((11, 11, 3), np.uint8)
        img[5, 5] = rgb_value  # (100 + 100 + 99) // 3 = 99: not above 99.5
        got = native.predict(img, rects)
        np.testing.assert_array_equal(got, _dlib_points(reference, img, rects))
        assert got[0, 1, 0] == 10.0 * leaf  # landmark 1 = (0, 0) + the leaf: (0, 0) or (1, 1) box widths


# ------------------------------------------------------------------------------------------
# Malformed model files: a ValueError naming the file and the fault


def _write(tmp_path: Path, name: str, data: bytes) -> Path:
    path = tmp_path / name
    path.write_bytes(data)
    return path


def _bad(tmp_path: Path, name: str, data: bytes, match: str) -> None:
    path = _write(tmp_path, name, data)
    with pytest.raises(ValueError, match=match) as info:
        _shape.ShapePredictor(str(path))
    assert str(path) in str(info.value)


def test_a_valid_small_model_loads(tmp_path):
    native = _shape.ShapePredictor(_write(tmp_path, "ok.dat", _model_bytes(_random_model(1))))
    assert (native.num_parts, native.num_cascades, native.num_trees, native.num_leaves) == (7, 3, 18, 144)


@pytest.mark.parametrize("change, match", [
    (lambda m: m.update(version=2), "unsupported version 2"),
    (lambda m: m.update(initial=[0.5, 0.5, 0.5]), "even number"),
    (lambda m: m.update(initial=[0.5, 0.5] * 7), "all its points at one place"),
    (lambda m: m["forests"][1][2][0].__setitem__(0, (20, 3, 1.0)), "split feature index 20 in cascade 1"),
    (lambda m: m["forests"][0][0][0].__setitem__(6, (0, 70000, 1.0)), "split feature index 70000"),
    (lambda m: m["forests"][0][0][1].pop(), "7 splits has 7 leaves"),
    (lambda m: m["forests"][0][0][1].append(np.zeros(14)), "7 splits has 9 leaves"),
    (lambda m: m["forests"][2][5][1].__setitem__(3, np.zeros(12)), "leaf value has 12 entries"),
    (lambda m: m["anchors"][0].__setitem__(4, 7), "anchor index 7 beyond the 7 landmarks"),
    (lambda m: m["anchors"].pop(), "anchor_idx has 2 cascades, forests 3"),
    (lambda m: m["deltas"].pop(), "deltas has 2 cascades"),
    (lambda m: m["deltas"][1].pop(), "cascade 1 has 19 deltas and 20 anchors"),
])
def test_inconsistent_models_are_refused(tmp_path, change, match):
    model = _random_model(2)
    change(model)
    _bad(tmp_path, "bad.dat", _model_bytes(model), match)


def test_truncated_and_padded_models_are_refused(tmp_path):
    good = _model_bytes(_random_model(3))
    for n in [0, 1, 2, 5, 50, len(good) // 3, len(good) // 2, len(good) - 1]:
        _bad(tmp_path, f"cut{n}.dat", good[:n], "file ends|exceeds what the rest")
    _bad(tmp_path, "padded.dat", good + b"\x00", "1 bytes after the model")


def test_bad_encodings_are_refused(tmp_path):
    floats = _int(1) + _int(-4) + _int(-1)  # version 1, then a 4 x 1 initial shape: 4 floats follow
    head = floats + b"".join(_float(v) for v in (0.1, 0.2, 0.3, 0.4))  # then the forests
    rest = b"".join(_float(v) for v in (0.2, 0.3, 0.4)) + _int(0) * 3  # 3 more floats, no cascades
    cases = {
        "negative size": (head + _int(-1), "negative value for the unsigned forests"),
        "control byte": (head + bytes([0x09]) + b"\x00" * 9, "bad integer control byte 0x09 for forests"),
        "sign bits": (head + bytes([0x31]) + b"\x00", "bad integer control byte 0x31"),
        "empty integer": (bytes([0x00]), "bad integer control byte 0x00 for the version"),
        "inf": (floats + _int(1) + _int(32000) + rest, "non-finite value"),
        "nan": (floats + _int(0) + _int(32002) + rest, "non-finite value"),
        "overflow": (floats + _int(1) + _int(200) + rest, "value overflows a float"),
        "exponent range": (floats + _int(1) + _int(40000) + rest, "value out of range"),
        "text float": (floats + b"1.5 0.2 " + rest, "old text float"),
        "row matrix": (_int(1) + _int(-1) + _int(-2) + _float(0.1) + _float(0.2), "expected a column vector"),
        "huge vector": (head + _int(2**40), "exceeds what the rest of the file can hold"),
        "huge matrix": (_int(1) + _int(-(2**30)) + _int(-1) + _float(0.1), "exceeds what the rest"),
    }
    for name, (data, match) in cases.items():
        _bad(tmp_path, name.replace(" ", "_") + ".dat", data, match)


@settings(max_examples=60, derandomize=True)
@given(data=st.binary(min_size=0, max_size=400))
def test_random_bytes_are_refused_not_crashed_on(tmp_path_factory, data):
    path = tmp_path_factory.mktemp("junk") / "junk.dat"
    path.write_bytes(data)
    with pytest.raises(ValueError, match="not a valid dlib shape_predictor file"):
        _shape.ShapePredictor(str(path))


@settings(max_examples=60, derandomize=True)
@given(at=st.integers(0, 10**6), value=st.integers(0, 255))
def test_a_corrupted_byte_is_refused_or_still_a_consistent_model(tmp_path_factory, at, value):
    """One byte of a valid file changed: a ValueError, or (when the change keeps the file well-formed,
    e.g. in a float) a model that predicts without crashing."""
    good = bytearray(_model_bytes(_random_model(4)))
    good[at % len(good)] = value
    path = tmp_path_factory.mktemp("flip") / "flip.dat"
    path.write_bytes(bytes(good))
    try:
        native = _shape.ShapePredictor(str(path))
    except ValueError as exc:
        assert str(path) in str(exc)
        return
    out = native.predict(np.full((20, 20, 3), 128, np.uint8), np.array([[2, 2, 17, 17]]))
    assert out.shape == (1, native.num_parts, 2)


def test_missing_file_is_an_oserror(tmp_path):
    with pytest.raises(OSError, match="cannot read the model file"):
        _shape.ShapePredictor(str(tmp_path / "absent.dat"))
    with pytest.raises(TypeError):
        _shape.ShapePredictor(3)


# ------------------------------------------------------------------------------------------
# Bad arguments


@pytest.fixture(scope="module")
def small(tmp_path_factory) -> Any:
    path = tmp_path_factory.mktemp("small") / "small.dat"
    path.write_bytes(_model_bytes(_random_model(5)))
    return _shape.ShapePredictor(str(path))


@pytest.mark.parametrize("image, error, match", [
    ([[[0, 0, 0]]], TypeError, "image: expected a numpy array"),
    (np.zeros((8, 8, 3), np.float32), TypeError, "image: expected dtype uint8"),
    (np.zeros((8, 8), np.uint8), ValueError, r"image: expected shape \(H, W, 3\), got \(8, 8\)"),
    (np.zeros((8, 8, 4), np.uint8), ValueError, r"got \(8, 8, 4\)"),
    (np.zeros((8, 16, 3), np.uint8)[:, ::2], ValueError, "image: expected a C-contiguous array"),
])
def test_bad_images_are_refused(small, image, error, match):
    with pytest.raises(error, match=match):
        small.predict(image, np.array([[0, 0, 5, 5]]))


@pytest.mark.parametrize("rects, error, match", [
    ([[0, 0, 5, 5]], TypeError, "rects: expected a numpy integer array"),
    (np.array([[0.0, 0.0, 5.0, 5.0]]), TypeError, "non-integer array"),
    (np.array([0, 0, 5, 5]), ValueError, r"rects: expected shape \(n, 4\), got \(4,\)"),
    (np.zeros((2, 3), np.int64), ValueError, r"got \(2, 3\)"),
    (np.array([[5, 0, 4, 5]]), ValueError, r"row 0 = \(5, 0, 4, 5\): expected left <= right"),
    (np.array([[0, 0, 5, 5], [0, 6, 5, 5]]), ValueError, "row 1"),
    (np.array([[0, 0, 2**31, 5]]), ValueError, "beyond"),
    (np.array([[-(2**63), 0, 5, 5]]), ValueError, "beyond"),
    (np.array([[0, 0, 5, 5]], np.uint64), TypeError, "Cannot cast"),
])
def test_bad_rects_are_refused(small, rects, error, match):
    with pytest.raises(error, match=match):
        small.predict(np.zeros((8, 8, 3), np.uint8), rects)


def test_predict_takes_two_arguments_and_an_unloaded_object_says_so(small):
    with pytest.raises(TypeError, match="expected 2 arguments"):
        small.predict(np.zeros((8, 8, 3), np.uint8))
    with pytest.raises(RuntimeError, match="no model loaded"):
        _shape.ShapePredictor.__new__(_shape.ShapePredictor).predict(np.zeros((8, 8, 3), np.uint8),
                                                                      np.zeros((0, 4), np.int64))
    # any integer dtype is taken
    a = small.predict(np.zeros((8, 8, 3), np.uint8), np.array([[0, 0, 5, 5]], np.int16))
    b = small.predict(np.zeros((8, 8, 3), np.uint8), np.array([[0, 0, 5, 5]], np.int64))
    np.testing.assert_array_equal(a, b)


def test_landmark_detector_backend_argument(monkeypatch):
    from gazesel.vision import landmarks

    with pytest.raises(ValueError, match="backend: expected None, 'native' or 'dlib', got 'fast'"):
        LandmarkDetector(backend="fast")
    assert repr(LandmarkDetector(backend="dlib")) == "LandmarkDetector(backend='dlib')"
    assert repr(LandmarkDetector(flip_average=True, backend="native")) == (
        "LandmarkDetector(flip_average=True, backend='native')")
    assert LandmarkDetector().backend == "native"
    monkeypatch.setattr(landmarks, "_native_module", lambda: None)  # as without the compiled extension
    assert LandmarkDetector().backend == "dlib"
    with pytest.raises(ImportError, match="backend='native'.*not built"):
        LandmarkDetector(backend="native")


def test_landmark_detector_refuses_boxes_thinner_than_a_pixel():
    img = np.zeros((50, 50, 3), np.uint8)
    for backend in ("native", "dlib"):
        with pytest.raises(ValueError, match="box 1 .* less than one pixel wide or high"):
            LandmarkDetector(backend=backend).locate(img, [[5.0, 5.0, 30.0, 30.0], [10.6, 5.0, 10.9, 30.0]])
        with pytest.raises(ValueError, match="beyond"):
            LandmarkDetector(backend=backend).locate(img, [[-1e12, 5.0, 30.0, 30.0]])


def test_float_encoding_of_the_test_writer_round_trips():
    """The test's own writer: dlib's mantissa/exponent pairs, decoded here as dlib decodes them."""
    for v in [0.0, 1.0, -2.5, 0.1, 1e-30, 3.0e38]:
        data = _float(v)
        m_size = data[0] & 0x0F
        mant = int.from_bytes(data[1:1 + m_size], "little") * (-1 if data[0] & 0x80 else 1)
        rest = data[1 + m_size:]
        exp = int.from_bytes(rest[1:1 + (rest[0] & 0x0F)], "little") * (-1 if rest[0] & 0x80 else 1)
        assert struct.pack("<f", math.ldexp(mant, exp)) == struct.pack("<f", np.float32(v))
