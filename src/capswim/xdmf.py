"""ParaView indexes of a run directory's snapshots: ``<body>.xdmf`` (XDMF 3 + HDF5).

The snapshots themselves are written by :mod:`capswim.io`; this module only
writes the temporal collections that reference their datasets.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import h5py
import numpy as np

from .io import BODIES, SnapshotRecord, atomic_write_text, list_snapshots

__all__ = ["write_xdmf"]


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


def write_xdmf(run_dir: str | Path) -> list[Path]:
    """(Re)write ``<body>.xdmf`` for every body present in the snapshots, atomically.

    Each file is an Xdmf 3 temporal collection with one uniform grid per
    snapshot (its own geometry, so moving meshes play back), referencing the
    HDF5 datasets by paths relative to the run directory. Per-element data
    are Cell attributes, per-node data Node attributes.
    """
    run_dir = Path(run_dir)
    records = list_snapshots(run_dir)
    written = []
    for body in BODIES:
        root = ET.Element("Xdmf", Version="3.0")
        domain = ET.SubElement(root, "Domain")
        collection = ET.SubElement(domain, "Grid", Name=body, GridType="Collection",
                                   CollectionType="Temporal")
        for rec in records:
            with h5py.File(rec.path, "r") as h5:
                if body in h5:
                    ref = rec.path.relative_to(run_dir).as_posix()
                    _xdmf_grid(collection, body, rec, h5[body], ref)
        if len(collection):
            ET.indent(root)
            text = '<?xml version="1.0"?>\n' + ET.tostring(root, encoding="unicode") + "\n"
            written.append(atomic_write_text(run_dir / f"{body}.xdmf", text))
        elif (run_dir / f"{body}.xdmf").exists():
            (run_dir / f"{body}.xdmf").unlink()
    return written
