"""``gazesel enroll``: enrol from files and folders, report bad images one line each, keep going."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gazesel.cli import main
from gazesel.vision.identity import IdentityGallery

# gazesel imports OpenCV and dlib only when a detector or embedder is made: the module skips here
cv2 = pytest.importorskip("cv2")
pytest.importorskip("dlib")

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"
JOHNS = DATA / "dlib" / "examples" / "johns"


@pytest.fixture(scope="module")
def johns() -> Path:
    if not JOHNS.is_dir():
        pytest.skip(f"the Johns are not at {JOHNS} (../shared/data relative to the repository root)")
    return JOHNS


def _images(johns: Path, person: str, n: int) -> list[str]:
    return [str(p) for p in sorted((johns / person).glob("*.jpg"))[:n]]


def run(capsys, *argv: str) -> tuple[int, str, str]:
    status = main(["enroll", "--quiet", *argv])
    out, err = capsys.readouterr()
    return status, out, err


@pytest.mark.data
def test_enrol_files_then_a_folder_into_one_gallery(tmp_path, capsys, johns) -> None:
    g = tmp_path / "team.npz"
    status, out, err = run(capsys, "--gallery", str(g), "John Simm", *_images(johns, "John_Simm", 2))
    assert (status, err) == (0, "")
    assert out.strip() == f"enrolled John Simm: 2 image(s) added, 2 in all (gallery {g}: 1 identities, 2 embeddings)"
    folder = tmp_path / "salley"
    folder.mkdir()
    for p in _images(johns, "John_Salley", 3):
        (folder / Path(p).name).symlink_to(p)
    (folder / "notes.txt").write_text("not an image suffix: ignored")
    status, out, err = run(capsys, "--gallery", str(g), "John_Salley", str(folder))
    assert status == 0, err
    gallery = IdentityGallery.load(g)
    assert gallery.names == ("John Simm", "John_Salley")
    assert len(gallery.samples("John_Salley")) == 3
    # a held-out image of each person is recognised with the enrolled gallery
    from gazesel.vision.identity import FaceEmbedder, embed_single_face

    e = FaceEmbedder()
    for person, name in (("John_Simm", "John Simm"), ("John_Salley", "John_Salley")):
        held_out = sorted((johns / person).glob("*.jpg"))[-1]
        assert gallery.identify(embed_single_face(held_out, e))[0].identity == name
    # enrolling again adds; --replace starts the person afresh
    status, out, _ = run(capsys, "--gallery", str(g), "John Simm", *_images(johns, "John_Simm", 1))
    assert status == 0 and "1 image(s) added, 3 in all" in out
    status, out, _ = run(capsys, "--gallery", str(g), "--replace", "John Simm", *_images(johns, "John_Simm", 1))
    assert status == 0 and "1 image(s) added, 1 in all" in out
    assert len(IdentityGallery.load(g).samples("John Simm")) == 1


@pytest.mark.data
def test_bad_images_get_one_line_each_and_the_rest_is_enrolled(tmp_path, capsys, johns) -> None:
    g = tmp_path / "g.npz"
    text = tmp_path / "notes.jpg"
    text.write_text("not an image")
    grey = tmp_path / "grey.png"
    cv2.imwrite(str(grey), np.full((120, 160, 3), 128, np.uint8))
    two = DATA / "face_recognition" / "examples" / "two_people.jpg"
    empty_dir = tmp_path / "empty"
    empty_dir.mkdir()
    good = _images(johns, "John_Savage", 2)
    args = [str(text), good[0], str(grey), str(tmp_path / "missing.png"), str(empty_dir), good[1]]
    if two.is_file():
        args.append(str(two))
    status, out, err = run(capsys, "--gallery", str(g), "John_Savage", *args)
    assert status == 1
    lines = err.strip().splitlines()
    assert f"gazesel enroll: {text}: not a readable image (OpenCV cannot decode it)" in lines
    assert f"gazesel enroll: {grey}: no face found" in lines
    assert f"gazesel enroll: {tmp_path / 'missing.png'}: no such file" in lines
    assert any(line.startswith(f"gazesel enroll: {empty_dir}: directory holds no image files") for line in lines)
    n_bad = 4
    if two.is_file():
        assert f"gazesel enroll: {two}: 2 faces found, enrolment needs exactly one" in lines
        n_bad += 1
    assert lines[-1] == f"gazesel enroll: {n_bad} image(s) skipped"
    assert len(lines) == n_bad + 1
    assert "2 image(s) added" in out
    assert len(IdentityGallery.load(g).samples("John_Savage")) == 2  # the good ones were still enrolled


def test_nothing_usable_leaves_the_gallery_alone(tmp_path, capsys) -> None:
    g = tmp_path / "g.npz"
    grey = tmp_path / "grey.png"
    cv2.imwrite(str(grey), np.full((120, 160, 3), 128, np.uint8))
    status, out, err = run(capsys, "--gallery", str(g), "Ann", str(grey))
    assert status == 1 and out == ""
    assert err.strip().splitlines()[-1] == f"gazesel enroll: error: no usable image for 'Ann'; gallery {g} not changed"
    assert not g.exists()


@pytest.mark.parametrize(
    ("make_args", "message"),
    [
        (lambda t: ["--gallery", str(t / "notes.npz"), "Ann", "x.jpg"],
         "not a gazesel identity gallery (not an .npz file)"),
        (lambda t: ["--gallery", str(t), "Ann", "x.jpg"], "is a directory, expected a gallery file"),
        (lambda t: ["--gallery", str(t / "no" / "g.npz"), "Ann", "x.jpg"], "does not exist"),
        (lambda t: ["--gallery", str(t / "g.npz"), " Ann", "x.jpg"],
         "NAME: expected an identity name (1-256 characters"),
        (lambda t: ["--gallery", str(t / "g.npz"), "--jitter", "-2", "Ann", "x.jpg"],
         "--jitter: expected an integer >= 0, got -2"),
    ],
)
def test_usage_errors_are_one_line_with_status_2(tmp_path, capsys, make_args, message) -> None:
    (tmp_path / "notes.npz").write_text("hello")
    status, out, err = run(capsys, *make_args(tmp_path))
    assert status == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and message in err and err.startswith("gazesel enroll: error:")


def test_progress_bar_goes_to_stderr(tmp_path, capsys) -> None:
    grey = tmp_path / "grey.png"
    cv2.imwrite(str(grey), np.full((60, 80, 3), 128, np.uint8))
    status = main(["enroll", "--gallery", str(tmp_path / "g.npz"), "Ann", str(grey)])
    out, err = capsys.readouterr()
    assert status == 1 and out == ""
    assert "enrolling Ann" in err  # tqdm's bar, on stderr only


@pytest.mark.data
def test_a_face_that_matches_someone_else_is_enrolled_with_a_warning(tmp_path, capsys, johns) -> None:
    g = tmp_path / "team.npz"
    simm = _images(johns, "John_Simm", 4)
    assert run(capsys, "--gallery", str(g), "John Simm", *simm[:2])[0] == 0
    # another person: no warning
    status, out, err = run(capsys, "--gallery", str(g), "John Savage", *_images(johns, "John_Savage", 2))
    assert status == 0 and err == ""
    # John Simm's other photos under a second name: enrolled, and each one said
    status, out, err = run(capsys, "--gallery", str(g), "Johnny", *simm[2:])
    assert status == 0 and out.startswith("enrolled Johnny: 2 image(s) added")
    lines = err.strip().splitlines()
    assert len(lines) == 2
    for path, line in zip(simm[2:], lines, strict=True):
        assert line.startswith(f"gazesel enroll: warning: {path}: the face is within the gallery's threshold (0.5) "
                               "of 'John Simm' (distance 0.")
        assert line.endswith("the same person under two names, or the wrong photo?")
    assert len(IdentityGallery.load(g).samples("Johnny")) == 2
