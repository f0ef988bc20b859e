"""read_scan against files written byte by byte in ScanNet's layout (not with write_scan)."""
from pathlib import Path

import numpy as np
import pytest

from datamodules.scannet import IGNORE, NYU40_TRAIN_IDS, Scan, ScanError, read_scan, scene_type_id, write_scan

SID = "scene0042_01"
# ScanNet's vh_clean_2 header, as written by VCGLIB
VERTEX_PROPS = [("x", "<f4"), ("y", "<f4"), ("z", "<f4"),
                ("red", "u1"), ("green", "u1"), ("blue", "u1"), ("alpha", "u1")]
PLY_TYPES = {"<f4": "float", "|u1": "uchar", "<u2": "ushort", "<i4": "int", "<f8": "double"}


def ply_bytes(vertex: np.ndarray, faces: np.ndarray | None = None) -> bytes:
    """Binary little-endian PLY of a structured vertex array, with 'list uchar int' faces."""
    faces = np.zeros((0, 3), np.int32) if faces is None else faces
    head = ["ply", "format binary_little_endian 1.0", "comment VCGLIB generated",
            f"element vertex {len(vertex)}"]
    head += [f"property {PLY_TYPES[vertex.dtype[n].str]} {n}" for n in vertex.dtype.names]
    head += [f"element face {len(faces)}", "property list uchar int vertex_indices", "end_header"]
    face = np.empty(len(faces), dtype=[("n", "u1"), ("v", "<i4", (3,))])
    face["n"], face["v"] = 3, faces
    return ("\n".join(head) + "\n").encode() + vertex.tobytes() + face.tobytes()


def vertices(xyz, rgb, extra=(), order=None):
    props = VERTEX_PROPS + [(n, dt) for n, dt, _ in extra]
    if order is not None:
        props = [next(p for p in props if p[0] == n) for n in order]
    v = np.empty(len(xyz), dtype=props)
    values = {c: xyz[:, i] for i, c in enumerate("xyz")}
    values.update({c: rgb[:, i] for i, c in enumerate(("red", "green", "blue"))}, alpha=255)
    values.update({name: val for name, _, val in extra})
    for name in v.dtype.names:  # an ``order`` may leave properties out
        v[name] = values[name]
    return v


def write_raw_scan(root: Path, xyz, rgb, labels=None, txt: str | None = "sceneType = Office\r\n",
                   faces=None, sid=SID) -> Path:
    d = root / sid
    d.mkdir(parents=True, exist_ok=True)
    (d / f"{sid}_vh_clean_2.ply").write_bytes(ply_bytes(vertices(xyz, rgb), faces))
    if labels is not None:
        lv = vertices(xyz, rgb, extra=[("label", "<u2", labels)])
        (d / f"{sid}_vh_clean_2.labels.ply").write_bytes(ply_bytes(lv, faces))
    if txt is not None:
        (d / f"{sid}.txt").write_bytes(txt.encode())
    return d


@pytest.fixture
def cloud():
    rng = np.random.default_rng(0)
    n = 500
    xyz = (rng.random((n, 3)) * [5.5, 5.1, 2.4]).astype(np.float32)
    rgb = rng.integers(0, 256, (n, 3), dtype=np.uint8)
    labels = rng.choice(np.arange(41, dtype=np.uint16), n)  # every NYU40 id, 0 and unmapped ones too
    faces = rng.integers(0, n, (2 * n, 3)).astype(np.int32)
    return xyz, rgb, labels, faces


def expected_sem(labels):
    lut = {nyu: i for i, nyu in enumerate(NYU40_TRAIN_IDS)}
    return np.array([lut.get(int(v), IGNORE) for v in labels], dtype=np.int64)


def test_reads_scannet_layout_exactly(tmp_path, cloud):
    xyz, rgb, labels, faces = cloud
    txt = "colorHeight = 968\r\nsceneType = Bedroom / Hotel\r\nnumDepthFrames = 5578\r\n"
    scan = read_scan(write_raw_scan(tmp_path, xyz, rgb, labels, txt, faces))
    assert scan.scene_id == SID and scan.scene_type == 3
    assert scan.xyz.dtype == np.float32 and scan.rgb.dtype == np.uint8 and scan.sem.dtype == np.int64
    np.testing.assert_array_equal(scan.xyz, xyz)  # identity without axisAlignment
    np.testing.assert_array_equal(scan.rgb, rgb)
    np.testing.assert_array_equal(scan.sem, expected_sem(labels))
    assert (scan.sem == IGNORE).any() and set(np.unique(scan.sem)) - {IGNORE} == set(range(20))


def test_axis_alignment_is_applied(tmp_path, cloud):
    xyz, rgb, labels, faces = cloud
    c, s = np.cos(0.3), np.sin(0.3)
    m = np.array([[c, -s, 0, 1.5], [s, c, 0, -2.0], [0, 0, 1, 0.25], [0, 0, 0, 1]])
    txt = f"axisAlignment = {' '.join(f'{v:.9f}' for v in m.ravel())} \r\nsceneType = Kitchen\r\n"
    scan = read_scan(write_raw_scan(tmp_path, xyz, rgb, labels, txt, faces))
    m = np.array([float(f"{v:.9f}") for v in m.ravel()]).reshape(4, 4)
    want = xyz.astype(np.float64) @ m[:3, :3].T + m[:3, 3]
    np.testing.assert_allclose(scan.xyz, want, atol=1e-5)
    assert scan.scene_type == 14


@pytest.mark.parametrize("raw, sid", [
    ("Living room / Lounge", 16), ("  living ROOM   /  lounge ", 16), ("copy/mail room", 9),
    ("Storage/Basement/Garage", 20), ("MISC.", 21), ("Conference\tRoom", 8),
])
def test_scene_type_is_case_and_space_insensitive(tmp_path, cloud, raw, sid):
    xyz, rgb, labels, _ = cloud
    assert scene_type_id(raw) == sid
    assert read_scan(write_raw_scan(tmp_path, xyz, rgb, labels, f"sceneType = {raw}\r\n")).scene_type == sid


def test_reordered_and_extra_vertex_properties_load_by_name(tmp_path, cloud):
    xyz, rgb, labels, faces = cloud
    d = write_raw_scan(tmp_path, xyz, rgb, labels, faces=faces)
    normals = np.ones(len(xyz), np.float32)
    order = ["red", "nx", "z", "green", "x", "alpha", "blue", "quality", "y"]
    v = vertices(xyz, rgb, extra=[("nx", "<f4", normals), ("quality", "<f8", 0.5)], order=order)
    (d / f"{SID}_vh_clean_2.ply").write_bytes(ply_bytes(v, faces))
    lv = vertices(xyz, rgb, extra=[("label", "<u2", labels)], order=["label", "y", "x", "z", "blue",
                                                                       "green", "red", "alpha"])
    (d / f"{SID}_vh_clean_2.labels.ply").write_bytes(ply_bytes(lv, faces))
    scan = read_scan(d)
    np.testing.assert_array_equal(scan.xyz, xyz)
    np.testing.assert_array_equal(scan.rgb, rgb)
    np.testing.assert_array_equal(scan.sem, expected_sem(labels))


def test_non_triangle_faces_and_ascii_ply_still_load(tmp_path, cloud):
    xyz, rgb, labels, _ = cloud
    d = write_raw_scan(tmp_path, xyz, rgb, labels)
    v = vertices(xyz, rgb)
    head = ["ply", "format ascii 1.0", f"element vertex {len(v)}"]
    head += [f"property {PLY_TYPES[v.dtype[n].str]} {n}" for n in v.dtype.names]
    head += ["element face 2", "property list uchar int vertex_indices", "end_header"]
    rows = [" ".join(repr(float(r[i])) if i < 3 else str(int(r[i])) for i in range(7)) for r in v]
    (d / f"{SID}_vh_clean_2.ply").write_text("\n".join(head + rows + ["3 0 1 2", "4 0 1 2 3"]) + "\n")
    np.testing.assert_array_equal(read_scan(d).xyz, xyz)
    # binary, one quad among triangles: the fast memory-mapped path refuses, the general one reads it
    quad = b"\x04" + np.array([0, 1, 2, 3], "<i4").tobytes()
    data = ply_bytes(v, np.array([[0, 1, 2]], np.int32)).replace(b"element face 1", b"element face 2")
    (d / f"{SID}_vh_clean_2.ply").write_bytes(data + quad)
    np.testing.assert_array_equal(read_scan(d).xyz, xyz)


def test_missing_labels_and_scene_type_are_allowed(tmp_path, cloud):
    xyz, rgb, _, faces = cloud
    scan = read_scan(write_raw_scan(tmp_path, xyz, rgb, None, "numColorFrames = 10\r\n", faces))
    assert (scan.sem == IGNORE).all() and scan.sem.dtype == np.int64 and len(scan.sem) == len(xyz)
    assert scan.scene_type == 0
    scan = read_scan(write_raw_scan(tmp_path / "b", xyz, rgb, None, None, faces))  # no .txt at all
    assert scan.scene_type == 0


def _one_line_naming(e: pytest.ExceptionInfo, path: Path, *words: str):
    msg = str(e.value)
    assert "\n" not in msg and str(path) in msg, msg
    assert all(w in msg for w in words), msg


def test_truncated_and_non_ply_vertex_files(tmp_path, cloud):
    xyz, rgb, labels, faces = cloud
    d = write_raw_scan(tmp_path, xyz, rgb, labels, faces=faces)
    ply = d / f"{SID}_vh_clean_2.ply"
    full = ply.read_bytes()
    for cut in (len(full) - 7, len(full) // 2, 100, 0):
        ply.write_bytes(full[:cut])
        with pytest.raises(ScanError) as e:
            read_scan(d)
        _one_line_naming(e, ply, "not a readable PLY")
    ply.write_bytes(b"\x00\x01garbage, not a mesh" * 50)
    with pytest.raises(ScanError) as e:
        read_scan(d)
    _one_line_naming(e, ply, "not a readable PLY")
    ply.unlink()
    with pytest.raises(ScanError) as e:
        read_scan(d)
    _one_line_naming(e, ply, "missing")


def test_missing_vertex_property(tmp_path, cloud):
    xyz, rgb, labels, faces = cloud
    d = write_raw_scan(tmp_path, xyz, rgb, labels, faces=faces)
    v = vertices(xyz, rgb, order=["x", "y", "z", "red", "green", "alpha"])
    (d / f"{SID}_vh_clean_2.ply").write_bytes(ply_bytes(v, faces))
    with pytest.raises(ScanError) as e:
        read_scan(d)
    _one_line_naming(e, d / f"{SID}_vh_clean_2.ply", "blue")


def test_labels_with_another_vertex_count(tmp_path, cloud):
    xyz, rgb, labels, faces = cloud
    d = write_raw_scan(tmp_path, xyz, rgb, labels, faces=faces)
    lv = vertices(xyz[:-3], rgb[:-3], extra=[("label", "<u2", labels[:-3])])
    (d / f"{SID}_vh_clean_2.labels.ply").write_bytes(ply_bytes(lv))
    with pytest.raises(ScanError) as e:
        read_scan(d)
    _one_line_naming(e, d / f"{SID}_vh_clean_2.labels.ply", str(len(xyz) - 3), str(len(xyz)))


def test_unknown_scene_type(tmp_path, cloud):
    xyz, rgb, labels, faces = cloud
    d = write_raw_scan(tmp_path, xyz, rgb, labels, "sceneType = Spaceship Bridge\r\n", faces)
    with pytest.raises(ScanError) as e:
        read_scan(d)
    _one_line_naming(e, d / f"{SID}.txt", "unknown scene type", "Spaceship Bridge")


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_coordinates(tmp_path, cloud, bad):
    xyz, rgb, labels, faces = cloud
    xyz = xyz.copy()
    xyz[17, 1] = bad
    d = write_raw_scan(tmp_path, xyz, rgb, labels, faces=faces)
    with pytest.raises(ScanError) as e:
        read_scan(d)
    _one_line_naming(e, d / f"{SID}_vh_clean_2.ply", "non-finite")


def test_empty_cloud(tmp_path):
    empty = np.zeros((0, 3), np.float32)
    d = write_raw_scan(tmp_path, empty, np.zeros((0, 3), np.uint8), np.zeros(0, np.uint16))
    with pytest.raises(ScanError) as e:
        read_scan(d)
    _one_line_naming(e, d / f"{SID}_vh_clean_2.ply", "empty")


def test_write_scan_round_trips_through_the_reader(tmp_path, cloud):
    xyz, rgb, labels, faces = cloud
    sem = expected_sem(labels)
    write_scan(tmp_path / SID, Scan(SID, xyz, rgb, sem, 18), faces=faces)
    d = tmp_path / SID
    assert (d / f"{SID}.txt").read_bytes() == b"sceneType = Office\r\n"
    scan = read_scan(d)
    np.testing.assert_array_equal(scan.xyz, xyz)
    np.testing.assert_array_equal(scan.rgb, rgb)
    np.testing.assert_array_equal(scan.sem, sem)
    assert scan.scene_type == 18
