"""ScanNet v2 constants and the reader of one scan folder.

Layout (docs/facts.md section 1)::

    <root>/scans/sceneXXXX_YY/sceneXXXX_YY.txt                 "key = value" lines (may end in \\r\\n)
    <root>/scans/sceneXXXX_YY/sceneXXXX_YY_vh_clean_2.ply        vertices x y z float, red green blue alpha uchar
    <root>/scans/sceneXXXX_YY/sceneXXXX_YY_vh_clean_2.labels.ply same vertices + ushort ``label`` (NYU40)

PLY is read with plyfile, not open3d: open3d's tensor reader silently drops ``ushort``
properties, which would lose the labels.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

# --- scene types (ScanNet ids 1..21) -------------------------------------------------------
SCENE_TYPES: tuple[str, ...] = (
    "Apartment", "Bathroom", "Bedroom / Hotel", "Bookstore / Library", "Classroom", "Closet",
    "ComputerCluster", "Conference Room", "Copy/Mail Room", "Dining Room", "Game room", "Gym",
    "Hallway", "Kitchen", "Laundry Room", "Living room / Lounge", "Lobby", "Office", "Stairs",
    "Storage/Basement/Garage", "Misc.",
)
NUM_SCENE_TYPES = len(SCENE_TYPES)  # 21: models always predict all of them
SCENE_TYPE_IDS: dict[str, int] = {name: i + 1 for i, name in enumerate(SCENE_TYPES)}
# The 13 classes the ScanNet benchmark evaluates (docs/facts.md section 2).
BENCHMARK_SCENE_TYPES: tuple[int, ...] = (1, 2, 3, 4, 8, 9, 13, 14, 15, 16, 18, 20, 21)
SHORT_NAMES: dict[int, str] = {
    1: "apartment", 2: "bathroom", 3: "bedroom", 4: "library", 5: "classroom", 6: "closet",
    7: "computer cluster", 8: "conference room", 9: "copy room", 10: "dining room",
    11: "game room", 12: "gym", 13: "hallway", 14: "kitchen", 15: "laundry room",
    16: "living room", 17: "lobby", 18: "office", 19: "stairs", 20: "storage", 21: "misc",
}

# --- semantic classes (NYU40 -> train ids 0..19) ------------------------------------------
NYU40_TRAIN_IDS: tuple[int, ...] = (1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 14, 16, 24, 28, 33, 34, 36, 39)
SEMANTIC_CLASSES: tuple[str, ...] = (
    "wall", "floor", "cabinet", "bed", "chair", "sofa", "table", "door", "window", "bookshelf",
    "picture", "counter", "desk", "curtain", "refrigerator", "shower curtain", "toilet", "sink",
    "bathtub", "otherfurniture",
)
NUM_SEMANTIC_CLASSES = len(SEMANTIC_CLASSES)  # 20
IGNORE = -100  # torch's default ignore_index: every NYU40 id outside the 20, 0 included
_NYU40_TO_TRAIN = np.full(65536, IGNORE, dtype=np.int64)
_NYU40_TO_TRAIN[list(NYU40_TRAIN_IDS)] = np.arange(NUM_SEMANTIC_CLASSES)


class ScanError(ValueError):
    """An expected fault in one scan's files; the message names the file and the cause."""


@dataclass
class Scan:
    scene_id: str
    xyz: np.ndarray  # float32 (N, 3), metres, axis-aligned when the .txt gives axisAlignment
    rgb: np.ndarray  # uint8 (N, 3)
    sem: np.ndarray  # int64 (N,), train ids 0..19 or IGNORE
    scene_type: int  # 1..21, 0 when unknown (test scans)


def _fold(name: str) -> str:
    return re.sub(r"\s+", " ", name).strip().casefold()


_FOLDED_IDS = {_fold(n): i for n, i in SCENE_TYPE_IDS.items()}


def scene_type_id(name: str) -> int:
    """ScanNet id 1..21 of a raw ``sceneType`` string (case and white space insensitive)."""
    try:
        return _FOLDED_IDS[_fold(name)]
    except KeyError:
        raise ScanError(f"unknown scene type {name!r}") from None


def nyu40_to_train(labels: np.ndarray) -> np.ndarray:
    return _NYU40_TO_TRAIN[np.asarray(labels, dtype=np.int64)]


def scan_files(scan_dir: Path) -> dict[str, Path]:
    scan_dir = Path(scan_dir)
    sid = scan_dir.name
    return {
        "txt": scan_dir / f"{sid}.txt",
        "ply": scan_dir / f"{sid}_vh_clean_2.ply",
        "labels": scan_dir / f"{sid}_vh_clean_2.labels.ply",
    }


def read_meta(path: Path) -> dict[str, str]:
    """ScanNet's ``key = value`` text file (``\\r\\n`` or ``\\n`` endings)."""
    meta: dict[str, str] = {}
    try:
        text = Path(path).read_text(encoding="utf-8", errors="replace")
    except OSError as e:
        raise ScanError(f"{path}: cannot read ({e.strerror or e})") from None
    for line in text.splitlines():
        if " = " in line:
            key, value = line.split(" = ", 1)
            meta[key.strip()] = value.strip()
    return meta


_FACE_LIST_LEN = {"face": {"vertex_indices": 3, "vertex_index": 3}}


def _read_vertices(path: Path, names: tuple[str, ...]) -> dict[str, np.ndarray]:
    from plyfile import PlyData

    if not path.is_file():
        raise ScanError(f"{path}: missing file")
    try:
        try:
            # Memory-maps the file; without known face-list lengths plyfile parses the ~300k
            # faces of a ScanNet mesh one by one in Python (over 1 s per file).
            ply = PlyData.read(str(path), known_list_len=_FACE_LIST_LEN)
        except Exception:  # noqa: BLE001 - e.g. faces that are not all triangles: the general parser
            ply = PlyData.read(str(path), mmap=False)
        vertex = ply["vertex"]
        data = vertex.data
    except Exception as e:  # noqa: BLE001 - plyfile raises many types for malformed files
        raise ScanError(f"{path}: not a readable PLY file ({type(e).__name__}: {e})") from None
    missing = [n for n in names if n not in data.dtype.names]
    if missing:
        raise ScanError(f"{path}: vertex properties missing: {', '.join(missing)}")
    return {n: np.asarray(data[n]) for n in names}


def read_scan(scan_dir: str | Path) -> Scan:
    """Read one ScanNet scan folder; raise :class:`ScanError` naming the file on bad input."""
    scan_dir = Path(scan_dir)
    files = scan_files(scan_dir)
    v = _read_vertices(files["ply"], ("x", "y", "z", "red", "green", "blue"))
    xyz = np.stack([v["x"], v["y"], v["z"]], axis=1).astype(np.float32)
    rgb = np.stack([v["red"], v["green"], v["blue"]], axis=1).astype(np.uint8)
    if len(xyz) == 0:
        raise ScanError(f"{files['ply']}: empty cloud (0 vertices)")
    if not np.isfinite(xyz).all():
        raise ScanError(f"{files['ply']}: non-finite (NaN or infinite) coordinates")

    if files["labels"].exists():
        label = _read_vertices(files["labels"], ("label",))["label"]
        if len(label) != len(xyz):
            raise ScanError(
                f"{files['labels']}: {len(label)} labelled vertices, but {files['ply'].name} has {len(xyz)}"
            )
        sem = nyu40_to_train(label)
    else:  # test scans ship without labels
        sem = np.full(len(xyz), IGNORE, dtype=np.int64)

    meta = read_meta(files["txt"]) if files["txt"].exists() else {}
    scene_type = 0
    if "sceneType" in meta:
        try:
            scene_type = scene_type_id(meta["sceneType"])
        except ScanError as e:
            raise ScanError(f"{files['txt']}: {e}") from None
    if "axisAlignment" in meta:
        try:
            m = np.array([float(t) for t in meta["axisAlignment"].split()], dtype=np.float64)
            m = m.reshape(4, 4)
        except ValueError:
            raise ScanError(f"{files['txt']}: axisAlignment is not 16 numbers") from None
        xyz_h = np.concatenate([xyz.astype(np.float64), np.ones((len(xyz), 1))], axis=1)
        xyz = (xyz_h @ m.T)[:, :3].astype(np.float32)
    return Scan(scene_id=scan_dir.name, xyz=xyz, rgb=rgb, sem=sem, scene_type=scene_type)


def write_scan(scan_dir: str | Path, scan: Scan, meta: dict[str, str] | None = None,
               faces: np.ndarray | None = None, labels_nyu40: np.ndarray | None = None,
               write_labels: bool = True) -> None:
    """Write ``scan`` in ScanNet's exact on-disk layout (binary little-endian PLY, ``\\r\\n`` .txt).

    ``scan.xyz`` is written as given (the caller puts the raw, unaligned coordinates there and
    the matching ``axisAlignment`` into ``meta``). Labels are NYU40 ids: ``labels_nyu40`` when
    given, else ``scan.sem`` mapped back to NYU40 (IGNORE -> 0).
    """
    from plyfile import PlyData, PlyElement

    scan_dir = Path(scan_dir)
    scan_dir.mkdir(parents=True, exist_ok=True)
    files = scan_files(scan_dir)
    n = len(scan.xyz)
    vert = np.empty(n, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"),
                              ("red", "u1"), ("green", "u1"), ("blue", "u1"), ("alpha", "u1")])
    vert["x"], vert["y"], vert["z"] = scan.xyz[:, 0], scan.xyz[:, 1], scan.xyz[:, 2]
    vert["red"], vert["green"], vert["blue"] = scan.rgb[:, 0], scan.rgb[:, 1], scan.rgb[:, 2]
    vert["alpha"] = 255
    if faces is None:
        faces = np.zeros((0, 3), dtype=np.int32)
    face = np.empty(len(faces), dtype=[("vertex_indices", "i4", (3,))])
    face["vertex_indices"] = faces
    PlyData([PlyElement.describe(vert, "vertex"), PlyElement.describe(face, "face")],
            text=False, byte_order="<").write(str(files["ply"]))
    if write_labels:
        if labels_nyu40 is None:
            ids = np.asarray((0,) + NYU40_TRAIN_IDS, dtype=np.uint16)
            labels_nyu40 = ids[np.where(scan.sem == IGNORE, 0, scan.sem + 1)]
        lv = np.empty(n, dtype=vert.dtype.descr + [("label", "<u2")])
        for name in vert.dtype.names:
            lv[name] = vert[name]
        lv["label"] = labels_nyu40
        PlyData([PlyElement.describe(lv, "vertex"), PlyElement.describe(face, "face")],
                text=False, byte_order="<").write(str(files["labels"]))
    meta = dict(meta or {})
    if scan.scene_type and "sceneType" not in meta:
        meta["sceneType"] = SCENE_TYPES[scan.scene_type - 1]
    with open(files["txt"], "w", newline="") as f:
        f.write("".join(f"{k} = {v}\r\n" for k, v in meta.items()))
