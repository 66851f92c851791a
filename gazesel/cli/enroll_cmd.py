"""``gazesel enroll --gallery G NAME IMAGE_OR_DIR...``: add a person to an identity gallery."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from .._validate import check_identity, check_int
from ._common import CommandError, add_command

SUMMARY = "enrol a person into an identity gallery from photos of their face"
"""``gazesel --help``: the command in one line."""

DESCRIPTION = """\
Embed the one face in each image (dlib HOG + ResNet) and add the embeddings to the identity gallery
G under NAME, creating G if needed. A directory adds the images inside it (not recursively). Images
that cannot be read, or that show no face or more than one face, are reported one line each and
skipped; the others are still enrolled and the exit status is then 1. A face the gallery would
already take for someone else is enrolled with a warning (one person under two names, or the wrong
photo), and so is a gallery of more identities than a default server takes in one report (a robot
reports only the people it tracks; the limit bounds those).
"""
"""``gazesel enroll --help``: what the command does."""


def register(sub: Any) -> None:
    p = add_command(sub, "enroll", SUMMARY, DESCRIPTION)
    p.add_argument("--gallery", required=True, metavar="G", help="gallery file (.npz), created if missing")
    p.add_argument("name", metavar="NAME", help="the person's identity name")
    p.add_argument("images", nargs="+", metavar="IMAGE_OR_DIR", help="face images, or directories of them")
    p.add_argument("--replace", action="store_true", help="forget NAME's earlier embeddings first")
    p.add_argument("--jitter", type=int, default=0, metavar="N",
                   help="dlib jitter passes per image, averaged (each costs one more embedding; default %(default)s)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def _expand(paths: list[str]) -> tuple[list[Path], list[str]]:
    from ..vision.identity import IMAGE_SUFFIXES

    files: list[Path] = []
    problems: list[str] = []
    for raw in paths:
        p = Path(raw)
        if p.is_dir():
            inside = sorted(q for q in p.iterdir() if q.is_file() and q.suffix.lower() in IMAGE_SUFFIXES)
            if not inside:
                problems.append(f"{raw}: directory holds no image files ({', '.join(IMAGE_SUFFIXES)})")
            files.extend(inside)
        else:
            files.append(p)  # missing or unreadable files are reported while processing
    return files, problems


def run(args: argparse.Namespace) -> int:
    from ..vision.identity import (
        EnrollmentDetector,
        EnrollmentError,
        FaceEmbedder,
        GalleryFormatError,
        IdentityGallery,
        embed_single_face,
    )

    try:
        name = check_identity(args.name, "NAME")
        check_int(args.jitter, "--jitter", low=0)
    except (TypeError, ValueError) as exc:
        raise CommandError(str(exc)) from None
    gallery_path = Path(args.gallery)
    if gallery_path.is_dir():
        raise CommandError(f"--gallery: {args.gallery} is a directory, expected a gallery file")
    if not gallery_path.parent.is_dir():
        raise CommandError(f"--gallery: the directory {str(gallery_path.parent)!r} does not exist")
    if gallery_path.exists():
        try:
            gallery = IdentityGallery.load(gallery_path)
        except GalleryFormatError as exc:
            raise CommandError(f"--gallery: {exc}") from None
    else:
        gallery = IdentityGallery()

    files, problems = _expand(args.images)
    for line in problems:
        print(f"gazesel enroll: {line}", file=sys.stderr)

    from tqdm import tqdm

    embedder = FaceEmbedder(jitter=args.jitter)
    detector = EnrollmentDetector()
    vectors = []
    used: list[Path] = []
    failures = list(problems)
    with tqdm(files, desc=f"enrolling {name}", unit="image", file=sys.stderr, disable=args.quiet,
              leave=False) as bar:
        for path in bar:
            try:
                vectors.append(embed_single_face(path, embedder, detector))
                used.append(path)
            except EnrollmentError as exc:
                failures.append(str(exc))
                bar.write(f"gazesel enroll: {exc}", file=sys.stderr)
    for line in _look_alikes(gallery, name, used, vectors):
        print(f"gazesel enroll: warning: {line}", file=sys.stderr)

    if not vectors:
        raise CommandError(f"no usable image for {name!r}; gallery {args.gallery} not changed", 1)
    import numpy as np

    if args.replace and name in gallery:
        gallery.remove(name)
    gallery.enroll(name, np.stack(vectors))
    try:
        gallery.save(gallery_path)
    except OSError as exc:
        raise CommandError(f"--gallery: cannot write {args.gallery} ({exc.strerror or exc})", 1) from None
    total = sum(len(gallery.samples(n)) for n in gallery.names)
    print(
        f"enrolled {name}: {len(vectors)} image(s) added, {len(gallery.samples(name))} in all "
        f"(gallery {args.gallery}: {len(gallery)} identities, {total} embeddings)"
    )
    over = _over_report_limit(len(gallery))
    if over:
        print(f"gazesel enroll: warning: {over}", file=sys.stderr)
    if failures:
        print(f"gazesel enroll: {len(failures)} image(s) skipped", file=sys.stderr)
        return 1
    return 0


def _over_report_limit(identities: int) -> str | None:
    """What to say of a gallery with more identities than a default server takes in one report.

    A robot's report lists only the identities it tracks (``RobotNode.make_report``), so a larger
    gallery works; the server's limit (:data:`gazesel.fleet.server.DEFAULT_MAX_IDENTITIES`,
    ``gazesel serve --max-identities``) then bounds how many people one robot may track at once.
    """
    from ..fleet.server import DEFAULT_MAX_IDENTITIES

    if identities <= DEFAULT_MAX_IDENTITIES:
        return None
    return (f"the gallery holds {identities} identities, more than the {DEFAULT_MAX_IDENTITIES} identities "
            f"a default server takes in one report (gazesel serve --max-identities); robots report only "
            f"the people they track, so only a report of more than {DEFAULT_MAX_IDENTITIES} tracked at once "
            f"is refused")


def _look_alikes(gallery: Any, name: str, paths: list[Path], vectors: list[Any]) -> list[str]:
    """One line per image whose face the gallery would take for someone other than ``name``.

    Enrolling the wrong photo under a name, or one person under two names, makes the
    gallery ambiguous; it is still enrolled (the user decides), but said.
    """
    others = [n for n in gallery.names if n != name]
    if not others or not vectors:
        return []
    import numpy as np

    d = gallery.distances(np.stack(vectors))
    cols = [gallery.names.index(n) for n in others]
    lines = []
    for path, row in zip(paths, d[:, cols], strict=True):
        k = int(np.argmin(row))
        if row[k] <= gallery.threshold:
            lines.append(f"{path}: the face is within the gallery's threshold ({gallery.threshold:g}) of "
                         f"{others[k]!r} (distance {row[k]:.2f}): the same person under two names, or the "
                         f"wrong photo?")
    return lines
