"""Identity accuracy on real faces: leave-one-out, robot-distance face sizes, strangers.

Run:  .venv/bin/python benchmarks/accuracy_identity.py          (all tables, ~2-3 min)
      .venv/bin/python benchmarks/accuracy_identity.py --quick  (Johns only)

Data: ``../shared/data`` relative to the repository root (see its SOURCES.md):
- the Johns (dlib ``examples/johns``: 5 people x 11 face crops of 150 px),
- face_recognition's ``knn_examples`` (train: 5 people, 9 images; single-face test images
  named after the person),
- facenet-pytorch's ``test_images`` + ``test_images_aligned`` (5 people, 1-2 images each),
- deepface's unit-test images grouped into 13 anonymous identity clusters (61 images).

Protocols (the gallery always holds *native-size* enrolment embeddings: people enrol close
to the robot; only the query is scaled):
- **leave-one-out**: each image is a query against a gallery of every other image of its
  data set (byte-identical duplicates are held out together). A person with no other image
  is then a stranger and must come out "unknown".
- **robot distance**: the query image is scaled (INTER_AREA) so the face box is ``S`` px wide
  (45 px is what a 640 x 480 camera with a 60 degree field of view sees at about 2 m, 30 px
  at about 3 m) and padded with 40 px of grey, then either (a) embedded at the true (scaled)
  box or (b) found by dlib HOG first ("detected": upsample 1, or 2 for "x2"; a detection
  counts when its IoU with the true box is >= 0.3).
- **strangers**: leave-one-person-out (gallery = everyone else of the data set, every image
  of the held-out person is a query) and cross data set (gallery = all Johns, queries = all
  faces of the other sets, and the reverse), which must all be "unknown".
- **calibration**: the threshold is chosen on the deepface clusters only; the Johns, knn and
  facenet sets are people it was not tuned on.
"""

from __future__ import annotations

import argparse
import hashlib
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / ".." / "shared" / "data"
sys.path.insert(0, str(ROOT))

from gazesel.vision.identity import (  # noqa: E402
    DEFAULT_MATCH_DISTANCE,
    FaceEmbedder,
    IdentityGallery,
)

ROBOT_FACE_PX = (45.0, 30.0)
"""Face widths (px) of the robot-distance tables: ~2 m and ~3 m with a 640 px, 60 deg camera."""


class Face:
    """One face of a data set (a plain class: this file is also loaded by benchmarks/accuracy.py
    through importlib without a sys.modules entry, which dataclasses need)."""

    def __init__(self, dataset: str, person: str, source: str, crop: np.ndarray, box: np.ndarray,
                 digest: str) -> None:
        self.dataset = dataset
        self.person = person
        self.source = source
        self.crop = crop  # BGR region around the face (a margin of one box width)
        self.box = box  # (4,) xyxy in the crop, from dlib HOG at native size
        self.digest = digest  # sha1 of the file: byte-identical duplicates share it


def _hog():
    import dlib

    return dlib.get_frontal_face_detector()


def _detect(det, bgr: np.ndarray, upsample: int) -> np.ndarray:
    rgb = np.ascontiguousarray(bgr[:, :, ::-1])
    rects = det(rgb, upsample)
    return np.array([[r.left(), r.top(), r.right() + 1, r.bottom() + 1] for r in rects], float).reshape(-1, 4)


def _load_face(det, dataset: str, person: str, path: Path) -> Face | None:
    import cv2

    raw = path.read_bytes()
    img = cv2.imdecode(np.frombuffer(raw, np.uint8), cv2.IMREAD_COLOR)
    if img is None:
        return None
    h, w = img.shape[:2]
    f = min(1.0, 1600.0 / max(h, w))
    small = cv2.resize(img, (round(w * f), round(h * f)), interpolation=cv2.INTER_AREA) if f < 1 else img
    boxes = _detect(det, small, 1 if max(small.shape[:2]) < 1000 else 0) / f
    if boxes.shape[0] == 0:
        return None
    box = boxes[np.argmax((boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1]))]
    m = box[2] - box[0]
    x0, y0 = int(max(box[0] - m, 0)), int(max(box[1] - m, 0))
    x1, y1 = int(min(box[2] + m, w)), int(min(box[3] + m, h))
    crop = np.ascontiguousarray(img[y0:y1, x0:x1])
    return Face(dataset, person, str(path.relative_to(DATA.resolve())), crop,
                box - np.array([x0, y0, x0, y0], float), hashlib.sha1(raw).hexdigest())


def load_sets(data: Path = DATA, which: tuple[str, ...] = ("johns", "knn", "facenet", "deepface")) -> dict[str, list[Face]]:
    data = data.resolve()
    det = _hog()
    sets: dict[str, list[Face]] = {}
    jpg = ("*.jpg", "*.jpeg", "*.png")

    def files(folder: Path) -> list[Path]:
        return sorted(p for pat in jpg for p in folder.glob(pat))

    def add(name: str, person: str, path: Path) -> None:
        face = _load_face(det, name, person, path)
        if face is not None:
            sets.setdefault(name, []).append(face)

    if "johns" in which:
        for d in sorted((data / "dlib/examples/johns").iterdir()):
            for p in files(d):
                add("johns", d.name, p)
    if "knn" in which:
        base = data / "face_recognition/examples/knn_examples"
        for d in sorted((base / "train").iterdir()):
            for p in files(d):
                add("knn", d.name, p)
        for fname, person in (("alex_lacamoire1.jpg", "alex_lacamoire"), ("johnsnow_test1.jpg", "kit_harington"),
                              ("obama1.jpg", "obama")):
            add("knn", person, base / "test" / fname)
    if "facenet" in which:
        base = data / "facenet_pytorch/data"
        for sub in ("test_images", "test_images_aligned"):
            for d in sorted((base / sub).iterdir()):
                for p in files(d):
                    add("facenet", d.name, p)
    if "deepface" in which:
        base = data / "deepface/tests/unit"
        for line in (base / "identity_clusters_derived.csv").read_text().splitlines()[1:]:
            fname, cluster = line.strip().split(",")
            add("deepface", cluster, base / "dataset" / fname)
    return sets


def scaled(face: Face, width_px: float) -> tuple[np.ndarray, np.ndarray]:
    """The crop scaled so the face box is ``width_px`` wide, padded by 40 px of grey."""
    import cv2

    f = width_px / (face.box[2] - face.box[0])
    h, w = face.crop.shape[:2]
    size = (max(1, round(w * f)), max(1, round(h * f)))
    img = cv2.resize(face.crop, size, interpolation=cv2.INTER_AREA)
    pad = 40
    img = cv2.copyMakeBorder(img, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=(114, 114, 114))
    box = face.box * np.array([size[0] / w, size[1] / h, size[0] / w, size[1] / h]) + pad
    return img, box


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    return inter / ((a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter)


def embed_native(embedder: FaceEmbedder, faces: list[Face]) -> np.ndarray:
    return np.concatenate([embedder.embed(f.crop, f.box[None]) for f in faces])


def embed_scaled(embedder: FaceEmbedder, faces: list[Face], width_px: float, det=None,
                 upsample: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """(n, 128) embeddings of scaled queries (NaN rows = not detected) and the detected mask."""
    out = np.full((len(faces), 128), np.nan)
    found = np.zeros(len(faces), bool)
    for i, f in enumerate(faces):
        img, box = scaled(f, width_px)
        if det is not None:
            cand = _detect(det, img, upsample)
            ious = [_iou(c, box) for c in cand]
            if not ious or max(ious) < 0.3:
                continue
            box = cand[int(np.argmax(ious))]
        found[i] = True
        out[i] = embedder.embed(img, box[None])[0]
    return out, found


def leave_one_out(faces: list[Face], gallery_emb: np.ndarray, query_emb: np.ndarray,
                  threshold: float = DEFAULT_MATCH_DISTANCE) -> dict[str, float]:
    """Accuracy of the decisions when each query is held out of the gallery (with its duplicates).

    A query whose person has no other image is a stranger: correct iff "unknown".
    Rows of ``query_emb`` that are NaN (not detected) count as wrong.
    """
    n_known = n_known_ok = n_rank1 = n_stranger = n_false_accept = 0
    for i, f in enumerate(faces):
        keep = [j for j, g in enumerate(faces) if j != i and g.digest != f.digest]
        gal = IdentityGallery(threshold=threshold)
        for person in dict.fromkeys(faces[j].person for j in keep):
            gal.enroll(person, gallery_emb[[j for j in keep if faces[j].person == person]])
        enrolled = f.person in gal
        if np.isnan(query_emb[i]).any():
            n_known += enrolled
            n_stranger += not enrolled
            continue
        m = gal.identify(query_emb[i])[0]
        if enrolled:
            n_known += 1
            n_known_ok += m.identity == f.person
            n_rank1 += m.best_identity == f.person
        else:
            n_stranger += 1
            n_false_accept += m.identity is not None
    return {"known": n_known, "correct": n_known_ok, "rank1": n_rank1,
            "strangers": n_stranger, "false_accepts": n_false_accept}


def stranger_rates(faces: list[Face], gallery_emb: np.ndarray, query_emb: np.ndarray,
                   threshold: float = DEFAULT_MATCH_DISTANCE) -> tuple[int, int, float]:
    """Leave-one-person-out: (queries, false accepts, smallest stranger distance)."""
    people = list(dict.fromkeys(f.person for f in faces))
    n = fa = 0
    dmin = np.inf
    for p in people:
        gal = IdentityGallery(threshold=threshold)
        for q in people:
            if q != p:
                gal.enroll(q, gallery_emb[[j for j, f in enumerate(faces) if f.person == q]])
        rows = [j for j, f in enumerate(faces) if f.person == p and not np.isnan(query_emb[j]).any()]
        if not rows:
            continue
        d = gal.distances(query_emb[rows]).min(axis=1)
        n += len(rows)
        fa += int((d <= threshold).sum())
        dmin = min(dmin, float(d.min()))
    return n, fa, dmin


def genuine_impostor(faces: list[Face], gallery_emb: np.ndarray, query_emb: np.ndarray):
    """Per query: distance to the nearest other image of the same person (genuine) and to the
    nearest image of anyone else (impostor); NaN where undefined."""
    gen, imp = [], []
    for i, f in enumerate(faces):
        if np.isnan(query_emb[i]).any():
            continue
        d = np.linalg.norm(gallery_emb - query_emb[i], axis=1)
        same = [j for j, g in enumerate(faces) if g.person == f.person and j != i and g.digest != f.digest]
        other = [j for j, g in enumerate(faces) if g.person != f.person]
        if same:
            gen.append(d[same].min())
        if other:
            imp.append(d[other].min())
    return np.array(gen), np.array(imp)


def _clear(gal: IdentityGallery, q: np.ndarray) -> list[bool]:
    """Which queries are clear matches by gazesel's rule (IdentityObserver.clear, GAZESEL's margin)."""
    from gazesel.methods import GAZESEL
    from gazesel.vision.observe import IdentityObserver

    obs = IdentityObserver(GAZESEL.perception, gal, None, tuple(gal.names), GAZESEL.tracker.window)
    return obs.clear(q, gal.identify(q))


def clear_matches(faces: list[Face], gallery_emb: np.ndarray, query_emb: np.ndarray) -> dict[str, int]:
    """Clear matches (a vote counting ``clear_match_votes``): leave-one-out for the enrolled
    people (clear and right, clear and wrong) and leave-one-person-out for strangers."""
    out = {"known": 0, "clear_right": 0, "clear_wrong": 0, "strangers": 0, "clear_strangers": 0}
    people = list(dict.fromkeys(f.person for f in faces))
    for i, f in enumerate(faces):
        if np.isnan(query_emb[i]).any():
            continue
        keep = [j for j, g in enumerate(faces) if j != i and g.digest != f.digest]
        gal = IdentityGallery()
        for person in dict.fromkeys(faces[j].person for j in keep):
            gal.enroll(person, gallery_emb[[j for j in keep if faces[j].person == person]])
        if f.person not in gal:
            continue
        out["known"] += 1
        (m,), (c,) = gal.identify(query_emb[i]), _clear(gal, query_emb[i][None, :])
        out["clear_right"] += c and m.identity == f.person
        out["clear_wrong"] += c and m.identity != f.person
    for p in people:
        gal = IdentityGallery()
        for q in people:
            if q != p:
                gal.enroll(q, gallery_emb[[j for j, f in enumerate(faces) if f.person == q]])
        rows = [j for j, f in enumerate(faces) if f.person == p and not np.isnan(query_emb[j]).any()]
        if rows and len(gal):
            out["strangers"] += len(rows)
            out["clear_strangers"] += sum(_clear(gal, query_emb[rows]))
    return out


def _pct(a: int, b: int) -> str:
    return f"{100.0 * a / b:5.1f}% ({a}/{b})" if b else "-"


def _table(header: list[str], rows: list[list[str]]) -> str:
    w = [max(len(str(r[i])) for r in [header] + rows) for i in range(len(header))]
    lines = ["| " + " | ".join(str(c).ljust(w[i]) for i, c in enumerate(r)) + " |" for r in [header] + rows]
    lines.insert(1, "|" + "|".join("-" * (x + 2) for x in w) + "|")
    return "\n".join(lines)


def calibrate(sets: dict[str, list[Face]], emb: dict[str, np.ndarray], scaled_emb: dict[str, np.ndarray]) -> None:
    """Print the genuine / impostor distance distributions of the calibration set (deepface)."""
    faces = sets["deepface"]
    print("\nCalibration set: deepface clusters (13 anonymous people). Nearest-neighbour distances:")
    rows = []
    for label, q in [("native", emb["deepface"])] + [(f"{int(px)} px", scaled_emb[("deepface", px)])
                                                       for px in ROBOT_FACE_PX if ("deepface", px) in scaled_emb]:
        g, i = genuine_impostor(faces, emb["deepface"], q)
        rows.append([label, f"{np.median(g):.3f}", f"{np.percentile(g, 95):.3f}", f"{g.max():.3f}",
                     f"{i.min():.3f}", f"{np.percentile(i, 5):.3f}", f"{np.median(i):.3f}"])
    print(_table(["query size", "genuine median", "genuine p95", "genuine max", "impostor min",
                  "impostor p5", "impostor median"], rows))
    g_nat, i_nat = genuine_impostor(faces, emb["deepface"], emb["deepface"])
    g45, i45 = genuine_impostor(faces, emb["deepface"], scaled_emb.get(("deepface", 45.0), emb["deepface"]))
    hi_genuine, lo_impostor = max(g_nat.max(), g45.max()), min(i_nat.min(), i45.min())
    rule = np.floor(100 * (hi_genuine + lo_impostor) / 2) / 100
    print(f"Rule: threshold = midpoint of the gap between the largest genuine distance (native or 45 px: "
          f"{hi_genuine:.3f}) and the smallest impostor distance ({lo_impostor:.3f}), rounded down to 0.01 "
          f"-> {rule:.2f} (DEFAULT_MATCH_DISTANCE = {DEFAULT_MATCH_DISTANCE})")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the Johns only")
    ap.add_argument("--variants", action="store_true", help="also compare embedder variants at robot distance")
    args = ap.parse_args(argv)
    if not DATA.is_dir():
        print(f"identity accuracy: no data at {DATA} (skipped)")
        return 0
    t0 = time.perf_counter()
    which = ("johns",) if args.quick else ("johns", "knn", "facenet", "deepface")
    sets = load_sets(DATA, which)
    embedder = FaceEmbedder()
    det = _hog()
    emb = {k: embed_native(embedder, v) for k, v in sets.items()}
    scaled_emb: dict[tuple[str, float], np.ndarray] = {}
    detected_emb: dict[tuple[str, float], tuple[np.ndarray, np.ndarray]] = {}
    for k, faces in sets.items():
        for px in ROBOT_FACE_PX:
            scaled_emb[(k, px)] = embed_scaled(embedder, faces, px)[0]
            detected_emb[(k, px)] = embed_scaled(embedder, faces, px, det, upsample=1)
        detected_emb[(k, -30.0)] = embed_scaled(embedder, faces, 30.0, det, upsample=2)

    print(f"Identity: dlib ResNet embeddings, nearest-neighbour gallery, threshold {DEFAULT_MATCH_DISTANCE} "
          f"(FaceEmbedder defaults: {embedder!r})")
    print("\nLeave-one-out identity accuracy (gallery at native size; 'accepted' = right name and under the "
          "threshold, 'rank-1' = nearest identity right; strangers = people with no other image):")
    rows = []
    for k, faces in sets.items():
        n_people = len({f.person for f in faces})
        variants = [("native", emb[k], None)]
        for px in ROBOT_FACE_PX:
            variants.append((f"{int(px)} px, true box", scaled_emb[(k, px)], None))
            q, found = detected_emb[(k, px)]
            variants.append((f"{int(px)} px, HOG-detected", q, found))
        q, found = detected_emb[(k, -30.0)]
        variants.append(("30 px, HOG x2-detected", q, found))
        for label, q, found in variants:
            r = leave_one_out(faces, emb[k], q)
            det_rate = _pct(int(found.sum()), len(found)) if found is not None else "-"
            rows.append([k, f"{n_people}/{len(faces)}", label, det_rate, _pct(r["correct"], r["known"]),
                         _pct(r["rank1"], r["known"]),
                         _pct(r["false_accepts"], r["strangers"]) if r["strangers"] else "-"])
    print(_table(["set", "people/images", "query", "detected", "accepted", "rank-1", "strangers accepted"], rows))

    print("\nStrangers, leave-one-person-out (gallery = the other people of the set; every image of the "
          "held-out person is a query):")
    rows = []
    for k, faces in sets.items():
        for label, q in [("native", emb[k])] + [(f"{int(px)} px", scaled_emb[(k, px)]) for px in ROBOT_FACE_PX]:
            n, fa, dmin = stranger_rates(faces, emb[k], q)
            rows.append([k, label, _pct(fa, n), f"{dmin:.3f}"])
    if "johns" in sets and len(sets) > 1:
        gal = IdentityGallery()
        for p in dict.fromkeys(f.person for f in sets["johns"]):
            gal.enroll(p, emb["johns"][[j for j, f in enumerate(sets["johns"]) if f.person == p]])
        for k in sets:
            if k == "johns":
                continue
            for label, q in [("native", emb[k])] + [(f"{int(px)} px", scaled_emb[(k, px)]) for px in ROBOT_FACE_PX]:
                d = gal.distances(q).min(axis=1)
                rows.append([f"{k} vs Johns gallery", label, _pct(int((d <= gal.threshold).sum()), len(d)),
                             f"{d.min():.3f}"])
    print(_table(["queries", "query size", "false accepts", "smallest distance"], rows))

    print("\nClear matches (gazesel's rule: nearest identity at least clear_match_margin 0.10 inside the "
          "threshold, no other identity inside it; such a vote counts 3): leave-one-out for the enrolled, "
          "leave-one-person-out for strangers:")
    rows = []
    for k, faces in sets.items():
        variants = [("native", emb[k])] + [(f"{int(px)} px, true box", scaled_emb[(k, px)]) for px in ROBOT_FACE_PX]
        variants += [(f"{int(px)} px, HOG-detected", detected_emb[(k, px)][0]) for px in ROBOT_FACE_PX]
        for label, q in variants:
            r = clear_matches(faces, emb[k], q)
            rows.append([k, label, _pct(r["clear_right"], r["known"]), str(r["clear_wrong"]),
                         _pct(r["clear_strangers"], r["strangers"])])
    print(_table(["set", "query", "clear and right", "clear and wrong", "strangers clear"], rows))

    if "deepface" in sets:
        calibrate(sets, emb, {k: v for k, v in scaled_emb.items()})
    print("\nOther people's distances (not used for calibration):")
    rows = []
    for k in sets:
        if k == "deepface":
            continue
        for label, q in [("native", emb[k])] + [(f"{int(px)} px", scaled_emb[(k, px)]) for px in ROBOT_FACE_PX]:
            g, i = genuine_impostor(sets[k], emb[k], q)
            rows.append([k, label, f"{np.median(g):.3f}" if g.size else "-", f"{g.max():.3f}" if g.size else "-",
                         f"{i.min():.3f}"])
    print(_table(["set", "query size", "genuine median", "genuine max", "impostor min"], rows))

    if "knn" in sets:
        multi_face_table(sets["knn"], emb["knn"], embedder, det)
    if args.variants:
        variant_table(sets, emb, det)

    # enrolment time: detection + embedding of one 150 px John, median of 11
    from gazesel.vision.identity import EnrollmentDetector, embed_single_face

    enrol_det = EnrollmentDetector()
    embed_single_face(sets["johns"][0].crop, embedder, enrol_det)  # builds the detector
    times = []
    for f in sets["johns"][:11]:
        t = time.perf_counter()
        embed_single_face(f.crop, embedder, enrol_det)
        times.append(time.perf_counter() - t)
    print(f"\nEnrolment cost: median {1e3 * statistics.median(times):.0f} ms per image (HOG + 5 landmarks + "
          f"embedding, 150 px crops); 10 images enrol a person in ~{10 * statistics.median(times):.1f} s "
          f"(paper: < 2 min).")
    print(f"(total {time.perf_counter() - t0:.0f} s)")
    return 0


def multi_face_table(faces: list[Face], emb: np.ndarray, embedder: FaceEmbedder, det) -> None:
    """knn test photos with several people, identified against the knn *train* gallery."""
    import cv2

    base = DATA / "face_recognition/examples/knn_examples"
    gal = IdentityGallery()
    train = [j for j, f in enumerate(faces) if "/train/" in f.source]
    for p in dict.fromkeys(faces[j].person for j in train):
        gal.enroll(p, emb[[j for j in train if faces[j].person == p]])
    print("\nGroup photos (knn_examples/test), gallery = knn train images; every named person must be found "
          "and nobody else named:")
    rows = []
    for fname, expected in (("kit_with_rose.jpg", {"kit_harington", "rose_leslie"}),
                            ("obama_and_biden.jpg", {"obama", "biden"})):
        img = cv2.imread(str(base / "test" / fname))
        if img is None:
            continue
        boxes = _detect(det, img, 1)
        names = [m.identity for m in gal.identify(embedder.embed(img, boxes))]
        known = [n for n in names if n is not None]
        ok = expected <= set(known) and len(known) == len(set(known)) and set(known) <= expected
        rows.append([fname, str(len(boxes)), ", ".join(n or "unknown" for n in names), "yes" if ok else "NO"])
    print(_table(["image", "faces", "identities", "right"], rows))


def variant_table(sets: dict[str, list[Face]], emb: dict[str, np.ndarray], det) -> None:
    print("\nEmbedder variants at robot distance, true box (leave-one-out accepted / rank-1):")
    rows = []
    for label, kwargs in [("no upsampling", {"min_face_px": None}), ("upsample to 80 px", {"min_face_px": 80}),
                          ("upsample to 100 px", {"min_face_px": 100}),
                          ("upsample to 150 px (default)", {"min_face_px": 150})]:
        e = FaceEmbedder(**kwargs)
        for k in ("johns", "deepface"):
            if k not in sets:
                continue
            for px in ROBOT_FACE_PX:
                q = embed_scaled(e, sets[k], px)[0]
                r = leave_one_out(sets[k], emb[k], q)
                g, i = genuine_impostor(sets[k], emb[k], q)
                rows.append([label, k, f"{int(px)} px", _pct(r["correct"], r["known"]), _pct(r["rank1"], r["known"]),
                             f"{np.median(g):.3f}", f"{i.min():.3f}"])
    # the per-frame pipeline (gazesel.vision.pipeline) aligns on the 68 landmarks it already has
    from gazesel.vision.landmarks import LandmarkDetector

    e, lmd = FaceEmbedder(), LandmarkDetector()
    for k in ("johns", "deepface"):
        if k not in sets:
            continue
        for px in ROBOT_FACE_PX:
            q = []
            for f in sets[k]:
                img, box = scaled(f, px)
                q.append(e.embed(img, box[None], lmd.locate(img, box[None]))[0])
            q = np.array(q)
            r = leave_one_out(sets[k], emb[k], q)
            g, i = genuine_impostor(sets[k], emb[k], q)
            rows.append(["150 px, 68-landmark query", k, f"{int(px)} px", _pct(r["correct"], r["known"]),
                         _pct(r["rank1"], r["known"]), f"{np.median(g):.3f}", f"{i.min():.3f}"])
    print(_table(["embedder", "set", "face", "accepted", "rank-1", "genuine median", "impostor min"], rows))
    print("(68-landmark query: aligned on LandmarkDetector's 68 points found on the small face, as the "
          "pipeline does; the gallery stays 5-point aligned, as `gazesel enroll` makes it)")


if __name__ == "__main__":
    sys.exit(main())
