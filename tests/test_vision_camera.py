"""PinholeCamera: construction checks, field of view, projection, calibration files."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from gazesel.vision.camera import PinholeCamera

pytest.importorskip("cv2")


def test_importing_vision_loads_no_heavy_library():
    code = ("import sys, gazesel.vision, gazesel.vision.headpose, gazesel.vision.detect, gazesel.vision.camera;"
            "print(sorted(m for m in ('cv2', 'dlib', 'face_recognition_models') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_lazy_identity_exports_resolve():
    import gazesel.vision as v

    assert "IdentityGallery" in v.__all__ and "FaceEmbedder" in dir(v)
    with pytest.raises(AttributeError, match="no attribute 'Nope'"):
        v.Nope  # noqa: B018 - the attribute access itself must raise


def test_from_fov_focal_length_and_round_trip():
    cam = PinholeCamera.from_fov(640, 480, math.radians(90.0))
    assert cam.fx == pytest.approx(320.0) and cam.fy == pytest.approx(320.0)
    assert (cam.cx, cam.cy) == (319.5, 239.5)
    assert (cam.width, cam.height) == (640, 480)
    for deg in (1.0, 45.0, 60.0, 120.0, 179.0):
        assert math.degrees(PinholeCamera.from_fov(640, 480, math.radians(deg)).hfov) == pytest.approx(deg)


@pytest.mark.parametrize("hfov", [0.0, -0.1, math.pi, 4.0, float("nan"), float("inf")])
def test_from_fov_rejects_bad_angles(hfov):
    with pytest.raises(ValueError, match="hfov"):
        PinholeCamera.from_fov(640, 480, hfov)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(fx=0.0, fy=1.0, cx=0.0, cy=0.0), "fx"),
        (dict(fx=1.0, fy=-3.0, cx=0.0, cy=0.0), "fy"),
        (dict(fx=1.0, fy=1.0, cx=float("nan"), cy=0.0), "cx"),
        (dict(fx=1.0, fy=1.0, cx=0.0, cy=0.0, distortion=[0.1, 0.2, 0.3]), "distortion: expected 0, 4, 5"),
        (dict(fx=1.0, fy=1.0, cx=0.0, cy=0.0, distortion=[0.1, np.inf, 0, 0]), "distortion"),
        (dict(fx=1.0, fy=1.0, cx=0.0, cy=0.0, width=0), "width"),
        (dict(fx=1.0, fy=1.0, cx=0.0, cy=0.0, height=2.5), "height"),
    ],
)
def test_constructor_rejects_bad_numbers(kwargs, match):
    with pytest.raises(ValueError, match=match):
        PinholeCamera(**kwargs)


def test_constructor_rejects_non_numbers():
    with pytest.raises(TypeError, match="fx"):
        PinholeCamera("a", 1, 0, 0)  # type: ignore[arg-type]  # the wrong type is the point of the test


def test_project_principal_point_and_pinhole_formula():
    cam = PinholeCamera(500.0, 400.0, 320.0, 240.0)
    np.testing.assert_allclose(cam.project([0.0, 0.0, 2.0]), [320.0, 240.0])
    np.testing.assert_allclose(cam.project([[0.2, -0.1, 2.0]]), [[320 + 500 * 0.1, 240 - 400 * 0.05]])
    with pytest.raises(ValueError, match="in front of the camera"):
        cam.project([0.0, 0.0, -1.0])
    with pytest.raises(ValueError, match=r"points: expected shape \(\.\.\., 3\)"):
        cam.project([1.0, 2.0])


def test_undistort_inverts_the_distortion_of_project():
    cam = PinholeCamera(600.0, 600.0, 320.0, 240.0, np.array([-0.25, 0.08, 0.001, -0.0005, 0.0]))
    ideal = PinholeCamera(600.0, 600.0, 320.0, 240.0)
    rng = np.random.default_rng(1)
    pts = np.column_stack([rng.uniform(-0.4, 0.4, 50), rng.uniform(-0.3, 0.3, 50), np.ones(50)])
    seen = cam.project(pts)
    assert np.abs(seen - ideal.project(pts)).max() > 1.0  # the distortion is real
    np.testing.assert_allclose(cam.undistort(seen), ideal.project(pts), atol=0.05)


def test_scaled_camera_matches_resized_pixels():
    cam = PinholeCamera(500.0, 500.0, 319.5, 239.5, width=640, height=480)
    half = cam.scaled(0.5)
    assert (half.width, half.height) == (320, 240)
    p = np.array([0.3, -0.2, 1.5])
    np.testing.assert_allclose(half.project(p), (cam.project(p) + 0.5) * 0.5 - 0.5)


def test_check_image_size():
    cam = PinholeCamera.from_fov(640, 480, 1.0)
    cam.check_image(np.zeros((480, 640, 3), np.uint8))
    with pytest.raises(ValueError, match="calibrated for 640x480 pixels, got an image of 320x240"):
        cam.check_image(np.zeros((240, 320, 3), np.uint8))


@pytest.mark.parametrize("suffix", [".yaml", ".xml", ".json"])
def test_save_load_round_trip(tmp_path, suffix):
    cam = PinholeCamera(517.7, 519.1, 320.0, 240.5, np.array([0.1, -0.2, 0.001, 0.002, 0.05]), 640, 480)
    path = tmp_path / f"cal{suffix}"
    cam.save(path)
    assert PinholeCamera.load(path) == cam
    bare = PinholeCamera(500.0, 500.0, 300.0, 200.0)
    bare.save(path)
    back = PinholeCamera.load(path)
    assert back == bare and back.width is None


def test_load_reads_an_opencv_calibration_sample_file(tmp_path):
    path = tmp_path / "out_camera_data.yml"
    path.write_text(
        "%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\n"
        "camera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n"
        "   data: [ 6.5e+02, 0., 3.2e+02, 0., 6.6e+02, 2.4e+02, 0., 0., 1. ]\n"
        "distortion_coefficients: !!opencv-matrix\n   rows: 5\n   cols: 1\n   dt: d\n"
        "   data: [ -0.4, 0.2, 0., 0., -0.05 ]\n"
    )
    cam = PinholeCamera.load(path)
    assert (cam.fx, cam.fy, cam.cx, cam.cy, cam.width, cam.height) == (650.0, 660.0, 320.0, 240.0, 640, 480)
    np.testing.assert_allclose(cam.distortion, [-0.4, 0.2, 0.0, 0.0, -0.05])


def test_load_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="calibration file not found"):
        PinholeCamera.load(tmp_path / "missing.yaml")
    empty = tmp_path / "nok.yaml"
    empty.write_text("%YAML:1.0\n---\nfoo: 1\n")
    with pytest.raises(ValueError, match="no camera_matrix"):
        PinholeCamera.load(empty)
    junk = tmp_path / "junk.yaml"
    junk.write_bytes(b"\x00\x01 not yaml at all {{{")
    with pytest.raises(ValueError, match="junk.yaml"):
        PinholeCamera.load(junk)


@pytest.mark.parametrize("name, content", [("notes.txt", "hello\n"), ("cut.json", '{"robot": "r"\n'),
                                           ("list.json", "[1, 2]\n")])
def test_load_error_gives_the_parsers_reason_not_the_binding_noise(tmp_path, name, content):
    path = tmp_path / name
    path.write_text(content)
    with pytest.raises(ValueError) as info:
        PinholeCamera.load(path)
    msg = str(info.value)
    # the binding's SystemError text says nothing; OpenCV's own reason names the file and the line
    assert "returned a result with an exception set" not in msg and "<class" not in msg
    assert msg.startswith(f"{path}: not an OpenCV calibration file (Parsing error at {path}(1): ")


def test_from_matrix_rejects_skew():
    with pytest.raises(ValueError, match="matrix"):
        PinholeCamera.from_matrix([[500, 1, 320], [0, 500, 240], [0, 0, 1]])
