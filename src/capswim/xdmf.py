"""ParaView indexes of a run directory's snapshots: ``<body>.xdmf`` (XDMF 3 + HDF5).

The snapshots themselves are written by :mod:`capswim.io`; this module only
writes the temporal collections that reference their datasets:

- :func:`append_xdmf`: after each new snapshot, one grid is added to each
  body's index; only the new snapshot file is opened (the earlier grids are
  read back from the index itself), so a run's indexing cost per snapshot
  does not grow with the number of earlier snapshot files;
- :func:`write_xdmf`: the full rescan of every snapshot file (the simple
  twin, and the fallback when an index is missing or stale);
- :func:`sync_xdmf`: on resume, the indexes cut back to the snapshots kept
  (a checkpoint rollback drops the later ones), rebuilt by a full rescan
  once if they do not match the snapshot files.

Every index is written atomically (temporary file, then rename): a crash
mid-write leaves the previous valid index.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path

import h5py
import numpy as np

from .io import (_SNAPSHOT_NAME, BODIES, SNAPSHOT_DIR, XDMF_FILES, SnapshotRecord,
                 atomic_write_text, list_snapshots, snapshot_path)

__all__ = ["write_xdmf", "append_xdmf", "sync_xdmf", "xdmf_text"]

_GRID_NAME = re.compile(r"^(?:capsule|squirmer)_(\d{6})$")


def _data_item(parent: ET.Element, ref: str, dataset: h5py.Dataset) -> None:
    number = "Int" if np.issubdtype(dataset.dtype, np.integer) else "Float"
    item = ET.SubElement(parent, "DataItem", DataType=number,
                         Precision=str(dataset.dtype.itemsize),
                         Dimensions=" ".join(str(n) for n in dataset.shape), Format="HDF")
    item.text = f"{ref}:{dataset.name}"


def _attribute_type(shape: tuple[int, ...]) -> str:
    if len(shape) == 1:
        return "Scalar"
    return {3: "Vector", 9: "Tensor"}.get(shape[1], "Matrix")


def _xdmf_grid(collection: ET.Element, body: str, record: SnapshotRecord,
               g: h5py.Group, ref: str) -> None:
    grid = ET.SubElement(collection, "Grid", Name=f"{body}_{record.index:06d}", GridType="Uniform")
    ET.SubElement(grid, "Time", Value=repr(record.time))
    topo = ET.SubElement(grid, "Topology", TopologyType="Triangle",
                         NumberOfElements=str(g["cells"].shape[0]), NodesPerElement="3")
    _data_item(topo, ref, g["cells"])
    geo = ET.SubElement(grid, "Geometry", GeometryType="XYZ")
    _data_item(geo, ref, g["points"])
    for kind, center in (("point_data", "Node"), ("cell_data", "Cell")):
        for name, ds in g[kind].items():
            attr = ET.SubElement(grid, "Attribute", Name=name,
                                 AttributeType=_attribute_type(ds.shape), Center=center)
            _data_item(attr, ref, ds)


def _new_index(body: str) -> tuple[ET.Element, ET.Element]:
    """An empty temporal collection: ``(root, collection)``."""
    root = ET.Element("Xdmf", Version="3.0")
    domain = ET.SubElement(root, "Domain")
    collection = ET.SubElement(domain, "Grid", Name=body, GridType="Collection",
                               CollectionType="Temporal")
    return root, collection


def xdmf_text(root: ET.Element) -> str:
    """The text of an index (indented; the same for the same grids however they were made)."""
    ET.indent(root)
    return '<?xml version="1.0"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def _read_index(path: Path, body: str) -> tuple[ET.Element, ET.Element, list[int]] | None:
    """``(root, collection, snapshot indexes of its grids)`` of an index; None when it is
    missing or is not one this module wrote."""
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError):
        return None
    collection = root.find("Domain/Grid")
    if root.tag != "Xdmf" or collection is None or collection.get("Name") != body:
        return None
    indexes = []
    for grid in collection.findall("Grid"):
        m = _GRID_NAME.match(grid.get("Name", ""))
        if m is None or not grid.get("Name").startswith(body):
            return None
        indexes.append(int(m.group(1)))
    return root, collection, indexes


def write_xdmf(run_dir: str | Path) -> list[Path]:
    """(Re)write ``<body>.xdmf`` for every body present in the snapshots, atomically.

    Each file is an Xdmf 3 temporal collection with one uniform grid per
    snapshot (its own geometry, so moving meshes play back), referencing the
    HDF5 datasets by paths relative to the run directory. Per-element data
    are Cell attributes, per-node data Node attributes. Opens every snapshot
    file (the full rescan; :func:`append_xdmf` is the incremental twin).
    """
    run_dir = Path(run_dir)
    records = list_snapshots(run_dir)
    written = []
    for body in BODIES:
        root, collection = _new_index(body)
        for rec in records:
            with h5py.File(rec.path, "r") as h5:
                if body in h5:
                    ref = rec.path.relative_to(run_dir).as_posix()
                    _xdmf_grid(collection, body, rec, h5[body], ref)
        if len(collection):
            written.append(atomic_write_text(run_dir / XDMF_FILES[body], xdmf_text(root)))
        elif (run_dir / XDMF_FILES[body]).exists():
            (run_dir / XDMF_FILES[body]).unlink()
    return written


_HEAD = '<?xml version="1.0"?>\n<Xdmf Version="3.0">\n  <Domain>\n'
_TAIL = "    </Grid>\n  </Domain>\n</Xdmf>\n"


def _opening(body: str) -> str:
    return f'{_HEAD}    <Grid Name="{body}" GridType="Collection" CollectionType="Temporal">\n'


def _last_grid(text: str, body: str) -> int | None:
    """The snapshot index of the last grid of an index's text (-1 when it has none); None
    when the text is not a whole index of ``body`` as :func:`xdmf_text` writes it."""
    if not text.startswith(_opening(body)) or not text.endswith(_TAIL):
        return None
    key = f'<Grid Name="{body}_'
    at = text.rfind(key)
    if at < 0:
        return -1
    digits = text[at + len(key): at + len(key) + 6]
    return int(digits) if digits.isdigit() else None


def _grid_text(body: str, record: SnapshotRecord, g: h5py.Group, ref: str) -> str:
    """One grid as it reads inside an index of :func:`xdmf_text` (indented, with its newline)."""
    holder = ET.Element("Grid")
    _xdmf_grid(holder, body, record, g, ref)
    grid = holder[0]
    ET.indent(grid, level=3)
    grid.tail = None
    return "      " + ET.tostring(grid, encoding="unicode") + "\n"


def append_xdmf(run_dir: str | Path, index: int) -> list[Path]:
    """Add snapshot ``index`` (already written) to each body's index, atomically.

    Opens only ``snapshots/snap_<index>.h5`` and inserts its grid before the
    closing tags of the existing ``<body>.xdmf`` text (no earlier snapshot
    file is opened, no XML is parsed). An index that is missing (while
    ``index > 0``), not whole, or whose last grid is of this or a later
    snapshot (stale) is rebuilt by :func:`write_xdmf` instead. The result
    equals the full rescan's text. Returns the indexes written.
    """
    run_dir = Path(run_dir)
    path = snapshot_path(run_dir, index)
    ref = path.relative_to(run_dir).as_posix()
    texts = {}
    with h5py.File(path, "r") as h5:
        record = SnapshotRecord(index, path, float(h5.attrs["time"]))
        for body in BODIES:
            if body not in h5:
                continue
            target = run_dir / XDMF_FILES[body]
            if target.exists():
                text = target.read_text()
            elif index == 0:
                text = _opening(body) + _TAIL             # an index without grids yet
            else:
                return write_xdmf(run_dir)                # missing: the full rescan
            last = _last_grid(text, body)
            if last is None or last >= index:
                return write_xdmf(run_dir)                # not whole, or stale: the full rescan
            cut = len(text) - len(_TAIL)
            texts[target] = text[:cut] + _grid_text(body, record, h5[body], ref) + text[cut:]
    return [atomic_write_text(target, text) for target, text in texts.items()]


def sync_xdmf(run_dir: str | Path, n_snapshots: int) -> list[Path]:
    """On resume: the indexes hold exactly the snapshots ``0 .. n_snapshots - 1``.

    Grids of later snapshots (dropped by a checkpoint rollback) are removed
    from each index. When the grids left are not the snapshot files present
    (compared by name), or the index of a body of the first snapshot is
    missing or unreadable, the indexes are rebuilt once by the full rescan
    (:func:`write_xdmf`). Opens at most the first snapshot file (for its
    bodies) unless it rebuilds. Returns the indexes written.
    """
    run_dir = Path(run_dir)
    folder = run_dir / SNAPSHOT_DIR
    names = (_SNAPSHOT_NAME.match(p.name) for p in (folder.iterdir() if folder.is_dir() else ()))
    files = sorted(k for k in (int(m.group(1)) for m in names if m) if k < n_snapshots)
    if not files:
        return write_xdmf(run_dir)                        # removes any index left
    with h5py.File(snapshot_path(run_dir, files[0]), "r") as h5:
        bodies = [body for body in BODIES if body in h5]
    found = {body: _read_index(run_dir / XDMF_FILES[body], body) for body in BODIES}
    for body in BODIES:
        kept = None if found[body] is None else [k for k in found[body][2] if k < n_snapshots]
        if (body in bodies) != (kept is not None) or (kept is not None and kept != files):
            return write_xdmf(run_dir)
    written = []
    for body in bodies:
        root, collection, grids = found[body]
        if all(k < n_snapshots for k in grids):
            continue
        for grid, k in zip(collection.findall("Grid"), grids):
            if k >= n_snapshots:
                collection.remove(grid)
        written.append(atomic_write_text(run_dir / XDMF_FILES[body], xdmf_text(root)))
    return written
